"""ROS bags in and out, without ROS (the library behind `import-bag`, `export-bag` and bags as DATASET).

SYNOPSIS

    >>> from eurocalib import bags
    >>> report = bags.import_bag("rec.bag", "DATASET")                         # doctest: +SKIP
    >>> report["sensors"]["cam0"]["topic"], report["sensors"]["cam0"]["messages"]  # doctest: +SKIP
    ('/cam0/image_raw', 2912)
    >>> bags.export_bag("DATASET", "out.bag")                                  # doctest: +SKIP
    >>> with bags.open_bag("rec_ros2/") as bag:                                # doctest: +SKIP
    ...     streams, skipped = bags.plan_streams(bag, {"/left/image": "cam0"})

Bags are read and written with `rosbags` (pure Python): ROS 1 `.bag` files and ROS 2 bags (a
folder with metadata.yaml, or a bare `.db3` / `.mcap` file). What is read, how images become
grey, which stamps are used and what an import writes: data_specs/bags.md.

Every bag problem (missing, truncated or corrupt, unknown message type or encoding, a topic
that is not there) raises InputError naming the bag and the topic; outputs are written into a
staging folder beside the target and renamed into place at the end, so an interrupted or failed
run leaves nothing that looks complete.
"""

from __future__ import annotations

import contextlib
import os
import re
import sqlite3
import struct
import sys
import time
from array import array
from collections import Counter
from dataclasses import dataclass, field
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


# ---------------------------------------------------------------------------------------------
# Messages -> stamps, values, grey images.

def message_stamp(msg, t_recv: int, stamps: str) -> int:
    """int64 ns: the header stamp (sec * 1e9 + nanosec, integer maths) or the receive time."""
    if stamps == "receive":
        return t_recv
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


_NUM_VALUES = {IMU: 6, TRANSFORM_STAMPED: 7, POSE_STAMPED: 7, POINT_STAMPED: 3}


def message_values(msg, msgtype: str) -> tuple:
    """The data.csv values of a non-image message, in the column order of data_specs/csv."""
    if msgtype == IMU:
        w, a = msg.angular_velocity, msg.linear_acceleration
        return (w.x, w.y, w.z, a.x, a.y, a.z)
    if msgtype == TRANSFORM_STAMPED:
        p, q = msg.transform.translation, msg.transform.rotation
        return (p.x, p.y, p.z, q.w, q.x, q.y, q.z)
    if msgtype == POSE_STAMPED:
        p, q = msg.pose.position, msg.pose.orientation
        return (p.x, p.y, p.z, q.w, q.x, q.y, q.z)
    if msgtype == POINT_STAMPED:
        p = msg.point
        return (p.x, p.y, p.z)
    raise ValueError(f"no table for {msgtype}")


def image_array(msg, msgtype: str, writable: bool = True) -> np.ndarray:
    """The grey image (H x W, uint8 or uint16) of a sensor_msgs Image or CompressedImage
    (conversions: see _RAW_ENCODINGS and data_specs/bags.md). Raises ImageError.
    writable=False may return a read-only view of the message's buffer (no copy)."""
    import cv2

    if msgtype == COMPRESSED_IMAGE:
        return _decode_compressed(msg)[0]
    enc = str(msg.encoding).strip().lower()
    if enc not in _RAW_ENCODINGS:
        raise ImageError(f"encoding {msg.encoding!r} is not supported (expected one of {', '.join(RAW_ENCODINGS)})")
    dtype, channels, code = _RAW_ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    item = np.dtype(dtype).itemsize
    row = w * channels * item
    data = np.asarray(msg.data, dtype=np.uint8).ravel()
    if h <= 0 or w <= 0:
        raise ImageError(f"image of {w} x {h} px (expected a positive size)")
    if step < row or data.size < step * (h - 1) + row:
        raise ImageError(f"{data.size} bytes for {w} x {h} px {enc} with step {step} "
                         f"(expected step >= {row} and {step * h} bytes)")
    if step * h > data.size:  # last row without its padding
        data = np.concatenate([data, np.zeros(step * h - data.size, np.uint8)])
    a = np.ascontiguousarray(data[: step * h].reshape(h, step)[:, :row]).view(dtype)
    if item > 1 and bool(msg.is_bigendian) != (sys.byteorder == "big"):
        a = a.byteswap()
    a = a.reshape((h, w, channels) if channels > 1 else (h, w))
    if code is not None:
        if enc.startswith("bayer_") and (h < 2 or w < 2):
            raise ImageError(f"Bayer image of {w} x {h} px (expected at least 2 x 2)")
        a = cv2.cvtColor(a, getattr(cv2, code))
    return a.copy() if writable and not a.flags.writeable else a


def _decode_compressed(msg):
    """(grey array, the PNG bytes when they can be written as they are or None, "png" | "jpeg")."""
    import cv2

    data = np.asarray(msg.data, dtype=np.uint8).ravel()
    head = data[:8].tobytes()
    fmt = str(msg.format)
    if "compresseddepth" in fmt.lower().replace(" ", ""):
        raise ImageError(f"format {fmt!r} (compressedDepth) is not supported (expected PNG or JPEG images)")
    is_png = head.startswith(_PNG_MAGIC)
    if not is_png and not head.startswith(_JPEG_MAGIC):
        raise ImageError(f"format {fmt!r}: data starting {head[:4].hex()} is neither PNG nor JPEG "
                         "(expected a PNG or JPEG image)")
    a = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if a is None:
        raise ImageError(f"format {fmt!r}: {'PNG' if is_png else 'JPEG'} data cannot be decoded "
                         f"({data.size} bytes; expected an intact image)")
    kind = "png" if is_png else "jpeg"
    if a.ndim == 2:
        return a, (data if is_png else None), kind
    if a.shape[2] == 3:  # imdecode gives OpenCV's B, G, R order whatever the file holds
        return cv2.cvtColor(a, cv2.COLOR_BGR2GRAY), None, kind
    if a.shape[2] == 4:
        return cv2.cvtColor(a, cv2.COLOR_BGRA2GRAY), None, kind
    raise ImageError(f"decoded image with {a.shape[2]} channels (expected grey or colour)")


def read_image(path: Path, listed_in: Path) -> np.ndarray:
    """cv2.imread(PATH, IMREAD_UNCHANGED); InputError if the image is missing or unreadable."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        why = "missing" if not Path(path).is_file() else "unreadable"
        raise InputError(f"{path}: image {why} (expected the image listed in {listed_in})")
    return img


def encode_png(grey: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", grey)
    if not ok:  # pragma: no cover - OpenCV encodes any 8/16-bit grey array
        raise ImageError(f"cannot encode a {grey.shape} {grey.dtype} image as PNG")
    return buf.tobytes()


# ---------------------------------------------------------------------------------------------
# Import.

@dataclass
class _SensorState:
    stream: Stream
    t: array = field(default_factory=lambda: array("q"))
    values: array = field(default_factory=lambda: array("d"))
    delay: array = field(default_factory=lambda: array("q"))  # receive - header stamp, ns
    seen: set = field(default_factory=set)  # camera stamps already written
    repeated: int = 0
    messages: int = 0
    size: tuple | None = None
    depth: Counter = field(default_factory=Counter)
    encodings: Counter = field(default_factory=Counter)


def _check_stamp(bag: Bag, topic: str, t: int, t_recv: int, stamps: str) -> None:
    if t <= 0:
        if stamps == "header":
            raise InputError(f"{bag.path}: {topic}: message received at {t_recv} ns has header stamp {t} "
                             "(expected a stamp > 0; if the publisher never sets it, use --stamps receive)")
        raise InputError(f"{bag.path}: {topic}: receive time {t} ns (expected > 0)")


def _measured_rate(t: np.ndarray) -> float | None:
    """1 / median interval (Hz), to 6 significant digits: what validate compares rate_hz with."""
    if len(t) < 2:
        return None
    return float(f"{1e9 / float(np.median(np.diff(t))):.6g}")


def convert_bag(bag: Bag, streams, mav0: Path, *, stamps: str = "header", images: bool = True,
                jobs: int = 0, show_progress: bool = True) -> dict:
    """Read STREAMS of BAG once and write mav0/<sensor>/{sensor.yaml, data.csv, data/*.png} into
    MAV0 (an empty folder). images=False writes no PNGs and no camera data.csv (the camera
    stamps and sizes are returned instead; bags as DATASET stream frames later).

    Returns {sensor: dict(stream, t_ns int64[N] (sorted, unique), bag_order_t_ns (a camera's
    stamps in the order frames are read), size (w, h) for cameras, messages, repeated,
    delay_ns int64[M] (receive - header stamp))}.
    """
    from eurocalib.util import ordered_map, progress

    if stamps not in STAMPS:
        raise InputError(f"--stamps {stamps!r} (expected one of {', '.join(STAMPS)})")
    states = {s.topic: _SensorState(s) for s in streams}
    for s in streams:
        (mav0 / s.sensor / ("data" if s.sensor_type == "camera" and images else "")).mkdir(parents=True, exist_ok=True)
    total = sum(s.count for s in streams)
    bar = progress(total=total, desc=f"read {bag.path.name}", unit="msg") if show_progress else None

    def frames():
        """Handle every table message here; hand image messages on (in the reading thread)."""
        for topic, msgtype, t_recv, msg in bag.messages([s.topic for s in streams]):
            st = states[topic]
            t = message_stamp(msg, t_recv, stamps)
            _check_stamp(bag, topic, t, t_recv, stamps)
            st.messages += 1
            if stamps == "header":
                st.delay.append(t_recv - t)
            if bar is not None:
                bar.update(1)
            if st.stream.sensor_type != "camera":
                st.t.append(t)
                st.values.extend(message_values(msg, msgtype))
                continue
            if t in st.seen:
                st.repeated += 1
                continue
            st.seen.add(t)
            yield st, t, msgtype, msg

    def write_frame(job):
        st, t, msgtype, msg = job
        try:
            if msgtype == COMPRESSED_IMAGE:
                grey, png, enc = _decode_compressed(msg)
            else:
                grey, png, enc = image_array(msg, msgtype, writable=False), None, str(msg.encoding)
        except ImageError as e:
            raise InputError(f"{bag.path}: {st.stream.topic}: image stamped {t} ns: {e}") from None
        data = png.tobytes() if png is not None else encode_png(grey)
        with open(mav0 / st.stream.sensor / "data" / f"{t}.png", "wb") as f:
            f.write(data)
        return st, t, (grey.shape[1], grey.shape[0]), grey.dtype.itemsize * 8, enc

    def probe_frame(job):
        st, t, msgtype, msg = job
        try:
            if msgtype == IMAGE:
                if str(msg.encoding).strip().lower() not in _RAW_ENCODINGS:
                    image_array(msg, msgtype)  # raises the unsupported-encoding error
                dtype = _RAW_ENCODINGS[str(msg.encoding).strip().lower()][0]
                return st, t, (int(msg.width), int(msg.height)), np.dtype(dtype).itemsize * 8, str(msg.encoding)
            if st.size is None:  # one decode per camera for the size; frames() checks the rest
                grey, _, kind = _decode_compressed(msg)
                return st, t, (grey.shape[1], grey.shape[0]), grey.dtype.itemsize * 8, kind
            return st, t, st.size, None, "compressed"
        except ImageError as e:
            raise InputError(f"{bag.path}: {st.stream.topic}: image stamped {t} ns: {e}") from None

    try:
        results = ordered_map(write_frame, frames(), jobs) if images else map(probe_frame, frames())
        for st, t, size, bits, enc in results:
            if st.size is None:
                st.size = size
            elif size != st.size:
                raise InputError(f"{bag.path}: {st.stream.topic}: image stamped {t} ns is {size[0]} x {size[1]} px, "
                                 f"earlier ones {st.size[0]} x {st.size[1]} (expected one size per camera)")
            st.t.append(t)
            st.encodings[enc] += 1
            if bits:
                st.depth[bits] += 1
    finally:
        if bar is not None:
            bar.close()

    out = {}
    for st in states.values():
        s = st.stream
        t = np.frombuffer(st.t, dtype=np.int64).copy() if len(st.t) else np.zeros(0, np.int64)
        bag_order = t
        order = np.argsort(t, kind="stable")
        t = t[order]
        if s.sensor_type != "camera":
            k = _NUM_VALUES[s.msgtype]
            values = np.frombuffer(st.values, dtype=np.float64).reshape(-1, k)[order] if len(st.values) \
                else np.zeros((0, k))
            keep = np.ones(len(t), bool)
            keep[1:] = np.diff(t) != 0  # repeated stamps: the first received is kept
            st.repeated += int((~keep).sum())
            t, values = t[keep], values[keep]
        if len(t) < 2 and s.sensor_type in ("camera", "imu"):
            raise InputError(f"{bag.path}: {s.topic}: {len(t)} message(s) with distinct stamps (expected at least 2 "
                             "to measure the rate)")
        sensor_dir = mav0 / s.sensor
        if s.sensor_type == "camera":
            if images:
                from eurocalib.io.dataset import write_camera_csv

                write_camera_csv(str(sensor_dir / "data.csv"), t, [f"{x}.png" for x in t])
        else:
            from eurocalib.io.dataset import CSV_KIND_OF_SENSOR_TYPE, write_timed_table

            write_timed_table(str(sensor_dir / "data.csv"), CSV_KIND_OF_SENSOR_TYPE[s.sensor_type], t, values)
        write_template_sensor_yaml(sensor_dir / "sensor.yaml", s, bag.path, _measured_rate(t), st.size)
        delay = np.frombuffer(st.delay, dtype=np.int64) if len(st.delay) else np.zeros(0, np.int64)
        out[s.sensor] = {"stream": s, "t_ns": t, "bag_order_t_ns": bag_order, "size": st.size,
                         "messages": st.messages, "repeated": st.repeated, "delay_ns": delay,
                         "encodings": dict(st.encodings), "bits": sorted(st.depth)}
    return out


def write_template_sensor_yaml(path: Path, stream: Stream, bag_path: Path, rate_hz, size) -> None:
    """sensor.yaml of an imported sensor: measured rate_hz, the camera's resolution, an identity
    T_BS marked as a placeholder (in the comment and by `T_BS_placeholder: true`), except imu0's,
    which is the body frame by definition; an IMU gets zero noise densities, meaning "not yet
    measured"."""
    from eurocalib.io.dataset import ImuNoise, SensorYaml, write_sensor_yaml

    s = SensorYaml()
    s.sensor_type = stream.sensor_type
    note = f"imported by eurocalib import-bag from {bag_path.name} topic {stream.topic}; "
    if stream.sensor == "imu0":
        note += "T_BS identity: imu0 is the body frame"
    else:
        note += "T_BS is a placeholder (identity), not a calibration"
        s.extra = [("T_BS_placeholder", "true")]
    if stream.sensor_type == "imu":
        note += "; noise densities 0 = not yet measured (fill in from the datasheet or an Allan deviation)"
        s.imu_noise = ImuNoise()
        n = s.imu_noise
        n.gyroscope_noise_density = n.gyroscope_random_walk = 0.0
        n.accelerometer_noise_density = n.accelerometer_random_walk = 0.0
        s.imu_noise = n
    s.comment = note
    s.T_BS = np.eye(4)
    if rate_hz is not None:
        s.rate_hz = rate_hz
    if stream.sensor_type == "camera" and size is not None:
        s.resolution = [int(size[0]), int(size[1])]
    write_sensor_yaml(str(path), s)


def _ms_summary(delay_ns: np.ndarray):
    if delay_ns.size == 0:
        return None
    d = delay_ns.astype(np.float64) * 1e-6
    return {"median": float(np.median(d)), "min": float(d.min()), "max": float(d.max())}


def import_bag(bag_path, out, *, topics: dict | None = None, stamps: str = "header", force: bool = False,
               jobs: int = 0, show_progress: bool = True, echo=None) -> dict:
    """Import BAG into the dataset folder OUT (OUT/mav0/..., OUT/import_report.json).

    topics: {topic: sensor} (None: the default mapping, see plan_streams). stamps: "header"
    (default) or "receive". force: replace a non-empty OUT. jobs: PNG encoding threads (0: all
    cores). echo: callable(str) that gets the mapping before reading (e.g. print).
    Returns the report (data_specs/bags.md). Raises InputError; nothing is left at OUT then.
    """
    from eurocalib._version import __version__
    from eurocalib.util import ordered_map, staged_output, write_json
    from eurocalib.io.validation import validate_dataset

    started = time.time()
    if stamps not in STAMPS:
        raise InputError(f"--stamps {stamps!r} (expected one of {', '.join(STAMPS)})")
    with open_bag(bag_path) as bag, staged_output(out, force=force, inputs=[bag.path]) as stage:
        streams, skipped = plan_streams(bag, topics)
        if echo is not None:
            echo(f"{bag.path} ({bag.format}) -> {out}, {stamps} stamps:\n{describe_plan(streams, skipped)}")
        (stage / "mav0").mkdir(parents=True)
        result = convert_bag(bag, streams, stage / "mav0", stamps=stamps, images=True, jobs=jobs,
                             show_progress=show_progress)
        check = validate_dataset(stage)
        if check.errors:
            shown = "; ".join(str(i).replace(str(stage), str(out)) for i in check.errors[:5])
            more = f" (and {len(check.errors) - 5} more)" if len(check.errors) > 5 else ""
            raise InputError(f"{bag.path}: the imported data is not a valid dataset: {shown}{more}")
        report = {
            "tool": "eurocalib import-bag",
            "version": __version__,
            "bag": str(bag.path.resolve()),
            "bag_format": bag.format,
            "stamps": stamps,
            "sensors": {},
            "skipped_topics": skipped,
            "validation_warnings": [str(i).replace(str(stage), str(out)) for i in check.warnings],
        }
        for name, r in result.items():
            s, t = r["stream"], r["t_ns"]
            entry = {
                "topic": s.topic,
                "msgtype": s.msgtype,
                "sensor_type": s.sensor_type,
                "messages": r["messages"],
                "rows": int(len(t)),
                "repeated_stamps_dropped": r["repeated"],
                "first_t_ns": int(t[0]) if len(t) else None,
                "last_t_ns": int(t[-1]) if len(t) else None,
                "rate_hz": _measured_rate(t),
                "receive_minus_stamp_ms": _ms_summary(r["delay_ns"]),
            }
            if s.sensor_type == "camera":
                entry["resolution"] = list(r["size"])
                entry["encodings"] = r["encodings"]
                entry["bits_per_pixel"] = r["bits"]
            report["sensors"][name] = entry
        report["seconds"] = time.time() - started
        write_json(stage / "import_report.json", report)
    return report


# ---------------------------------------------------------------------------------------------
# Export.

def export_topic(sensor: str, sensor_type: str) -> str:
    """EuRoC's topic of a sensor: /camN/image_raw, /imuN, /vicon/firefly_sbx/firefly_sbx for
    vicon0, /leica/position for leica0, else /<sensor>."""
    if sensor_type == "camera":
        return f"/{sensor}/image_raw"
    for topic, name in EUROC_TOPICS.items():
        if name == sensor:
            return topic
    return f"/{sensor}"


_EXPORT_MSGTYPE = {"camera": IMAGE, "imu": IMU, "pose": TRANSFORM_STAMPED, "position": POINT_STAMPED}


def _grey_encoding(img: np.ndarray) -> tuple[str, int]:
    """(sensor_msgs/Image encoding, channels) of an array as cv2.imread(IMREAD_UNCHANGED) gives it."""
    bits = {np.dtype(np.uint8): "8", np.dtype(np.uint16): "16"}.get(img.dtype)
    if bits is None:
        raise ImageError(f"pixels of type {img.dtype} (expected 8 or 16 bit)")
    if img.ndim == 2:
        return f"mono{bits}", 1
    if img.shape[2] == 3:
        return f"bgr{bits}", 3
    if img.shape[2] == 4:
        return f"bgra{bits}", 4
    raise ImageError(f"{img.shape[2]} channels (expected grey or colour)")


class _Messages:
    """Builds and serialises the exported messages for one typestore (ROS 1 or ROS 2)."""

    def __init__(self, ros2: bool):
        from rosbags.typesys import Stores, get_typestore

        self.ts = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
        self.ros2 = ros2
        T = self.ts.types
        self.Header, self.Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
        self.Vector3, self.Quaternion = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
        self.T = T
        self.no_cov = np.zeros(9)
        self.no_orientation = np.zeros(9)
        self.no_orientation[0] = -1.0  # sensor_msgs/Imu: orientation not estimated
        self.has_seq = "seq" in dict(self.ts.fielddefs["std_msgs/msg/Header"][1])

    def serialize(self, msg, msgtype: str) -> bytes:
        return self.ts.serialize_cdr(msg, msgtype) if self.ros2 else self.ts.serialize_ros1(msg, msgtype)

    def header(self, seq: int, t_ns: int, frame_id: str):
        stamp = self.Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))
        if self.has_seq:
            return self.Header(seq=seq, stamp=stamp, frame_id=frame_id)
        return self.Header(stamp=stamp, frame_id=frame_id)

    def image(self, seq, t, frame_id, img: np.ndarray):
        enc, ch = _grey_encoding(img)
        h, w = img.shape[:2]
        data = np.ascontiguousarray(img)
        if data.dtype.byteorder == ">" or (data.dtype.byteorder == "=" and sys.byteorder == "big"):
            data = data.astype(data.dtype.newbyteorder("<"))
        return self.T[IMAGE](header=self.header(seq, t, frame_id), height=h, width=w, encoding=enc, is_bigendian=0,
                             step=w * ch * data.dtype.itemsize, data=data.view(np.uint8).ravel())

    def table(self, msgtype, seq, t, frame_id, child, v):
        T = self.T
        if msgtype == IMU:
            return T[IMU](header=self.header(seq, t, frame_id),
                          orientation=self.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                          orientation_covariance=self.no_orientation,
                          angular_velocity=self.Vector3(x=v[0], y=v[1], z=v[2]),
                          angular_velocity_covariance=self.no_cov,
                          linear_acceleration=self.Vector3(x=v[3], y=v[4], z=v[5]),
                          linear_acceleration_covariance=self.no_cov)
        if msgtype == TRANSFORM_STAMPED:
            tf = T["geometry_msgs/msg/Transform"](translation=self.Vector3(x=v[0], y=v[1], z=v[2]),
                                                  rotation=self.Quaternion(w=v[3], x=v[4], y=v[5], z=v[6]))
            return T[TRANSFORM_STAMPED](header=self.header(seq, t, frame_id), child_frame_id=child, transform=tf)
        p = T["geometry_msgs/msg/Point"](x=v[0], y=v[1], z=v[2])
        return T[POINT_STAMPED](header=self.header(seq, t, frame_id), point=p)


def export_bag(dataset, out, *, ros2: bool = False, force: bool = False, jobs: int = 0,
               show_progress: bool = True, echo=None) -> dict:
    """Write the sensors of DATASET into a bag at OUT with EuRoC's topic names and types (what
    Kalibr's bagcreater does): cameras -> sensor_msgs/Image (mono8/mono16 as the PNGs are),
    IMUs -> sensor_msgs/Imu, pose -> geometry_msgs/TransformStamped, position ->
    geometry_msgs/PointStamped; header stamp = receive time = the data.csv timestamp.

    ros2: a ROS 2 bag folder OUT (mcap storage) instead of a ROS 1 .bag. Returns
    {"bag": OUT, "topics": {topic: dict(sensor, msgtype, messages)}, "skipped": [...]}.
    """
    from eurocalib.util import ordered_map, progress, staged_output
    from eurocalib.io.dataset import open_dataset

    ds = open_dataset(dataset)
    out = Path(out)
    if ros2 and out.suffix == ".bag":
        raise InputError(f"{out}: a ROS 2 bag is a folder; a name ending in .bag is taken for ROS 1 by readers "
                         "(expected a name without .bag)")
    if not ros2 and out.suffix != ".bag":
        raise InputError(f"{out}: expected a name ending in .bag for a ROS 1 bag (or --ros2 for a ROS 2 folder)")
    sensors, skipped = [], []
    for name in ds.sensor_names():
        st = ds.sensor(name).sensor_type
        if st not in _EXPORT_MSGTYPE:
            skipped.append({"sensor": name, "reason": f"sensor_type {st} has no bag message"})
        elif not (ds.sensor_dir(name) / "data.csv").is_file():
            skipped.append({"sensor": name, "reason": "no data.csv"})
        else:
            sensors.append((name, st))
    if not sensors:
        raise InputError(f"{ds.mav0}: no camera, imu, pose or position sensor with a data.csv (nothing to export)")
    # Every event (sensor index, row), merged by time; ties keep the sensor order.
    tables, stamps, events = {}, [], []
    for k, (name, st) in enumerate(sensors):
        if st == "camera":
            tables[name] = ds.camera_frames(name)
        else:
            tables[name] = ds.read_table(name)
        t = np.asarray(tables[name]["t_ns"], np.int64)
        if np.any(t < 0):
            raise InputError(f"{ds.mav0 / name / 'data.csv'}: negative timestamps (expected >= 0 for ROS time)")
        stamps.append(t)
        events.append(np.stack([np.full(len(t), k), np.arange(len(t))], axis=1))
    t_all = np.concatenate(stamps)
    ev = np.concatenate(events)
    order = np.lexsort((ev[:, 0], t_all))
    t_all, ev = t_all[order], ev[order]

    def load(item):
        k, i = item
        name = sensors[k][0]
        return read_image(tables[name]["dir"] / tables[name]["filename"][i], ds.mav0 / name / "data.csv")

    cam_idx = {k for k, (_, st) in enumerate(sensors) if st == "camera"}
    image_items = ((int(k), int(i)) for k, i in ev if int(k) in cam_idx)
    msgs = _Messages(ros2)
    counts = Counter()
    summary = {"bag": str(out), "format": "ros2-mcap" if ros2 else "ros1", "topics": {}, "skipped": skipped}
    with staged_output(out, force=force, inputs=[ds.root], new_path=True) as stage:
        if ros2:
            from rosbags.rosbag2 import StoragePlugin, Writer

            writer = Writer(stage, version=8, storage_plugin=StoragePlugin.MCAP)
        else:
            from rosbags.rosbag1 import Writer

            writer = Writer(stage)
        if echo is not None:
            echo(f"{ds.mav0} -> {out} ({summary['format']}):\n" + "\n".join(
                f"  {name:<7} -> {export_topic(name, st)} ({_EXPORT_MSGTYPE[st]}, {len(stamps[k])} messages)"
                for k, (name, st) in enumerate(sensors)))
        bar = progress(total=len(t_all), desc=f"write {out.name}", unit="msg") if show_progress else None
        with writer:
            conns = [writer.add_connection(export_topic(n, st), _EXPORT_MSGTYPE[st], typestore=msgs.ts)
                     for n, st in sensors]
            images = ordered_map(load, image_items, jobs)
            try:
                for t, (k, i) in zip(t_all.tolist(), ev.tolist()):
                    name, st = sensors[k]
                    msgtype = _EXPORT_MSGTYPE[st]
                    if st == "camera":
                        try:
                            msg = msgs.image(i, t, name, next(images))
                        except ImageError as e:
                            raise InputError(f"{tables[name]['dir'] / tables[name]['filename'][i]}: {e}") from None
                    else:
                        frame = "vicon" if st == "pose" else "leica" if st == "position" else name
                        msg = msgs.table(msgtype, i, t, frame, name, tables[name]["values"][i])
                    writer.write(conns[k], t, msgs.serialize(msg, msgtype))
                    counts[k] += 1
                    if bar is not None:
                        bar.update(1)
            finally:
                images.close()
                if bar is not None:
                    bar.close()
    for k, (name, st) in enumerate(sensors):
        summary["topics"][export_topic(name, st)] = {"sensor": name, "msgtype": _EXPORT_MSGTYPE[st],
                                                     "messages": int(counts[k])}
    return summary
