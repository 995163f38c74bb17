"""Bags for the tests, written with rosbags' own writers (not eurocalib's export) from synthetic data.

Messages are built here with rosbags' typestores directly, so that a mistake in
eurocalib.io.bags' export cannot hide the same mistake in its import.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from eurocalib import _core

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
IMU = "sensor_msgs/msg/Imu"
TRANSFORM = "geometry_msgs/msg/TransformStamped"
POSE = "geometry_msgs/msg/PoseStamped"
POINT = "geometry_msgs/msg/PointStamped"


class Factory:
    """sensor_msgs / geometry_msgs messages of one typestore (ROS 1 Noetic or ROS 2 Humble)."""

    def __init__(self, ros2: bool):
        from rosbags.typesys import Stores, get_typestore

        self.ros2 = ros2
        self.ts = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
        self.T = self.ts.types

    def header(self, t_ns: int, frame: str = "f", seq: int = 0):
        stamp = self.T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        if self.ros2:
            return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)
        return self.T["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id=frame)

    def image(self, t_ns, data: np.ndarray, encoding: str, *, width: int, height: int, step: int,
              bigendian: int = 0):
        return self.T[IMAGE](header=self.header(t_ns), height=height, width=width, encoding=encoding,
                             is_bigendian=bigendian, step=step, data=np.ascontiguousarray(data).view(np.uint8).ravel())

    def mono(self, t_ns, img: np.ndarray):
        enc = "mono8" if img.dtype == np.uint8 else "mono16"
        h, w = img.shape
        little = img.astype(img.dtype.newbyteorder("<"))
        return self.image(t_ns, little, enc, width=w, height=h, step=w * img.dtype.itemsize)

    def compressed(self, t_ns, data: bytes, fmt: str):
        return self.T[COMPRESSED](header=self.header(t_ns), format=fmt, data=np.frombuffer(data, np.uint8).copy())

    def imu(self, t_ns, v):
        V, Q = self.T["geometry_msgs/msg/Vector3"], self.T["geometry_msgs/msg/Quaternion"]
        return self.T[IMU](header=self.header(t_ns), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
                           orientation_covariance=np.zeros(9), angular_velocity=V(x=v[0], y=v[1], z=v[2]),
                           angular_velocity_covariance=np.zeros(9), linear_acceleration=V(x=v[3], y=v[4], z=v[5]),
                           linear_acceleration_covariance=np.zeros(9))

    def transform(self, t_ns, v):
        V, Q = self.T["geometry_msgs/msg/Vector3"], self.T["geometry_msgs/msg/Quaternion"]
        tf = self.T["geometry_msgs/msg/Transform"](translation=V(x=v[0], y=v[1], z=v[2]),
                                                   rotation=Q(x=v[4], y=v[5], z=v[6], w=v[3]))
        return self.T[TRANSFORM](header=self.header(t_ns), child_frame_id="marker", transform=tf)

    def pose(self, t_ns, v):
        P, Q = self.T["geometry_msgs/msg/Point"], self.T["geometry_msgs/msg/Quaternion"]
        pose = self.T["geometry_msgs/msg/Pose"](position=P(x=v[0], y=v[1], z=v[2]),
                                                orientation=Q(x=v[4], y=v[5], z=v[6], w=v[3]))
        return self.T[POSE](header=self.header(t_ns), pose=pose)

    def point(self, t_ns, v):
        return self.T[POINT](header=self.header(t_ns), point=self.T["geometry_msgs/msg/Point"](x=v[0], y=v[1], z=v[2]))


def write_bag(path: Path, fmt: str, factory: Factory, messages) -> Path:
    """Write MESSAGES [(topic, msgtype, receive time ns, message)] in receive-time order.
    fmt: ros1 (PATH.bag), sqlite3 or mcap (a ROS 2 folder PATH); ros1-lz4, ros1-bz2 (compressed
    chunks), sqlite3-zstd (zstd per message), mcap-zstd (zstd chunks). Returns the bag path."""
    messages = sorted(messages, key=lambda m: m[2])
    storage, _, compression = fmt.partition("-")
    if storage == "ros1":
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        if compression:
            writer.set_compression(Writer.CompressionFormat[compression.upper()])
    else:
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
        if compression:
            mode = CompressionMode.STORAGE if storage == "mcap" else CompressionMode.MESSAGE
            writer.set_compression(mode, CompressionFormat.ZSTD)
    serialize = factory.ts.serialize_cdr if factory.ros2 else factory.ts.serialize_ros1
    with writer:
        conns = {}
        for topic, msgtype, _, _ in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=factory.ts)
        for topic, msgtype, t_recv, msg in messages:
            writer.write(conns[topic], t_recv, serialize(msg, msgtype))
    return path


def receive_times(t_ns: np.ndarray, rng, lo_ms: float = 1.0, hi_ms: float = 9.0) -> np.ndarray:
    """Receive times: the stamps plus a transport delay of lo..hi ms (int64 ns)."""
    return t_ns + rng.integers(int(lo_ms * 1e6), int(hi_ms * 1e6), size=len(t_ns))


def camera_frames(mav0: Path, cam: str):
    """(t_ns int64[N], [image arrays]) of a dataset camera."""
    d = _core.read_camera_csv(str(mav0 / cam / "data.csv"))
    imgs = [cv2.imread(str(mav0 / cam / "data" / f), cv2.IMREAD_UNCHANGED) for f in d["filename"]]
    return np.asarray(d["t_ns"], np.int64), imgs


def table(mav0: Path, sensor: str, kind: str):
    d = _core.read_timed_table(str(mav0 / sensor / "data.csv"), kind)
    return np.asarray(d["t_ns"], np.int64), np.asarray(d["values"])


def euroc_messages(f: Factory, mav0: Path, rng, cameras=("cam0", "cam1"), topics=None):
    """Messages of a synthetic dataset with EuRoC's topics (or TOPICS {sensor: topic}), Image
    mono8 and Imu, received 1-9 ms after their stamps."""
    topics = topics or {"cam0": "/cam0/image_raw", "cam1": "/cam1/image_raw", "imu0": "/imu0"}
    out = []
    for cam in cameras:
        t, imgs = camera_frames(mav0, cam)
        for ti, tr, img in zip(t.tolist(), receive_times(t, rng).tolist(), imgs):
            out.append((topics[cam], IMAGE, tr, f.mono(ti, img)))
    t, v = table(mav0, "imu0", "imu")
    for ti, tr, row in zip(t.tolist(), receive_times(t, rng).tolist(), v):
        out.append((topics["imu0"], IMU, tr, f.imu(ti, row)))
    return out


_SEQUENCES: dict = {}


def synth_sequence(tmp_path_factory, scenario: str, seed: int) -> Path:
    """A 3 s synthetic sequence, made once per test session (shared by the test_bags* modules)."""
    from eurocalib import synthetic

    key = (scenario, seed)
    if key not in _SEQUENCES:
        out = tmp_path_factory.mktemp(scenario)
        synthetic.generate(out, scenario, seed=seed, duration=3.0, supersampling=1)
        _SEQUENCES[key] = out
    return _SEQUENCES[key]


class Run:
    """What an in-process `eurocalib ARGS` gave: returncode, stdout, stderr (as subprocess's)."""

    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def cli(capsys, *args, check=None) -> Run:
    """eurocalib.cli.main(ARGS) in this process (the CLI's own error handling, no interpreter
    start-up): an exception that escapes main() fails the test as a traceback would."""
    from eurocalib.cli import main

    capsys.readouterr()
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    if check is not None:
        assert rc == check, f"exit {rc} != {check}\nstdout:\n{out}\nstderr:\n{err}"
    return Run(rc, out, err)
