"""Camera-IMU calibration: T_BS of each camera and the camera-IMU time offsets.

The estimator is C++ (calib/solvers/camera_imu.h): a continuous-time batch problem in Ceres with
a cumulative B-spline of the IMU pose in the target frame, gyroscope and accelerometer residuals
weighted by the discretised noise model of imu0/sensor.yaml, bias splines with the random-walk
prior, gravity (direction and magnitude; the magnitude held at gravity_magnitude only with
estimate_gravity_magnitude=False), T_BS per camera and one time offset per camera
(t_body = t_cam + time_offset_s, Kalibr's timeshift_cam_imu).

SYNOPSIS

    >>> from eurocalib import camera_imu                                   # doctest: +SKIP
    >>> p = camera_imu.load_problem("../shared/data/euroc/imu_april",
    ...         target="../shared/data/euroc/imu_april/april_6x6.yaml",
    ...         detections="../shared/data/euroc/imu_april/detections",
    ...         intrinsics_from="../shared/data/euroc/V1_01_easy_excerpt")   # doctest: +SKIP
    >>> r = camera_imu.calibrate(p)                                        # doctest: +SKIP
    >>> r.cameras[0]["T_BS"].shape, r.cameras[0]["time_offset_s"], r.status  # doctest: +SKIP
    ((4, 4), 2.4e-06, 'warning')
    >>> camera_imu.write_outputs("out", p, r)                              # doctest: +SKIP

load_problem(dataset, target, detections=None, intrinsics_from=None, cameras=None, imu="imu0")
    dataset          folder containing mav0/ (or mav0): imu0/data.csv, imu0/sensor.yaml
    target           Kalibr target yaml
    detections       folder with <cam>/detections.csv; default DATASET/mav0/<cam>/detections.csv
    intrinsics_from  folder whose mav0/<cam>/sensor.yaml have intrinsics and T_BS (a
                     calibrate-cameras output or a dataset); default DATASET itself. Its T_BS
                     give the fixed transforms between the cameras, never the answer.
    cameras          camera names, default every camera sensor of the dataset
Returns a dict (imu arrays, noise, target points, camera dicts) for calibrate().

calibrate(problem, progress=None, **options) -> CameraImuResult; options are the fields of
    _core.CameraImuOptions (spline_order, knot_spacing_s, bias_knot_spacing_s, max_time_offset_s,
    refine_camera_chain, imu_model, exact_reprojection, num_threads, ...). The result's `raw`
    dict (SI units) has per camera T_BS (4x4), T_BS_covariance (6x6, [rotation rad, translation
    m]), rotation_std_rad / translation_std_m (per body axis) and their totals, time_offset_s,
    time_offset_std_s, reprojection_rms_px, and the IMU residuals, biases, gravity, excitation and
    stage timings; `problems` (a quantity is not observable: the CLI exits 1) and `warnings` (the
    IMU model check) state how far to trust it. build_report gives the report.json content
    (degrees, mm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eurocalib import _core, _solver, geometry
from eurocalib.errors import InputError
from eurocalib.io import dataset
from eurocalib.util import amend_comment, mark_T_BS_estimated, mark_untrusted, resolve_mav0, save_figure, write_json

REPORT_VERSION = 1
OPTION_NAMES = [
    "spline_order", "knot_spacing_s", "bias_knot_spacing_s", "gravity_magnitude", "estimate_gravity_magnitude",
    "max_time_offset_s",
    "estimate_time_offset", "refine_camera_chain", "imu_model", "exact_reprojection", "min_corners_per_frame",
    "outlier_threshold_sigma", "max_iterations", "num_threads", "max_rotation_std_deg", "max_translation_std_mm",
    "max_time_offset_std_s", "min_rotation_excitation_rad_s", "imu_model_check_p_value", "imu_model_check_max_std",
    "max_target_scale_error",
]


def _camera_sensor(mav0: Path, name: str, what: str):
    path = mav0 / name / "sensor.yaml"
    if not path.is_file():
        raise InputError(f"{path}: no such file (expected the {what} of camera {name})")
    s = dataset.read_sensor_yaml(str(path))
    if s.sensor_type != "camera":
        raise InputError(f"{path}: sensor_type {s.sensor_type} (expected camera)")
    if len(s.intrinsics) != 4 or not s.distortion_coefficients or s.resolution is None:
        raise InputError(f"{path}: no intrinsics/distortion_coefficients/resolution (expected a calibrated "
                         f"camera; pass --intrinsics-from a calibrate-cameras output)")
    if len(s.distortion_coefficients) != 4:
        raise InputError(f"{path}: {len(s.distortion_coefficients)} distortion coefficients (expected 4)")
    return s, path


def check_intrinsics(src, cameras, intrinsics_from=None) -> None:
    """Before any long work: every camera of CAMERAS (None: all of SRC's) has the intrinsics
    load_problem will read, from INTRINSICS_FROM or else the input SRC (eurocalib.io.sources);
    InputError naming the file, or the option a bag (which has no intrinsics) needs."""
    if intrinsics_from is None and src.kind == "bag":
        raise InputError(f"{src.path}: a bag has no camera intrinsics (expected --intrinsics-from DIR: a "
                         "calibrate-cameras output or a calibrated dataset)")
    intr_mav0 = resolve_mav0(intrinsics_from) if intrinsics_from is not None else src.mav0
    for name in cameras if cameras is not None else src.sensors("camera"):
        _camera_sensor(intr_mav0, name, "intrinsics")


def load_problem(dataset_path, target, detections=None, intrinsics_from=None, cameras=None, imu="imu0",
                 imu_noise_from=None) -> dict:
    """Read everything calibrate() needs; InputError naming the file on any problem.

    imu_noise_from: the four noise densities to use instead of the dataset's own: a folder whose
    mav0/<imu>/sensor.yaml has them (an `eurocalib imu-noise` output, a dataset) or a Kalibr
    imu.yaml (eurocalib.io.sources.read_imu_noise)."""
    ds = dataset.open_dataset(dataset_path)
    mav0 = ds.mav0
    if imu not in ds.sensor_names():
        raise InputError(f"{mav0}: no sensor {imu!r} (sensors here: {', '.join(ds.sensor_names()) or 'none'})")
    imu_sensor = ds.sensor(imu)
    if imu_sensor.sensor_type != "imu" or (imu_sensor.imu_noise is None and imu_noise_from is None):
        raise InputError(f"{mav0 / imu / 'sensor.yaml'}: expected sensor_type imu with the four noise densities")
    table = ds.read_table(imu)
    if len(table["t_ns"]) < 100:
        raise InputError(f"{mav0 / imu / 'data.csv'}: {len(table['t_ns'])} samples (expected at least 100)")
    t_ns = np.asarray(table["t_ns"], dtype=np.int64)
    bad = np.nonzero(np.diff(t_ns) <= 0)[0]
    if len(bad):
        line = int(table["line"][bad[0] + 1])
        raise InputError(f"{mav0 / imu / 'data.csv'}:{line}: timestamp not after the previous one "
                         f"(expected strictly increasing)")
    n, noise_path = imu_sensor.imu_noise, mav0 / imu / "sensor.yaml"
    # --- imu-noise hook: an `eurocalib imu-noise` output, a dataset, or a Kalibr imu.yaml ---
    if imu_noise_from is not None:
        from eurocalib.io.sources import read_imu_noise

        n, noise_path = read_imu_noise(imu_noise_from, imu)
        imu_sensor.imu_noise = n  # OUT/mav0/<imu>/sensor.yaml then states the noise the solve used
    # --- end of the imu-noise hook ---
    noise = {k: float(getattr(n, k)) for k in ("gyroscope_noise_density", "gyroscope_random_walk",
                                               "accelerometer_noise_density", "accelerometer_random_walk")}
    for k, v in noise.items():
        if not (v > 0 and math.isfinite(v)):
            raise InputError(f"{noise_path}: {k} = {v} (expected a finite number > 0)")

    tgt = dataset.read_target_yaml(str(target))
    points = np.asarray(tgt.points(), dtype=float)

    if cameras is None:
        cameras = ds.sensor_names("camera")
    if not cameras:
        raise InputError(f"{mav0}: no camera sensors (expected mav0/cam*/sensor.yaml)")
    intr_mav0 = resolve_mav0(intrinsics_from) if intrinsics_from is not None else mav0
    cams = []
    for name in cameras:
        sensor, spath = _camera_sensor(intr_mav0, name, "intrinsics")
        det_path = (Path(detections) / name / "detections.csv") if detections is not None else (
            mav0 / name / "detections.csv")
        if not det_path.is_file():
            raise InputError(f"{det_path}: no such file (expected the target detections of {name}; "
                             f"run `eurocalib detect` or pass --detections DIR)")
        det = dataset.read_detections_csv(str(det_path))
        ids = np.asarray(det["corner_id"])
        if len(ids) and (ids.min() < 0 or ids.max() >= len(points)):
            raise InputError(f"{det_path}: corner_id {int(ids.max() if ids.max() >= len(points) else ids.min())} "
                             f"outside the target of {len(points)} points ({target})")
        cams.append({
            "name": name, "distortion_model": sensor.distortion_model,
            "width": int(sensor.resolution[0]), "height": int(sensor.resolution[1]),
            "params": list(sensor.intrinsics) + list(sensor.distortion_coefficients),
            "T_BS_given": np.asarray(sensor.T_BS, dtype=float), "sensor": sensor, "sensor_path": str(spath),
            "t_ns": np.asarray(det["t_ns"], dtype=np.int64), "corner_id": ids.astype(np.int32),
            "uv": np.asarray(det["uv"], dtype=float), "detections_path": str(det_path),
        })
    # The chain between the cameras (fixed unless refine_camera_chain): cam_i_from_cam0.
    T0 = cams[0]["T_BS_given"]
    for c in cams:
        c["cam_from_ref"] = np.linalg.inv(c["T_BS_given"]) @ T0
    return {"dataset": str(ds.root), "mav0": str(mav0), "imu_name": imu, "imu_sensor": imu_sensor,
            "imu_t_ns": t_ns, "imu_line": np.asarray(table["line"]),
            "gyro": np.asarray(table["values"][:, :3], dtype=float),
            "accel": np.asarray(table["values"][:, 3:6], dtype=float), "noise": noise,
            "target": str(target), "target_points": points, "cameras": cams,
            "intrinsics_from": str(intr_mav0), "imu_noise_from": str(noise_path)}


def make_options(**options) -> _core.CameraImuOptions:
    """The solver options; an option not given (or None) keeps CameraImuOptions' default (the IMU
    model: calibrated; "auto" solves again with scale-misalignment when the score test rejects it)."""
    unknown = [k for k in options if k not in OPTION_NAMES]
    if unknown:
        raise TypeError(f"unknown option {unknown[0]!r} (expected one of {', '.join(OPTION_NAMES)})")
    return _solver.set_options(_core.CameraImuOptions(), **options)


@dataclass
class CameraImuResult(_solver.SolverResult):
    """What calibrate() returns: the binding's dict (`raw`, SI units) with its trust (problems,
    warnings, usable, status) and the options the solve ran with."""

    options: dict

    @property
    def cameras(self) -> list:
        return self.raw["cameras"]

    @property
    def imu_model(self) -> str:
        """The model of the solution: "calibrated" or "scale-misalignment" (auto resolved)."""
        return self.raw["imu_model"]

    def imu_model_selection(self) -> dict:
        """What report.json states as imu_model_selection (data_specs/calibrate_imu_camera_report.md)."""
        r = self.raw
        tested = r["imu_model_score_dof"] > 0
        requested = self.options["imu_model"]
        if requested != "auto":
            reason = f"--imu-model {requested} given"
        elif r["target_scale_wrong"]:
            reason = "the target scale test failed (named in status_reason): the IMU model was not changed"
        elif r["imu_model_check_skipped"]:
            reason = r["imu_model_check"]
        elif r["imu_model"] == "scale-misalignment":
            reason = "the score test rejected the calibrated model (p < {:.0e})".format(
                self.options["imu_model_check_p_value"])
        else:
            reason = "the score test accepts the calibrated model"
        out = {"requested": requested, "chosen": r["imu_model"],
               "statistic": r["imu_model_score"] if tested else None,
               "statistic_white": r["imu_model_score_white"] if tested else None,
               "dof": r["imu_model_score_dof"] if tested else None,
               "p_value": r["imu_model_score_p_value"] if tested and not r["imu_model_check_skipped"] else None,
               "skipped": bool(not tested or r["imu_model_check_skipped"]),
               "weakest_term_std": r["imu_model_check_max_std"] if tested else None,
               "reason": reason, "calibrated_fit": None}
        if r["calibrated_fit_available"]:
            out["calibrated_fit"] = {
                "gyro_residual_rms_sigma": r["calibrated_fit_gyro_rms_sigma"],
                "accel_residual_rms_sigma": r["calibrated_fit_accel_rms_sigma"],
                "final_cost": r["calibrated_fit_cost"],
                "cameras": [{"name": c["name"], "T_BS": np.asarray(T).tolist(),
                             "difference_to_chosen_T_BS": _difference(np.asarray(T), np.asarray(c["T_BS"]))}
                            for c, T in zip(self.cameras, r["calibrated_fit_T_BS"])]}
        return out

    def target_scale_check(self) -> dict:
        r = self.raw
        return {"scale": r["target_scale"], "scale_std": r["target_scale_std"], "statistic": r["target_scale_score"],
                "dof": 1, "p_value": r["target_scale_p_value"], "wrong": bool(r["target_scale_wrong"]),
                "message": r["target_scale_check"]}

    def imu_model_check(self):
        """The calibrated model's score test for scale-misalignment terms (camera_imu.h) as
        report.json states it, or None when it did not run (the scale-misalignment model)."""
        r = self.raw
        if r["imu_model_score_dof"] == 0:
            return None
        return {"test": "score test of gyroscope/accelerometer scale-misalignment at identity",
                "statistic": r["imu_model_score"], "statistic_white": r["imu_model_score_white"],
                "dof": r["imu_model_score_dof"],
                "p_value": r["imu_model_score_p_value"], "misspecified": bool(r["imu_model_misspecified"]),
                "message": r["imu_model_check"]}


def calibrate(problem: dict, progress=None, held: dict | None = None, **options) -> CameraImuResult:
    """Run the solver on a load_problem() dict (see the module docstring). progress: optional
    callable given a dict per stage start and Ceres iteration (_solver.call). held: calibration
    values held constant instead of estimated (_core.CameraImuHeldCalibration): any of T_BS (one
    4x4 per camera), time_offset_s (one per camera), gyro_matrix and accel_matrix (3x3, with
    imu_model scale-misalignment), steps (default False; True: each camera's held_step, the
    Gauss-Newton step to what the data support, at the cost of one more marginalisation); the
    trajectory, biases and gravity are still estimated."""
    opts = make_options(**options)
    if held:
        h = _core.CameraImuHeldCalibration()
        if held.get("T_BS") is not None:
            h.T_BS = [np.asarray(T, dtype=float) for T in held["T_BS"]]
        if held.get("time_offset_s") is not None:
            h.time_offset_s = [float(v) for v in held["time_offset_s"]]
        if held.get("gyro_matrix") is not None or held.get("accel_matrix") is not None:
            h.imu_matrices = True
            h.gyro_matrix = np.asarray(held.get("gyro_matrix", np.eye(3)), dtype=float)
            h.accel_matrix = np.asarray(held.get("accel_matrix", np.eye(3)), dtype=float)
        h.steps = bool(held.get("steps", False))
        opts.held = h
        _solver.set_options(opts)  # Check() the held values
    cams = [{k: c[k] for k in ("name", "distortion_model", "width", "height", "params", "cam_from_ref",
                               "t_ns", "corner_id", "uv")} for c in problem["cameras"]]
    noise = _core.ImuNoise()
    for k, v in problem["noise"].items():
        setattr(noise, k, v)
    raw = _solver.call(_core.calibrate_camera_imu, problem["imu_t_ns"], problem["gyro"], problem["accel"], noise,
                       problem["target_points"], cams, opts, progress=progress)
    return CameraImuResult(raw=raw, options={k: getattr(opts, k) for k in OPTION_NAMES})


def _solver_std_note(c: dict) -> str:
    """One camera's standard deviations in a sentence for the calibration files' comments: the
    stated ones (robust to time-correlated residuals) and, beside them, the white-noise ones."""
    def axes(v, scale):
        return " ".join(f"{scale * x:.3g}" for x in v)

    return (f"std (correlation-robust) t_BS [{axes(c['translation_std_m'], 1e3)}] mm, rotation about body x y z "
            f"[{axes(c['rotation_std_rad'], math.degrees(1))}] deg, time offset {1e3 * c['time_offset_std_s']:.3g} ms; "
            f"if the residuals were white: t_BS [{axes(c['translation_std_white_m'], 1e3)}] mm, rotation "
            f"[{axes(c['rotation_std_white_rad'], math.degrees(1))}] deg, time offset "
            f"{1e3 * c['time_offset_std_white_s']:.3g} ms")


def gravity_note(r: dict) -> str:
    """|g| of a solve in a sentence for the calibration files' comments: the estimate with its std
    (the correlation-robust one, and the white one beside it), or the value it was held at."""
    if r["gravity_magnitude_estimated"]:
        return (f"gravity magnitude estimated by calibrate-imu-camera: {r['gravity_magnitude']:.5f} +- "
                f"{r['gravity_magnitude_std']:.2g} m/s^2 (correlation-robust std; white "
                f"{r['gravity_magnitude_std_white']:.2g})")
    return f"gravity magnitude held at {r['gravity_magnitude']:.5f} m/s^2 by calibrate-imu-camera (--hold-gravity)"


def _difference(T: np.ndarray, T_ref: np.ndarray) -> dict:
    return {"rotation_deg": geometry.rotation_difference_deg(T[:3, :3], T_ref[:3, :3]),
            "translation_mm": 1e3 * float(np.linalg.norm(T[:3, 3] - T_ref[:3, 3]))}


def _camera_report(c: dict, T_BS_given: np.ndarray) -> dict:
    T = np.asarray(c["T_BS"])
    return {
        "name": c["name"],
        "T_BS": T.tolist(),
        "rotation_std_deg": math.degrees(c["rotation_std_total_rad"]),
        "translation_std_mm": 1e3 * c["translation_std_total_m"],
        "rotation_axis_std_deg": [math.degrees(v) for v in c["rotation_std_rad"]],
        "translation_axis_std_mm": [1e3 * v for v in c["translation_std_m"]],
        "rotation_std_white_deg": math.degrees(c["rotation_std_total_white_rad"]),
        "translation_std_white_mm": 1e3 * c["translation_std_total_white_m"],
        "rotation_axis_std_white_deg": [math.degrees(v) for v in c["rotation_std_white_rad"]],
        "translation_axis_std_white_mm": [1e3 * v for v in c["translation_std_white_m"]],
        "time_offset_s": c["time_offset_s"],
        "time_offset_std_s": c["time_offset_std_s"],
        "time_offset_std_white_s": c["time_offset_std_white_s"],
        "residual_autocorrelation": c["residual_autocorrelation"],
        "time_offset_initial_s": c["time_offset_initial_s"],
        "time_offset_correlation": c["time_offset_correlation"],
        "reprojection_rms_px": c["reprojection_rms_px"],
        "pixel_sigma_px": c["pixel_sigma_px"],
        "variance_scale": c["variance_scale"],
        "num_frames": c["num_frames"],
        "num_frames_rejected": c["num_frames_rejected"],
        "num_corners": c["num_corners"],
        "num_outlier_corners": c["num_outliers"],
        "difference_to_input_T_BS": _difference(T, T_BS_given),
    }


def build_report(problem: dict, result: CameraImuResult) -> dict:
    """The report.json content (data_specs/calibrate_imu_camera_report.md): the result in the units
    people read (degrees, mm)."""
    r = result.raw
    return {
        "format": "eurocalib-calibrate-imu-camera-report",
        "version": REPORT_VERSION,
        "status": result.status,
        "status_reason": result.status_reason,
        "dataset": problem["dataset"],
        "target": problem["target"],
        "intrinsics_from": problem["intrinsics_from"],
        "time_convention": "t_body = t_cam + time_offset_s (Kalibr: t_imu = t_cam + timeshift_cam_imu)",
        "cameras": [_camera_report(c, p["T_BS_given"]) for c, p in zip(result.cameras, problem["cameras"])],
        "imu_model": result.imu_model,
        "imu_model_selection": result.imu_model_selection(),
        "target_scale_check": result.target_scale_check(),
        "imu": {
            "name": problem["imu_name"],
            "gyro_sigma_rad_s": r["gyro_sigma"],
            "accel_sigma_m_s2": r["accel_sigma"],
            "gyro_residual_rms_sigma": r["gyro_rms_sigma"],
            "accel_residual_rms_sigma": r["accel_rms_sigma"],
            "gyro_bias_mean_rad_s": list(r["gyro_bias_mean"]),
            "accel_bias_mean_m_s2": list(r["accel_bias_mean"]),
            "gravity_in_target_m_s2": list(r["gravity_in_target"]),
            "gravity_direction_std_deg": [math.degrees(v) for v in r["gravity_direction_std_rad"]],
            "gravity_direction_std_white_deg": [math.degrees(v) for v in r["gravity_direction_std_white_rad"]],
            "gravity_magnitude_m_s2": r["gravity_magnitude"],
            "gravity_magnitude_estimated": bool(r["gravity_magnitude_estimated"]),
            "gravity_magnitude_std_m_s2": r["gravity_magnitude_std"] if r["gravity_magnitude_estimated"] else None,
            "gravity_magnitude_std_white_m_s2": (r["gravity_magnitude_std_white"]
                                                 if r["gravity_magnitude_estimated"] else None),
            "model": result.imu_model,
            "gyro_matrix": np.asarray(r["gyro_matrix"]).tolist(),
            "gyro_matrix_std": np.asarray(r["gyro_matrix_std"]).tolist(),
            "accel_matrix": np.asarray(r["accel_matrix"]).tolist(),
            "accel_matrix_std": np.asarray(r["accel_matrix_std"]).tolist(),
            "gyro_matrix_std_white": np.asarray(r["gyro_matrix_std_white"]).tolist(),
            "accel_matrix_std_white": np.asarray(r["accel_matrix_std_white"]).tolist(),
            "model_check": result.imu_model_check(),
        },
        "residual_correlation": {"bandwidth_s": r["covariance_bandwidth_s"], "gyro": r["gyro_residual_autocorrelation"],
                                 "accel": r["accel_residual_autocorrelation"],
                                 **{c["name"]: c["residual_autocorrelation"] for c in result.cameras}},
        "excitation": {
            "rotation_rms_rad_s": list(r["rotation_excitation_rad_s"]),
            "acceleration_rms_m_s2": list(r["acceleration_excitation_m_s2"]),
        },
        "variance_scales": {"gyro": r["gyro_variance_scale"], "accel": r["accel_variance_scale"],
                            **{c["name"]: c["variance_scale"] for c in result.cameras}},
        "solver": {
            "options": result.options,
            "spline_start_s": r["spline_start_s"],
            "spline_end_s": r["spline_end_s"],
            "num_pose_knots": r["num_pose_knots"],
            "num_bias_knots": r["num_bias_knots"],
            "num_iterations": r["num_iterations"],
            "final_cost": r["final_cost"],
            "stage_seconds": {name: sec for name, sec in r["stage_seconds"]},
        },
    }


def _per_axis_figure(plt, title: str, unit: str, draw):
    """Three rows over time, one per body axis; draw(ax, i) plots axis i."""
    fig, ax = plt.subplots(3, 1, sharex=True, figsize=(10, 7))
    for i, a in enumerate(ax):
        draw(a, i)
        a.set_ylabel(f"{'xyz'[i]} [{unit}]")
    ax[0].set_title(title)
    ax[-1].set_xlabel("time since first IMU sample [s]")
    return fig, ax


def _plots(out: Path, r: dict, cameras: list) -> list:
    """Per IMU sensor: measured vs predicted, and residuals with the +-3 sigma noise bounds; the
    biases; each camera's reprojection residuals. [(path, caption)], the figures drawn on every
    core (util.forked_map: matplotlib holds the GIL, so threads would not overlap them)."""
    import functools

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from eurocalib.report.camera_imu import reprojection_figure
    from eurocalib.util import forked_map

    t = np.asarray(r["imu_t_s"])

    def per_axis(kind, unit, sig, residuals):
        meas, pred = np.asarray(r[f"{kind}_measured"]), np.asarray(r[f"{kind}_predicted"])

        def measured_and_predicted(a, i):
            a.plot(t, meas[:, i], lw=0.6, label="measured")
            a.plot(t, pred[:, i], lw=0.6, label="predicted")

        def residual(a, i):
            a.plot(t, meas[:, i] - pred[:, i], ".", ms=1)
            a.axhline(3 * sig, color="r", lw=0.8)
            a.axhline(-3 * sig, color="r", lw=0.8)

        if residuals:
            fig, _ = _per_axis_figure(plt, f"{kind} residuals and the +-3 sigma noise bounds (sigma = {sig:.3g} {unit})",
                                      unit, residual)
            p, caption = out / f"{kind}_residuals.png", f"{kind} residuals vs +-3 sigma"
        else:
            what = "angular velocity" if kind == "gyro" else "acceleration"
            fig, ax = _per_axis_figure(plt, f"{what}: measured vs predicted (body frame)", unit, measured_and_predicted)
            ax[0].legend(loc="upper right")
            p, caption = out / f"{kind}_measured_vs_predicted.png", f"{kind}: measured vs predicted"
        save_figure(fig, p)
        return p, caption

    def biases():
        fig, ax = plt.subplots(2, 1, sharex=True, figsize=(10, 6))
        for a, kind, unit in ((ax[0], "gyro", "rad/s"), (ax[1], "accel", "m/s^2")):
            b = np.asarray(r[f"{kind}_bias"])
            for i in range(3):
                a.plot(t, b[:, i], label="xyz"[i])
            a.set_ylabel(f"{kind} bias [{unit}]")
            a.legend(loc="upper right")
        ax[0].set_title("bias estimates")
        ax[-1].set_xlabel("time since first IMU sample [s]")
        p = out / "biases.png"
        save_figure(fig, p)
        return p, "bias estimates over time"

    def reprojection(c):
        p = out / f"reprojection_{c['name']}.png"
        reprojection_figure(plt, c, f"{c['name']} reprojection residuals", p)
        return p, f"{c['name']} reprojection residuals"

    tasks = [functools.partial(per_axis, kind, unit, sig, residuals)
             for kind, unit, sig in (("gyro", "rad/s", r["gyro_sigma"]), ("accel", "m/s^2", r["accel_sigma"]))
             for residuals in (False, True)]
    tasks += [biases] + [functools.partial(reprojection, c) for c in cameras]
    return forked_map(lambda draw: draw(), tasks)


IMU_INTRINSICS_KEYS = ("imu_model", "gyroscope_matrix", "accelerometer_matrix")


def _imu_sensor_with_intrinsics(sensor, result: CameraImuResult):
    """The IMU's sensor.yaml with the solution's intrinsics (data_specs/sensor_yaml.md: imu_model,
    gyroscope_matrix M_g and accelerometer_matrix M_a, 9 numbers row-major each;
    w_raw = M_g w + b_g, a_raw = M_a a + b_a in the body frame)."""
    from eurocalib.io import formats

    extra = [(k, v) for k, v in sensor.extra if k not in IMU_INTRINSICS_KEYS]
    extra += [("imu_model", result.imu_model),
              ("gyroscope_matrix", formats.yaml_flow(np.asarray(result.raw["gyro_matrix"]).ravel())),
              ("accelerometer_matrix", formats.yaml_flow(np.asarray(result.raw["accel_matrix"]).ravel()))]
    sensor.extra = extra
    return sensor


def correct_imu(gyro, accel, gyro_matrix, accel_matrix, gyro_bias=None, accel_bias=None):
    """Raw samples (N x 3) corrected by IMU intrinsics (data_specs/sensor_yaml.md):
    w = M_g^-1 (w_raw - b_g), f = M_a^-1 (a_raw - b_a) (biases default to zero)."""
    bg = 0.0 if gyro_bias is None else np.asarray(gyro_bias)
    ba = 0.0 if accel_bias is None else np.asarray(accel_bias)
    w = np.linalg.solve(np.asarray(gyro_matrix, float), (np.asarray(gyro, float) - bg).T).T
    f = np.linalg.solve(np.asarray(accel_matrix, float), (np.asarray(accel, float) - ba).T).T
    return w, f


def read_imu_intrinsics(path) -> dict:
    """gyroscope_matrix and accelerometer_matrix (3x3) and imu_model of an IMU sensor.yaml that
    calibrate-imu-camera wrote; InputError naming the file when they are missing or malformed."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file (expected the IMU sensor.yaml of a calibrate-imu-camera output)")
    s = dataset.read_sensor_yaml(str(path))
    keys = dict(s.extra)
    missing = [k for k in IMU_INTRINSICS_KEYS if k not in keys]
    if missing:
        raise InputError(f"{path}: no {', '.join(missing)} (expected the IMU intrinsics a calibrate-imu-camera "
                         f"output writes)")
    out = {"imu_model": yaml.safe_load(keys["imu_model"]), "path": str(path)}
    for k in ("gyroscope_matrix", "accelerometer_matrix"):
        v = yaml.safe_load(keys[k])
        if not (isinstance(v, list) and len(v) == 9 and all(isinstance(x, (int, float)) for x in v)):
            raise InputError(f"{path}: {k} is {keys[k]} (expected 9 numbers, row-major)")
        M = np.asarray(v, dtype=float).reshape(3, 3)
        if not np.all(np.isfinite(M)) or not abs(np.linalg.det(M) - 1.0) < 0.5:
            raise InputError(f"{path}: {k} {M.tolist()} is not a plausible scale-misalignment matrix "
                             f"(expected close to identity)")
        out[k] = M
    return out


def cross_validated_std_note(report: dict, name: str) -> str | None:
    """A camera's stds in a line for its calibration files, when cross-validation checked them
    (then they are the report's: widened where the halves disagreed); None otherwise."""
    if "cross_validation" not in report:
        return None
    c = next(c for c in report["cameras"] if c["name"] == name)
    how = "widened to the halves' spread" if c.get("std_source") == "cross-validated" else "the halves agree"
    return (f"{name} std cross-validated over halves, {how}: translation "
            f"{' '.join(f'{v:.3f}' for v in c['translation_axis_std_mm'])} mm, rotation "
            f"{' '.join(f'{v:.4f}' for v in c['rotation_axis_std_deg'])} deg (body x y z), time offset "
            f"{1e3 * c['time_offset_std_s']:.4f} ms")


def write_outputs(out, problem: dict, result: CameraImuResult, report: dict | None = None,
                  plots: bool = True, recording=()) -> dict:
    """OUT/mav0/<cam>/sensor.yaml, OUT/mav0/<imu>/sensor.yaml, OUT/camchain-imucam.yaml,
    OUT/report.json, plots and OUT/report.html (recording: the streams of its Recording table,
    io.sources' recording_streams). Returns the report dict."""
    from eurocalib.io import formats
    from eurocalib.report import camera_imu as camera_imu_report

    out = Path(out)
    report = report or build_report(problem, result)
    for c, p in zip(result.cameras, problem["cameras"]):
        s = p["sensor"]
        s.T_BS = np.asarray(c["T_BS"])
        s.time_offset_s = float(c["time_offset_s"])
        mark_T_BS_estimated(s, "T_BS and time_offset_s estimated by eurocalib calibrate-imu-camera; "
                            + _solver_std_note(c))
        note = cross_validated_std_note(report, c["name"])
        if note:
            amend_comment(s, "cross-validated over halves", note)
        d = out / "mav0" / c["name"]
        d.mkdir(parents=True, exist_ok=True)
        dataset.write_sensor_yaml(str(d / "sensor.yaml"), s)
    d = out / "mav0" / problem["imu_name"]
    d.mkdir(parents=True, exist_ok=True)
    imu = _imu_sensor_with_intrinsics(problem["imu_sensor"], result)
    amend_comment(imu, "gravity magnitude", gravity_note(result.raw))
    dataset.write_sensor_yaml(str(d / "sensor.yaml"), imu)
    formats.write_kalibr_imu_chain(
        out / "kalibr_imu_chain.yaml", problem["noise"], imu.rate_hz, result.raw["gyro_matrix"],
        result.raw["accel_matrix"], rostopic=f"/{problem['imu_name']}",
        comment=f"eurocalib calibrate-imu-camera, IMU model {result.imu_model} (identity matrices: calibrated).\n"
                "OpenVINS' kalibr model: w_m = Tw R_IMUtoGYRO w + b_g, a_m = Ta R_IMUtoACC a + b_a, the IMU frame\n"
                "that of every T_BS / T_cam_imu of this calibration (data_specs/sensor_yaml.md).")
    formats.write_kalibr_camchain(out / "camchain-imucam.yaml", [
        {"name": c["name"], "distortion_model": p["distortion_model"], "intrinsics": p["params"][:4],
         "distortion": p["params"][4:], "resolution": [p["width"], p["height"]], "T_BS": np.asarray(c["T_BS"]),
         "time_offset_s": float(c["time_offset_s"])}
        for c, p in zip(result.cameras, problem["cameras"])], imucam=True,
        comment="\n".join([f"{c['name']}: {_solver_std_note(c)}" for c in result.cameras] + [gravity_note(result.raw)]
                          + [n for n in (cross_validated_std_note(report, c["name"]) for c in result.cameras) if n]))
    if result.problems:  # an untrusted result says so in its calibration files too
        mark_untrusted(out, result.problems)
    report.setdefault("motion_advice", camera_imu_report.motion_advice(report))
    write_json(out / "report.json", report)
    images = _plots(out, result.raw, result.cameras) if plots else []
    camera_imu_report.write_html(out, report, images, recording=recording)
    return report
