"""Test a calibration against the data of one recording: does the recording support it?

For every parameter the data can test, the given value is held and compared with what the data
support, with the correlation-robust uncertainty (data_specs/verify.md): each camera's T_BS and
time offset to the IMU by the score test at the given values (camera-IMU solves with them held,
every camera its own T_BS, so the stereo extrinsics are tested too; the variance from the solve at
the values the data support), each camera's intrinsics by a
Wald test of the free camera fit, a tracker's T_BS (vicon0, leica0) by a Wald test of
align-groundtruth's free fit, and on a flight that ships mav0/state_groundtruth_estimate0 that
ground truth, by a Wald test of the T_BS and clock offset it implies with the raw tracker samples
against the same fit (posyaw position / rotation RMSE as its effect). Each check prints one line: the verdict at 1 % (consistent,
rejected, or untestable with the reason: not excited, no observations), the p-value, the
difference in physical units and in sigmas, and its effect in practice (px over the observed
corners; mm at 1 m and 5 m for a T_BS; px of motion at the recorded angular rates for an offset).
Where the data reject a value, report.json gives the estimate they support with its std.

DATASET is a folder (or a bag, with --topic / --stamps: then pass --calibration and
--imu-noise-from): a camera or camera-IMU calibration sequence (with --target and detections:
--detections DIR/<cam>/detections.csv, else DATASET/mav0/<cam>/detections.csv), or a flight with a
tracker. The calibration under test is DATASET's own sensor.yaml files, or --calibration: a dataset
folder, an eurocalib output folder, or a Kalibr camchain / camchain-imucam yaml. A camera without
a stated time_offset_s is tested at zero (EuRoC's claim: its data are spatio-temporally aligned).

Writes OUT/report.json (data_specs/verify.md) and OUT/report.html (verdicts at the top, then the
evidence with plots), all at once when the run ends. Exit 0 when the checks ran, whatever their
verdicts; with --strict, 1 when any check rejects (a CI job guarding a calibration).

example:
  eurocalib verify ../shared/data/euroc/imu_april --calibration ../shared/data/euroc/V1_01_easy_excerpt \\
      --target ../shared/data/euroc/imu_april/april_6x6.yaml \\
      --detections ../shared/data/euroc/imu_april/detections -o out/verify
  eurocalib verify ../shared/data/euroc/V2_03_difficult -o out/verify-vicon
"""

from __future__ import annotations

import sys

from eurocalib.commands import _runner, add_cpp_default_argument

NAME = "verify"
HELP = "test a given calibration against one recording (score / Wald tests, verdict per parameter)"
ORDER = 75


def add_arguments(p):
    from eurocalib.commands import add_imu_noise_argument
    from eurocalib.io.sources import add_dataset_argument
    from eurocalib.util import add_force_argument

    add_dataset_argument(p)
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="output folder (report.json, report.html)")
    p.add_argument("--calibration", metavar="PATH",
                   help="the calibration under test: dataset folder, eurocalib output, Kalibr camchain yaml "
                        "(default DATASET's own sensor.yaml files)")
    p.add_argument("--target", metavar="TARGET.yaml", help="Kalibr target yaml (needed by the camera checks)")
    p.add_argument("--detections", metavar="DIR",
                   help="folder of <cam>/detections.csv (default DATASET/mav0/<cam>/detections.csv)")
    p.add_argument("--cameras", metavar="cam0,cam1", help="cameras to test (default every camera of the calibration)")
    p.add_argument("--sensor", choices=["vicon0", "leica0"], default=None,
                   help="the tracker whose T_BS to test (default the dataset's, when it has one)")
    p.add_argument("--imu", default="imu0", metavar="NAME", help="IMU sensor (default imu0)")
    add_imu_noise_argument(p)
    add_cpp_default_argument(p, "--gravity", options="CameraImuOptions", field="gravity_magnitude", type=float,
                             metavar="G", help="gravity magnitude in m/s^2: where the camera-IMU solves start their "
                                               "estimate of it (default %(cpp_default)s, Kalibr's)")
    add_cpp_default_argument(p, "--imu-model", options="CameraImuOptions", field="imu_model",
                             choices=["calibrated", "auto", "scale-misalignment"],
                             help="IMU model of the camera-IMU solves (default %(cpp_default)s, as calibrate-imu-camera)")
    p.add_argument("--no-intrinsics", action="store_true", help="skip the intrinsics checks (no camera fit)")
    add_cpp_default_argument(p, "--threads", options="CameraImuOptions", field="num_threads", type=int, metavar="N",
                             help="solver threads (default %(cpp_default)s in the camera-IMU solves, and "
                                  "align-groundtruth's own in the tracker fit; the result does not depend on it)")
    p.add_argument("--strict", action="store_true", help="exit 1 when any check rejects")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    add_force_argument(p)


def _check_solver_options(args) -> None:
    """--threads and --gravity in the ranges CameraImuOptions' Check() holds (their one home)."""
    from eurocalib import camera_imu
    from eurocalib.commands import check_solver_options

    check_solver_options(camera_imu.make_options, {"num_threads": "--threads", "gravity_magnitude": "--gravity"},
                         num_threads=args.threads, gravity_magnitude=args.gravity)


SPEC = _runner.Spec(inputs={"dataset": "DATASET", "calibration": "--calibration", "target": "--target",
                            "detections": "--detections", "imu_noise_from": "--imu-noise-from"},
                    source="dataset", check=_check_solver_options)


def run(args) -> int:
    return _runner.run(args, SPEC, _verify, then=_summary)


def _verify(args, out, src) -> dict:
    from eurocalib import verify
    from eurocalib.commands import camera_list
    from eurocalib.io import sources

    if args.imu in src.sensors("imu"):  # the camera-IMU and tracker fits weight the IMU by its noise: a
        sources.imu_noise(src, args.imu, args.imu_noise_from)  # bag carries none, say where to get it
    report = verify.verify(src.mav0, args.calibration, target=args.target, detections=args.detections,
                           sensor=args.sensor, imu=args.imu, imu_noise_from=args.imu_noise_from,
                           gravity=args.gravity, cameras=camera_list(args.cameras),
                           intrinsics=not args.no_intrinsics, threads=args.threads, imu_model=args.imu_model)
    report["dataset"] = str(src.path)
    streams = src.recording_streams([c["sensor"] for c in report["checks"]] + [args.imu])
    verify.write_outputs(out, report, plots=not args.no_plots, recording=streams)
    return report


def _summary(args, report: dict) -> int:
    from pathlib import Path

    from eurocalib import verify

    for line in verify.summary_lines(report):
        print(line)
    print(f"report: {Path(args.output) / 'report.html'}")
    if args.strict and report["counts"]["rejected"]:
        print(f"verify: {report['counts']['rejected']} check(s) rejected (--strict)", file=sys.stderr)
        return 1
    return 0
