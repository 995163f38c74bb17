"""Compare a calibration with a reference: projection difference of the intrinsics (over the imager,
intrinsics only and after fitting the implied rotation), parameter differences (in the candidate's
standard deviations when its report.json has them), T_BS rotation and translation differences,
camera-pair relative rotation and baseline, time offsets, and optionally the reprojection RMS of
both calibrations on the same detected corners with only the target poses re-solved.

CANDIDATE and REFERENCE are each a dataset folder (mav0/<sensor>/sensor.yaml), a Kalibr
camchain.yaml / camchain-imucam.yaml, an mrcal .cameramodel or a folder of them, or one
sensor.yaml; the kind is detected and sensors are matched by name.

The verdict (agree / differ, with the reasons): each difference is judged against the standard
deviations the inputs' report.json files state (a calibrate-* output: beyond 3 combined sigma is
differ; a camera's intrinsics as one joint chi^2 test of the vector against the summed
covariances), else against default tolerances for a VIO rig (data_specs/tolerances.md). A camera
whose intrinsics-only projection difference p95 is at most --agree-below (0.1 px) agrees whatever
its sigma count: statistically distinguishable is not different in practice. A placeholder
T_BS (import-bag's T_BS_placeholder, a comment saying placeholder, an identity camera T_BS) and a
cameras-only calibration (cameras tied to cam0) are recognised: their T_BS is not compared with
the other side's body-frame T_BS, with a note, and the camera pairs are.

Writes OUT/report.json (data_specs/compare_report.md), OUT/report.html (self-contained: verdict,
summary table, heatmaps on a fixed scale with the limit marked) and OUT/projection_diff_<camera>.png,
and prints a compact table with the verdict. Exit status 0 whatever the verdict (a "differ" is a
finding: read report.json's verdict); with --tolerances FILE (YAML, data_specs/tolerances.md),
whose limits replace the defaults and uncertainties for the quantities it names, 1 when any of
its limits is exceeded.

One calibration and the data instead of two calibrations: `eurocalib verify DATASET
--calibration PATH` tests a calibration directly against a recording (a score or Wald test per
parameter, each with its verdict), without recalibrating and comparing two uncertainties.

example:
  eurocalib compare out/calib ../shared/data/euroc/V1_01_easy_excerpt -o out/cmp
  eurocalib compare mine/camchain-imucam.yaml shipped/ -o cmp --tolerances tol.yaml
"""

from __future__ import annotations

from eurocalib.commands import _runner, add_cpp_default_argument

NAME = "compare"
HELP = "compare a calibration with a reference (projection difference, extrinsics, time offsets)"
ORDER = 70


def add_arguments(p):
    p.add_argument("candidate", metavar="CANDIDATE", help="calibration to check (dataset folder, camchain, .cameramodel)")
    p.add_argument("reference", metavar="REFERENCE", help="calibration to compare against")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="output folder (report.json, report.html)")
    p.add_argument("--detections", metavar="DIR", help="folder of <camera>/detections.csv: compare reprojection RMS")
    p.add_argument("--target", metavar="T.yaml", help="Kalibr target yaml of the detections (with --detections)")
    p.add_argument("--tolerances", metavar="FILE",
                   help="YAML of limits overriding the defaults and uncertainties; exit 1 when any is exceeded")
    add_cpp_default_argument(p, "--grid-width", options="ProjectionDiffOptions", field="grid_width", type=int,
                             metavar="N", help="projection-difference grid points across the imager "
                                               "(default %(cpp_default)s)")
    p.add_argument("--relative-only", action="store_true",
                   help="compare cameras only with each other (pairs), not T_BS or time offsets (a cameras-only "
                        "calibration is recognised without it)")
    p.add_argument("--agree-below", type=float, default=None, metavar="PX",
                   help="a camera whose intrinsics-only projection difference p95 is at most PX agrees whatever "
                        "its sigma count (default 0.1, data_specs/tolerances.md projection_agree_px)")
    p.add_argument("--max-frames", type=int, default=None, metavar="N",
                   help="with --detections: use at most N frames per camera, evenly spaced (default all)")
    p.add_argument("--no-plots", action="store_true",
                   help="skip the projection-difference heatmaps (the report's verdict and numbers are the same)")
    from eurocalib.util import add_force_argument

    add_force_argument(p)


def _check_options(args) -> None:
    from eurocalib.commands import check_solver_options
    from eurocalib.compare.projection import projection_options

    check_solver_options(projection_options, {"grid_width": "--grid-width"}, grid_width=args.grid_width)


SPEC = _runner.Spec(
    inputs={"candidate": "CANDIDATE", "reference": "REFERENCE", "detections": "--detections", "target": "--target",
            "tolerances": "--tolerances"},
    check=_check_options,
    ranges=(_runner.Range("--max-frames", lo=1),
            _runner.Range("--agree-below", lo=0, expected="a number of px >= 0")))


def run(args) -> int:
    return _runner.run(args, SPEC, _compare, then=_summary)


def _compare(args, out, src):
    from eurocalib import compare as C
    from eurocalib.report import command_line

    tol = C.load_tolerances(args.tolerances) if args.tolerances else None  # fail early on a bad file
    cand = C.load_calibration(args.candidate)
    ref = C.load_calibration(args.reference)
    result = C.compare_calibrations(cand, ref, detections=args.detections, target=args.target,
                                    grid_width=args.grid_width, max_frames=args.max_frames,
                                    relative_only=args.relative_only, agree_below_px=args.agree_below)
    ok = True
    if tol is not None:
        ok = C.apply_tolerances(result.report, tol)
    C.write_outputs(out, result, title=f"compare: {args.candidate} vs {args.reference}", command=command_line(),
                    plots=not args.no_plots)
    return result, ok


def _summary(args, compared) -> int:
    from pathlib import Path

    from eurocalib import compare as C

    result, ok = compared
    print(C.format_table(result.report), end="")
    print(f"report: {Path(args.output) / 'report.html'}")
    return 0 if ok else 1
