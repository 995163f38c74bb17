"""Check an ASL/EuRoC dataset, or a ROS bag, against the format specs in data_specs/.

Reports every problem as `path:line: what is wrong (expected ...)`: unknown or missing
sensor_type, malformed T_BS (not 4x4, not a rigid transform), missing or extra CSV columns,
non-numeric values, NaN/inf, non-monotonic or duplicate timestamps, rates inconsistent with
rate_hz, images listed but missing, of the wrong size (read from the PNG header) or cut short (no
IEND chunk at the end; nothing is decoded), focal lengths <= 0, a principal point outside the
image, negative IMU noise densities, detections.csv rows naming frames the camera's data.csv does
not have, data without a sensor.yaml. Warnings (gaps in a stream, sensors without data, a noise
density of 0: not measured yet) are listed apart and do not change the exit status.

A ROS bag given as DATASET (--topic, --stamps as for import-bag) is checked as the dataset
import-bag would write from it, with the same issues, named under BAG/mav0/: every frame is
converted to grey and its size checked; nothing is written beside the bag.

Exit status: 0 valid, 1 invalid, 2 usage error. The dataset is only read.
With -o DIR, also writes DIR/report.json (data_specs/validate_report.md); an existing non-empty
DIR is replaced only with --force.

Example:
  eurocalib validate ../shared/data/euroc/V2_03_difficult
"""

from eurocalib.commands import _runner

NAME = "validate"
HELP = "check a dataset against the format specs"
ORDER = 10


def add_arguments(p):
    from eurocalib.io.sources import add_dataset_argument

    add_dataset_argument(p)
    p.add_argument("-o", "--output", metavar="DIR", help="also write DIR/report.json")
    p.add_argument("-q", "--quiet", action="store_true", help="print only the verdict line and errors")
    from eurocalib.util import add_force_argument

    add_force_argument(p)


SPEC = _runner.Spec(inputs={"dataset": "DATASET"}, source="dataset")  # -o is optional


def run(args) -> int:
    return _runner.run(args, SPEC, _run)


def _run(args, out, src) -> int:
    import sys

    from eurocalib.io.validation import validate_input
    from eurocalib.util import write_json

    result = validate_input(src)
    for issue in result.errors:
        print(f"error: {issue}")
    if not args.quiet:
        for issue in result.warnings:
            print(f"warning: {issue}")
        for s in result.sensors:
            rate = f", {s.measured_rate_hz:.4g} Hz" if s.measured_rate_hz else ""
            dur = f", {s.duration_s:.1f} s" if s.duration_s else ""
            print(f"  {s.name:32s} {s.sensor_type or '?':16s} {s.rows:8d} rows{rate}{dur}")
    verdict = "valid" if result.ok else "INVALID"
    print(f"{args.dataset}: {verdict} ({len(result.errors)} errors, {len(result.warnings)} warnings)",
          file=sys.stdout)
    if out is not None:
        write_json(out / "report.json", result.to_json())
    return 0 if result.ok else 1
