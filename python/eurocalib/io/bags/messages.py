"""Messages -> stamps, values and grey images (as cv_bridge's mono8 does)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from eurocalib.errors import InputError
from eurocalib.io.bags.topics import (
    _JPEG_MAGIC,
    _PNG_MAGIC,
    _RAW_ENCODINGS,
    COMPRESSED_IMAGE,
    IMU,
    POINT_STAMPED,
    POSE_STAMPED,
    RAW_ENCODINGS,
    TRANSFORM_STAMPED,
    ImageError,
)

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
