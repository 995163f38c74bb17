"""Ground-truth alignment in space and time (EuRoC paper, section 5.2): the marker (Vicon pose) or
prism (Leica position) extrinsics T_BS, the tracker-to-IMU clock offset (t_imu = t_sensor +
time_offset_s, optionally drifting), gravity in the tracker frame, and the body trajectory at the
IMU rate, by one batch nonlinear least-squares smoother (Ceres) over every IMU sample (residuals
weighted by the noise model of the IMU's sensor.yaml, bias random-walk prior) and every tracker
sample. Initialisation is unattended: a coarse-to-fine offset search on smoothed signals (pose:
gyro vs tracker angular rate; position: accelerometer vs the tracker's second derivative), the
rotation from matched angular rates. Tracker dropouts, outliers (e.g. a Vicon frame flipping) and
irregular stamps are handled and counted. An IMU gap (longer than 5 sample periods) is not bridged:
the ground truth is split there into segments that share T_BS, the clock offset and gravity, and a
stretch shorter than 2 s between gaps is dropped. Every gap is in report.json (`gaps`) and printed
as a warning.

Writes OUT/mav0/<sensor>/sensor.yaml (T_BS, time_offset_s and the drift terms),
OUT/mav0/state_groundtruth_estimate0/{data.csv,sensor.yaml} (the shipped format), OUT/report.json
(data_specs/align_groundtruth_report.md), plots and OUT/report.html. When DATASET has a
state_groundtruth_estimate0, the report compares with it after a position + yaw alignment, and
checks the input T_BS against the gyroscope. Exit 1 with the reason when the result cannot be
trusted (the outputs are still written, marked "untrusted"), among them final residuals that the
noise model does not allow (tracker residuals over 10x the tracker noise of --tracker-noise, far from Gaussian or
over 10% gated; IMU chi^2/n over 9).

IMU intrinsics (w_raw = M_g w + b_g, a_raw = M_a a + b_a, data_specs/sensor_yaml.md):
--imu-intrinsics-from DIR applies the matrices of a calibrate-imu-camera output to the raw samples
first (the best known way to correct EuRoC's ADIS16448: its camera-IMU calibration determines them
well). --imu-model scale-misalignment estimates them inside the smoother instead, constant over the
sequence (here the gyroscope defines the body frame: M_g lower triangular, M_a full); a fit with an
entry more than 5 % from the calibrated model is not believed (untrusted). --imu-model auto solves
with the calibrated model, runs a score test of those terms (robust to time-correlated residuals,
as calibrate-imu-camera's), solves again with scale-misalignment when it rejects (p < 1e-4), and
keeps that refit only when it is plausible; the test is skipped, and says why, when the motion does
not excite the terms. The default stays calibrated: on V2_03 the scale-misalignment refit's
accelerometer matrix is implausible (scales up to 1.24: the model absorbs other misfit). report.json
has imu_model, imu_model_selection and imu_intrinsics (the matrices with their standard deviations).

Gravity: |g| is estimated where the motion determines it, with the calibrated IMU model (the
tracker's metric accelerations and the attitude's changes separate it from the accelerometer
bias), and reported in report.json (gravity.magnitude_m_s2 with magnitude_std_m_s2): the local
gravity as this accelerometer's scale sees it. Under scale-misalignment, whose accelerometer scale
it would trade with, and with --hold-gravity it is held at --gravity.

The IMU noise densities come from the IMU's sensor.yaml or from --imu-noise-from (an `eurocalib
imu-noise` output, a Kalibr imu.yaml, or any dataset with mav0/<imu>/sensor.yaml). DATASET may
be a ROS bag with an IMU and a tracker topic (--topic, --stamps as for import-bag); a bag has no
noise densities, so it needs --imu-noise-from. The result is that of import-bag followed by this
command on the folder.

example:
  eurocalib align-groundtruth ../shared/data/euroc/V2_03_difficult -o out/gt
"""

from __future__ import annotations

from eurocalib.commands import _runner

NAME = "align-groundtruth"
HELP = "marker/prism T_BS, tracker clock offset and ground truth at the IMU rate"
ORDER = 60


def _tracker_noise_default(o) -> str:
    """--tracker-noise's default as typed, with the trust check's ratio beside it."""
    import math

    return (f"{o.tracker_position_sigma_m * 1e3:g},{math.degrees(o.tracker_rotation_sigma_rad):.2g} (motion capture; "
            f"a total station: e.g. 0.5,0), untrusted beyond {o.max_tracker_noise_ratio:g}x it")


def add_arguments(p):
    from eurocalib.commands import add_cpp_default_argument, add_imu_noise_argument
    from eurocalib.io.sources import add_dataset_argument

    add_dataset_argument(p)
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="output folder")
    p.add_argument("--sensor", default=None, metavar="NAME",
                   help="tracker: vicon0 (pose) or leica0 (position); default: the one DATASET has")
    p.add_argument("--imu", default="imu0", metavar="NAME", help="IMU sensor (default imu0)")
    add_imu_noise_argument(p)
    def option(*flags, field, **kwargs):
        add_cpp_default_argument(p, *flags, options="GroundTruthOptions", field=field, **kwargs)

    option("--offset-model", field="offset_model", choices=["constant", "linear", "piecewise-linear"],
           help="tracker clock offset: constant, linear (offset + drift) or piecewise-linear (default %(cpp_default)s)")
    option("--knot-spacing", field="knot_spacing_s", type=float, metavar="S",
           help="piecewise-linear offset: knot spacing in s (default %(cpp_default)s)")
    option("--search-range", field="search_range_s", type=float, metavar="S",
           help="initial offset search over +-S seconds (default %(cpp_default)s, at least 1)")
    option("--smoothing", field="search_smoothing_s", type=float, metavar="S",
           help="Gaussian sigma in s applied to both signals of the offset search (default %(cpp_default)s)")
    option("--gravity", field="gravity_magnitude", type=float, metavar="G",
           help="gravity magnitude in m/s^2 where it is held: under the scale-misalignment IMU model, with "
                "--hold-gravity, and as the start of its estimate (default %(cpp_default)s, Kalibr's, which synth "
                "also simulates with; its truth.yaml states the value as gravity_world)")
    p.add_argument("--hold-gravity", action="store_true",
                   help="hold |g| at --gravity instead of estimating it (by default it is estimated where the "
                        "motion determines it: with the calibrated IMU model)")
    option("--outlier-threshold", field="outlier_threshold", type=float, metavar="K",
           help="drop tracker samples whose residual exceeds K sigma after the first pass (default %(cpp_default)s)")
    option("--tracker-noise", field="tracker_position_sigma_m", show=_tracker_noise_default, metavar="MM,DEG",
           help="the tracker's 1-sigma noise per axis, position in mm and rotation in deg: the first solve's "
                "weights and the trust check's basis (residuals far beyond it: untrusted); default %(cpp_default)s")
    option("--imu-model", field="imu_model", choices=["calibrated", "scale-misalignment", "auto"],
           help="IMU model: calibrated, scale-misalignment (matrices estimated) or auto (calibrated unless a score "
                "test of the matrices, robust to time-correlated residuals, rejects it) (default %(cpp_default)s)")
    p.add_argument("--imu-intrinsics-from", metavar="DIR",
                   help="a calibrate-imu-camera output: apply the IMU scale-misalignment matrices of its "
                        "mav0/<imu>/sensor.yaml to the raw IMU samples first (the same IMU)")
    p.add_argument("--cross-validate", action="store_true",
                   help="also align the two halves of the recording (IMU and tracker cut at the median tracker "
                        "stamp) and compare their T_BS and offsets (at the cut, each half's drift applied) against "
                        "the stated stds: beyond 3 sigma a warning, and the stds are widened to the halves' spread")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    from eurocalib.util import add_force_argument

    add_force_argument(p)


SPEC = _runner.Spec(inputs={"dataset": "DATASET", "imu_noise_from": "--imu-noise-from",
                            "imu_intrinsics_from": "--imu-intrinsics-from"}, source="dataset")


def run(args) -> int:
    return _runner.run(args, SPEC, _run)


# The GroundTruthOptions fields the CLI sets, by the option that sets each one.
SOLVER_FLAGS = {"offset_model": "--offset-model", "knot_spacing_s": "--knot-spacing",
                "search_range_s": "--search-range", "search_smoothing_s": "--smoothing",
                "gravity_magnitude": "--gravity", "outlier_threshold": "--outlier-threshold",
                "imu_model": "--imu-model"}


def _solver_options(args) -> dict:
    """groundtruth.align()'s options from the command line (None: the C++ default)."""
    return dict(offset_model=args.offset_model, knot_spacing_s=args.knot_spacing, search_range_s=args.search_range,
                smoothing_s=args.smoothing, gravity=args.gravity, estimate_gravity=False if args.hold_gravity else None,
                outlier_threshold=args.outlier_threshold, imu_model=args.imu_model)


def _tracker_noise(text: str | None):
    """--tracker-noise MM,DEG as (m, rad); a rotation of 0 (a position tracker has none) is None:
    the default, which a position tracker does not use."""
    import math

    from eurocalib.errors import UsageError

    if text is None:
        return None
    try:
        mm, deg = (float(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"--tracker-noise {text!r} (expected MM,DEG, e.g. 1,0.29)") from None
    if not (mm > 0 and math.isfinite(mm)) or not (deg >= 0 and math.isfinite(deg)):
        raise UsageError(f"--tracker-noise {text!r} (expected a position noise > 0 mm and a rotation noise >= 0 deg)")
    return mm * 1e-3, math.radians(deg) if deg > 0 else None


def _run(args, out, src) -> int:
    import sys

    from eurocalib import groundtruth
    from eurocalib.commands import check_solver_options
    from eurocalib.errors import UntrustedResult
    from eurocalib.io import sources
    from eurocalib.util import StageProgress, preload_matplotlib

    fields = {groundtruth.OPTION_FIELDS[k]: v for k, v in _solver_options(args).items()}
    check_solver_options(groundtruth.options_from_fields, SOLVER_FLAGS, **fields)  # before any long work
    tracker_noise = _tracker_noise(args.tracker_noise)
    ds = src.dataset()
    src.require(("pose", "position"), [args.sensor] if args.sensor else None, "align-groundtruth")
    sensor = groundtruth.pick_tracker(ds, args.sensor)
    src.require("imu", [args.imu], "align-groundtruth")
    noise, noise_path = sources.imu_noise(src, args.imu, args.imu_noise_from)
    ds.sensor(args.imu).imu_noise = noise  # the cached sensor.yaml that groundtruth.align reads
    intrinsics, extra = None, {"imu_noise_from": str(noise_path)}
    if args.imu_intrinsics_from is not None:
        from pathlib import Path

        from eurocalib import camera_imu
        from eurocalib.util import resolve_mav0

        intrinsics = camera_imu.read_imu_intrinsics(resolve_mav0(args.imu_intrinsics_from) / args.imu / "sensor.yaml")
        extra["imu_intrinsics_applied"] = {"from": str(Path(intrinsics["path"]).resolve()), "imu_model": intrinsics["imu_model"],
                                   "gyroscope_matrix": intrinsics["gyroscope_matrix"].tolist(),
                                   "accelerometer_matrix": intrinsics["accelerometer_matrix"].tolist(),
                                   "applied": "w = M_g^-1 w_raw, f = M_a^-1 a_raw before the smoother"}
        print(f"{args.imu}: IMU intrinsics ({intrinsics['imu_model']}) from {intrinsics['path']} applied to the raw "
              f"samples")
    if not args.no_plots:
        preload_matplotlib()  # on the core the solve leaves idle
    with StageProgress(NAME) as show:
        r = groundtruth.align(ds, sensor=sensor, imu=args.imu, **_solver_options(args), progress=show,
                              imu_intrinsics=intrinsics, tracker_noise=tracker_noise)
    cv = None
    if args.cross_validate:  # --- cross-validation hook (eurocalib.cross_validation) ---
        import time

        from eurocalib import cross_validation

        t = time.perf_counter()
        print(f"{NAME}: cross-validation: aligning the two halves", file=sys.stderr)
        cv = cross_validation.groundtruth_cross_validate(
            ds, jobs=2, sensor=sensor, imu=args.imu, **_solver_options(args), imu_intrinsics=intrinsics,
            tracker_noise=tracker_noise)
        extra["cross_validation_seconds"] = time.perf_counter() - t
    report = groundtruth.write_outputs(out, r, plots=not args.no_plots, report_extra=extra, cross_validation=cv,
                                       recording=src.recording_streams([args.imu, sensor]))
    m = (report.get("cross_validation") or {}).get("sensors")
    if m:
        g = m[0]
        parts = [f"{k.replace('_', ' ')} {g[k]['n_sigma_max']:.1f}" for k in ("rotation", "translation", "time_offset")
                 if k in g]
        print(f"cross-validation {sensor}: halves' T_BS {g['translation']['difference_norm_mm']:.2f} mm apart; worst "
              f"stated sigmas: {', '.join(parts)}")
    off = report["time_offset"]
    print(f"{sensor}: offset {off['offset_s']:+.6f} s (+-{off['offset_std_s'] * 1e3:.3f} ms), "
          f"T_BS rotation std {max(report['T_BS_rotation_std_deg']):.4f} deg, "
          f"translation std {max(report['T_BS_translation_std_mm']):.3f} mm; "
          f"{r.cleaning['num_used']} tracker samples, {len(r.state_t_ns)} states, {r.solver['wall_time_s']:.1f} s")
    sel = report["imu_model_selection"]
    print(f"IMU model {report['imu_model']}: {sel['reason']}")
    if report["imu_model"] == "scale-misalignment":
        m = report["imu_intrinsics"]
        for name in ("gyro", "accel"):
            rows = "; ".join(" ".join(f"{v:+.5f}" for v in row) for row in m[f"{name}_matrix"])
            sd = max(max(row) for row in m[f"{name}_matrix_std"])
            print(f"  M_{name[0]} = [{rows}] (std <= {sd:.5f})")
    ref = report["reference"]
    if "shipped_groundtruth" in ref:
        c = ref["shipped_groundtruth"]
        print(f"vs shipped ground truth (position+yaw aligned): {c['rotation_rmse_deg']:.3f} deg, "
              f"{c['position_rmse_mm']:.2f} mm RMSE")
    if "shipped_T_BS" in ref:
        print(groundtruth.shipped_T_BS_sentence(ref["shipped_T_BS"]))
    for w in r.warnings + [w for w in report["status_reason"] if w not in r.warnings + r.problems]:
        print(f"warning: {w}")
    print(f"wrote {args.output}")
    if not r.usable:
        raise UntrustedResult("; ".join(r.problems))
    return 0
