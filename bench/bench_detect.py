"""Benchmark: `eurocalib detect` on 752x480 AprilGrid frames vs raw AprilTag 3 on the same frames.

Frames: a synthetic cam_april sequence written here (EuRoC's camera size, motion blur, noise),
plus the 4 real EuRoC frames when ../shared is present. Measured in the same run:
  raw     AprilTag 3 alone (the 2-bit-border tag36h11 family, full resolution, no refinement,
          no second pass), on decoded frames in memory, 2 threads with one detector each;
  ours    the full AprilGrid detector (full accuracy: refinement, safeguards, prediction pass),
          same frames, same threads;
  stream  the whole `detect` pipeline from PNG files (reading + decoding + detection), --jobs 2.
Prints frames/s and the ratios; the target is >= 100 frames/s on 2 cores. The machine may be
shared: the ratio, measured back to back, is the number that travels.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("EUROCALIB_SHARED_DATA", ROOT.parent / "shared" / "data"))
THREADS = 2


def run_threads(detectors, frames, fn):
    """Frames split over len(detectors) threads (frame i on detector i % n); returns (seconds, results)."""
    n = len(detectors)
    results = [None] * len(frames)

    def work(j):
        for i in range(j, len(frames), n):
            results[i] = fn(detectors[j], frames[i])

    t = time.perf_counter()
    with ThreadPoolExecutor(n) as ex:
        list(ex.map(work, range(n)))
    return time.perf_counter() - t, results


def main() -> int:
    sys.path.insert(0, str(ROOT / "python"))
    import cv2

    from eurocalib import _core, detection, synthetic

    n_frames = int(os.environ.get("BENCH_DETECT_FRAMES", "200"))
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "april"
        synthetic.generate(out, "cam_april", seed=11, duration=n_frames / 20.0, cameras=1)
        target = detection.read_target(out / "target.yaml")
        cam = out / "mav0" / "cam0"
        paths = sorted((cam / "data").glob("*.png"))
        frames = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths]
        real = sorted((SHARED / "euroc" / "cam_april" / "frames").glob("*.png"))
        frames += [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in real]
        assert all(f.shape == (480, 752) for f in frames)

        opts = detection.make_options(jobs=THREADS)
        raw_dets = [_core.AprilGridDetector(target, opts.aprilgrid) for _ in range(THREADS)]
        our_dets = [_core.AprilGridDetector(target, opts.aprilgrid) for _ in range(THREADS)]
        run_threads(raw_dets, frames[:4], lambda d, f: d.detect_raw_tags(f))  # warm up
        t_raw, raw = run_threads(raw_dets, frames, lambda d, f: d.detect_raw_tags(f))
        t_ours, ours = run_threads(our_dets, frames, lambda d, f: d.detect(f)["num_tags"])
        r = detection.detect_camera(cam, target, opts)
        t_stream = r["wall_seconds"]
        n_stream = len(r["frames"])

    n = len(frames)
    print(f"{n} frames of 752x480 ({n - len(real)} synthetic, {len(real)} real), {THREADS} threads, "
          f"{os.cpu_count()} cores visible, load average {os.getloadavg()[0]:.1f}")
    print(f"  raw AprilTag 3:      {n / t_raw:7.1f} frames/s   tags/frame {np.mean(raw):5.1f}")
    print(f"  ours (in memory):    {n / t_ours:7.1f} frames/s   tags/frame {np.mean(ours):5.1f}")
    print(f"  ours (detect, PNG):  {n_stream / t_stream:7.1f} frames/s   ({n_stream} synthetic frames from files)")
    print(f"  ratio ours / raw AprilTag 3: {t_raw / t_ours:.2f}x (in memory), "
          f"{(n_stream / t_stream) / (n / t_raw):.2f}x (from PNG files)")
    print(f"  target: >= 100 frames/s on 2 cores -> {'met' if n / t_ours >= 100 else 'NOT met'} in memory, "
          f"{'met' if n_stream / t_stream >= 100 else 'NOT met'} from files (on this machine, now)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
