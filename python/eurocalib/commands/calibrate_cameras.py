"""Calibrate the intrinsics of every camera of DATASET and the transforms between them.

Reads the target corners from --detections DIR (the detect command's output, DIR/<cam>/detections.csv;
the dataset then needs no images) or detects them in the images, and solves one joint problem
(Zhang initialisation, PnP, Ceres with a robust pass and an outlier pass; no initial guess needed).
DATASET may be a ROS bag (--topic, --stamps as for import-bag): its images are streamed, never
written, and the result is that of import-bag followed by calibrate-cameras on the folder.
Writes

  OUT/mav0/<cam>/sensor.yaml   EuRoC format: intrinsics, distortion, resolution, rate, T_BS. cam0's
                               T_BS is copied from the input's cam0 sensor.yaml when it has one
                               (else identity: the body frame is cam0); each other camera's T_BS
                               is cam0's composed with the estimated cam0-to-camera transform
  OUT/camchain.yaml            Kalibr camchain (T_cn_cnm1 between consecutive cameras)
  OUT/<cam>.cameramodel        mrcal model (pinhole-radtan only: mrcal 2.2 has no equidistant model)
  OUT/report.json, report.html residuals, used/rejected frames and corners, intrinsics with their
                               standard deviations, T_cam1_cam0 (matrix, baseline, rotation) with
                               its uncertainty, the projection uncertainty over each imager,
                               degeneracy checks (data_specs/calibrate_cameras_report.md)
  OUT/plots/*.png              residual scatter, residual vs radius, per-frame RMS over time,
                               corner coverage, projection uncertainty map, per camera

The projection uncertainty (mrcal's) is the 1-sigma error of projecting points at the median
target distance, propagated from the covariance of every parameter of the solve, tied to the
target frames: it is the uncertainty of a comparison with the best rotation fitted. The
intrinsics-only projection uncertainty is that of swapping in other intrinsics (no rotation
fitted), larger. A small one says nothing about model error: --cross-validate also calibrates two
disjoint halves of the frames (alternate time blocks of --cross-validate-block seconds) and
reports, per camera, the projection difference between them (with a map) next to what noise
alone predicts; where they differ beyond what noise explains, every stated uncertainty (intrinsics
std and covariance, projection uncertainties) is widened to cover the model error the excess
implies, the noise-only figures kept beside them; beyond 3x the run warns that the lens model does not fit (status warning; on EuRoC's
cameras radtan-4 misses the corners).

OUT appears whole when the run ends; an existing non-empty OUT is replaced only with --force.
Exit status 1 with the reason when the input is invalid or the result cannot be trusted (too few
frames, poor image coverage, near-singular covariance); the report is still written then, the
calibration files are not.
"""

from __future__ import annotations

from eurocalib.commands import _runner, add_cpp_default_argument

NAME = "calibrate-cameras"
HELP = "calibrate camera intrinsics and stereo extrinsics from target corners"
ORDER = 40


def add_arguments(p):
    from eurocalib.commands import add_dataset_target_output

    add_dataset_target_output(p)
    p.add_argument("--detections", metavar="DIR", default=None,
                   help="read DIR/<cam>/detections.csv instead of detecting corners in the images")
    p.add_argument("--cameras", default=None, metavar="cam0,cam1",
                   help="comma-separated cameras, the first is the reference (default: every camera)")
    add_cpp_default_argument(p, "--model", options="CameraCalibrationOptions", field="model",
                             choices=["pinhole-radtan", "pinhole-equi"], help="camera model (default %(cpp_default)s)")
    add_cpp_default_argument(p, "--jobs", options="DetectOptions", field="jobs", type=int, metavar="N",
                             help="detector threads (default %(cpp_default)s: all cores)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--cross-validate", action="store_true",
                   help="also calibrate two disjoint halves of the frames and report their projection difference")
    p.add_argument("--cross-validate-block", type=float, default=2.0, metavar="S",
                   help="length of the alternating time blocks of the halves, s (default 2)")
    from eurocalib.util import add_force_argument

    add_force_argument(p)


SPEC = _runner.Spec(inputs={"dataset": "DATASET", "target": "--target", "detections": "--detections"},
                    source="dataset",
                    ranges=(_runner.Range("--jobs", lo=0, expected="0 for all cores, or a positive number"),
                            _runner.Range("--cross-validate-block", lo=0, lo_open=True,
                                          expected="a positive number of seconds")))


def run(args) -> int:
    return _runner.run(args, SPEC, _calibrate)


def _calibrate(args, out, src) -> int:
    import sys
    from pathlib import Path

    from eurocalib import cameras as cc
    from eurocalib import detection
    from eurocalib.commands import camera_list
    from eurocalib.errors import InputError, UntrustedResult
    from eurocalib.util import StageProgress, preload_matplotlib

    ds = src.dataset()
    target = cc.read_target(args.target)
    names = src.require("camera", camera_list(args.cameras), "calibrate-cameras")
    resolution = {}
    for n in names:
        s = ds.sensor(n)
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
            detection.check_detections_match_frames(src, n, obs[n]["t_ns"], det_dir / n / "detections.csv")
    else:
        obs = detection.detect_cameras(src, target, names, detection.make_options(jobs=args.jobs))
    if not args.no_plots:
        preload_matplotlib()  # on the core the solve leaves idle
    with StageProgress(NAME) as show:
        result = cc.calibrate(obs, target, model=args.model, progress=show)
    cv = cc.cross_validate(obs, target, model=args.model, block_s=args.cross_validate_block) if args.cross_validate else None
    report = cc.write_outputs(out, ds, names, target, result, obs, plots=not args.no_plots, cross_validation=cv,
                              recording=src.recording_streams(names))
    print(result.raw["brief_report"], end="", file=sys.stderr)
    for n, c in report["cameras"].items():
        pu, x = c.get("projection_uncertainty_px"), (c.get("cross_validation") or {}).get("projection_diff_px")
        io = c.get("projection_uncertainty_intrinsics_only_px")
        if pu:
            print(f"{n}: projection uncertainty median {pu['median']:.3f} px, p95 {pu['p95']:.3f} px at "
                  f"{pu['distance_m']:.2f} m (tied to the frames)"
                  + (f", intrinsics only median {io['median']:.3f} px, p95 {io['p95']:.3f} px" if io else "")
                  + (f"; cross-validation difference median {x['median']:.3f} px, "
                     f"p95 {x['p95']:.3f} px" if x else ""), file=sys.stderr)
    for w in report["status_reason"][len(result.status_reason):]:
        print(f"warning: {w}", file=sys.stderr)
    for w in report.get("notes", []):
        print(f"note: {w}", file=sys.stderr)
    print(f"wrote {args.output}", file=sys.stderr)
    if not result.usable:
        raise UntrustedResult("; ".join(result.problems) + f" (report: {Path(args.output) / 'report.json'})")
    return 0
