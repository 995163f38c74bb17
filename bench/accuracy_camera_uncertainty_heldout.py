"""Measurement: are calibrate-cameras' two projection uncertainties the size of the real errors, on
corners from another generator than ours, and what does compare say of such a calibration?

Corners: mrcal.synthesize_board_observations (tests/heldout_mrcal.py): a 10 x 8 chessboard at
random poses around 1.1 m, an EuRoC-like radtan stereo pair (752 x 480, f 458 px), white noise of
--sigma px. Per camera, real / stated as sqrt(sum e^2 / sum std^2) over the map's grid (what a
1-sigma map states; also the ratio of the medians):

  intrinsics only  raw error of the estimated intrinsics against the true lens, nothing fitted,
                   against projection_uncertainty_intrinsics_only (what swapping intrinsics shows)
  frame-tied       the error of a point tied to the frames against projection_uncertainty (the
                   exact counterpart of mrcal's uncertainty)
  fitted           the projection difference from the truth with the implied rotation fitted
                   against the frame-tied map at infinity (what compare's fitted mode shows)

The bar: the median over seeds and cameras of each within 0.5-2. Then compare of a calibration
(through the CLI) against its truth for a few seeds: the verdict, the intrinsics-only p95 and the
joint test's sigma count. Then model error (--model-error runs: mrcal's rational OPENCV8 lens with
a k3 radtan-4 cannot describe): the noise-only and the cross-validation-widened intrinsics-only
ratios. Optionally (--real DIR) a real recording's cross-validated run: noise-only and widened
uncertainties per camera.

Usage: accuracy_camera_uncertainty_heldout.py [--seeds 201-210] [--sigma 0.2] [--compare-seeds 3]
       [--model-error k3,k3,...] [--real ../shared/data/euroc/imu_april]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))


def _seeds(s: str) -> list[int]:
    if "-" in s:
        a, b = map(int, s.split("-"))
        return list(range(a, b + 1))
    return [int(x) for x in s.split(",")]


def _cli(*args):
    subprocess.run([sys.executable, "-m", "eurocalib.cli", *map(str, args)], check=True, capture_output=True, text=True)


def main() -> int:
    from heldout_mrcal import honesty, synthesize, write_truth_dataset

    from eurocalib import cameras as cc

    p = argparse.ArgumentParser()
    p.add_argument("--seeds", default="201-210")
    p.add_argument("--sigma", type=float, default=0.2)
    p.add_argument("--compare-seeds", type=int, default=3)
    p.add_argument("--model-error", default="-0.008,-0.015")
    p.add_argument("--real", type=Path, default=None)
    a = p.parse_args()
    keys = ("intrinsics_only", "frames_tied", "fitted")
    ratios = {k: [] for k in keys}
    io_over_tied = []
    for seed in _seeds(a.seeds):
        obs, target, truth = synthesize(seed, sigma_px=a.sigma)
        r = cc.calibrate(obs, target)
        h = honesty(r, truth)
        for i, (n, e) in enumerate(h.items()):
            for k in keys:
                ratios[k].append(e[k]["ratio_rms"])
            io_over_tied.append(r.projection_uncertainty_intrinsics_only(i)["median"] /
                                r.projection_uncertainty_infinity(i)["median"])
            print(f"seed {seed} {n}: " + "; ".join(
                f"{k} real/stated {e[k]['ratio_rms']:.2f} (medians {e[k]['ratio_median']:.2f}; stated median "
                f"{e[k]['stated']['median']:.4f} px)" for k in keys)
                + f"; intrinsics-only / frame-tied at infinity {io_over_tied[-1]:.2f}", flush=True)
    ok = True
    for k in keys:
        m = float(np.median(ratios[k]))
        ok &= 0.5 <= m <= 2.0
        print(f"{k}: median real/stated {m:.2f} over {len(ratios[k])} cameras (range {min(ratios[k]):.2f}-"
              f"{max(ratios[k]):.2f}): {'within' if 0.5 <= m <= 2 else 'NOT within'} 0.5-2")
    print(f"intrinsics-only / frame-tied uncertainty at infinity (medians): median {np.median(io_over_tied):.2f}")

    with tempfile.TemporaryDirectory() as tmp:
        for seed in _seeds(a.seeds)[:a.compare_seeds]:
            obs, _, truth = synthesize(seed, sigma_px=0.05)  # about our detector's noise on rendered frames
            w = Path(tmp) / f"s{seed}"
            ds, det, tgt = write_truth_dataset(w / "truth", obs, truth)
            _cli("calibrate-cameras", ds, "--target", tgt, "--detections", det, "-o", w / "cal", "--no-plots")
            _cli("compare", w / "cal", ds, "-o", w / "cmp")
            rep = json.loads((w / "cmp" / "report.json").read_text())
            cams = ", ".join(f"{n} intrinsics-only p95 {c['projection_diff_px']['intrinsics_only']['p95']:.3f} px, "
                             f"fitted p95 {c['projection_diff_px']['fitted']['p95']:.3f} px, joint "
                             f"{c['parameters_joint']['mahalanobis']:.1f} sigma (limit {c['parameters_joint']['limit']:.2f})"
                             for n, c in rep["cameras"].items())
            ok &= rep["verdict"]["status"] == "agree"
            print(f"compare seed {seed} (sigma 0.05 px): {rep['verdict']['status']}; {cams}", flush=True)

    for k3 in [float(x) for x in a.model_error.split(",") if x]:
        seed = _seeds(a.seeds)[0]
        obs, target, truth = synthesize(seed, sigma_px=a.sigma, lensmodel="LENSMODEL_OPENCV8",
                                        extra_distortion=(k3, 0, 0, 0))
        r = cc.calibrate(obs, target)
        cv = cc.cross_validate(obs, target)
        wid = {n: cv["cameras"][n]["widening"]["factor"] for n in obs}
        h0, h1 = honesty(r, truth), honesty(r, truth, wid)
        for n in obs:
            w = cv["cameras"][n]["widening"]
            print(f"model error k3 {k3} {n}: halves' difference / noise rms {w['rms_ratio']:.1f} p95 {w['p95_ratio']:.1f} "
                  f"-> factor {w['factor']:.2f}; intrinsics-only real/stated noise-only "
                  f"{h0[n]['intrinsics_only']['ratio_rms']:.2f}, widened {h1[n]['intrinsics_only']['ratio_rms']:.2f} "
                  f"(raw error p95 {h0[n]['intrinsics_only']['real']['p95']:.3f} px)", flush=True)

    if a.real is not None:
        with tempfile.TemporaryDirectory() as tmp:
            d = a.real
            _cli("calibrate-cameras", d, "--target", next(d.glob("*.yaml")), "--detections", d / "detections",
                 "-o", Path(tmp) / "cal", "--cross-validate", "--no-plots")
            rep = json.loads((Path(tmp) / "cal" / "report.json").read_text())
            for n, c in rep["cameras"].items():
                no = c["projection_uncertainty_noise_only_px"]
                w = c["cross_validation"]["widening"]
                print(f"real {d.name} {n}: widening {w['factor']:.1f} (rms {w['rms_ratio']:.1f}, p95 {w['p95_ratio']:.1f}); "
                      + "; ".join(f"{k} p95 noise-only {no[k]['p95']:.3f} px, stated {c[k]['p95']:.3f} px" for k in no)
                      + f"; fu std noise-only {c['intrinsics_std_noise_only'][0]:.3f} px, stated {c['intrinsics_std'][0]:.3f} px")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
