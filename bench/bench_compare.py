"""Benchmark: the pieces of `compare` that cost time, against mrcal/OpenCV baselines run here.

1. Projection difference (C++, calib/eval) on EuRoC cam0 vs a perturbed copy, 60-wide grid, both
   intrinsics-only and rotation-fitted; baseline: mrcal.projection_diff on the same models
   (no uncertainties; fitted over the whole imager).
2. The whole of `compare` on two EuRoC calibrations (load, compare, judge the verdict, write
   report.json, two heatmaps and report.html), against the four projection differences it makes
   (the maths): what the verdict, the plots and the page cost on top.
3. Reprojection with target poses re-solved (compare --detections): frames per second on the real
   imu_april corners; baseline: a single cv2.solvePnP per frame (the least any pose re-solve does).
"""

from __future__ import annotations

import copy
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("EUROCALIB_SHARED_DATA", ROOT.parent / "shared" / "data")) / "euroc"


def best_of(fn, n=5):
    best = float("inf")
    for _ in range(n):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> int:
    sys.path.insert(0, str(ROOT / "python"))
    import mrcal

    from eurocalib.compare import projection_difference, solve_target_pose
    from eurocalib.io.formats import camera_from_sensor_yaml

    ref = camera_from_sensor_yaml(SHARED / "V1_01_easy_excerpt/mav0/cam0/sensor.yaml")
    cand = copy.deepcopy(ref)
    cand.intrinsics[2] += 0.7
    cand.distortion[0] += 0.003

    def model(c):
        return mrcal.cameramodel(intrinsics=("LENSMODEL_OPENCV4", c.params), imagersize=c.resolution,
                                 extrinsics_rt_fromref=np.zeros(6))

    ma, mb = model(ref), model(cand)
    ours_raw = best_of(lambda: projection_difference(ref, cand, False))
    ours_fit = best_of(lambda: projection_difference(ref, cand, True))
    mr_raw = best_of(lambda: mrcal.projection_diff((ma, mb), gridn_width=60, focus_radius=0, use_uncertainties=False))
    mr_fit = best_of(lambda: mrcal.projection_diff((ma, mb), gridn_width=60, focus_radius=1e6, use_uncertainties=False))
    print("projection difference, 60 x 38 grid (best of 5)")
    print(f"  intrinsics only: ours {ours_raw * 1e3:7.2f} ms, mrcal {mr_raw * 1e3:7.2f} ms, ratio {mr_raw / ours_raw:5.1f}x")
    print(f"  fitted:          ours {ours_fit * 1e3:7.2f} ms, mrcal {mr_fit * 1e3:7.2f} ms, ratio {mr_fit / ours_fit:5.1f}x")

    import shutil
    import tempfile

    from eurocalib.compare import compare
    from eurocalib.io.formats import format_sensor_yaml_camera

    with tempfile.TemporaryDirectory() as tmp:
        shipped = SHARED / "V1_01_easy_excerpt"
        cand_dir = Path(tmp) / "cand"
        shutil.copytree(shipped / "mav0", cand_dir / "mav0", ignore=shutil.ignore_patterns("data", "*.csv"))
        (cand_dir / "mav0/cam0/sensor.yaml").write_text(format_sensor_yaml_camera(cand))
        n = [0]

        def whole():
            n[0] += 1
            compare(cand_dir, shipped, out_dir=Path(tmp) / f"out{n[0]}")

        t_whole = best_of(whole, 3)
    maths = 2 * (ours_raw + ours_fit)  # two cameras, both modes
    print(f"whole compare (2 cameras, report + heatmaps + html): {t_whole * 1e3:7.1f} ms, "
          f"{t_whole / maths:5.1f}x its projection differences ({maths * 1e3:.1f} ms)")

    det = SHARED / "imu_april/detections/cam0/detections.csv"
    if not det.is_file():
        print(f"skipping reprojection benchmark: {det} not found")
        return 0
    import cv2

    from eurocalib import _core

    d = _core.read_detections_csv(str(det))
    pts_all = np.asarray(_core.read_target_yaml(str(SHARED / "imu_april/april_6x6.yaml")).points())
    t, ids, uv = np.asarray(d["t_ns"]), np.asarray(d["corner_id"]), np.asarray(d["uv"])
    starts = np.flatnonzero(np.r_[True, t[1:] != t[:-1]])
    frames = list(zip(starts, np.r_[starts[1:], len(t)]))[:200]
    K, D = ref.camera_matrix(), np.array(ref.distortion)

    def ours():
        for s, e in frames:
            solve_target_pose(ref, pts_all[ids[s:e]], uv[s:e])

    def baseline():
        for s, e in frames:
            cv2.solvePnP(pts_all[ids[s:e]], uv[s:e].reshape(-1, 1, 2), K, D, flags=cv2.SOLVEPNP_IPPE)

    a, b = best_of(ours, 3), best_of(baseline, 3)
    print(f"pose re-solve on {len(frames)} real frames: ours {len(frames) / a:7.0f} frames/s, "
          f"cv2.solvePnP alone {len(frames) / b:7.0f} frames/s, ratio {a / b:4.1f}x the baseline's time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
