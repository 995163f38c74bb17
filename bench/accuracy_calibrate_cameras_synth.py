"""Measurement: calibrate-cameras on rendered, detected synthetic sequences (cam_april,
cam_checkerboard) over several seeds, against the truth: the largest projection difference over
the covered area, stereo rotation and baseline errors, and whether the reported standard
deviations are honest (the RMS of (estimate - truth) / std over all intrinsics of all seeds
should be about 1; the fraction beyond 3 std about 0.3 %). Also the time of each stage.

Usage: accuracy_calibrate_cameras_synth.py [--seeds N] [--duration S] [--scenarios A,B] [--work DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))


def main() -> int:
    from test_calibrate_cameras_synth import E2E_DURATION_S, errors_against_truth, render_detect_calibrate

    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--duration", type=float, default=E2E_DURATION_S)
    p.add_argument("--scenarios", default="cam_april,cam_checkerboard")
    p.add_argument("--work", type=Path, default=None, help="keep the sequences here (default: a temporary folder)")
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = a.work or Path(tmp)
        for scenario in a.scenarios.split(","):
            z = []
            for seed in range(1, a.seeds + 1):
                d = work / f"{scenario}_{seed}"
                seq, det, cal, sec = render_detect_calibrate(d, scenario, seed, a.duration)
                e = errors_against_truth(seq, det, cal)
                for cam, c in e["cameras"].items():
                    z.append(c["err_over_std"])
                    print(f"{scenario} seed {seed} {cam}: max projection diff {c['max_projection_diff_px']:.4f} px, "
                          f"max |err|/std {np.abs(c['err_over_std']).max():.2f}")
                print(f"{scenario} seed {seed}: rotation error {e['rotation_error_deg']:.5f} deg, baseline error "
                      f"{e['baseline_error_mm']:+.4f} mm, rotation err/std {np.round(e['rotation_err_over_std'], 2)}, "
                      f"translation err/std {np.round(e['translation_err_over_std'], 2)}; "
                      + ", ".join(f"{k} {v:.1f} s" for k, v in sec.items()))
            z = np.concatenate(z)
            print(f"{scenario}: RMS of err/std {np.sqrt(np.mean(z ** 2)):.2f} over {len(z)} intrinsics, "
                  f"{np.mean(np.abs(z) > 3):.1%} beyond 3 std")
    return 0


if __name__ == "__main__":
    sys.exit(main())
