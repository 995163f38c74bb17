"""Camera-IMU calibration: T_BS of every camera relative to the IMU (body frame) and one
camera-IMU time offset per camera (t_imu = t_cam + time_offset_s, Kalibr's timeshift_cam_imu),
by continuous-time batch estimation: a B-spline of the IMU pose in the target frame, gyroscope
and accelerometer residuals weighted by the noise model of imu0/sensor.yaml, bias splines with
the random-walk prior, gravity direction (magnitude 9.80655 m/s^2), and the target corners
reprojected with fixed intrinsics. Initialisation is unattended: target poses by PnP, the time
offset by cross-correlating angular-rate norms (within +-0.5 s by default), the rotation from
matched angular rates.

Intrinsics (and the fixed transforms between the cameras) come from --intrinsics-from (a
calibrate-cameras output or any dataset whose camera sensor.yaml files have intrinsics), by
default from DATASET itself. With --detections DIR (DIR/<cam>/detections.csv) no images are read.

Writes OUT/mav0/<cam>/sensor.yaml (T_BS, time_offset_s), OUT/mav0/imu0/sensor.yaml,
OUT/camchain-imucam.yaml (Kalibr), OUT/report.json (data_specs/calibrate_imu_camera_report.md),
plots (measured vs predicted rates, residuals vs +-3 sigma, biases, reprojection residuals) and
OUT/report.html. Exit 1 with the reason when a quantity is not observable (too little rotation
about an axis, a standard deviation beyond its limit): the outputs are still written, marked
"untrusted".

IMU model: with the default `calibrated` model a score test checks, from the solution alone,
whether gyroscope/accelerometer scale and misalignment errors are visible in the data; when they
are (p < 1e-4) the run warns (exit 0, status "warning"), because the calibrated model then bends
the trajectory to absorb them and T_BS comes out biased by several of its standard deviations.
EuRoC's ADIS16448 is such an IMU (gyro scales of 1.004): use --imu-model scale-misalignment there.

example:
  eurocalib calibrate-imu-camera ../shared/data/euroc/imu_april \\
      --target ../shared/data/euroc/imu_april/april_6x6.yaml \\
      --detections ../shared/data/euroc/imu_april/detections \\
      --intrinsics-from ../shared/data/euroc/V1_01_easy_excerpt -o out/imucam
"""

from __future__ import annotations

import sys

NAME = "calibrate-imu-camera"
HELP = "camera-IMU extrinsics (T_BS) and time offsets from a target sequence"
ORDER = 50


def add_arguments(p):
    p.add_argument("dataset", metavar="DATASET", help="dataset folder (containing mav0/, or mav0 itself)")
    p.add_argument("--target", required=True, metavar="TARGET.yaml", help="Kalibr target yaml (aprilgrid or checkerboard)")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="output folder")
    p.add_argument("--detections", metavar="DIR", help="folder of <cam>/detections.csv (default DATASET/mav0/<cam>/detections.csv)")
    p.add_argument("--intrinsics-from", metavar="DIR", help="folder whose mav0/<cam>/sensor.yaml have the intrinsics (default DATASET)")
    p.add_argument("--cameras", metavar="cam0,cam1", help="cameras to use (default every camera of DATASET)")
    p.add_argument("--imu", default="imu0", metavar="NAME", help="IMU sensor (default imu0)")
    p.add_argument("--imu-noise-from", metavar="DIR",
                   help="folder whose mav0/<imu>/sensor.yaml has the noise densities to use (an `eurocalib "
                        "imu-noise` output; default the dataset's own)")
    p.add_argument("--imu-model", choices=["calibrated", "scale-misalignment"], default="calibrated",
                   help="calibrated (default) or scale-misalignment: also estimate gyro (full 3x3) and "
                        "accelerometer (upper-triangular) scale/misalignment matrices")
    p.add_argument("--refine-camera-chain", action="store_true",
                   help="estimate every camera's T_BS independently (default: the transforms between "
                        "cameras are held at the --intrinsics-from values)")
    p.add_argument("--spline-order", type=int, default=4, metavar="N", help="pose spline order: 4 (cubic, default) or 6 (quintic)")
    p.add_argument("--knot-spacing", type=float, default=0.02, metavar="S", help="pose knot spacing in s (default 0.02)")
    p.add_argument("--bias-knot-spacing", type=float, default=1.0, metavar="S", help="bias knot spacing in s (default 1.0)")
    p.add_argument("--max-time-offset", type=float, default=0.5, metavar="S",
                   help="search range of the initial time offset, +-S seconds (default 0.5)")
    p.add_argument("--gravity", type=float, default=9.80655, metavar="G",
                   help="gravity magnitude in m/s^2, held fixed (default 9.80655, Kalibr's)")
    p.add_argument("--no-time-offset", action="store_true", help="hold the time offsets at zero")
    p.add_argument("--exact-reprojection", action="store_true",
                   help="every corner in the solve instead of each frame's compressed pose information (slower)")
    p.add_argument("--threads", type=int, default=1, metavar="N", help="solver threads (default 1)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


def run(args) -> int:
    import time

    from eurocalib import camera_imu
    from eurocalib._util import check_output_outside
    from eurocalib.errors import InputError, UntrustedResult

    if args.threads < 1:
        raise InputError(f"--threads {args.threads} (expected >= 1)")
    cameras = [c.strip() for c in args.cameras.split(",") if c.strip()] if args.cameras else None
    t = time.perf_counter()
    problem = camera_imu.load_problem(args.dataset, args.target, detections=args.detections,
                                      intrinsics_from=args.intrinsics_from, cameras=cameras, imu=args.imu,
                                      imu_noise_from=args.imu_noise_from)
    out = check_output_outside(args.output, args.dataset, args.detections, args.intrinsics_from, args.imu_noise_from)
    t_load = time.perf_counter() - t
    result = camera_imu.calibrate(
        problem, spline_order=args.spline_order, knot_spacing_s=args.knot_spacing,
        bias_knot_spacing_s=args.bias_knot_spacing, max_time_offset_s=args.max_time_offset,
        estimate_time_offset=not args.no_time_offset, refine_camera_chain=args.refine_camera_chain,
        gravity_magnitude=args.gravity, imu_model=args.imu_model, exact_reprojection=args.exact_reprojection, num_threads=args.threads)
    report = camera_imu.build_report(problem, result)
    report["solver"]["stage_seconds"] = {"load": t_load, **report["solver"]["stage_seconds"]}
    camera_imu.write_outputs(out, problem, result, report, plots=not args.no_plots)
    for c in report["cameras"]:
        tr = [row[3] for row in c["T_BS"][:3]]
        print(f"{c['name']}: t_BS [{tr[0]:+.4f} {tr[1]:+.4f} {tr[2]:+.4f}] m  rot std {c['rotation_std_deg']:.4f} deg  "
              f"trans std {c['translation_std_mm']:.2f} mm  time offset {c['time_offset_s'] * 1e3:+.3f} "
              f"+- {c['time_offset_std_s'] * 1e3:.3f} ms  reproj rms {c['reprojection_rms_px']:.3f} px  "
              f"({c['num_frames']} frames)")
    imu = report["imu"]
    print(f"imu: gyro residual rms {imu['gyro_residual_rms_sigma']:.2f} sigma, accel {imu['accel_residual_rms_sigma']:.2f} "
          f"sigma; gravity in target [{', '.join(f'{g:+.3f}' for g in imu['gravity_in_target_m_s2'])}] m/s^2")
    print(f"report: {out / 'report.html'}")
    if report["status"] == "warning":
        for w in report["status_reason"]:
            print(f"warning: {w}", file=sys.stderr)
    if result["problems"]:
        raise UntrustedResult("; ".join(result["problems"]) + f" (outputs written to {out}, marked untrusted)")
    return 0
