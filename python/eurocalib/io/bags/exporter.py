"""An EuRoC dataset -> a ROS 1 or ROS 2 bag with EuRoC's topics (`export-bag`)."""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

import numpy as np

from eurocalib.errors import InputError
from eurocalib.io.bags.messages import read_image
from eurocalib.io.bags.topics import EUROC_TOPICS, IMAGE, IMU, POINT_STAMPED, TRANSFORM_STAMPED, ImageError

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
    from eurocalib.io.dataset import open_dataset
    from eurocalib.util import naming_os_errors, ordered_map, progress, staged_output

    ds = open_dataset(dataset)
    out = Path(out)
    if ros2 and out.suffix in (".bag", ".mcap", ".db3"):
        taken = "ROS 1" if out.suffix == ".bag" else "one bare storage file"
        raise InputError(f"{out}: a ROS 2 bag is a folder (OUT/OUT.mcap with its metadata.yaml); a name ending in "
                         f"{out.suffix} is taken for {taken} by readers (expected a folder name without {out.suffix})")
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
        with naming_os_errors(stage), writer:  # a full disk names the bag (staged_output: under OUT)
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
