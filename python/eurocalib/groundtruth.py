"""Ground-truth alignment in space and time (EuRoC paper, section 5.2; `eurocalib align-groundtruth`).

SYNOPSIS

    >>> from eurocalib import groundtruth
    >>> r = groundtruth.align("../shared/data/euroc/V2_03_difficult", sensor="vicon0")  # doctest: +SKIP
    >>> round(groundtruth.offset_at(r, r["offset_reference_ns"]), 3)                  # doctest: +SKIP
    0.2
    >>> r["T_BS"].shape, r["groundtruth"].shape                                        # doctest: +SKIP
    ((4, 4), (22981, 16))
    >>> cmp = groundtruth.compare_groundtruth(r["state_t_ns"], r["groundtruth"],
    ...                                       ref_t_ns, ref_values)                     # doctest: +SKIP

The estimator (C++, calib/solvers/groundtruth_alignment.h) is a batch nonlinear least-squares
smoother over one body state per IMU sample, the marker (pose tracker) or prism (position tracker)
extrinsics T_BS, gravity in the tracker frame and the tracker clock offset
`t_imu = t_sensor + offset(t_sensor)` (constant, linear drift, or piecewise linear). Outputs and
the report are described in data_specs/align_groundtruth_report.md.
"""

from __future__ import annotations

import os

import numpy as np

from eurocalib.errors import InputError

OFFSET_MODELS = ("constant", "linear", "piecewise-linear")
TRACKER_TYPES = ("pose", "position")


def _read_inputs(ds, sensor: str, imu: str):
    s = ds.sensor(sensor)
    if s.sensor_type not in TRACKER_TYPES:
        raise InputError(f"{ds.mav0 / sensor / 'sensor.yaml'}: sensor_type {s.sensor_type!r} "
                         f"(expected pose or position for a tracker)")
    i = ds.sensor(imu)
    if i.sensor_type != "imu":
        raise InputError(f"{ds.mav0 / imu / 'sensor.yaml'}: sensor_type {i.sensor_type!r} (expected imu)")
    if i.imu_noise is None:
        raise InputError(f"{ds.mav0 / imu / 'sensor.yaml'}: no noise model (expected gyroscope_noise_density, "
                         "gyroscope_random_walk, accelerometer_noise_density, accelerometer_random_walk)")
    imu_table = ds.read_table(imu)
    trk_table = ds.read_table(sensor)
    if len(imu_table["t_ns"]) < 100:
        raise InputError(f"{ds.mav0 / imu / 'data.csv'}: {len(imu_table['t_ns'])} rows (expected at least 100)")
    if len(trk_table["t_ns"]) < 10:
        raise InputError(f"{ds.mav0 / sensor / 'data.csv'}: {len(trk_table['t_ns'])} rows (expected at least 10)")
    bad = np.nonzero(np.diff(imu_table["t_ns"]) <= 0)[0]
    if bad.size:
        line = int(imu_table["line"][bad[0] + 1])
        raise InputError(f"{ds.mav0 / imu / 'data.csv'}:{line}: timestamp not after the previous row "
                         "(expected strictly increasing IMU stamps)")
    if s.sensor_type == "pose":
        n = np.linalg.norm(trk_table["values"][:, 3:7], axis=1)
        badq = np.nonzero(~((n > 0.5) & (n < 1.5)))[0]
        if badq.size:
            line = int(trk_table["line"][badq[0]])
            raise InputError(f"{ds.mav0 / sensor / 'data.csv'}:{line}: quaternion norm {n[badq[0]]:.3g} "
                             "(expected a unit quaternion)")
    return s, i, imu_table, trk_table


def align(dataset, *, sensor: str = "vicon0", imu: str = "imu0", offset_model: str = "linear",
          knot_spacing_s: float = 10.0, search_range_s: float = 2.0, smoothing_s: float = 0.02,
          gravity: float = 9.80655, outlier_threshold: float = 5.0, max_iterations: int = 30,
          threads: int = 1) -> dict:
    """Align the tracker SENSOR of DATASET with its IMU; returns the solver's result dict.

    dataset: path or eurocalib.Dataset. sensor: a pose (vicon0) or position (leica0) tracker.
    offset_model: constant | linear | piecewise-linear (knots every knot_spacing_s, tracker clock).
    search_range_s: the initial offset search covers [-range, +range] (>= 1 s).
    Returns a dict with, among others: T_BS (4x4), T_BS_cov (6x6: rotation [rad, left, body
    frame], translation [m]), offset_model, offset_params, offset_cov, offset_reference_ns,
    knot_spacing_s, gravity_in_tracker, state_t_ns (int64[N]), groundtruth (N x 16, the columns of
    state_groundtruth_estimate0), search, residual statistics, cleaning (counts), usable,
    unusable_reason; plus sensor_type, sensor_yaml, imu_yaml and the input tables.
    Raises InputError on missing or malformed input.
    """
    from eurocalib import _core
    from eurocalib.dataset import Dataset, open_dataset

    if offset_model not in OFFSET_MODELS:
        raise InputError(f"offset model {offset_model!r} (expected one of {', '.join(OFFSET_MODELS)})")
    ds = dataset if isinstance(dataset, Dataset) else open_dataset(dataset)
    s, i, imu_table, trk_table = _read_inputs(ds, sensor, imu)
    values = trk_table["values"] if s.sensor_type == "pose" else trk_table["values"][:, :3]
    try:
        r = _core.align_groundtruth(
            imu_table["t_ns"], imu_table["values"], i.imu_noise, trk_table["t_ns"], values,
            offset_model=offset_model, knot_spacing_s=float(knot_spacing_s),
            search_range_s=float(search_range_s), search_smoothing_s=float(smoothing_s),
            gravity_magnitude=float(gravity), outlier_threshold=float(outlier_threshold),
            max_iterations=int(max_iterations), num_threads=int(threads))
    except ValueError as e:  # std::invalid_argument: inconsistent data or options
        raise InputError(f"{ds.mav0}: {e}") from None
    r.update(sensor=sensor, imu=imu, sensor_type=s.sensor_type, sensor_yaml=s, imu_yaml=i,
             imu_table=imu_table, tracker_table=trk_table, dataset=ds)
    return r


def offset_at(result: dict, t_sensor_ns) -> np.ndarray:
    """offset(t) [s] of the fitted model at tracker stamps t_sensor_ns (int64, scalar or array)."""
    t = (np.asarray(t_sensor_ns, dtype=np.int64) - np.int64(result["offset_reference_ns"])) * 1e-9
    x = np.asarray(result["offset_params"], float)
    model = result["offset_model"]
    if model == "constant":
        return np.full(np.shape(t), x[0])
    if model == "linear":
        return x[0] + x[1] * t
    u = t / result["knot_spacing_s"]
    j = np.clip(np.floor(u).astype(int), 0, len(x) - 2)
    f = u - j
    return (1 - f) * x[j] + f * x[j + 1]


def offset_std_at(result: dict, t_sensor_ns) -> np.ndarray:
    """Standard deviation [s] of offset(t) from the marginal covariance of the offset parameters."""
    t = np.atleast_1d((np.asarray(t_sensor_ns, dtype=np.int64) - np.int64(result["offset_reference_ns"])) * 1e-9)
    cov = np.asarray(result["offset_cov"], float)
    n = len(result["offset_params"])
    if cov.shape != (n, n):
        return np.zeros_like(t)
    J = np.zeros((t.size, n))
    if result["offset_model"] == "constant":
        J[:, 0] = 1
    elif result["offset_model"] == "linear":
        J[:, 0] = 1
        J[:, 1] = t
    else:
        u = t / result["knot_spacing_s"]
        j = np.clip(np.floor(u).astype(int), 0, n - 2)
        f = u - j
        J[np.arange(t.size), j] = 1 - f
        J[np.arange(t.size), j + 1] += f
    return np.sqrt(np.maximum(0.0, np.einsum("ij,jk,ik->i", J, cov, J)))


# ---------------------------------------------------------------------------------------------
# Rotation helpers (quaternions w x y z, Hamilton).

def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """(N, 4) w x y z -> (N, 3, 3)."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def rotation_angle_deg(R: np.ndarray) -> np.ndarray:
    """Angle [deg] of rotation matrices (..., 3, 3)."""
    c = (np.trace(R, axis1=-2, axis2=-1) - 1) / 2
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def project_so3(M: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def _slerp_rot(t_src, R_src, t_query):
    """Rotation at t_query by interpolating R_src (N,3,3) at sorted t_src (float s)."""
    from scipy.spatial.transform import Rotation, Slerp

    return Slerp(t_src, Rotation.from_matrix(R_src))(t_query).as_matrix()


def compare_groundtruth(est_t_ns, est, ref_t_ns, ref, *, max_dt_ns: int = 1_000_000) -> dict:
    """Compare two ground-truth tables (N x 16, state_groundtruth_estimate0 columns) after a
    position + yaw alignment (4 DoF: rotation about the tracker z axis and a translation, fitted to
    the positions, as in rpg_trajectory_evaluation's posyaw).

    Rows are matched by timestamp (nearest within max_dt_ns). Returns rotation and position
    error statistics (deg, mm), the fitted yaw and translation, and the number of matched rows.
    """
    est_t = np.asarray(est_t_ns, np.int64)
    ref_t = np.asarray(ref_t_ns, np.int64)
    j = np.clip(np.searchsorted(est_t, ref_t), 1, len(est_t) - 1)
    j = np.where(np.abs(est_t[j - 1] - ref_t) < np.abs(est_t[j] - ref_t), j - 1, j)
    ok = np.abs(est_t[j] - ref_t) <= max_dt_ns
    if ok.sum() < 10:
        raise InputError(f"only {int(ok.sum())} ground-truth rows match in time (expected overlapping sequences)")
    e = np.asarray(est)[j[ok]]
    r = np.asarray(ref)[ok]
    pe, pr = e[:, 0:3], r[:, 0:3]
    me, mr = pe.mean(0), pr.mean(0)
    A, B = pe - me, pr - mr
    # yaw maximising sum (R_z(yaw) a_i) . b_i over the xy-plane components
    sxx = np.sum(A[:, 0] * B[:, 0] + A[:, 1] * B[:, 1])
    sxy = np.sum(A[:, 0] * B[:, 1] - A[:, 1] * B[:, 0])
    yaw = np.arctan2(sxy, sxx)
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    t = mr - Rz @ me
    dp = (pe @ Rz.T + t) - pr
    perr = np.linalg.norm(dp, axis=1)
    Re = quat_to_rot(e[:, 3:7])
    Rr = quat_to_rot(r[:, 3:7])
    rerr = rotation_angle_deg(np.einsum("nji,jk,nkl->nil", Rr, Rz, Re))
    return {
        "num_matched": int(ok.sum()),
        "yaw_deg": float(np.degrees(yaw)),
        "translation_m": t.tolist(),
        "position_rmse_mm": float(np.sqrt(np.mean(perr ** 2)) * 1e3),
        "position_mean_mm": float(perr.mean() * 1e3),
        "position_max_mm": float(perr.max() * 1e3),
        "rotation_rmse_deg": float(np.sqrt(np.mean(rerr ** 2))),
        "rotation_mean_deg": float(rerr.mean()),
        "rotation_max_deg": float(rerr.max()),
        "velocity_rmse_m_s": float(np.sqrt(np.mean(np.sum((e[:, 7:10] @ Rz.T - r[:, 7:10]) ** 2, 1)))),
        "t_ns": ref_t[ok],
        "position_error_m": perr,
        "rotation_error_deg": rerr,
    }


def implied_T_BS(gt_t_ns, gt, tracker_t_ns, tracker_values, offset_s) -> dict:
    """T_BS implied by a ground truth and the raw tracker samples: for each tracker sample at
    t_imu = t_sensor + offset, the ground-truth body pose is interpolated (slerp / linear) and
    R_BS = chordal mean of R_RB^T R_RS, t_BS = mean of R_RB^T (p_RS - p_RB).
    tracker_values: N x 7 (p, q wxyz) or N x 3. offset_s: scalar or per sample.
    Returns dict(R_BS (3x3 or None), t_BS [3], t_BS_scatter_m [3]: per-axis std of the per-sample
    lever arms, i.e. how closely the ground truth follows the tracker)."""
    gt_t = np.asarray(gt_t_ns, np.int64)
    t0 = gt_t[0]
    tg = (gt_t - t0) * 1e-9
    tq = (np.asarray(tracker_t_ns, np.int64) - t0) * 1e-9 + np.asarray(offset_s, float)
    inside = (tq > tg[0]) & (tq < tg[-1])
    gt = np.asarray(gt)
    tv = np.asarray(tracker_values)[inside]
    R_rb = _slerp_rot(tg, quat_to_rot(gt[:, 3:7]), tq[inside])
    p_rb = np.stack([np.interp(tq[inside], tg, gt[:, c]) for c in range(3)], axis=1)
    lever = np.einsum("nji,nj->ni", R_rb, tv[:, :3] - p_rb)
    R_bs = None
    if tv.shape[1] == 7:
        R_bs = project_so3(np.einsum("nji,njk->ik", R_rb, quat_to_rot(tv[:, 3:7])))
    return {"R_BS": R_bs, "t_BS": lever.mean(0), "t_BS_scatter_m": lever.std(0)}


def bias_statistics(gt: np.ndarray) -> dict:
    out = {}
    for name, cols in (("gyro_rad_s", slice(10, 13)), ("accel_m_s2", slice(13, 16))):
        b = np.asarray(gt)[:, cols]
        out[name] = {"mean": b.mean(0).tolist(), "std": b.std(0).tolist(),
                     "min": b.min(0).tolist(), "max": b.max(0).tolist(),
                     "first": b[0].tolist(), "last": b[-1].tolist()}
    return out


def _yaml_float(x) -> str:
    """A float YAML 1.1 readers (PyYAML) also parse as a number: a dot and a signed exponent."""
    return f"{float(x):.12e}"


def write_outputs(out: str | os.PathLike, result: dict) -> list:
    """Write OUT/mav0/<sensor>/sensor.yaml, OUT/mav0/state_groundtruth_estimate0/{data.csv,
    sensor.yaml} (all atomically). Returns the paths written."""
    from pathlib import Path

    from eurocalib import _core
    from eurocalib._util import mark_T_BS_estimated

    out = Path(out)
    ds = result["dataset"]
    sensor = result["sensor"]
    s = _core.read_sensor_yaml(str(ds.mav0 / sensor / "sensor.yaml"))  # a copy keeps every key
    mark_T_BS_estimated(s, "T_BS and the time offset estimated by eurocalib align-groundtruth")
    s.T_BS = np.asarray(result["T_BS"])
    s.time_offset_s = float(offset_at(result, result["offset_reference_ns"]))
    extra = [(k, v) for k, v in s.extra if not k.startswith("time_offset_")]
    extra += [
        ("time_offset_model", result["offset_model"]),
        ("time_offset_reference_ns", str(int(result["offset_reference_ns"]))),
    ]
    x = result["offset_params"]
    if result["offset_model"] == "linear":
        extra.append(("time_offset_drift", _yaml_float(x[1])))
    elif result["offset_model"] == "piecewise-linear":
        extra.append(("time_offset_knot_spacing_s", _yaml_float(result["knot_spacing_s"])))
        extra.append(("time_offset_knots_s", "[" + ", ".join(_yaml_float(v) for v in x) + "]"))
    s.extra = extra
    written = []
    p = out / "mav0" / sensor / "sensor.yaml"
    p.parent.mkdir(parents=True, exist_ok=True)
    _core.write_sensor_yaml(str(p), s)
    written.append(p)

    gt_dir = out / "mav0" / "state_groundtruth_estimate0"
    gt_dir.mkdir(parents=True, exist_ok=True)
    _core.write_timed_table(str(gt_dir / "data.csv"), "groundtruth", result["state_t_ns"], result["groundtruth"])
    written.append(gt_dir / "data.csv")
    g = _core.SensorYaml()
    g.sensor_type = "visual-inertial"
    g.comment = (f"eurocalib align-groundtruth: batch nonlinear least-squares solution over the "
                 f"{sensor} {result['sensor_type']} and {result['imu']} measurements including time offset estimation.")
    g.T_BS = np.eye(4)
    _core.write_sensor_yaml(str(gt_dir / "sensor.yaml"), g)
    written.append(gt_dir / "sensor.yaml")
    if not result["usable"]:  # an untrusted result says so in its files too
        from eurocalib._util import mark_untrusted

        mark_untrusted(out, [result["unusable_reason"]])
    return written
