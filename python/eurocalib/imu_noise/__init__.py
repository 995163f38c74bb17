"""IMU noise densities from a static recording (the API behind `eurocalib imu-noise`).

SYNOPSIS

    >>> from eurocalib import imu_noise                                          # doctest: +SKIP
    >>> r = imu_noise.analyse("static_log", imu="imu0")                          # doctest: +SKIP
    >>> [round(a["noise_density"], 6) for a in r["per_axis"]][:3]                # doctest: +SKIP
    [0.000183, 0.000176, 0.000191]
    >>> imu_noise.sensor_values(r)["gyroscope_random_walk"]                      # doctest: +SKIP
    1.9e-05
    >>> report = imu_noise.write_outputs("out", r)                               # doctest: +SKIP

analyse(dataset, imu="imu0", taus_per_decade=None, threads=None, bias_model=None, quantisation=None,
        ramp=False) -> dict    (None: ImuLogOptions' default, calib/imu/allan.h)
    Streams DATASET/mav0/<imu>/data.csv through the C++ core (calib/imu/allan.h): the overlapping
    Allan deviation of every axis at log-spaced taus with each tau's confidence from its
    independent clusters, the stamps' gaps, values stuck at a rail and 1 s block means. Checks
    that the IMU is static, fits the noise model to each axis (eurocalib.imu_noise.allan_fit) and says when
    the recording is too short for the random walk. Raises InputError on a malformed file.
sensor_values(result, for_calibration=False) -> dict of the four sensor.yaml keys
    The largest of the three axes per sensor (below), times INFLATION when for_calibration.
write_outputs(out, result, for_calibration=False, plots=True) -> report dict
    OUT/mav0/<imu>/sensor.yaml, OUT/imu.yaml (Kalibr), OUT/report.json
    (data_specs/imu_noise_report.md), OUT/allan.png, OUT/overview.png, OUT/report.html.

Units are continuous time throughout: noise densities in rad/s/sqrt(Hz) and m/s^2/sqrt(Hz),
random walks in rad/s^2/sqrt(Hz) and m/s^3/sqrt(Hz) (the sensor.yaml keys), bias instability in
rad/s and m/s^2 (IEEE 952's B).

One value per sensor: sensor.yaml has one density for the three axes and the solvers weight every
axis by it, so the value is the largest of the three axes. An axis noisier than the stated value
would be weighted more than its noise allows and would pull the solution with a false confidence;
the largest over-states the quieter axes a little instead, which only costs some precision. The
per-axis values are in report.json.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from eurocalib.errors import InputError, OptionError
from eurocalib.imu_noise import allan_fit
from eurocalib.io.formats import KALIBR_YAML_HEADER
from eurocalib.report import command_line, recording_summary, write_html_report
from eurocalib.report.imu_noise import html_tables, write_plots
from eurocalib.util import forked_map, resolve_mav0, write_atomic, write_json

REPORT_VERSION = 1
AXES = ("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z")
UNITS = {
    "gyro": {"noise_density": "rad/s/sqrt(Hz)", "random_walk": "rad/s^2/sqrt(Hz)", "bias_instability": "rad/s",
             "adev": "rad/s"},
    "accel": {"noise_density": "m/s^2/sqrt(Hz)", "random_walk": "m/s^3/sqrt(Hz)", "bias_instability": "m/s^2",
              "adev": "m/s^2"},
}
SENSOR_KEYS = {("gyro", "noise_density"): "gyroscope_noise_density", ("gyro", "random_walk"): "gyroscope_random_walk",
               ("accel", "noise_density"): "accelerometer_noise_density",
               ("accel", "random_walk"): "accelerometer_random_walk"}

# --for-calibration: factors on the four values that make calibrate-imu-camera's standard
# deviations honest on an IMU with bias instability the camera-IMU model does not have (measured
# by bench/study_imu_noise_inflation.py; data_specs/imu_noise_report.md, "Inflation").
INFLATION = {"gyroscope_noise_density": 1.0, "gyroscope_random_walk": 1.0,
             "accelerometer_noise_density": 1.0, "accelerometer_random_walk": 1.0}
INFLATION_REASON = ("calibrate-imu-camera models white noise and a bias random walk only; the bias instability "
                    "and everything else a real IMU adds (data_specs/imu_noise_report.md, Inflation)")

# The static checks: a step between consecutive block means beyond STEP_SIGMAS robust standard
# deviations of all such steps is motion or a tilt change. Under the noise model the steps are
# Gaussian (white noise, random walk and bias instability all are): 10 sigmas never happen by
# chance in any number of blocks a recording can have, while a bump of the table or a rotation of
# a tenth of a degree gives tens to thousands of sigmas.
STEP_SIGMAS = 10.0
# A recording that moves all the time has no outstanding step; these catch it: any block's mean
# rate this far from the median (bias wander of any IMU at rest stays far below 3 deg/s), or any
# block's gravity direction this far from the median direction (bias drift moves it < 0.5 deg).
MAX_RATE_DEVIATION_RAD_S = 0.05
MAX_TILT_DEVIATION_DEG = 2.0
LONG_BLOCKS = 60           # the second test on means of 60 blocks (1 min), for slow tilts
SATURATION_RUN = 3         # samples in a row at an axis's extreme value
MAX_GAP_FRACTION = 0.01    # missing time beyond this share of the record: untrusted
K_WARN_RELATIVE = 0.5      # random-walk std / value beyond this: "too short"
K_TARGET_RELATIVE = 0.25   # the length asked for in that warning reaches this


def _sensor_of(axis: str) -> str:
    return "gyro" if axis.startswith("gyro") else "accel"


def _imu_paths(dataset, imu: str):
    mav0 = resolve_mav0(dataset)
    d = mav0 / imu
    csv, yml = d / "data.csv", d / "sensor.yaml"
    if not d.is_dir():
        names = sorted(p.name for p in mav0.iterdir() if (p / "sensor.yaml").is_file())
        raise InputError(f"{d}: no such sensor folder (expected --imu one of {', '.join(names) or 'none'})")
    if not csv.is_file():
        raise InputError(f"{csv}: no such file (expected the IMU samples of {imu})")
    return mav0, csv, yml


def _robust_sigma(x: np.ndarray) -> np.ndarray:
    med = np.median(x, axis=0)
    return 1.482602218505602 * np.median(np.abs(x - med), axis=0), med


def _step_events(means: np.ndarray, block_s: float, first_lines, csv: Path, scale: int, units) -> list:
    """Steps between consecutive block means beyond STEP_SIGMAS robust sigmas, grouped per event."""
    if len(means) < 20:
        return []
    d = np.diff(means, axis=0)
    sig, med = _robust_sigma(d)
    z = np.abs(d - med) / np.where(sig > 0, sig, np.inf)
    hit = np.nonzero(np.any(z > STEP_SIGMAS, axis=1))[0]
    events, last = [], -10
    for i in hit:
        if i <= last + 1:
            last = i
            continue
        last = i
        c = int(np.argmax(z[i]))
        block = (i + 1) * scale
        events.append({"line": int(first_lines[block]) if block < len(first_lines) else None,
                       "file": str(csv), "t_s": float((i + 1) * block_s), "axis": AXES[c],
                       "step": float(d[i, c] - med[c]), "unit": units[c], "sigmas": float(z[i, c]),
                       "block_s": float(block_s), "block": int(i + 1)})
    return events


def _tilt_change_deg(means: np.ndarray, block: int, width: int = 10) -> float | None:
    before = means[max(0, block - width):block, 3:6]
    after = means[block:block + width, 3:6]
    if len(before) == 0 or len(after) == 0:
        return None
    a, b = before.mean(axis=0), after.mean(axis=0)
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def _checks(log: dict, csv: Path) -> tuple[dict, list, list]:
    """Static, gap, saturation and sanity checks. Returns (checks, problems, warnings)."""
    problems, warnings = [], []
    duration = (log["last_ns"] - log["first_ns"]) * 1e-9
    units = [UNITS[_sensor_of(a)]["adev"] for a in AXES]
    # Gaps.
    gaps = [{"line": g["line"], "t_ns": g["t_ns"], "duration_s": g["duration_s"], "missing_samples": g["missing_samples"]}
            for g in log["gaps"][:10]]
    gap_fraction = log["gap_seconds"] / duration if duration > 0 else 0.0
    if log["num_gaps"]:
        g0 = log["gaps"][0]
        msg = (f"{csv}:{g0['line']}: {log['num_gaps']} gap(s) in the stamps, {log['gap_seconds']:.3f} s in all "
               f"({100 * gap_fraction:.3f} % of the record; the first of {g0['duration_s'] * 1e3:.1f} ms here); "
               f"the Allan deviation joins the pieces")
        (problems if gap_fraction > MAX_GAP_FRACTION else warnings).append(
            msg + (f" (expected at most {100 * MAX_GAP_FRACTION:g} % missing)" if gap_fraction > MAX_GAP_FRACTION else ""))
    # Saturation: an axis stuck at its largest or smallest value.
    saturation = []
    for c, axis in enumerate(AXES):
        for which, run in (("largest", log["max_run"][c]), ("smallest", log["min_run"][c])):
            if run["length"] >= SATURATION_RUN:
                saturation.append({"axis": axis, "value": run["value"], "samples": int(run["length"]),
                                   "line": int(run["line"]), "extreme": which})
                problems.append(f"{csv}:{run['line']}: {axis} stays at {run['value']:g} {units[c]}, its {which} value, "
                                f"for {run['length']} samples: saturated (expected a signal that never sticks at a rail)")
    # Motion and tilt changes: steps of the 1 s means, and of 1 min means for slow changes.
    means, block_s, first_lines = np.asarray(log["block_means"]), float(log["block_s"]), np.asarray(log["block_first_line"])
    events = _step_events(means, block_s, first_lines, csv, 1, units)
    if len(means) >= 20 * LONG_BLOCKS:
        n_long = len(means) // LONG_BLOCKS
        long_means = means[:n_long * LONG_BLOCKS].reshape(n_long, LONG_BLOCKS, 6).mean(axis=1)
        seen = {e["block"] for e in events}
        for e in _step_events(long_means, block_s * LONG_BLOCKS, first_lines, csv, LONG_BLOCKS, units):
            if not any(abs(e["block"] * LONG_BLOCKS - b) <= LONG_BLOCKS for b in seen):
                e["block"] *= LONG_BLOCKS
                events.append(e)
    for e in events:
        e["tilt_change_deg"] = _tilt_change_deg(means, e["block"])
    # Motion all the time: rates and gravity directions far from their medians.
    moving = []
    if len(means):
        dev = np.abs(means[:, 0:3] - np.median(means[:, 0:3], axis=0))
        i, c = np.unravel_index(int(np.argmax(dev)), dev.shape)
        if dev[i, c] > MAX_RATE_DEVIATION_RAD_S:
            moving.append((i, f"{AXES[c]} {block_s:g} s mean {means[i, c]:+.4f} rad/s, {dev[i, c]:.4f} from its median "
                              f"(expected within {MAX_RATE_DEVIATION_RAD_S} rad/s at rest)"))
        g = means[:, 3:6] / np.linalg.norm(means[:, 3:6], axis=1, keepdims=True)
        g_med = np.median(g, axis=0)
        ang = np.degrees(np.arccos(np.clip(g @ (g_med / np.linalg.norm(g_med)), -1.0, 1.0)))
        j = int(np.argmax(ang))
        if ang[j] > MAX_TILT_DEVIATION_DEG:
            moving.append((j, f"gravity direction of the {block_s:g} s mean {ang[j]:.2f} deg from its median "
                              f"(expected within {MAX_TILT_DEVIATION_DEG} deg at rest)"))
    for i, what in moving:
        problems.append(f"{csv}:{int(first_lines[i])}: not static at t = {i * block_s:.1f} s: {what} (expected an IMU "
                        f"at rest for the whole recording)")
    if events:
        e = events[0]
        tilt = f", gravity direction moves {e['tilt_change_deg']:.3f} deg" if e["tilt_change_deg"] is not None else ""
        problems.append(f"{csv}:{e['line']}: not static at t = {e['t_s']:.1f} s: {e['axis']} {e['block_s']:g} s means step "
                        f"by {e['step']:.3g} {e['unit']} ({e['sigmas']:.0f} robust sigmas of such steps){tilt}; "
                        f"{len(events)} such event(s) (expected an IMU at rest for the whole recording: record again, "
                        f"or cut the file to a static part)")
    # Sanity of the means: gravity on the accelerometer, no rotation on the gyroscope.
    mean = np.asarray(log["mean"])
    g = float(np.linalg.norm(mean[3:6]))
    tilt_deg = math.degrees(math.acos(min(1.0, abs(mean[5]) / g))) if g > 0 else None
    if not 0.8 * 9.80655 <= g <= 1.2 * 9.80655:
        warnings.append(f"{csv}: mean specific force {g:.3f} m/s^2 (expected about 9.81 m/s^2 at rest: accelerometer "
                        f"not in m/s^2?)")
    w = float(np.linalg.norm(mean[0:3]))
    if w > 0.05:
        warnings.append(f"{csv}: mean angular rate {w:.4f} rad/s (expected a bias below 0.05 rad/s at rest: rotating, "
                        f"or not in rad/s?)")
    checks = {
        "static": {"ok": not events and not moving, "events": events[:10], "num_events": len(events),
                   "step_sigmas": STEP_SIGMAS, "block_s": block_s, "moving": [w for _, w in moving]},
        "gaps": {"num_gaps": int(log["num_gaps"]), "gap_seconds": float(log["gap_seconds"]),
                 "fraction": gap_fraction, "first": gaps},
        "saturation": saturation,
        "temperature": "not checked: the ASL/EuRoC IMU data.csv has no temperature column (csv.md)",
        "mean_specific_force_m_s2": g, "tilt_deg": tilt_deg, "mean_rate_rad_s": w,
    }
    return checks, problems, warnings


def _adev_at(tau, adev, t: float) -> float | None:
    tau, adev = np.asarray(tau), np.asarray(adev)
    if not tau[0] <= t <= tau[-1]:
        return None
    return float(np.exp(np.interp(math.log(t), np.log(tau), np.log(adev))))


def log_options(**fields):
    """An ImuLogOptions with the fields given (None keeps the default, calib/imu/allan.h) and
    checked by its C++ Check(), the one home of their ranges: a value it refuses raises
    OptionError naming the field (set one at a time on a default instance, which passes)."""
    from eurocalib import _core

    options = _core.ImuLogOptions()
    for k, v in fields.items():
        if v is None:
            continue
        setattr(options, k, v)
        try:
            options.check()
        except ValueError as e:
            raise OptionError(f"ImuLogOptions: {k}: {e}", k) from None
    return options


def analyse(dataset, imu: str = "imu0", *, taus_per_decade: float | None = None, threads: int | None = None,
            bias_model: str | None = None, quantisation: bool | None = None, ramp: bool = False,
            progress=None) -> dict:
    """Read, check and fit a static IMU recording (see the module docstring). progress: optional
    callable given a dict {stage, stage_index, num_stages, iteration (-1), max_iterations, cost} at
    each stage start (reading and the Allan deviation, then one fit per axis), as the solvers do.
    taus_per_decade, threads: None keeps ImuLogOptions' default (calib/imu/allan.h)."""
    stages = ["read and Allan deviation"] + [f"fit {a}" for a in AXES]

    def stage(i):
        if progress is not None:
            progress({"stage": stages[i], "stage_index": i, "num_stages": len(stages), "iteration": -1,
                      "max_iterations": 0, "cost": 0.0})
    from eurocalib import _core
    from eurocalib.io import dataset as ds

    mav0, csv, yml = _imu_paths(dataset, imu)
    sensor = ds.read_sensor_yaml(str(yml)) if yml.is_file() else None
    if sensor is not None and sensor.sensor_type != "imu":
        raise InputError(f"{yml}: sensor_type {sensor.sensor_type} (expected imu)")
    options = log_options(taus_per_decade=None if taus_per_decade is None else float(taus_per_decade),
                          num_threads=None if threads is None else int(threads))
    stage(0)
    try:
        log = _core.imu_analyse_log(str(csv), options)
    except ValueError as e:
        raise InputError(f"{csv}: {e}") from None
    checks, problems, warnings = _checks(log, csv)
    al = log["allan"]
    tau, k = np.asarray(al["tau_s"]), np.asarray(al["num_clusters"])
    adev, adev_std = np.asarray(al["adev"]), np.asarray(al["adev_std"])
    n, dt = int(log["num_samples"]), float(log["period_s"])
    duration_h = (n - 1) * dt / 3600.0
    def fit_axis(c):
        try:
            return allan_fit.fit_curve(tau, adev[:, c], k, dt=dt, bias_model=bias_model,
                                       quantisation=quantisation, ramp=ramp)
        except ValueError as e:
            raise InputError(f"{csv}: {AXES[c]}: {e} (expected a longer static recording)") from None

    # The six fits are independent and pure Python (the GIL): on every core as processes, the
    # first fit's stage shown while they run, the others' as their results are taken.
    stage(1)
    fits = forked_map(fit_axis, range(len(AXES)))
    per_axis = []
    for c, axis in enumerate(AXES):
        if c:
            stage(1 + c)
        fit = fits[c]
        reading = _adev_at(tau, adev[:, c], 1.0)
        entry = {"axis": axis,
                 "noise_density": fit["noise_density"], "noise_density_std": fit["noise_density_std"],
                 "random_walk": fit["random_walk"], "random_walk_std": fit["random_walk_std"],
                 "bias_instability": fit["bias_instability"], "bias_instability_std": fit["bias_instability_std"],
                 "allan": {"tau_s": tau.tolist(), "adev": adev[:, c].tolist(), "adev_std": adev_std[:, c].tolist()},
                 "model": {k2: v for k2, v in fit.items() if k2 not in (
                     "noise_density", "noise_density_std", "random_walk", "random_walk_std", "bias_instability",
                     "bias_instability_std")}}
        entry["model"]["adev_at_1s"] = reading
        entry["model"]["reading_at_1s_vs_noise_density"] = (reading / fit["noise_density"] - 1.0) if reading else None
        rel = fit["random_walk_std"] / fit["random_walk"] if fit["random_walk"] > 0 else math.inf
        entry["model"]["random_walk_relative_std"] = rel
        if rel > K_WARN_RELATIVE:
            need_h = duration_h * (rel / K_TARGET_RELATIVE) ** 2 if math.isfinite(rel) else None
            warnings.append(
                f"{csv}: too short for the random walk of {axis}: {duration_h:.2f} h give it to "
                f"+-{100 * rel:.0f} %" + (f"; about {need_h:.1f} h would give +-{100 * K_TARGET_RELATIVE:.0f} %"
                                           if need_h else "")
                + " (sensor.yaml gets the value plus two standard deviations, an upper limit)")
        per_axis.append(entry)
    return {"dataset": str(Path(dataset)), "mav0": str(mav0), "imu": imu, "data_csv": str(csv),
            "sensor_yaml": str(yml) if sensor is not None else None, "sensor": sensor, "log": log,
            "checks": checks, "problems": problems, "warnings": warnings, "per_axis": per_axis,
            "duration_s": (n - 1) * dt,
            "options": {"taus_per_decade": options.taus_per_decade, "bias_model": bias_model or "auto",
                        "quantisation": "auto" if quantisation is None else quantisation, "rate_ramp": ramp}}


def sensor_values(result: dict, for_calibration: bool = False) -> dict:
    """The four sensor.yaml values: per sensor the largest of its three axes (module docstring).

    A random walk known to worse than K_WARN_RELATIVE becomes its value plus two standard
    deviations (an upper limit: a too-large random walk only loosens the bias prior). With
    for_calibration each value is multiplied by its INFLATION factor.
    Returns {key: value, key + "_axis": axis chosen, key + "_std": that axis's std}."""
    out = {}
    for (sensor, what), key in SENSOR_KEYS.items():
        rows = [a for a in result["per_axis"] if _sensor_of(a["axis"]) == sensor]
        vals = []
        for a in rows:
            v, sd = a[what], a[what + "_std"]
            if what == "random_walk" and (v <= 0 or sd / v > K_WARN_RELATIVE):
                v = v + 2.0 * sd
            vals.append((v, sd, a["axis"]))
        v, sd, axis = max(vals)
        f = INFLATION[key] if for_calibration else 1.0
        out[key], out[key + "_std"], out[key + "_axis"] = v * f, sd * f, axis
    return out


def status_of(result: dict) -> tuple[str, list]:
    if result["problems"]:
        return "untrusted", result["problems"] + result["warnings"]
    if result["warnings"]:
        return "warning", result["warnings"]
    return "ok", []


def build_report(result: dict, for_calibration: bool = False) -> dict:
    log = result["log"]
    status, reasons = status_of(result)
    values = sensor_values(result, for_calibration)
    n = int(log["num_samples"])
    return {
        "format": "eurocalib-imu-noise-report", "version": REPORT_VERSION,
        "status": status, "status_reason": reasons,
        "dataset": result["dataset"], "imu": result["imu"], "data_csv": result["data_csv"],
        "units": {"convention": "continuous time: a sample period dt gives a white-noise sigma noise_density / "
                                "sqrt(dt) and a bias random-walk step random_walk * sqrt(dt)",
                  **{s: u for s, u in UNITS.items()}},
        "recording": {"num_samples": n, "duration_s": result["duration_s"], "period_s": float(log["period_s"]),
                      "rate_hz": 1.0 / float(log["period_s"]), "first_timestamp_ns": int(log["first_ns"]),
                      "last_timestamp_ns": int(log["last_ns"])},
        "checks": result["checks"],
        "per_axis": result["per_axis"],
        "sensor_yaml": {"choice": "per sensor the largest of its three axes (an axis noisier than the stated value "
                                  "would be overweighted)", **values},
        "for_calibration": {"enabled": bool(for_calibration), "factors": dict(INFLATION), "reason": INFLATION_REASON},
        "options": result["options"],
    }


def _sensor_yaml_text(result: dict, values: dict, report: dict, for_calibration: bool) -> str:
    from eurocalib import _core
    from eurocalib.io import dataset as ds

    s = result["sensor"] if result["sensor"] is not None else ds.SensorYaml()
    s.sensor_type = "imu"
    if s.rate_hz is None:
        s.rate_hz = float(round(report["recording"]["rate_hz"], 6))
    n = ds.ImuNoise()
    for key in ("gyroscope_noise_density", "gyroscope_random_walk", "accelerometer_noise_density",
                "accelerometer_random_walk"):
        setattr(n, key, float(values[key]))
    s.imu_noise = n
    what = "inflated for calibration" if for_calibration else "measured"
    s.comment = (f"{s.comment + '; ' if s.comment else ''}noise {what} by eurocalib imu-noise from "
                 f"{report['recording']['duration_s'] / 3600:.2f} h at rest")
    text = _core.format_sensor_yaml(s)
    lines = [f"# eurocalib imu-noise ({report['status']}): continuous-time densities, per sensor the largest of "
             f"its three axes (report.json has each axis with its standard deviation)."]
    if for_calibration:
        f = report["for_calibration"]["factors"]
        lines.append("# --for-calibration: the measured values multiplied by " + ", ".join(
            f"{k} x{v:g}" for k, v in f.items()) + ";")
        lines.append("# because " + INFLATION_REASON + ".")
    if report["status"] != "ok":
        lines += [f"# {report['status'].upper()}: {r}" for r in report["status_reason"]]
    return "\n".join(lines) + "\n" + text


def _kalibr_imu_yaml(result: dict, values: dict, report: dict, for_calibration: bool) -> str:
    rate = report["recording"]["rate_hz"]
    f = "; inflated for calibration" if for_calibration else ""
    return KALIBR_YAML_HEADER + "\n".join([
        f"# Kalibr imu.yaml from eurocalib imu-noise ({report['status']}{f}): continuous-time densities.",
        "#Accelerometers",
        f"accelerometer_noise_density: {values['accelerometer_noise_density']:.6e}   # [m/s^2/sqrt(Hz)] white noise",
        f"accelerometer_random_walk: {values['accelerometer_random_walk']:.6e}     # [m/s^3/sqrt(Hz)] bias random walk",
        "#Gyroscopes",
        f"gyroscope_noise_density: {values['gyroscope_noise_density']:.6e}       # [rad/s/sqrt(Hz)] white noise",
        f"gyroscope_random_walk: {values['gyroscope_random_walk']:.6e}         # [rad/s^2/sqrt(Hz)] bias random walk",
        f"rostopic: /{result['imu']}",
        f"update_rate: {rate:.1f}   # Hz (for discretization of the values above)",
        ""])


def _model_curves(result: dict) -> dict:
    """axis -> (fit, terms): the fitted model's Allan deviation at the measured taus and that of
    each of its terms (label -> values), for the figures."""
    out = {}
    for a in result["per_axis"]:
        tau, p = np.asarray(a["allan"]["tau_s"]), a["model"]["params"]
        out[a["axis"]] = (np.sqrt(allan_fit.model_avar(tau, p)),
                          {label: np.sqrt(v) for label, v in allan_fit.term_avars(tau, p).items()})
    return out


def write_outputs(out, result: dict, *, for_calibration: bool = False, plots: bool = True) -> dict:
    """OUT/mav0/<imu>/sensor.yaml, OUT/imu.yaml, OUT/report.json, plots and OUT/report.html."""
    out = Path(out)
    report = build_report(result, for_calibration)
    values = report["sensor_yaml"]
    write_atomic(out / "mav0" / result["imu"] / "sensor.yaml", _sensor_yaml_text(result, values, report, for_calibration))
    write_atomic(out / "imu.yaml", _kalibr_imu_yaml(result, values, report, for_calibration))
    write_json(out / "report.json", report)
    images = write_plots(out, result, _model_curves(result), UNITS, AXES) if plots else []
    tables = html_tables(result, values, for_calibration, SENSOR_KEYS)
    rec = report["recording"]
    streams = [{"stream": result["imu"], "kind": "samples", "count": rec["num_samples"],
                "first_ns": rec["first_timestamp_ns"], "last_ns": rec["last_timestamp_ns"]}]
    write_html_report(out, "imu-noise", report, images=images, tables=tables, command=command_line(),
                      summary=recording_summary(streams))
    return report
