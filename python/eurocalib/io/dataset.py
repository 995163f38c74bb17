"""Reading and writing ASL/EuRoC datasets (data_specs/dataset.md).

SYNOPSIS

    >>> import eurocalib
    >>> ds = eurocalib.open_dataset("../shared/data/euroc/V1_01_easy_excerpt")   # doctest: +SKIP
    >>> ds.sensor_names()                                                        # doctest: +SKIP
    ['cam0', 'cam1', 'imu0', 'state_groundtruth_estimate0']
    >>> cam0 = ds.sensor("cam0")                                                 # doctest: +SKIP
    >>> cam0.intrinsics, cam0.T_BS.shape                                         # doctest: +SKIP
    ([458.654, 457.296, 367.215, 248.375], (4, 4))
    >>> imu = ds.read_table("imu0")                                              # doctest: +SKIP
    >>> imu["t_ns"].dtype, imu["values"].shape                                   # doctest: +SKIP
    (dtype('int64'), (91, 6))

All parsing happens in the C++ core: timestamps are int64 nanoseconds, tables come back as numpy
arrays (no Python object per row), errors raise InputError naming the file and the line.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from eurocalib._core import (  # noqa: F401  the io layer's types, readers and writers (calib/io)
    ImuNoise,
    SensorYaml,
    TargetConfig,
    read_camera_csv,
    read_detections_csv,
    read_ply,
    read_sensor_yaml,
    read_target_yaml,
    read_timed_table,
    write_camera_csv,
    write_detections_csv,
    write_ply,
    write_sensor_yaml,
    write_target_yaml,
    write_timed_table,
)
from eurocalib.errors import InputError
from eurocalib.util import resolve_mav0

# sensor_type -> kind of its data.csv (None: no numeric table)
CSV_KIND_OF_SENSOR_TYPE = {
    "imu": "imu",
    "position": "position",
    "pose": "pose",
    "visual-inertial": "groundtruth",
    "camera": "camera",
    "pointcloud": None,
}


class Dataset:
    """An ASL/EuRoC dataset folder. Nothing is read until asked for; sensor.yaml files are cached."""

    def __init__(self, path: str | os.PathLike):
        self.root = Path(path)
        self.mav0 = resolve_mav0(path)
        self._sensors: dict[str, SensorYaml] = {}

    def __repr__(self) -> str:
        return f"Dataset({str(self.root)!r}, sensors={self.sensor_names()})"

    def sensor_names(self, sensor_type: str | None = None) -> list[str]:
        """Folders of mav0/ holding a sensor.yaml, optionally only those of one sensor_type."""
        names = sorted(p.parent.name for p in self.mav0.glob("*/sensor.yaml"))
        if sensor_type is None:
            return names
        return [n for n in names if self.sensor(n).sensor_type == sensor_type]

    def sensor_dir(self, name: str) -> Path:
        return self.mav0 / name

    def sensor(self, name: str) -> SensorYaml:
        """The parsed sensor.yaml of sensor NAME (InputError if missing or malformed)."""
        if name not in self._sensors:
            path = self.mav0 / name / "sensor.yaml"
            if not path.is_file():
                raise InputError(f"{path}: no such file (expected sensor {name!r} in {self.mav0}; "
                                 f"sensors here: {', '.join(self.sensor_names()) or 'none'})")
            self._sensors[name] = read_sensor_yaml(str(path))
        return self._sensors[name]

    def read_table(self, name: str) -> dict:
        """data.csv of a numeric sensor as dict(t_ns=int64[N], values=float[N, K], line=int[N])."""
        kind = CSV_KIND_OF_SENSOR_TYPE.get(self.sensor(name).sensor_type)
        if kind in (None, "camera"):
            raise InputError(f"{self.mav0 / name}: sensor_type {self.sensor(name).sensor_type} has no numeric data.csv")
        path = self.mav0 / name / "data.csv"
        if not path.is_file():
            raise InputError(f"{path}: no such file (expected the {kind} data of {name})")
        return read_timed_table(str(path), kind)

    def camera_frames(self, name: str) -> dict:
        """The image list of camera NAME: dict(t_ns=int64[N], filename=[...], dir=Path)."""
        path = self.mav0 / name / "data.csv"
        if not path.is_file():
            raise InputError(f"{path}: no such file (expected the image list of camera {name})")
        d = read_camera_csv(str(path))
        d["dir"] = self.mav0 / name / "data"
        return d


def open_dataset(path: str | os.PathLike) -> Dataset:
    """Open DATASET (a folder containing mav0/, or mav0 itself)."""
    return Dataset(path)


def frames_not_in_list(det_t_ns, frames_t_ns) -> np.ndarray:
    """The distinct detection timestamps (ascending) that are not frames of the camera list."""
    det = np.unique(np.asarray(det_t_ns, np.int64))
    return det[~np.isin(det, np.asarray(frames_t_ns, np.int64))]
