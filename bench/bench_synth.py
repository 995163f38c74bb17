"""Benchmark: `eurocalib synth` writes a 60 s imu_april stereo sequence (2 x 1,197 frames of
752x480, 12,001 IMU samples), target: under 60 s on 2 cores.

Prints the wall and CPU time of the generator, the time per image, and as a baseline measured
in the same run the CPU time to write the same number of 752x480 8-bit PNGs of a noisy frame with
cv2.imwrite (the I/O and PNG-encoding floor any generator has). The exit status judges the wall
time, or CPU / threads when the machine is loaded (the wall time then measures other users). Usage:
bench_synth.py [--threads N] [--duration S] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def png_baseline(folder: Path, n: int) -> float:
    import cv2

    rng = np.random.default_rng(0)
    img = np.clip(120 + 60 * np.sin(np.arange(752) / 9.0)[None, :] + rng.normal(0, 2, (480, 752)), 0, 255)
    img = img.astype(np.uint8)
    folder.mkdir(parents=True, exist_ok=True)
    t = time.process_time()
    for i in range(n):
        cv2.imwrite(str(folder / f"{i}.png"), img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    return time.process_time() - t


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--keep", metavar="DIR", help="write there and keep the sequence")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "python"))
    from eurocalib import synthetic

    tmp = Path(tempfile.mkdtemp(prefix="bench_synth_"))
    out = Path(args.keep) if args.keep else tmp / "imu_april"
    try:
        cpu0, wall0 = time.process_time(), time.perf_counter()
        s = synthetic.generate(out, "imu_april", seed=0, duration=args.duration, threads=args.threads)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        n_img = s.num_cameras * s.frames_per_camera
        base = png_baseline(tmp / "png", n_img // 4) * 4  # a quarter, scaled: same per-image cost
        size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
        print(f"synth imu_april: {args.duration:g} s, {s.num_cameras} cameras x {s.frames_per_camera} frames, "
              f"{s.imu_samples} IMU samples, threads {args.threads}, {size / 1e6:.0f} MB written")
        print(f"  {'total wall':36s} {wall:7.2f} s   (target < 60 s)")
        print(f"  {'total CPU of this process':36s} {cpu:7.2f} s   (load average now {os.getloadavg()[0]:.1f})")
        print(f"  {'CPU per image':36s} {1e3 * cpu / n_img:7.2f} ms")
        print(f"  baseline: CPU of cv2.imwrite of {n_img} PNGs: {base:.2f} s -> "
              f"synth CPU / baseline = {cpu / base:.1f}x")
        # On a shared machine the wall time measures the other users; CPU / threads is the wall
        # time on that many free cores (the generator scales linearly: one job per image).
        free_wall = cpu / args.threads
        load = os.getloadavg()[0]
        print(f"  {'wall on free cores (CPU / threads)':36s} {free_wall:7.2f} s")
        print(f"  cam0 sees the target in {100 * s.frames_with_target:.0f}% of frames, "
              f"{s.mean_corners_per_frame:.0f} corners per frame")
        judged = wall if load < args.threads + 0.5 else free_wall
        return 0 if judged < 60.0 else 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
