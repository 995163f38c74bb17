"""A bag -> an EuRoC dataset, built beside the target and renamed into place (`import-bag`)."""

from __future__ import annotations

import time
from array import array
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from eurocalib.errors import InputError
from eurocalib.io.bags.messages import (
    _NUM_VALUES,
    _decode_compressed,
    encode_png,
    image_array,
    message_stamp,
    message_values,
)
from eurocalib.io.bags.topics import (
    _RAW_ENCODINGS,
    COMPRESSED_IMAGE,
    IMAGE,
    STAMPS,
    Bag,
    ImageError,
    Stream,
    describe_plan,
    open_bag,
    plan_streams,
)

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
    from eurocalib.util import naming_os_errors, ordered_map, progress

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
        with naming_os_errors(png_path := mav0 / st.stream.sensor / "data" / f"{t}.png"), open(png_path, "wb") as f:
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
    from eurocalib.io.validation import validate_dataset
    from eurocalib.util import staged_output, write_json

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
