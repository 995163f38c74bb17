"""Write a synthetic ASL/EuRoC calibration sequence with its exact truth.

OUT/mav0/...            the recording (cameras, imu0, vicon0 or leica0), as `eurocalib validate` expects
OUT/target.yaml         the Kalibr target file (camera scenarios)
OUT/truth/mav0/<sensor>/sensor.yaml   the true calibration, in the format the calibration commands write
OUT/truth/mav0/state_groundtruth_estimate0/   the true body trajectory and biases at the IMU rate
OUT/truth/mav0/camN/{target_from_camera,corners}.csv   true poses and noise-free corner projections
OUT/truth/truth.yaml    everything else: noise used, biases, gravity, clocks, the seed

Scenarios: cam_april, cam_checkerboard (stereo pair waving at a 6x6 AprilGrid / 7x6 checkerboard),
imu_april (the same plus a 200 Hz IMU with camera-IMU excitation and a time offset), vicon_room
(IMU + 100 Hz Vicon marker poses), machine_hall (IMU + 20 Hz Leica prism positions), imu_static
(hours of a 200 Hz IMU at rest with per-axis white noise, bias instability and random walk, for
`eurocalib imu-noise`; its truth in OUT/truth/truth.yaml, data_specs/imu_noise_report.md).
The same seed gives the same files, whatever the number of threads.
"""

from __future__ import annotations

from eurocalib.commands import _runner, add_cpp_default_argument

NAME = "synth"
HELP = "write a synthetic EuRoC-format sequence with exact truth"
ORDER = 20


def add_arguments(p):
    from eurocalib.synthetic import SCENARIOS

    p.add_argument("out", metavar="OUT", help="output folder (created; must not be inside a dataset you keep)")
    p.add_argument("--scenario", required=True, choices=SCENARIOS, help="what to simulate")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="length in seconds (default: 30 for cam_*, 10800 for imu_static, 60 otherwise)")
    p.add_argument("--cameras", type=int, default=None, metavar="N",
                   help="number of cameras, 1-4 (default 2; vicon_room/machine_hall have none)")
    p.add_argument("--time-offset", type=float, default=None, metavar="S",
                   help="t_body = t_sensor + S: camera-IMU for imu_april (default 0.004), "
                        "tracker-IMU for vicon_room/machine_hall (default 0.2, at most 0.5)")
    p.add_argument("--no-images", action="store_true",
                   help="do not render images (no camera folders under mav0; the truth is still written)")
    p.add_argument("--ideal", action="store_true",
                   help="no noise, biases, jitter or drift (to test the truth itself)")
    p.add_argument("--no-motion-blur", action="store_true", help="render each frame at its mid-exposure pose")
    add_cpp_default_argument(p, "--supersampling", options="SynthRenderOptions", field="supersampling", type=int,
                             metavar="N", help="N x N samples per pixel (default %(cpp_default)s)")
    add_cpp_default_argument(p, "--threads", options="SynthOptions", field="num_threads", type=int, metavar="N",
                             help="rendering threads (default %(cpp_default)s: all cores; the output does not "
                                  "depend on it)")
    p.add_argument("--preview", nargs="?", const="", default=None, metavar="PNG",
                   help="also write a contact sheet of a few frames (default OUT/preview.png)")
    from eurocalib.util import add_force_argument

    add_force_argument(p)


def _check(args) -> None:
    from eurocalib.errors import UsageError

    if args.preview is not None and args.no_images:
        raise UsageError("--preview needs images (drop --no-images)")


# an earlier OUT is replaced only with --force; a sequence written inside a dataset would join it
SPEC = _runner.Spec(output="out", outside_datasets=True, check=_check,
                    ranges=(_runner.Range("--duration", lo=0, lo_open=True, expected="a positive number of seconds"),
                            _runner.Range("--supersampling", lo=1),
                            _runner.Range("--threads", lo=0, expected="0 for all cores, or a positive number")))


def run(args) -> int:
    return _runner.run(args, SPEC, _run)


def _run(args, out, src) -> int:
    import sys
    from pathlib import Path

    from eurocalib import synthetic
    from eurocalib.util import progress

    bar = progress(total=None, desc="simulating" if args.scenario == "imu_static" else "rendering",
                   unit="sample" if args.scenario == "imu_static" else "img")

    def on_progress(done, total):
        if bar.total != total:
            bar.total = total
        bar.n = done
        bar.refresh()

    try:
        s = synthetic.generate(
            out, args.scenario, seed=args.seed, duration=args.duration, cameras=args.cameras,
            time_offset=args.time_offset, images=not args.no_images, ideal=args.ideal,
            motion_blur=not args.no_motion_blur, threads=args.threads,
            supersampling=args.supersampling, progress=on_progress)
    finally:
        bar.close()
    print(f"{s.scenario}: {s.duration_s:g} s, {s.num_cameras} camera(s) x {s.frames_per_camera} frames, "
          f"{s.imu_samples} IMU samples, {s.tracker_samples} tracker samples in {s.seconds:.1f} s -> {args.out}")
    if s.num_cameras:
        print(f"cam0: target seen in {100 * s.frames_with_target:.0f}% of frames, "
              f"{s.mean_corners_per_frame:.1f} corners per frame on average")
    if args.preview is not None:
        path = Path(args.preview) if args.preview else out / "preview.png"
        synthetic.contact_sheet(out, path)
        print(f"preview: {args.preview or Path(args.out) / 'preview.png'}")
    sys.stdout.flush()
    return 0
