"""Benchmark: `validate` on a full-size EuRoC-like sequence (2 x 3,000 images, 40,000 IMU rows).

Target: a full sequence validates in seconds. Baseline measured in the same run: the
bare minimum any validator must do — Python's csv module reading every data.csv and one stat()
per listed image — so the ratio shows what the real checks cost on top.
"""

from __future__ import annotations

import csv
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def make_dataset(root: Path, n_images=3000, n_imu=40000) -> None:
    import cv2

    from eurocalib import _core

    t0 = 1403715273262142976
    for cam in ("cam0", "cam1"):
        d = root / "mav0" / cam
        (d / "data").mkdir(parents=True)
        s = _core.SensorYaml()
        s.sensor_type, s.comment, s.rate_hz, s.resolution = "camera", cam, 20.0, (752, 480)
        _core.write_sensor_yaml(str(d / "sensor.yaml"), s)
        t = t0 + np.arange(n_images, dtype=np.int64) * 50_000_000
        png = cv2.imencode(".png", np.zeros((480, 752), np.uint8))[1].tobytes()
        names = [f"{x}.png" for x in t]
        for n in names:
            (d / "data" / n).write_bytes(png)
        _core.write_camera_csv(str(d / "data.csv"), t, names)
    d = root / "mav0" / "imu0"
    s = _core.SensorYaml()
    s.sensor_type, s.rate_hz = "imu", 200.0
    noise = _core.ImuNoise()
    noise.gyroscope_noise_density = 1.7e-4
    noise.gyroscope_random_walk = 1.9e-5
    noise.accelerometer_noise_density = 2e-3
    noise.accelerometer_random_walk = 3e-3
    s.imu_noise = noise
    _core.write_sensor_yaml(str(d / "sensor.yaml"), s)
    t = t0 + np.arange(n_imu, dtype=np.int64) * 5_000_000
    vals = np.random.default_rng(0).normal(size=(n_imu, 6))
    _core.write_timed_table(str(d / "data.csv"), "imu", t, vals)


def baseline(root: Path) -> None:
    for p in sorted((root / "mav0").glob("*/data.csv")):
        with open(p, newline="") as f:
            rows = list(csv.reader(f))
        if p.parent.name.startswith("cam"):
            for r in rows[1:]:
                os.stat(p.parent / "data" / r[1])


def main() -> None:
    from eurocalib.io.validation import validate_dataset

    tmp = Path(tempfile.mkdtemp(prefix="bench_validate_"))
    try:
        make_dataset(tmp)
        baseline(tmp)  # warm the page cache for both
        t = time.perf_counter()
        baseline(tmp)
        t_base = time.perf_counter() - t
        t = time.perf_counter()
        result = validate_dataset(tmp)
        t_ours = time.perf_counter() - t
        assert result.ok, [str(i) for i in result.errors[:5]]
        print(f"validate, 2 x 3000 images + 40000 IMU rows: {t_ours:.2f} s "
              f"(baseline csv-read + stat: {t_base:.2f} s, ratio {t_ours / t_base:.2f}x)")
    finally:
        shutil.rmtree(tmp)


if __name__ == "__main__":
    main()
