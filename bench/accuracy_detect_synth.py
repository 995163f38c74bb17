"""Accuracy of `eurocalib detect` against synthetic truth, the figures that go with bench_detect.py.

Speed changes to the detector are only worth having at full accuracy; this prints the accuracy
figures on seeded synthetic sequences (both cameras), with the metric of
tests/test_detect_synth.py (imported, so the two cannot drift apart): recall of fully visible
tags >= 15 px wide (>= 99 %), wrong ids (0), corners where the truth has none (0), median and
99th percentile corner error (<= 0.05 px, <= 0.2 px). The sequences are longer and more varied
than the test's, so a regression the test's 1.5 s might miss shows here.

    .venv/bin/python bench/accuracy_detect_synth.py [SEED ...]    (default seeds: 1 3 5 7 9)
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DURATION_S = 3.0


def main(argv: list[str]) -> int:
    sys.path.insert(0, str(ROOT / "python"))
    sys.path.insert(0, str(ROOT / "tests"))
    from test_detect_synth import evaluate

    from eurocalib import synthetic

    seeds = [int(a) for a in argv] or [1, 3, 5, 7, 9]
    ok = True
    print(f"synthetic {DURATION_S:.0f} s sequences, cam0 + cam1, detect --jobs 2")
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in ("cam_april", "cam_checkerboard"):
            for seed in seeds:
                out = Path(tmp) / f"{scenario}_{seed}"
                synthetic.generate(out, scenario, seed=seed, duration=DURATION_S)
                t = time.perf_counter()
                s = evaluate(out)
                seconds = time.perf_counter() - t
                good = (s["recall"] >= 0.99 and s["wrong"] == 0 and s["unverified"] == 0 and s["median"] <= 0.05
                        and s["p99"] <= 0.2)
                ok = ok and good
                unit = "tags" if scenario == "cam_april" else "boards"
                print(f"  {scenario:16s} seed {seed}: recall {100 * s['recall']:6.2f} % of {s['expected']:5d} {unit:6s} "
                      f"wrong {s['wrong']}  unverified {s['unverified']}  at margin {s['at_margin']}  corners {s['corners']:6d}  "
                      f"median {s['median']:.3f} px  p99 {s['p99']:.3f} px  ({seconds:.1f} s)"
                      f"{'' if good else '  <- below the bar'}")
    print("all within the accuracy bar" if ok else "NOT all within the accuracy bar")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
