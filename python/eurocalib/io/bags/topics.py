"""Opening a bag, and which topic becomes which EuRoC sensor (data_specs/bags.md)."""

from __future__ import annotations

import contextlib
import os
import re
import sqlite3
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eurocalib.errors import InputError

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
IMU = "sensor_msgs/msg/Imu"
TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"

# message type -> sensor_type of the EuRoC sensor it becomes
SENSOR_TYPE_OF_MSGTYPE = {
    IMAGE: "camera",
    COMPRESSED_IMAGE: "camera",
    IMU: "imu",
    TRANSFORM_STAMPED: "pose",
    POSE_STAMPED: "pose",
    POINT_STAMPED: "position",
}
# sensor name prefix (EuRoC's) -> sensor_type; a sensor is named <prefix><n>
SENSOR_TYPE_OF_PREFIX = {"cam": "camera", "imu": "imu", "vicon": "pose", "leica": "position"}
PREFIX_OF_SENSOR_TYPE = {v: k for k, v in SENSOR_TYPE_OF_PREFIX.items()}
# EuRoC's topic names (the ROS 1 bags shipped beside the ASL zips); export writes these
EUROC_TOPICS = {
    "/cam0/image_raw": "cam0",
    "/cam1/image_raw": "cam1",
    "/imu0": "imu0",
    "/vicon/firefly_sbx/firefly_sbx": "vicon0",
    "/leica/position": "leica0",
}
STAMPS = ("header", "receive")

# sensor_msgs/Image encodings -> (dtype, channels, OpenCV conversion to grey or None).
# Colour: cv::cvtColor's ITU-R BT.601 luma Y = 0.299 R + 0.587 G + 0.114 B (rounded), the
# conversion cv_bridge's imgmsg_to_cv2(msg, "mono8") applies. Bayer: OpenCV's bilinear
# demosaicing straight to grey (cv::COLOR_Bayer<pattern>2GRAY, again what cv_bridge does; ROS
# names the pattern by the first two rows, rggb = R G / G B). YUV 4:2:2: the Y samples.
# 16-bit images stay 16-bit.
_RAW_ENCODINGS = {
    "mono8": (np.uint8, 1, None),
    "8uc1": (np.uint8, 1, None),
    "mono16": (np.uint16, 1, None),
    "16uc1": (np.uint16, 1, None),
    "rgb8": (np.uint8, 3, "COLOR_RGB2GRAY"),
    "bgr8": (np.uint8, 3, "COLOR_BGR2GRAY"),
    "rgba8": (np.uint8, 4, "COLOR_RGBA2GRAY"),
    "bgra8": (np.uint8, 4, "COLOR_BGRA2GRAY"),
    "rgb16": (np.uint16, 3, "COLOR_RGB2GRAY"),
    "bgr16": (np.uint16, 3, "COLOR_BGR2GRAY"),
    "rgba16": (np.uint16, 4, "COLOR_RGBA2GRAY"),
    "bgra16": (np.uint16, 4, "COLOR_BGRA2GRAY"),
    "bayer_rggb8": (np.uint8, 1, "COLOR_BayerRGGB2GRAY"),
    "bayer_bggr8": (np.uint8, 1, "COLOR_BayerBGGR2GRAY"),
    "bayer_gbrg8": (np.uint8, 1, "COLOR_BayerGBRG2GRAY"),
    "bayer_grbg8": (np.uint8, 1, "COLOR_BayerGRBG2GRAY"),
    "bayer_rggb16": (np.uint16, 1, "COLOR_BayerRGGB2GRAY"),
    "bayer_bggr16": (np.uint16, 1, "COLOR_BayerBGGR2GRAY"),
    "bayer_gbrg16": (np.uint16, 1, "COLOR_BayerGBRG2GRAY"),
    "bayer_grbg16": (np.uint16, 1, "COLOR_BayerGRBG2GRAY"),
    "yuv422": (np.uint8, 2, "COLOR_YUV2GRAY_UYVY"),
    "uyvy": (np.uint8, 2, "COLOR_YUV2GRAY_UYVY"),
    "yuv422_yuy2": (np.uint8, 2, "COLOR_YUV2GRAY_YUY2"),
    "yuyv": (np.uint8, 2, "COLOR_YUV2GRAY_YUY2"),
}
RAW_ENCODINGS = tuple(_RAW_ENCODINGS)
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_JPEG_MAGIC = b"\xff\xd8\xff"


class ImageError(ValueError):
    """An image message that cannot be turned into a grey array (the caller adds bag and topic)."""


# ---------------------------------------------------------------------------------------------
# Reading bags.

def bag_format(path: str | os.PathLike) -> str:
    """'ros1', 'ros2' (a folder with metadata.yaml), 'ros2-sqlite3' (.db3) or 'ros2-mcap' (.mcap);
    InputError if PATH is none of these."""
    p = Path(path)
    if p.is_dir():
        if (p / "metadata.yaml").is_file():
            return "ros2"
        raise InputError(f"{p}: a folder without metadata.yaml (expected a ROS 2 bag folder, a ROS 1 .bag, "
                         "or a .db3 / .mcap file)")
    if not p.exists():
        raise InputError(f"{p}: no such file (expected a ROS 1 .bag, a ROS 2 bag folder, or a .db3 / .mcap file)")
    kinds = {".bag": "ros1", ".db3": "ros2-sqlite3", ".mcap": "ros2-mcap"}
    if p.suffix not in kinds:
        raise InputError(f"{p}: not a bag name (expected a ROS 1 .bag, a ROS 2 bag folder, or a .db3 / .mcap file)")
    return kinds[p.suffix]


def is_bag(path: str | os.PathLike) -> bool:
    """True if PATH names a bag (by bag_format's rules) rather than a dataset folder."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file()
    return p.suffix in (".bag", ".db3", ".mcap")


def _bag_exceptions():
    """What rosbags raises on a damaged bag (besides its own errors): struct/EOF errors from
    truncated records, asserts in the ROS 1 index reader, sqlite errors, decoding errors."""
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError

    return (AnyReaderError, Reader1Error, Reader2Error, SerdeError, TypesysError, struct.error, EOFError,
            AssertionError, sqlite3.Error, UnicodeDecodeError, ValueError, KeyError, IndexError, TypeError,
            OSError)


def _describe(err: BaseException) -> str:
    text = " ".join(str(a) for a in err.args) if err.args else ""
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


class Bag:
    """An open bag (a rosbags AnyReader) with errors turned into InputError. Use open_bag()."""

    def __init__(self, path: str | os.PathLike):
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        self.format = bag_format(self.path)
        # ROS 2 sqlite3 bags from Humble and before carry no message definitions.
        default = get_typestore(Stores.ROS1_NOETIC if self.format == "ros1" else Stores.ROS2_HUMBLE)
        try:
            self._reader = AnyReader([self.path], default_typestore=default)
            self._reader.open()
        except InputError:
            raise
        except _bag_exceptions() as e:
            hint = ("an intact, indexed ROS 1 bag; `rosbag reindex` repairs one whose recording was cut off"
                    if self.format == "ros1" else "an intact ROS 2 bag")
            raise InputError(f"{self.path}: cannot open the bag ({_describe(e)}) (expected {hint})") from None
        self.topics = {}  # topic -> (msgtype, message count, [connections])
        for name, info in self._reader.topics.items():
            self.topics[name] = (info.msgtype, int(info.msgcount), list(info.connections))

    def close(self) -> None:
        reader, self._reader = self._reader, None
        if reader is not None:
            with contextlib.suppress(Exception):
                reader.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def messages(self, topics):
        """Yield (topic, msgtype, receive time ns, deserialised message) of TOPICS, in the bag's
        (receive time) order."""
        conns = [c for t in topics for c in self.topics[t][2]]
        if not conns:
            return
        errors = _bag_exceptions()
        it = self._reader.messages(connections=conns)
        while True:
            try:
                con, t_recv, raw = next(it)
            except StopIteration:
                return
            except errors as e:
                raise InputError(f"{self.path}: unreadable while reading {', '.join(topics)} ({_describe(e)}) "
                                 "(expected an intact bag; is it truncated?)") from None
            try:
                msg = self._reader.deserialize(raw, con.msgtype)
            except errors as e:
                raise InputError(f"{self.path}: {con.topic}: message at receive time {t_recv} ns cannot be "
                                 f"deserialised as {con.msgtype} ({_describe(e)})") from None
            yield con.topic, con.msgtype, int(t_recv), msg


def open_bag(path: str | os.PathLike) -> Bag:
    """Open the bag at PATH for reading (a context manager)."""
    return Bag(path)


# ---------------------------------------------------------------------------------------------
# Topic -> sensor mapping.

@dataclass
class Stream:
    """One bag topic and the sensor it becomes."""

    topic: str
    msgtype: str
    sensor: str
    sensor_type: str
    count: int


def parse_topic_mapping(items) -> dict:
    """--topic TOPIC=SENSOR items -> {topic: sensor} (InputError on a malformed item)."""
    mapping: dict = {}
    for item in items or []:
        topic, sep, sensor = str(item).rpartition("=")
        if not sep or not topic or not sensor:
            raise InputError(f"--topic {item!r}: expected TOPIC=SENSOR, e.g. /cam0/image_raw=cam0")
        if not topic.startswith("/"):
            topic = "/" + topic
        if topic in mapping:
            raise InputError(f"--topic {item!r}: topic {topic} is mapped twice")
        if sensor in mapping.values():
            raise InputError(f"--topic {item!r}: sensor {sensor} is named twice (expected one topic per sensor)")
        sensor_type_of_name(sensor, f"--topic {item!r}")
        mapping[topic] = sensor
    return mapping


def sensor_type_of_name(sensor: str, what: str) -> str:
    m = re.fullmatch(r"(cam|imu|vicon|leica)(\d+)", sensor)
    if not m:
        raise InputError(f"{what}: {sensor!r} names no sensor kind (expected camN for images, imuN, viconN for "
                         "poses or leicaN for positions, N = 0, 1, ...)")
    return SENSOR_TYPE_OF_PREFIX[m.group(1)]


def plan_streams(bag: Bag, mapping: dict | None = None):
    """The streams to import and the topics left out: (list[Stream], list[dict(topic, msgtype, reason)]).

    mapping {topic: sensor} (from --topic): exactly those topics; every one must exist, carry a
    supported type and agree with the sensor's kind. None: EuRoC's topic names first, then every
    other topic of a supported type by type in sorted topic order (cam0, cam1, ..., imu0, ...).
    """
    supported = ", ".join(sorted(SENSOR_TYPE_OF_MSGTYPE))
    streams: list[Stream] = []
    skipped: list[dict] = []
    if mapping:
        for topic, sensor in mapping.items():
            if topic not in bag.topics:
                raise InputError(f"{bag.path}: no topic {topic} "
                                 f"(topics here: {', '.join(sorted(bag.topics)) or 'none'})")
            msgtype, count, _ = bag.topics[topic]
            if msgtype not in SENSOR_TYPE_OF_MSGTYPE:
                raise InputError(f"{bag.path}: {topic} is {msgtype} (expected one of {supported})")
            want = SENSOR_TYPE_OF_MSGTYPE[msgtype]
            have = sensor_type_of_name(sensor, f"--topic {topic}={sensor}")
            if want != have:
                prefix = PREFIX_OF_SENSOR_TYPE[want]
                raise InputError(f"{bag.path}: {topic} is {msgtype} (sensor_type {want}) but {sensor} names "
                                 f"sensor_type {have} (expected {prefix}N, e.g. {prefix}0)")
            if count == 0:
                raise InputError(f"{bag.path}: {topic} has no messages (expected at least 2)")
            streams.append(Stream(topic, msgtype, sensor, want, count))
        for topic in sorted(set(bag.topics) - set(mapping)):
            skipped.append({"topic": topic, "msgtype": bag.topics[topic][0], "reason": "not named by --topic"})
        return streams, skipped

    taken: set = set()
    candidates = []
    for topic in sorted(bag.topics):
        msgtype, count, _ = bag.topics[topic]
        if msgtype not in SENSOR_TYPE_OF_MSGTYPE:
            skipped.append({"topic": topic, "msgtype": msgtype, "reason": "unsupported message type"})
        elif count == 0:
            skipped.append({"topic": topic, "msgtype": msgtype, "reason": "no messages"})
        elif msgtype == COMPRESSED_IMAGE and _raw_image_topic(bag, topic):
            skipped.append({"topic": topic, "msgtype": msgtype,
                            "reason": f"image_transport copy of {_raw_image_topic(bag, topic)}"})
        else:
            candidates.append((topic, msgtype, count))
    rest = []
    for topic, msgtype, count in candidates:
        sensor = EUROC_TOPICS.get(topic)
        if sensor and sensor_type_of_name(sensor, topic) == SENSOR_TYPE_OF_MSGTYPE[msgtype]:
            streams.append(Stream(topic, msgtype, sensor, SENSOR_TYPE_OF_MSGTYPE[msgtype], count))
            taken.add(sensor)
        else:
            rest.append((topic, msgtype, count))
    for topic, msgtype, count in rest:
        kind = SENSOR_TYPE_OF_MSGTYPE[msgtype]
        n = 0
        while f"{PREFIX_OF_SENSOR_TYPE[kind]}{n}" in taken:
            n += 1
        sensor = f"{PREFIX_OF_SENSOR_TYPE[kind]}{n}"
        taken.add(sensor)
        streams.append(Stream(topic, msgtype, sensor, kind, count))
    if not streams:
        raise InputError(f"{bag.path}: no topic of a supported type (expected one of {supported}; topics here: "
                         + (", ".join(f"{t} ({bag.topics[t][0]})" for t in sorted(bag.topics)) or "none") + ")")
    streams.sort(key=lambda s: (list(SENSOR_TYPE_OF_PREFIX.values()).index(s.sensor_type), _natural(s.sensor)))
    return streams, skipped


def _raw_image_topic(bag: Bag, topic: str) -> str | None:
    """The raw Image topic that TOPIC (T/compressed) is image_transport's compressed copy of, if
    the bag has it: the default mapping reads the camera once."""
    base = topic.rpartition("/")[0]
    if topic.endswith("/compressed") and bag.topics.get(base, (None,))[0] == IMAGE and bag.topics[base][1] > 0:
        return base
    return None


def _natural(name: str):
    m = re.fullmatch(r"(\D*)(\d+)", name)
    return (m.group(1), int(m.group(2))) if m else (name, 0)


def describe_plan(streams, skipped) -> str:
    """The mapping as printed by the commands: one line per topic."""
    width = max([len(s.topic) for s in streams] + [len(s["topic"]) for s in skipped] + [1])
    lines = [f"  {s.topic:<{width}} -> {s.sensor:<7} ({s.msgtype}, {s.count} messages)" for s in streams]
    lines += [f"  {s['topic']:<{width}}    skipped ({s['msgtype']}: {s['reason']})" for s in skipped]
    return "\n".join(lines)
