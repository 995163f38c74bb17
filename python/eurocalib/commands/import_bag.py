"""Turn a ROS bag into an ASL/EuRoC dataset that `eurocalib validate` accepts.

Reads ROS 1 .bag files and ROS 2 bags (a folder with metadata.yaml, or a bare .db3 / .mcap file)
with rosbags; ROS is not needed. Message types and what they become (data_specs/bags.md):

  sensor_msgs/Image, sensor_msgs/CompressedImage   camN: grey PNGs in data/ + data.csv
  sensor_msgs/Imu                                   imuN: data.csv (angular rate, acceleration)
  geometry_msgs/TransformStamped, PoseStamped       viconN: pose data.csv
  geometry_msgs/PointStamped                        leicaN: position data.csv

Image encodings: mono8, mono16, 8UC1, 16UC1 kept as they are; rgb8/bgr8/rgba8/bgra8 (and 16-bit)
to grey with OpenCV's ITU-R BT.601 luma (as cv_bridge's mono8); bayer_* by OpenCV's
demosaicing to grey; yuv422 by its Y samples; CompressedImage PNG (16-bit stays 16-bit) and
JPEG decoded by OpenCV.

Topics: EuRoC's names (/cam0/image_raw, /cam1/image_raw, /imu0,
/vicon/firefly_sbx/firefly_sbx, /leica/position), then every other topic of a supported type by
type in sorted topic order; --topic TOPIC=SENSOR (repeatable) reads exactly the named topics.
The mapping is printed before reading. Time: the header stamp (default; a bag's receive time
carries transport delay and jitter) or, with --stamps receive, the receive time. A repeated stamp
keeps the first message received.

Writes OUT/mav0/<sensor>/{sensor.yaml, data.csv, data/*.png} and OUT/import_report.json. Each
sensor.yaml is a template: the measured rate_hz, a camera's resolution, and an identity T_BS
marked as a placeholder; an IMU's noise densities are 0, meaning "not yet measured" (fill them in
before calibrate-imu-camera or align-groundtruth). PNGs are encoded on all cores (--jobs); the
bag is streamed (memory stays flat). The dataset is built in a hidden folder beside OUT and
renamed into place when complete: a failed or interrupted import leaves nothing at OUT.

Example:
  eurocalib import-bag cam_april.bag -o cam_april
  eurocalib import-bag rig.mcap -o rig --topic /left/image_raw=cam0 --topic /imu/data=imu0
"""

from __future__ import annotations

from eurocalib.commands import _runner

NAME = "import-bag"
HELP = "convert a ROS 1 / ROS 2 bag into an ASL/EuRoC dataset"
ORDER = 15


def add_arguments(p):
    from eurocalib.io.sources import add_bag_arguments

    p.add_argument("bag", metavar="BAG", help="ROS 1 .bag, ROS 2 bag folder, or a .db3 / .mcap file")
    p.add_argument("-o", "--output", required=True, metavar="DATASET", help="dataset folder to write (new or empty)")
    add_bag_arguments(p)
    p.add_argument("--force", action="store_true", help="replace a non-empty DATASET")
    p.add_argument("--jobs", type=int, default=0, metavar="N", help="PNG encoding threads (default 0: all cores)")


SPEC = _runner.Spec(inputs={"bag": "BAG"}, stages="api",
                    ranges=(_runner.Range("--jobs", lo=0, expected="0 for all cores, or a positive number"),))


def run(args) -> int:
    return _runner.run(args, SPEC, _import)


def _import(args, out, src) -> int:
    import sys

    from eurocalib.io import bags

    topics = bags.parse_topic_mapping(args.topic) or None
    report = bags.import_bag(args.bag, args.output, topics=topics, stamps=args.stamps, force=args.force,
                             jobs=args.jobs, echo=print)
    for name, s in report["sensors"].items():
        extra = f", {s['resolution'][0]} x {s['resolution'][1]} px" if "resolution" in s else ""
        delay = s["receive_minus_stamp_ms"]
        lag = f", received {delay['median']:.2f} ms after the stamp (median)" if delay else ""
        dropped = f", {s['repeated_stamps_dropped']} repeated stamps dropped" if s["repeated_stamps_dropped"] else ""
        print(f"{name}: {s['rows']} rows, {s['rate_hz']:g} Hz{extra}{lag}{dropped}")
    for w in report["validation_warnings"]:
        print(f"  warning: {w}", file=sys.stderr)
    print(f"wrote {args.output} in {report['seconds']:.1f} s (sensor.yaml files are templates: "
          "T_BS placeholders, IMU noise 0 = not measured)")
    return 0
