"""Benchmark: what `batch` costs on top of its steps, and what a rerun costs.

1. Content hashing of a dataset folder (a 10 s synthetic vicon_room sequence plus a large payload
   file standing in for images or a bag): our streamed SHA-256 against coreutils' `sha256sum` over
   the same files (baseline, same run, page cache warm for both), and the cached pass (stat only).
2. A plan of two runs (ground-truth alignment of that sequence and of another), --jobs 2: the
   second, identical call against the first.
   Target: under 15 % of the first call's time; checked here, not in the tests.

    .venv/bin/python bench/bench_batch.py [--payload-mb 512]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

RERUN_TARGET = 0.15


def make_inputs(root: Path, payload_mb: int) -> Path:
    from eurocalib import synthetic

    for name, seed in (("a", 5), ("b", 6)):
        synthetic.generate(root / name, "vicon_room", seed=seed, duration=10.0, images=False)
    rng = np.random.default_rng(1)
    with open(root / "a" / "payload.bin", "wb") as f:  # outside mav0: hashed, never read by a command
        for _ in range(payload_mb):
            f.write(rng.bytes(1 << 20))
    gravity = float(np.linalg.norm(synthetic.read_truth(root / "a")["gravity_world"]))  # what synth simulated with
    (root / "plan.yaml").write_text("".join(
        f"  - name: {n}\n    dataset: {n}\n    steps:\n      - align-groundtruth: [--gravity, {gravity!r}, --no-plots]\n"
        for n in ("a", "b")).join(["runs:\n", ""]))
    return root / "a"


def sha256sum_all(folder: Path) -> None:
    files = sorted(str(p) for p in folder.rglob("*") if p.is_file())
    subprocess.run(["sha256sum", *files], check=True, stdout=subprocess.DEVNULL)


def timed(f):
    t = time.perf_counter()
    f()
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--payload-mb", type=int, default=512)
    args = ap.parse_args()
    from eurocalib import batch

    tmp = Path(tempfile.mkdtemp(prefix="bench_batch_"))
    try:
        seq = make_inputs(tmp, args.payload_mb)
        mb = sum(p.stat().st_size for p in seq.rglob("*") if p.is_file()) / 2**20
        sha256sum_all(seq)  # warm the page cache
        t_base = timed(lambda: sha256sum_all(seq))
        h = batch._Hasher({})
        t_ours = timed(lambda: h.path(str(seq)))
        t_cached = timed(lambda: batch._Hasher(dict(h.used)).path(str(seq)))
        print(f"hash {mb:.0f} MB in {len(h.used)} files: {t_ours:.2f} s ({mb / t_ours:.0f} MB/s); "
              f"sha256sum {t_base:.2f} s, ratio {t_ours / t_base:.2f}x; cached (stat only) {t_cached * 1e3:.1f} ms")

        cmd = [sys.executable, "-m", "eurocalib.cli", "batch", str(tmp / "plan.yaml"), "-o", str(tmp / "out"),
               "--jobs", "2"]
        t_first = timed(lambda: subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL))
        t_second = timed(lambda: subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL))
        ratio = t_second / t_first
        print(f"batch, 2 runs: first call {t_first:.1f} s, identical second call {t_second:.2f} s = "
              f"{100 * ratio:.1f} % (target < {100 * RERUN_TARGET:.0f} %)")
        if ratio >= RERUN_TARGET:
            sys.exit(f"rerun took {100 * ratio:.1f} % of the first call (target < {100 * RERUN_TARGET:.0f} %)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    os.environ.pop("EUROCALIB_PROGRESS", None)
    main()
