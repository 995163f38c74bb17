"""Benchmark: the real EuRoC imu_april stereo calibration (~360k corners, ~1400 frames per
camera) solved by eurocalib, and OpenCV's calibrateCamera on the same frames of cam0 with the
same model (k1 k2 p1 p2), measured in the same run. Prints times, their ratio and the RMS of both,
the solve's CPU seconds beside its wall time and each stage's wall time, and the load average (on
a shared machine the wall time says little, the CPU seconds more).

Target: the whole calibrate-cameras command (bench_performance.py) in at most 4 s on an idle
2-core machine; the solve is about half of it.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT.parent / "shared" / "data" / "euroc" / "imu_april"
NUM_FRAMES = 150


def main() -> int:
    if not DATA.is_dir():
        print(f"skip: real data not found at {DATA}")
        return 0
    import cv2

    from eurocalib import cameras as cc

    target = cc.read_target(DATA / "april_6x6.yaml")
    res = {"cam0": (752, 480), "cam1": (752, 480)}
    obs = cc.load_detections(DATA / "detections", ["cam0", "cam1"], res)
    n = sum(len(o["t_ns"]) for o in obs.values())
    t0, c0 = time.perf_counter(), os.times()
    r = cc.calibrate(obs, target)
    t_ours, c1 = time.perf_counter() - t0, os.times()
    cpu = c1.user + c1.system - c0.user - c0.system
    print(f"load average {os.getloadavg()[0]:.1f}; eurocalib stereo: {n} corners, {t_ours:.2f} s wall, "
          f"{cpu:.2f} CPU-s, usable={r.usable}, "
          f"RMS {r.cameras[0]['reprojection_rms_px']:.4f} / {r.cameras[1]['reprojection_rms_px']:.4f} px")
    print("  stages: " + ", ".join(f"{k} {v:.2f}s" for k, v in r.raw["stage_seconds"]))

    # OpenCV and eurocalib on the same NUM_FRAMES evenly spread frames of cam0 (OpenCV's dense
    # solver takes minutes on all 1400 frames).
    P = np.asarray(target.points(), np.float32)
    full = obs["cam0"]
    frames = np.unique(full["t_ns"])
    keep = frames[np.linspace(0, len(frames) - 1, NUM_FRAMES).astype(int)]
    sel = np.isin(full["t_ns"], keep)
    d = {k: (np.asarray(v)[sel] if k in ("t_ns", "corner_id", "uv") else v) for k, v in full.items()}
    objp, imgp = [], []
    for t in keep:
        s = d["t_ns"] == t
        if s.sum() < 8:
            continue
        objp.append(P[d["corner_id"][s]])
        imgp.append(np.asarray(d["uv"][s], np.float32))
    t0 = time.perf_counter()
    flags = cv2.CALIB_FIX_K3
    K0 = np.array([[460.0, 0, 375.5], [0, 460.0, 239.5], [0, 0, 1]])
    rms_cv, K, dist, _, _ = cv2.calibrateCamera(objp, imgp, res["cam0"], K0, None,
                                                flags=flags | cv2.CALIB_USE_INTRINSIC_GUESS)
    t_cv = time.perf_counter() - t0
    print(f"OpenCV calibrateCamera cam0: {len(objp)} frames, {t_cv:.2f} s, RMS {rms_cv:.4f} px, "
          f"fu {K[0, 0]:.3f}")
    t0 = time.perf_counter()
    r0 = cc.calibrate({"cam0": d}, target)
    t_mono = time.perf_counter() - t0
    print(f"eurocalib cam0 alone: {t_mono:.2f} s, RMS {r0.cameras[0]['reprojection_rms_px']:.4f} px "
          f"(inliers; {r0.cameras[0]['corners_rejected']} rejected), fu {r0.cameras[0]['params'][0]:.3f}")
    print(f"ratio eurocalib(cam0) / OpenCV(cam0) time: {t_mono / t_cv:.3f}")
    print(f"ratio eurocalib(stereo) / OpenCV(cam0) time: {t_ours / t_cv:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
