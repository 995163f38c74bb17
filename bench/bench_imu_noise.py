"""imu-noise on a held-out 3 h, 200 Hz static log: speed against numpy + allantools, and accuracy.

The log is `synth --scenario imu_static` with a seed used nowhere in development (HELD_OUT_SEED;
its per-axis white noise, random walk and Gauss-Markov bias instability are drawn from it).

Speed: the whole command (`eurocalib imu-noise DIR -o OUT`: Python start, reading, Allan
deviation, the fit, plots, report) against `numpy.loadtxt` of the same data.csv plus
`allantools.oadev` of every axis at the same taus, each a fresh process, measured in this run
(best of --repeats). Target: ratio <= 0.5.
Accuracy targets: N within 3 % on every axis; K within 50 % and within 3 of its
own stated standard deviations; the Allan deviation within 1 % of allantools' at the same tau;
sensor.yaml written with all four keys.
Prints the numbers; exit 1 when a target is missed.
Usage: bench_imu_noise.py [--seed N] [--hours 3] [--repeats 2] [--threads 1]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
HELD_OUT_SEED = 2718281

BASELINE = """
import sys, numpy as np, allantools
data = np.loadtxt(sys.argv[1], delimiter=",", comments="#")
taus = np.load(sys.argv[2])
rate = float(sys.argv[3])
adev = [allantools.oadev(data[:, c], rate=rate, data_type="freq", taus=taus)[1] for c in range(1, 7)]
np.save(sys.argv[4], np.array(adev).T)
"""


def timed(cmd) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return time.perf_counter() - t


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=HELD_OUT_SEED)
    ap.add_argument("--hours", type=float, default=3.0)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "python"))
    from eurocalib import synthetic

    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        seq, out = tmp / "static", tmp / "out"
        t = time.perf_counter()
        synthetic.generate(seq, "imu_static", seed=args.seed, duration=args.hours * 3600.0)
        print(f"synth imu_static seed {args.seed}: {args.hours:g} h at 200 Hz in {time.perf_counter() - t:.1f} s")
        ours_cmd = [sys.executable, "-m", "eurocalib.cli", "imu-noise", str(seq), "-o", str(out),
                    "--threads", str(args.threads)]
        ours = [timed(ours_cmd)]
        report = json.loads((out / "report.json").read_text())
        taus = np.asarray(report["per_axis"][0]["allan"]["tau_s"])
        np.save(tmp / "taus.npy", taus)
        base_cmd = [sys.executable, "-c", BASELINE, str(seq / "mav0" / "imu0" / "data.csv"), str(tmp / "taus.npy"),
                    repr(report["recording"]["rate_hz"]), str(tmp / "allantools.npy")]
        base = [timed(base_cmd)]
        for _ in range(args.repeats - 1):
            ours.append(timed(ours_cmd))
            base.append(timed(base_cmd))
        ratio = min(ours) / min(base)
        print(f"speed: imu-noise {min(ours):.1f} s, loadtxt + allantools.oadev {min(base):.1f} s "
              f"({len(taus)} taus x 6 axes): ratio {ratio:.2f} (target <= 0.5)")
        ok &= ratio <= 0.5

        ref = np.load(tmp / "allantools.npy")
        truth = {a["axis"]: a for a in yaml.safe_load((seq / "truth" / "truth.yaml").read_text())["imu0"]["per_axis"]}
        worst_adev = 0.0
        for c, a in enumerate(report["per_axis"]):
            t = truth[a["axis"]]
            dn = a["noise_density"] / t["noise_density"] - 1
            dk = a["random_walk"] / t["random_walk"] - 1
            zk = (a["random_walk"] - t["random_walk"]) / a["random_walk_std"]
            d_adev = float(np.max(np.abs(np.asarray(a["allan"]["adev"]) / ref[:, c] - 1)))
            worst_adev = max(worst_adev, d_adev)
            reading = a["model"]["adev_at_1s"]
            bad = []
            bad += ["N"] if abs(dn) > 0.03 else []
            bad += ["K"] if abs(dk) > 0.5 or abs(zk) > 3 else []
            bad += ["ADEV"] if d_adev > 0.01 else []
            ok &= not bad
            print(f"{a['axis']:8s} N {a['noise_density']:.4e} (truth {t['noise_density']:.4e}, {100 * dn:+.2f} %, "
                  f"reading at 1 s {100 * (reading / t['noise_density'] - 1):+.1f} %)  "
                  f"K {a['random_walk']:.3e} +- {a['random_walk_std']:.1e} (truth {t['random_walk']:.3e}, "
                  f"{100 * dk:+.0f} %, {zk:+.2f} sigma)  B {a['bias_instability']:.2e} +- {a['bias_instability_std']:.1e} "
                  f"[{a['model']['model']}]  ADEV vs allantools max {100 * d_adev:.1e} %" + (f"  FAIL {bad}" if bad else ""))
        s = yaml.safe_load((out / "mav0" / "imu0" / "sensor.yaml").read_text())
        keys = ["gyroscope_noise_density", "gyroscope_random_walk", "accelerometer_noise_density",
                "accelerometer_random_walk"]
        have = all(isinstance(s.get(k), float) and s[k] > 0 for k in keys)
        ok &= have
        print(f"sensor.yaml: {', '.join(f'{k} {s.get(k)}' for k in keys)}" + ("" if have else "  FAIL: keys missing"))
        print(f"report status: {report['status']} {report['status_reason']}")
    print("all targets met" if ok else "some targets missed")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
