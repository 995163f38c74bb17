"""Benchmark: `import-bag` on a ROS 1 bag of 300 synthetic 752x480 frames + 3,000 IMU messages.

Target: the import takes at most 1.5x the minimum work measured in the same run: rosbags reading
and deserialising every message plus one PNG encode + file write per image, in one thread,
nothing else (no stamps, no sorting, no CSV or YAML, no validation). The import adds all that,
and encodes on all cores. Also reported: the ROS 2 mcap bag of the same data, and the peak memory
the import allocates (numpy/Python, traced) against the bag's size, which shows the streaming.

Each timing is the best of two runs, alternating, after one read of the bag to warm the page
cache. Exit status 1 when the target is missed.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

TARGET_RATIO = 1.5


def minimum_work(bag: Path, out: Path) -> int:
    """Read + deserialise every message; encode and write every image as a PNG."""
    import cv2
    from rosbags.highlevel import AnyReader

    out.mkdir()
    n = 0
    with AnyReader([bag]) as reader:
        for con, t, raw in reader.messages():
            msg = reader.deserialize(raw, con.msgtype)
            if con.msgtype == "sensor_msgs/msg/Image":
                img = msg.data.reshape(msg.height, msg.step)
                (out / f"{t}.png").write_bytes(cv2.imencode(".png", img)[1].tobytes())
                n += 1
    return n


def timed(fn, *args, **kwargs) -> float:
    t = time.perf_counter()
    fn(*args, **kwargs)
    return time.perf_counter() - t


def bag_bytes(bag: Path) -> int:
    return bag.stat().st_size if bag.is_file() else sum(p.stat().st_size for p in bag.iterdir())


def main() -> int:
    from eurocalib import synthetic
    from eurocalib.io import bags

    tmp = Path(tempfile.mkdtemp(prefix="bench_import_bag_"))
    ok = True
    try:
        seq = tmp / "seq"
        s = synthetic.generate(seq, "imu_april", seed=1, duration=15.0, cameras=1, supersampling=1)
        print(f"synthetic imu_april: {s.frames_per_camera} frames of 752x480, {s.imu_samples} IMU samples")
        for ros2 in (False, True):
            bag = tmp / ("rec_ros2" if ros2 else "rec.bag")
            bags.export_bag(seq, bag, ros2=ros2, show_progress=False)
            minimum_work(bag, tmp / "warm")  # page cache
            shutil.rmtree(tmp / "warm")
            base, ours = [], []
            for k in range(2):
                base.append(timed(minimum_work, bag, tmp / f"base{k}"))
                ours.append(timed(bags.import_bag, bag, tmp / f"ours{k}", show_progress=False))
            t_base, t_ours = min(base), min(ours)
            ratio = t_ours / t_base
            name = "ROS 2 mcap" if ros2 else "ROS 1"
            line = (f"import-bag {name}: {t_ours:.2f} s (minimum work: read + deserialise + PNG write, one "
                    f"thread: {t_base:.2f} s), ratio {ratio:.2f}x (target <= {TARGET_RATIO}x)")
            if not ros2:
                ok = ratio <= TARGET_RATIO
                line += "" if ok else "  NOT MET"
            print(line)
            for k in range(2):
                shutil.rmtree(tmp / f"base{k}")
                shutil.rmtree(tmp / f"ours{k}")
            if not ros2:
                tracemalloc.start()
                bags.import_bag(bag, tmp / "mem", show_progress=False)
                _, peak = tracemalloc.get_traced_memory()
                tracemalloc.stop()
                shutil.rmtree(tmp / "mem")
                print(f"  peak traced allocation during the import: {peak / 2**20:.1f} MB for a "
                      f"{bag_bytes(bag) / 2**20:.0f} MB bag")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
