"""Calibrate the intrinsics of every camera of DATASET and the transforms between them.

Reads the target corners from --detections DIR (the detect command's output, DIR/<cam>/detections.csv;
the dataset then needs no images) or detects them in the images, and solves one joint problem
(Zhang initialisation, PnP, Ceres with a robust pass and an outlier pass; no initial guess needed).
Writes

  OUT/mav0/<cam>/sensor.yaml   EuRoC format: intrinsics, distortion, resolution, rate, T_BS. cam0's
                               T_BS is copied from the input's cam0 sensor.yaml when it has one
                               (else identity: the body frame is cam0); each other camera's T_BS
                               is cam0's composed with the estimated cam0-to-camera transform
  OUT/camchain.yaml            Kalibr camchain (T_cn_cnm1 between consecutive cameras)
  OUT/<cam>.cameramodel        mrcal model (pinhole-radtan only: mrcal 2.2 has no equidistant model)
  OUT/report.json, report.html residuals, used/rejected frames and corners, intrinsics with their
                               standard deviations, T_cam1_cam0 with its uncertainty, degeneracy
                               checks (data_specs/calibrate_cameras_report.md)
  OUT/plots/*.png              residual scatter, residual vs radius, per-frame RMS over time,
                               corner coverage, per camera

OUT appears whole when the run ends; an existing non-empty OUT is replaced only with --force.
Exit status 1 with the reason when the input is invalid or the result cannot be trusted (too few
frames, poor image coverage, near-singular covariance); the report is still written then, the
calibration files are not.
"""

from __future__ import annotations

NAME = "calibrate-cameras"
HELP = "calibrate camera intrinsics and stereo extrinsics from target corners"
ORDER = 40


def add_arguments(p):
    p.add_argument("dataset", metavar="DATASET", help="dataset folder (containing mav0/, or mav0 itself)")
    p.add_argument("--target", required=True, metavar="TARGET.yaml", help="Kalibr target yaml (aprilgrid or checkerboard)")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="output folder (outside the dataset)")
    p.add_argument("--detections", metavar="DIR", default=None,
                   help="read DIR/<cam>/detections.csv instead of detecting corners in the images")
    p.add_argument("--cameras", default=None, metavar="cam0,cam1",
                   help="comma-separated cameras, the first is the reference (default: every camera)")
    p.add_argument("--model", default="pinhole-radtan", choices=["pinhole-radtan", "pinhole-equi"],
                   help="camera model (default pinhole-radtan, EuRoC's)")
    p.add_argument("--jobs", type=int, default=0, metavar="N", help="detector threads (default 0: all cores)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    from eurocalib._util import add_force_argument

    add_force_argument(p)


def run(args) -> int:
    from eurocalib._util import staged_output

    with staged_output(args.output, force=args.force, inputs=[args.dataset, args.detections, args.target]) as out:
        return _run(args, out)


def _run(args, out) -> int:
    import sys
    from pathlib import Path

    from eurocalib import camera_calibration as cc
    from eurocalib.dataset import open_dataset
    from eurocalib.detection import check_detections_match_frames
    from eurocalib.errors import InputError, UntrustedResult

    ds = open_dataset(args.dataset)
    target = cc.read_target(args.target)
    names = ([c.strip() for c in args.cameras.split(",") if c.strip()] if args.cameras
             else ds.sensor_names("camera"))
    if not names:
        raise InputError(f"{ds.mav0}: no camera sensors (expected mav0/cam*/sensor.yaml with sensor_type: camera)")
    resolution = {}
    for n in names:
        s = ds.sensor(n)
        if s.sensor_type != "camera":
            raise InputError(f"{ds.mav0 / n / 'sensor.yaml'}: sensor_type {s.sensor_type} (expected camera)")
        if s.resolution is None and args.detections:
            raise InputError(f"{ds.mav0 / n / 'sensor.yaml'}: no resolution (expected resolution: [width, height])")
        if s.resolution is not None:
            resolution[n] = tuple(s.resolution)
    if args.detections:
        det_dir = Path(args.detections)
        if not det_dir.is_dir():
            raise InputError(f"{det_dir}: not a folder (expected the detect command's output, DIR/<cam>/detections.csv)")
        obs = cc.load_detections(det_dir, names, resolution)
        for n in names:
            check_detections_match_frames(ds.mav0, n, obs[n]["t_ns"], det_dir / n / "detections.csv")
    else:
        obs = cc.detect(ds.mav0, target, names, jobs=args.jobs)
    result = cc.calibrate(obs, target, model=args.model)
    report = cc.write_outputs(out, ds, names, target, result, obs, plots=not args.no_plots)
    print(result.raw["brief_report"], end="", file=sys.stderr)
    print(f"wrote {args.output}", file=sys.stderr)
    if not result.usable:
        raise UntrustedResult("; ".join(result.problems) + f" (report: {Path(args.output) / 'report.json'})")
    return 0
