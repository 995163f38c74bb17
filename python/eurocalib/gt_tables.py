"""Ground-truth tables (state_groundtruth_estimate0 columns: p, q wxyz, v, gyro and accel
biases) compared with each other and with the raw tracker samples: align-groundtruth's report on
a shipped ground truth, and verify's groundtruth check."""

from __future__ import annotations

import numpy as np

from eurocalib import geometry
from eurocalib.errors import InputError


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
    Rz = geometry.rotvec_to_rot([0.0, 0.0, yaw])
    t = mr - Rz @ me
    perr = np.linalg.norm((pe @ Rz.T + t) - pr, axis=1)
    Re = geometry.quat_wxyz_to_rot(e[:, 3:7])
    Rr = geometry.quat_wxyz_to_rot(r[:, 3:7])
    rerr = geometry.rotation_difference_deg(Rz @ Re, Rr)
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
    lever arms, i.e. how closely the ground truth follows the tracker; used: the mask of the
    tracker samples inside the ground truth, lever_m: their lever arms R_RB^T (p_RS - p_RB) (n x 3),
    rotation_rad: their Log(R_RB^T R_RS R_BS^T) (n x 3, body frame; None for a position tracker))."""
    gt_t = np.asarray(gt_t_ns, np.int64)
    t0 = gt_t[0]
    tg = (gt_t - t0) * 1e-9
    tq = (np.asarray(tracker_t_ns, np.int64) - t0) * 1e-9 + np.asarray(offset_s, float)
    # Inside the ground truth's span and not across a gap of its stamps (a split at an IMU gap).
    j = np.clip(np.searchsorted(tg, tq), 1, len(tg) - 1)
    spacing = np.diff(tg)
    inside = (tq > tg[0]) & (tq < tg[-1]) & (spacing[j - 1] <= 2 * np.median(spacing))
    gt = np.asarray(gt)
    tv = np.asarray(tracker_values)[inside]
    R_rb = geometry.slerp_rot(tg, geometry.quat_wxyz_to_rot(gt[:, 3:7]), tq[inside])
    p_rb = np.stack([np.interp(tq[inside], tg, gt[:, c]) for c in range(3)], axis=1)
    lever = np.einsum("nji,nj->ni", R_rb, tv[:, :3] - p_rb)
    R_bs = rot = None
    if tv.shape[1] == 7:
        R_each = np.einsum("nji,njk->nik", R_rb, geometry.quat_wxyz_to_rot(tv[:, 3:7]))
        R_bs = geometry.nearest_rotation(R_each.sum(0))
        rot = geometry.rot_to_rotvec(R_each @ R_bs.T)
    return {"R_BS": R_bs, "t_BS": lever.mean(0), "t_BS_scatter_m": lever.std(0), "used": inside, "lever_m": lever,
            "rotation_rad": rot}


def bias_statistics(gt: np.ndarray) -> dict:
    out = {}
    for name, cols in (("gyro_rad_s", slice(10, 13)), ("accel_m_s2", slice(13, 16))):
        b = np.asarray(gt)[:, cols]
        out[name] = {"mean": b.mean(0).tolist(), "std": b.std(0).tolist(),
                     "min": b.min(0).tolist(), "max": b.max(0).tolist(),
                     "first": b[0].tolist(), "last": b[-1].tolist()}
    return out


def resample(gt_t_ns, gt, t_ns) -> tuple[np.ndarray, np.ndarray]:
    """A ground-truth table at other stamps T_NS (those inside its span): slerp for the
    orientation, linear for every other column. Returns (stamps kept, N x 16 table), so that two
    tables on different clocks or rates can be compared row by row (compare_groundtruth matches
    only stamps within 1 ms)."""
    src = np.asarray(gt_t_ns, np.int64)
    t = np.asarray(t_ns, np.int64)
    t = t[(t >= src[0]) & (t <= src[-1])]
    if len(t) < 2:
        return t, np.zeros((len(t), 16))
    ts, tq = (src - src[0]) * 1e-9, (t - src[0]) * 1e-9
    g = np.asarray(gt, float)
    out = np.stack([np.interp(tq, ts, g[:, c]) for c in range(g.shape[1])], axis=1)
    out[:, 3:7] = geometry.rot_to_quat_wxyz(geometry.slerp_rot(ts, geometry.quat_wxyz_to_rot(g[:, 3:7]), tq))
    return t, out
