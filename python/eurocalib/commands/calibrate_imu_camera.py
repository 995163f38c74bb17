"""Camera-IMU calibration: T_BS of every camera relative to the IMU (body frame) and one
camera-IMU time offset per camera (t_imu = t_cam + time_offset_s, Kalibr's timeshift_cam_imu),
by continuous-time batch estimation: a B-spline of the IMU pose in the target frame, gyroscope
and accelerometer residuals weighted by the noise model of imu0/sensor.yaml, bias splines with
the random-walk prior, gravity (direction and magnitude), and the
target corners reprojected with fixed intrinsics. Initialisation is unattended: target poses by PnP, the time
offset by cross-correlating angular-rate norms (within +-0.5 s by default), the rotation from
matched angular rates.

Intrinsics (and the fixed transforms between the cameras) come from --intrinsics-from (a
calibrate-cameras output or any dataset whose camera sensor.yaml files have intrinsics), by
default from DATASET itself. Target corners come from --detections DIR (DIR/<cam>/detections.csv;
no images are read), else from DATASET/mav0/<cam>/detections.csv, else the target is detected in
the images as `eurocalib detect` does, into OUT/detections/ (a detect output: reuse it with
--detections). The IMU noise densities come from the IMU's sensor.yaml or from --imu-noise-from:
an `eurocalib imu-noise` output, a Kalibr imu.yaml, or any dataset with mav0/<imu>/sensor.yaml.

DATASET may be a ROS bag (--topic, --stamps as for import-bag): images are streamed from it, and
the result is that of import-bag followed by this command on the folder. A bag has no intrinsics
and no IMU noise: pass --intrinsics-from and --imu-noise-from.

Writes OUT/mav0/<cam>/sensor.yaml (T_BS, time_offset_s), OUT/mav0/imu0/sensor.yaml,
OUT/camchain-imucam.yaml (Kalibr), OUT/report.json (data_specs/calibrate_imu_camera_report.md),
plots (measured vs predicted rates, residuals vs +-3 sigma, biases, reprojection residuals) and
OUT/report.html, all at once when the run ends (an existing non-empty OUT is replaced only with
--force). Exit 1 with the reason when a quantity is not observable (too little rotation
about an axis, a standard deviation beyond its limit): the outputs are still written, marked
"untrusted".

IMU model: by default (`auto`) the problem is solved with the `calibrated` model and a score test
checks, from that solution alone, whether gyroscope/accelerometer scale and misalignment errors
are visible in the data; when they are (p < 1e-4) it is solved again with `scale-misalignment`
(EuRoC's ADIS16448 is such an IMU: gyro scales of 1.004), because the calibrated model would bend
the trajectory to absorb them and give a T_BS biased by several of its standard deviations. The
test is skipped, and says so, when the motion does not excite the terms it tests (rotation about
one axis only). An explicit --imu-model is used as given (`calibrated` then only warns). The
estimated intrinsics are written to OUT/mav0/<imu>/sensor.yaml (gyroscope_matrix,
accelerometer_matrix: w_raw = M_g w + b_g, data_specs/sensor_yaml.md) and, for OpenVINS, to
OUT/kalibr_imu_chain.yaml.

Target size: the accelerometer measures the metric scale the camera poses get from target.yaml.
A target of the wrong size (tagSize halved, squares measured wrong) is named, "the target appears
2.0x the size in target.yaml: check tagSize" (exit 1), before any IMU model is blamed; a size no
target has (88 m: millimetres given as metres) is an error when target.yaml is read.

example:
  eurocalib calibrate-imu-camera ../shared/data/euroc/imu_april \\
      --target ../shared/data/euroc/imu_april/april_6x6.yaml \\
      --detections ../shared/data/euroc/imu_april/detections \\
      --intrinsics-from ../shared/data/euroc/V1_01_easy_excerpt -o out/imucam
"""

from __future__ import annotations

import sys

from eurocalib.commands import _runner

NAME = "calibrate-imu-camera"
HELP = "camera-IMU extrinsics (T_BS) and time offsets from a target sequence"
ORDER = 50


def add_arguments(p):
    from eurocalib.commands import add_cpp_default_argument, add_dataset_target_output, add_imu_noise_argument

    add_dataset_target_output(p, "output folder")
    p.add_argument("--detections", metavar="DIR",
                   help="folder of <cam>/detections.csv (default DATASET/mav0/<cam>/detections.csv, else the "
                        "target is detected in the images into OUT/detections)")
    p.add_argument("--intrinsics-from", metavar="DIR", help="folder whose mav0/<cam>/sensor.yaml have the intrinsics (default DATASET)")
    p.add_argument("--cameras", metavar="cam0,cam1", help="cameras to use (default every camera of DATASET)")
    p.add_argument("--imu", default="imu0", metavar="NAME", help="IMU sensor (default imu0)")
    add_imu_noise_argument(p)
    p.add_argument("--jobs", type=int, default=0, metavar="N",
                   help="work side by side on N cores (default 0: all cores): the detector's threads when the "
                        "target is detected in the images, and with --cross-validate the two halves' solves (at most "
                        "2 at once; the same numbers as one after the other)")
    add_cpp_default_argument(
        p, "--imu-model", options="CameraImuOptions", field="imu_model",
        choices=["calibrated", "auto", "scale-misalignment"],
        help="calibrated: biases and gravity, no scale errors; scale-misalignment: also the gyro (full 3x3) and "
             "accelerometer (lower-triangular) scale/misalignment matrices; auto: calibrated, solved again with "
             "scale-misalignment when its correlation-robust score test rejects it, or with --cross-validate the "
             "model that predicts the other half better (default %(cpp_default)s: on real EuRoC data its halves "
             "agree best, data_specs/consistency.md; the report states the score test either way)")
    p.add_argument("--refine-camera-chain", action="store_true",
                   help="estimate every camera's T_BS independently (default: the transforms between "
                        "cameras are held at the --intrinsics-from values)")
    solver = dict(options="CameraImuOptions")
    add_cpp_default_argument(p, "--spline-order", **solver, field="spline_order", type=int, metavar="N",
                             help="pose spline order: 4 (cubic) or 6 (quintic) (default %(cpp_default)s)")
    add_cpp_default_argument(p, "--knot-spacing", **solver, field="knot_spacing_s", type=float, metavar="S",
                             help="pose knot spacing in s (default %(cpp_default)s)")
    add_cpp_default_argument(p, "--bias-knot-spacing", **solver, field="bias_knot_spacing_s", type=float, metavar="S",
                             help="bias knot spacing in s (default %(cpp_default)s)")
    add_cpp_default_argument(p, "--max-time-offset", **solver, field="max_time_offset_s", type=float, metavar="S",
                             help="search range of the initial time offset, +-S seconds (default %(cpp_default)s)")
    add_cpp_default_argument(p, "--gravity", **solver, field="gravity_magnitude", type=float, metavar="G",
                             help="gravity magnitude in m/s^2: the start of its estimate, or its value with --hold-gravity "
                                  "(default %(cpp_default)s, Kalibr's)")
    p.add_argument("--hold-gravity", action="store_true",
                   help="hold the gravity magnitude at --gravity instead of estimating it (a local value known "
                        "better than the recording determines it)")
    p.add_argument("--no-time-offset", action="store_true", help="hold the time offsets at zero")
    p.add_argument("--exact-reprojection", action="store_true",
                   help="every corner in the solve instead of each frame's compressed pose information (slower)")
    add_cpp_default_argument(p, "--threads", **solver, field="num_threads", type=int, metavar="N",
                             help="solver threads (default %(cpp_default)s; the result does not depend on it)")
    p.add_argument("--cross-validate", action="store_true",
                   help="also solve the two halves of the recording (IMU and detections cut at the median frame) "
                        "and compare their T_BS and time offsets against the stated stds: beyond 3 sigma a warning, "
                        "and the stds are widened to the halves' spread. With --imu-model auto the IMU model is then "
                        "chosen by held-out prediction (each candidate fitted on one half, scored on the other)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    from eurocalib.util import add_force_argument

    add_force_argument(p)


# The solver options the CLI sets, by the field of CameraImuOptions each one is.
SOLVER_FLAGS = {"spline_order": "--spline-order", "knot_spacing_s": "--knot-spacing",
                "bias_knot_spacing_s": "--bias-knot-spacing", "max_time_offset_s": "--max-time-offset",
                "gravity_magnitude": "--gravity", "num_threads": "--threads"}


def _solver_options(args) -> dict:
    return dict(spline_order=args.spline_order, knot_spacing_s=args.knot_spacing,
                bias_knot_spacing_s=args.bias_knot_spacing, max_time_offset_s=args.max_time_offset,
                estimate_time_offset=not args.no_time_offset, refine_camera_chain=args.refine_camera_chain,
                gravity_magnitude=args.gravity, estimate_gravity_magnitude=not args.hold_gravity,
                imu_model=args.imu_model, exact_reprojection=args.exact_reprojection,
                num_threads=args.threads)


def _check_solver_options(args) -> None:
    from eurocalib import camera_imu
    from eurocalib.commands import check_solver_options

    check_solver_options(camera_imu.make_options, SOLVER_FLAGS, **_solver_options(args))


SPEC = _runner.Spec(
    inputs={"dataset": "DATASET", "target": "--target", "detections": "--detections",
            "intrinsics_from": "--intrinsics-from", "imu_noise_from": "--imu-noise-from"},
    source="dataset", check=_check_solver_options,
    ranges=(_runner.Range("--jobs", lo=0, expected="0 for all cores, or a positive number"),))


def run(args) -> int:
    return _runner.run(args, SPEC, _calibrate)


def _calibrate(args, out, src) -> int:
    import time
    from pathlib import Path

    from eurocalib import camera_imu, detection
    from eurocalib.commands import camera_list
    from eurocalib.errors import UntrustedResult
    from eurocalib.io import sources
    from eurocalib.report import camera_imu as camera_imu_report
    from eurocalib.util import StageProgress, amend_comment, preload_matplotlib

    requested = args.imu_model or camera_imu.make_options().imu_model  # the C++ default when not given

    src.require("imu", [args.imu], "calibrate-imu-camera")
    sources.imu_noise(src, args.imu, args.imu_noise_from)  # a clear error for noise that was never measured
    cameras = camera_list(args.cameras)
    camera_imu.check_intrinsics(src, cameras, args.intrinsics_from)  # before the detection pass
    detections = args.detections
    detected = False
    if detections is None:
        names = cameras if cameras is not None else src.sensors("camera")
        lacking = [c for c in names if not (src.mav0 / c / "detections.csv").is_file()]
        if lacking or not names:
            names = src.require("camera", cameras, "target detection")
            print(f"{src.path}: no detections.csv for {', '.join(lacking or names)}: detecting the target in the "
                  f"images of {', '.join(names)} into {Path(args.output) / 'detections'}", file=sys.stderr)
            rep = detection.detect_dataset(src, args.target, out / "detections", cameras=names, jobs=args.jobs)
            for name, cam in rep["cameras"].items():
                print(f"{name}: {cam['frames_with_target']}/{cam['frames_total']} frames with the target, "
                      f"{cam['corners_total']} corners", file=sys.stderr)
            detections, detected = out / "detections", True
    t = time.perf_counter()
    problem = camera_imu.load_problem(src.mav0, args.target, detections=detections,
                                      intrinsics_from=args.intrinsics_from, cameras=cameras, imu=args.imu,
                                      imu_noise_from=args.imu_noise_from)
    for c in problem["cameras"]:
        detection.check_detections_match_frames(src, c["name"], c["t_ns"], c["detections_path"])
    if args.imu_noise_from is not None:  # OUT's IMU sensor.yaml carries these densities: say whence
        amend_comment(problem["imu_sensor"], "not yet measured", f"noise densities from {problem['imu_noise_from']}")
    t_load = time.perf_counter() - t
    options = _solver_options(args)
    cv, t_cv = None, 0.0
    if args.cross_validate:
        # --- cross-validation hook (eurocalib.cross_validation): the halves first, so that with
        # auto the full recording is solved once, with the model the halves' prediction chose ---
        import os

        from eurocalib import cross_validation

        t = time.perf_counter()
        print(f"{NAME}: cross-validation: solving the two halves"
              + (" with both IMU models and scoring each on the other half" if requested == "auto" else ""),
              file=sys.stderr)
        cv = cross_validation.camera_imu_cross_validate(
            problem, jobs=min(2, args.jobs or os.cpu_count() or 1),
            predict_model=requested == "auto", **options)
        options["imu_model"] = cv["imu_model"]
        t_cv = time.perf_counter() - t
    if not args.no_plots:
        preload_matplotlib()  # on the core the solve leaves idle
    with StageProgress(NAME) as show:
        result = camera_imu.calibrate(problem, progress=show, **options)
    report = camera_imu.build_report(problem, result)
    report["solver"]["stage_seconds"] = {"load": t_load, **report["solver"]["stage_seconds"]}
    if cv is not None:
        report["solver"]["stage_seconds"]["cross-validation"] = t_cv
        report["solver"]["options"]["imu_model"] = requested
        report["imu_model_selection"]["requested"] = requested
        cross_validation.apply_to_camera_imu_report(report, cv)
    # --- end of the cross-validation hook ---
    report["dataset"], report["imu_noise_from"] = str(src.path), str(src.shown(problem["imu_noise_from"]))
    report["detections"] = {"path": "detections" if detected else str(Path(detections).resolve()) if detections
                            else None, "detected": detected}
    from eurocalib.io import gaps  # the IMU's and the cameras' gaps: reported, each a warning

    report["gaps"] = gaps.of_input(src, args.imu, [c["name"] for c in problem["cameras"]],
                                   imu_table={"t_ns": problem["imu_t_ns"], "line": problem["imu_line"]})
    t0 = int(problem["imu_t_ns"][0])  # the IMU stamps load_problem read; times in the warnings are from there
    report["status_reason"] += [gaps.warning(g, t0) for g in report["gaps"]]
    if report["gaps"] and report["status"] == "ok":
        report["status"] = "warning"
    streams = src.recording_streams([c["name"] for c in problem["cameras"]] + [args.imu])
    camera_imu.write_outputs(out, problem, result, report, plots=not args.no_plots, recording=streams)
    for line in camera_imu_report.summary_lines(report):
        print(line)
    print(f"report: {Path(args.output) / 'report.html'}")
    for w in report["status_reason"]:  # the solver's warnings and the gaps; problems end the run below
        if w not in result.problems:
            print(f"warning: {w}", file=sys.stderr)
    if not result.usable:
        raise UntrustedResult("; ".join(result.problems) + f" (outputs written to {args.output}, marked untrusted)")
    return 0
