"""Benchmark: calibrate-imu-camera on the real EuRoC imu_april problem (72 s, two cameras, about
1,440 frames and 179,000 corners each, 14,374 IMU samples), target: under TARGET_CPU_S of process CPU
per solve (the command's 8 s on 2 cores; bench_performance.py times the whole command).

Prints the wall time and process CPU time per stage (CPU from one stage's start to the next's,
read in the progress callback), the total wall and CPU time of the process, and as a baseline
measured in the same run the time of one plain pass over the inputs that any solver needs:
cv2.solvePnP (IPPE) on every frame of both cameras. The solve is single-threaded by default (--threads 1), so on an otherwise idle machine
its wall time equals its CPU time; on a shared machine the wall time measures the other users, so
the pass/fail criterion is the process CPU time < TARGET_CPU_S per solve (exit 1 otherwise). Both IMU
models are solved, one after the other: calibrated (the default) and scale-misalignment (what
EuRoC's IMU needs; 15 more parameters).
Usage: bench_calibrate_imu_camera.py [--threads N] [--spline-order N --knot-spacing S] [--imu-model M]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
TARGET_CPU_S = 16.0  # 8 s of wall time on 2 cores
SHARED = Path(os.environ.get("EUROCALIB_SHARED_DATA", ROOT.parent / "shared" / "data")) / "euroc"


def pnp_baseline(problem) -> float:
    import cv2

    t = time.perf_counter()
    pts = problem["target_points"]
    for c in problem["cameras"]:
        K = np.array([[c["params"][0], 0, c["params"][2]], [0, c["params"][1], c["params"][3]], [0, 0, 1]])
        dist = np.array(c["params"][4:])
        t_ns = c["t_ns"]
        starts = np.r_[0, np.nonzero(np.diff(t_ns))[0] + 1, len(t_ns)]
        for a, b in zip(starts[:-1], starts[1:]):
            if b - a >= 8:
                cv2.solvePnP(pts[c["corner_id"][a:b]], c["uv"][a:b], K, dist, flags=cv2.SOLVEPNP_IPPE)
    return time.perf_counter() - t


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--spline-order", type=int, default=4)
    ap.add_argument("--knot-spacing", type=float, default=0.02)
    ap.add_argument("--imu-model", choices=["auto", "calibrated", "scale-misalignment"], default=None,
                    help="solve only this model (default: auto, the command's default, and both explicit models)")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "python"))
    from eurocalib import camera_imu

    d = SHARED / "imu_april"
    if not (d / "mav0" / "imu0" / "data.csv").is_file():
        print(f"skipped: real data not found at {d}")
        return 0
    models = [args.imu_model] if args.imu_model else ["auto", "calibrated", "scale-misalignment"]
    ok = True
    base = None
    for model in models:
        cpu0, wall0 = time.process_time(), time.perf_counter()
        problem = camera_imu.load_problem(d, d / "april_6x6.yaml", detections=d / "detections",
                                          intrinsics_from=SHARED / "V1_01_easy_excerpt", cameras=["cam0", "cam1"])
        t_load = time.perf_counter() - wall0
        starts = []  # (stage, process CPU at its start): a stage's CPU runs to the next start

        def on_progress(p, starts=starts):
            if p["iteration"] == -1:
                starts.append((p["stage"], time.process_time()))

        r = camera_imu.calibrate(problem, progress=on_progress, num_threads=args.threads,
                                 spline_order=args.spline_order, knot_spacing_s=args.knot_spacing, imu_model=model)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        ends = [c for _, c in starts[1:]] + [time.process_time()]
        stage_cpu = {name: end - c for (name, c), end in zip(starts, ends)}
        if base is None:
            base = pnp_baseline(problem)
        n_frames = sum(c["num_frames"] for c in r.cameras)
        n_corners = sum(len(c["t_ns"]) for c in problem["cameras"])
        print(f"calibrate-imu-camera, real imu_april, IMU model {model}: {len(problem['imu_t_ns'])} IMU samples, "
              f"{n_frames} frames used, {n_corners} corners, spline order {args.spline_order}, "
              f"knots {args.knot_spacing} s, threads {args.threads}")
        print(f"  {'load (io)':32s} {t_load:7.2f} s")
        for name, sec in r.raw["stage_seconds"]:
            print(f"  {name:32s} {sec:7.2f} s wall {stage_cpu.get(name, float('nan')):7.2f} CPU-s")
        print(f"  {'total wall':32s} {wall:7.2f} s   (load average now {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
        print(f"  {'total CPU of this process':32s} {cpu:7.2f} s   (target < {TARGET_CPU_S:g} s)")
        print(f"  baseline: one cv2.solvePnP per frame, both cameras: {base:.2f} s -> solve / baseline = {wall / base:.1f}x")
        for c in camera_imu.build_report(problem, r)["cameras"]:
            print(f"  {c['name']}: rot std {c['rotation_std_deg']:.4f} deg, trans std {c['translation_std_mm']:.3f} mm, "
                  f"offset {c['time_offset_s'] * 1e3:+.4f} +- {c['time_offset_std_s'] * 1e3:.4f} ms")
        ok &= cpu < TARGET_CPU_S
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
