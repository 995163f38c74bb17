"""Write a dataset's recordings into a ROS bag (what Kalibr's bagcreater does).

EuRoC's topic names and message types, so a dataset or a synth sequence can feed tools that
only read bags:

  camN        /camN/image_raw                   sensor_msgs/Image (mono8, mono16 as the PNGs are)
  imuN        /imuN                             sensor_msgs/Imu (orientation marked absent)
  vicon0      /vicon/firefly_sbx/firefly_sbx    geometry_msgs/TransformStamped
  leica0      /leica/position                   geometry_msgs/PointStamped
  other pose / position sensors: /<sensor>

Header stamp and receive time are the data.csv timestamp. Ground truth and point clouds are
not exported (they are listed as skipped). ROS 1 (.bag) by default; --ros2 writes a ROS 2 bag
folder with mcap storage. Images are streamed (read on --jobs threads); the bag is written
beside OUT and renamed into place when complete.

Example:
  eurocalib export-bag cam_april -o cam_april.bag
  eurocalib export-bag cam_april -o cam_april_ros2 --ros2
"""

from __future__ import annotations

from eurocalib.commands import _runner

NAME = "export-bag"
HELP = "write a dataset into a ROS 1 / ROS 2 bag with EuRoC's topics"
ORDER = 16


def add_arguments(p):
    p.add_argument("dataset", metavar="DATASET", help="dataset folder (containing mav0/, or mav0 itself)")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="OUT.bag (ROS 1) or, with --ros2, a bag folder")
    p.add_argument("--ros2", action="store_true", help="write a ROS 2 bag (mcap storage) instead of ROS 1")
    p.add_argument("--force", action="store_true", help="replace an existing OUT")
    p.add_argument("--jobs", type=int, default=0, metavar="N", help="image reading threads (default 0: all cores)")


SPEC = _runner.Spec(inputs={"dataset": "DATASET"}, stages="api", new_path=True,
                    ranges=(_runner.Range("--jobs", lo=0, expected="0 for all cores, or a positive number"),))


def run(args) -> int:
    return _runner.run(args, SPEC, _export)


def _export(args, out, src) -> int:
    from eurocalib.io import bags

    summary = bags.export_bag(args.dataset, args.output, ros2=args.ros2, force=args.force, jobs=args.jobs, echo=print)
    for s in summary["skipped"]:
        print(f"  skipped {s['sensor']}: {s['reason']}")
    n = sum(t["messages"] for t in summary["topics"].values())
    print(f"wrote {summary['bag']} ({summary['format']}, {n} messages on {len(summary['topics'])} topics)")
    return 0
