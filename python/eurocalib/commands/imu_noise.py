"""IMU noise densities (the four sensor.yaml keys) from a static recording, by Allan deviation.

Record the IMU at rest for hours (2 h or more: the random walk shows only at long taus), then

  eurocalib imu-noise DATASET [--imu imu0] -o OUT

reads DATASET/mav0/<imu>/data.csv (or the IMU topic of a ROS bag given as DATASET; --topic,
--stamps as for import-bag) in one streamed pass, computes the overlapping Allan deviation
of every axis at log-spaced taus (each with its confidence from the number of independent
clusters) and fits the noise model to the whole curve: white noise N (slope -1/2), bias
instability (flicker or Gauss-Markov with its correlation time), rate random walk K (slope +1/2)
and, when the data show it, quantisation. Each parameter has a standard deviation.

Checks: the IMU must be static (steps of the 1 s and 1 min means: motion, a tilt change), the
stamps must not have gaps (warned; more than 1 % missing is untrusted), no axis may stick at a
rail (saturation), and the record must be long enough for K (warned with the relative
uncertainty reached and the length that would give +-25 %). The EuRoC IMU format has no
temperature column, so no temperature check is made.

Writes OUT/mav0/<imu>/sensor.yaml (the input's, with the four densities replaced: continuous
time, per sensor the largest of its three axes), OUT/imu.yaml (Kalibr), OUT/report.json
(data_specs/imu_noise_report.md: per axis the values, their standard deviations and the Allan
curve), OUT/allan.png, OUT/overview.png and OUT/report.html. Exit 1 when the recording is not
static, saturated or full of gaps (the outputs are still written, marked untrusted).

--for-calibration writes the values multiplied by factors measured on synthetic camera-IMU
calibrations with bias instability (data_specs/imu_noise_report.md, Inflation), with the factors
and the reason in the YAML comments and the report.

example:
  eurocalib synth static --scenario imu_static --seed 7 --duration 7200
  eurocalib imu-noise static -o out/noise
"""

from __future__ import annotations

import sys

from eurocalib.commands import _runner, add_cpp_default_argument

NAME = "imu-noise"
HELP = "IMU noise densities and random walks from a static recording (Allan deviation)"
ORDER = 45


def add_arguments(p):
    from eurocalib.io.sources import add_dataset_argument

    add_dataset_argument(p)
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="output folder")
    p.add_argument("--imu", default="imu0", metavar="NAME", help="IMU sensor (default imu0)")
    p.add_argument("--for-calibration", action="store_true",
                   help="write the values inflated by the measured factors for calibrate-imu-camera")
    p.add_argument("--bias-model", choices=["auto", "flicker", "gauss-markov"], default="auto",
                   help="bias-instability model: auto (both fitted, averaged by AIC weight; default), flicker, "
                        "or first-order Gauss-Markov")
    p.add_argument("--quantisation", choices=["auto", "on", "off"], default="auto",
                   help="quantisation term: auto (kept when the AIC says so; default), on, off")
    p.add_argument("--rate-ramp", action="store_true", help="also fit a rate ramp (slope +1)")
    add_cpp_default_argument(p, "--taus-per-decade", options="ImuLogOptions", field="taus_per_decade", type=float,
                             metavar="N", help="tau spacing (default %(cpp_default)s)")
    add_cpp_default_argument(p, "--threads", options="ImuLogOptions", field="num_threads", type=int, metavar="N",
                             help="threads for the Allan sums (default %(cpp_default)s; the result does not depend on it)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    from eurocalib.util import add_force_argument

    add_force_argument(p)


def _check_log_options(args) -> None:
    """--taus-per-decade and --threads in the ranges ImuLogOptions' Check() holds (their one home)."""
    from eurocalib import imu_noise
    from eurocalib.commands import check_solver_options

    check_solver_options(imu_noise.log_options, {"taus_per_decade": "--taus-per-decade", "num_threads": "--threads"},
                         taus_per_decade=args.taus_per_decade, num_threads=args.threads)


SPEC = _runner.Spec(inputs={"dataset": "DATASET"}, source="dataset", check=_check_log_options)


def run(args) -> int:
    # The output is checked (not an input, empty or --force) before the hours of samples are read,
    # and appears whole when the command ends.
    return _runner.run(args, SPEC, _analyse, then=_summary)


def _analyse(args, stage, src):
    from eurocalib import imu_noise
    from eurocalib.util import StageProgress, amend_comment, preload_matplotlib

    if src.kind == "bag":  # a folder may hold an IMU without a sensor.yaml
        src.require("imu", [args.imu], "imu-noise")
    if not args.no_plots:
        preload_matplotlib()  # beside the C++ read of the log, which releases the GIL
    with StageProgress(NAME) as show:
        result = imu_noise.analyse(
            src.mav0 if src.kind == "bag" else args.dataset, args.imu, taus_per_decade=args.taus_per_decade,
            threads=args.threads, bias_model=None if args.bias_model == "auto" else args.bias_model.replace("-", "_"),
            quantisation={"auto": None, "on": True, "off": False}[args.quantisation], ramp=args.rate_ramp,
            progress=show)
    result = src.shown(result)  # a bag's files are named under BAG/mav0/
    result["dataset"] = str(src.path)
    if result["sensor"] is not None:  # the written sensor.yaml holds measured values
        amend_comment(result["sensor"], "not yet measured")
    report = imu_noise.write_outputs(stage, result, for_calibration=args.for_calibration, plots=not args.no_plots)
    return report, result


def _summary(args, analysed) -> int:
    from pathlib import Path

    from eurocalib import imu_noise
    from eurocalib.errors import UntrustedResult

    report, result = analysed
    out = Path(args.output)
    for a in report["per_axis"]:
        u = imu_noise.UNITS["gyro" if a["axis"].startswith("gyro") else "accel"]
        print(f"{a['axis']:8s} N {a['noise_density']:.4e} +- {a['noise_density_std']:.1e} {u['noise_density']}  "
              f"K {a['random_walk']:.4e} +- {a['random_walk_std']:.1e} {u['random_walk']}  "
              f"B {a['bias_instability']:.3e} +- {a['bias_instability_std']:.1e} {u['bias_instability']}  "
              f"({a['model']['model']})")
    v = report["sensor_yaml"]
    tag = " (inflated for calibration)" if args.for_calibration else ""
    print(f"sensor.yaml{tag}: gyroscope_noise_density {v['gyroscope_noise_density']:.4e}, gyroscope_random_walk "
          f"{v['gyroscope_random_walk']:.4e}, accelerometer_noise_density {v['accelerometer_noise_density']:.4e}, "
          f"accelerometer_random_walk {v['accelerometer_random_walk']:.4e}")
    print(f"report: {out / 'report.html'}")
    if report["status"] == "warning":
        for w in report["status_reason"]:
            print(f"warning: {w}", file=sys.stderr)
    if report["status"] == "untrusted":
        raise UntrustedResult("; ".join(result["problems"]) + f" (outputs written to {out}, marked untrusted)")
    return 0
