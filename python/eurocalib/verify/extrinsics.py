"""Camera-IMU checks of a given calibration: each camera's T_BS and time offset, by the score test
at the given values (camera_imu.calibrate with the calibration held, data_specs/verify.md).

The camera-IMU solver is run with every camera's T_BS and time offset held at the given values
(refine_camera_chain: each camera its own T_BS, so the stereo extrinsics are tested too) and only
the trajectory, biases and gravity free. At those values it reports, per camera, the Gauss-Newton
step delta from the given values to what the data support (camera_imu.h, held_step: -S^+ g, the
score g turned into parameter units). The variance of that score is not taken from the same
solve: there a wrong given value makes the residuals large and smoothly wrong, and the variance
scales and the Newey-West middle term, estimated from those residuals, grow with the very error
tested (a 2 mm lever arm inflated the camera's variance 36 times in simulation and hid itself).
It is taken from a second held solve at the supported values (given moved by delta), whose
residuals are those of the data's own fit: P, the robust covariance there. Then
X_A = delta_A^T P_AA^+ delta_A for a group A (a camera's T_BS, 6 dof, or its offset, 1 dof), chi^2
on dim A when the given value is right (delta is then within the noise and both solves agree).
The supported value is one Gauss-Newton step from the given one: exact for the near-linear
differences the test is about (millimetres, tenths of a degree, milliseconds); a given value
degrees off is rejected all the same, its supported value then only a first step.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from eurocalib import geometry
from eurocalib.verify.stats import check, quadratic_form, sigmas

ROTATION_LIMIT_DEG = 0.5  # a T_BS whose rotation std exceeds this is not excited (CameraImuOptions)
TRANSLATION_LIMIT_MM = 10.0
TIME_OFFSET_LIMIT_S = 0.002
EFFECT_RANGES_M = (1.0, 5.0)
MAX_EFFECT_FRAMES = 60  # frames whose corners measure the reprojection effect (evenly spaced)


def held_problem(dataset, cameras: dict, target, detections, imu: str, imu_noise_from=None) -> dict:
    """camera_imu.load_problem of DATASET with the given cameras' intrinsics (name -> formats.Camera):
    they are written to a temporary mav0 so that any calibration kind (folder, camchain) serves."""
    from eurocalib import camera_imu
    from eurocalib.io.formats import format_sensor_yaml_camera

    with tempfile.TemporaryDirectory(prefix="eurocalib-verify-") as tmp:
        for name, cam in cameras.items():
            d = Path(tmp) / "mav0" / name
            d.mkdir(parents=True)
            (d / "sensor.yaml").write_text(format_sensor_yaml_camera(cam))
        problem = camera_imu.load_problem(dataset, target, detections=detections, intrinsics_from=tmp,
                                          cameras=list(cameras), imu=imu, imu_noise_from=imu_noise_from)
    for c in problem["cameras"]:
        c["sensor_path"] = None  # the temporary file is gone; the calibration names its source
    return problem


def held_solve(problem: dict, held_cams: dict, steps: bool = True, **options):
    """The solve with every camera's T_BS and offset held at the values of HELD_CAMS (name ->
    Camera; a missing offset is EuRoC's claim: zero, "spatio-temporally aligned"); steps: report
    the Gauss-Newton step from them (camera_imu.h held_step)."""
    from eurocalib import camera_imu

    held = {"T_BS": [np.asarray(held_cams[c["name"]].T_BS, float) for c in problem["cameras"]],
            "time_offset_s": [float(held_cams[c["name"]].time_offset_s or 0.0) for c in problem["cameras"]],
            "steps": steps}
    options = dict(options, refine_camera_chain=True)
    return camera_imu.calibrate(problem, held=held, **options)


def _moved(cam, c: dict):
    """CAM with the T_BS and offset of a held solve's camera result C moved by its step."""
    import dataclasses

    d = np.array(c["held_step"], dtype=float)  # a writable copy of the binding's array
    T = np.asarray(cam.T_BS, float)
    T_new = geometry.make_T(geometry.rotvec_to_rot(d[:3]) @ T[:3, :3], T[:3, 3] + d[3:])
    return dataclasses.replace(cam, T_BS=T_new,
                               time_offset_s=float(cam.time_offset_s or 0.0) + float(c["held_time_offset_step_s"]))


def score_and_variance(problem: dict, cameras: dict, **options) -> tuple:
    """The held solve at the given values (its result: the residuals the plots show) and the held
    solve at the supported values (given moved by one Gauss-Newton step), whose robust covariance
    is the variance of the test: (at_given, at_supported, name -> {delta [6] (rotation vector,
    translation m), offset_delta s})."""
    at_given = held_solve(problem, cameras, steps=True, **options)
    supported = {c["name"]: _moved(cameras[c["name"]], c) for c in at_given.cameras}
    at_supported = held_solve(problem, supported, steps=False, **options)
    steps = {}
    for c in at_given.cameras:
        name = c["name"]
        steps[name] = {"delta": np.array(c["held_step"], dtype=float),
                       "offset_delta": float(c["held_time_offset_step_s"])}
    return at_given, at_supported, steps


def _camera_points(cam, problem_cam: dict, points: np.ndarray) -> list:
    """Per sampled frame, the observed corners as points in the camera (target pose by PnP with
    the given intrinsics): the depths at which a T_BS difference is seen."""
    from eurocalib.compare.projection import solve_target_pose

    t = problem_cam["t_ns"]
    stamps = np.unique(t)
    if len(stamps) > MAX_EFFECT_FRAMES:
        stamps = stamps[np.linspace(0, len(stamps) - 1, MAX_EFFECT_FRAMES).round().astype(int)]
    model = cam.core_model()
    out = []
    for s in stamps:
        sel = t == s
        if sel.sum() < 8:
            continue
        pts = points[problem_cam["corner_id"][sel]]
        pose = solve_target_pose(cam, pts, problem_cam["uv"][sel], model)
        if pose is not None:
            T = pose[0]
            out.append(pts @ T[:3, :3].T + T[:3, 3])
    return out


def reprojection_effect_px(cam, X_frames: list, cam_from_cam_new: np.ndarray) -> dict:
    """How far the observed corners move (px) when the camera is moved by cam_from_cam_new with
    the body trajectory fixed: |pi(T^-1 X) - pi(X)| per corner, median / p95 / max."""
    model = cam.core_model()
    T = geometry.invert_T(cam_from_cam_new)
    d = []
    for X in X_frames:
        a, ok_a = model.project(X)
        b, ok_b = model.project(X @ T[:3, :3].T + T[:3, 3])
        ok = ok_a & ok_b
        d.append(np.linalg.norm(a[ok] - b[ok], axis=1))
    d = np.concatenate(d) if d else np.zeros(0)
    if not len(d):
        return {"reprojection_px_median": None, "reprojection_px_p95": None, "reprojection_px_max": None,
                "corners": 0}
    return {"reprojection_px_median": float(np.median(d)), "reprojection_px_p95": float(np.percentile(d, 95)),
            "reprojection_px_max": float(d.max()), "corners": int(len(d))}


def position_effect_mm(T_given: np.ndarray, T_other: np.ndarray) -> dict:
    """Where a point on the camera's optical axis at 1 m and 5 m lands in the body frame by one
    T_BS against the other: |T_a X - T_b X| in mm."""
    out = {}
    for r in EFFECT_RANGES_M:
        X = np.array([0.0, 0.0, r, 1.0])
        out[f"position_mm_at_{r:g}m"] = 1e3 * float(np.linalg.norm((T_given @ X - T_other @ X)[:3]))
    return out


def motion_effect_px(cam, T_BS: np.ndarray, gyro: np.ndarray, dt_s: float) -> dict:
    """An offset error dt shifts each corner by its image velocity times dt; rotation dominates the
    image motion of a target at calibration range: |v| ~ f |w_perp|, w_perp the recorded angular
    rate in the camera frame across the optical axis. p95 and max over the IMU samples."""
    w_cam = np.asarray(gyro, float) @ np.asarray(T_BS, float)[:3, :3]  # R_BS^T w_B, row-wise
    f = 0.5 * (cam.intrinsics[0] + cam.intrinsics[1])
    px = f * np.linalg.norm(w_cam[:, :2], axis=1) * abs(dt_s)
    return {"motion_px_p95": float(np.percentile(px, 95)), "motion_px_max": float(px.max()),
            "angular_rate_p95_rad_s": float(np.percentile(np.linalg.norm(w_cam[:, :2], axis=1), 95))}


def _T_BS_check(name, cam, c: dict, step: dict, X_frames: list) -> dict:
    T_given = np.asarray(cam.T_BS, float)
    delta = step["delta"]
    P = np.array(c["T_BS_covariance"], dtype=float)
    rot_std_deg = math.degrees(float(np.sqrt(np.trace(P[:3, :3]))))
    trans_std_mm = 1e3 * float(np.sqrt(np.trace(P[3:, 3:])))
    T_est = geometry.make_T(geometry.rotvec_to_rot(delta[:3]) @ T_given[:3, :3], T_given[:3, 3] + delta[3:])
    std = np.sqrt(np.diag(P))
    n_sigma = sigmas(delta, std)
    diff = {"rotation_deg": math.degrees(float(np.linalg.norm(delta[:3]))),
            "translation_mm": 1e3 * float(np.linalg.norm(delta[3:])),
            "rotation_axis_deg": np.degrees(delta[:3]).tolist(), "translation_axis_mm": (1e3 * delta[3:]).tolist(),
            "n_sigma": n_sigma, "n_sigma_max": max((abs(v) for v in n_sigma if v is not None), default=None),
            "sign": "supported minus given, body axes (rotation: R_supported = Exp(d) R_given)"}
    effect = {**reprojection_effect_px(cam, X_frames, geometry.invert_T(T_given) @ T_est),
              **position_effect_mm(T_given, T_est)}
    supported = {"T_BS": T_est.tolist(), "rotation_axis_std_deg": np.degrees(std[:3]).tolist(),
                 "translation_axis_std_mm": (1e3 * std[3:]).tolist()}
    test = "robust score test at the given T_BS (held solves, variance at the supported value)"
    if not (rot_std_deg <= ROTATION_LIMIT_DEG and trans_std_mm <= TRANSLATION_LIMIT_MM):
        return check(name, "T_BS", test=test, difference=diff, effect=effect, given=T_given.tolist(),
                     supported=supported,
                     reason=f"not excited: the data determine T_BS to {rot_std_deg:.3g} deg / {trans_std_mm:.3g} mm "
                            f"(limits {ROTATION_LIMIT_DEG} deg, {TRANSLATION_LIMIT_MM} mm)")
    x, dof = quadratic_form(delta, P)
    return check(name, "T_BS", test=test, statistic=x, dof=dof, difference=diff, effect=effect,
                 given=T_given.tolist(), supported=supported)


def _offset_check(name, cam, c: dict, step: dict, gyro) -> dict:
    given = float(cam.time_offset_s or 0.0)
    d, std = step["offset_delta"], float(c["time_offset_std_s"])
    diff = {"time_offset_ms": 1e3 * d, "n_sigma": sigmas([d], [std]),
            "n_sigma_max": abs(d) / std if std > 0 else None,
            "sign": "supported minus given"}
    effect = motion_effect_px(cam, cam.T_BS, gyro, d)
    supported = {"time_offset_s": given + d, "time_offset_std_s": std}
    test = "robust score test at the given offset (held solves, variance at the supported value)"
    g = {"time_offset_s": given, "stated": cam.time_offset_s is not None}
    if not (std <= TIME_OFFSET_LIMIT_S):
        return check(name, "time_offset", test=test, difference=diff, effect=effect, given=g, supported=supported,
                     reason=f"not excited: the data determine the offset to {1e3 * std:.3g} ms "
                            f"(limit {1e3 * TIME_OFFSET_LIMIT_S:g} ms)")
    return check(name, "time_offset", test=test, statistic=(d / std) ** 2, dof=1, difference=diff, effect=effect,
                 given=g, supported=supported)


def checks(problem: dict, cameras: dict, at_supported, steps: dict) -> list:
    """The T_BS and time-offset check of every camera (score_and_variance's results)."""
    out = []
    for pc, c in zip(problem["cameras"], at_supported.cameras):
        name = c["name"]
        cam = cameras[name]
        if c["num_frames"] == 0:
            for p in ("T_BS", "time_offset"):
                out.append(check(name, p, test="score test at the given value",
                                 reason="no observations: no frame of the target overlaps the IMU"))
            continue
        X = _camera_points(cam, pc, problem["target_points"])
        out.append(_T_BS_check(name, cam, c, steps[name], X))
        out.append(_offset_check(name, cam, c, steps[name], problem["gyro"]))
    return out
