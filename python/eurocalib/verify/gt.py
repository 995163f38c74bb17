"""Ground-truth check: the ground truth a flight ships (mav0/state_groundtruth_estimate0/data.csv)
tested through what the IMU and the tracker determine (data_specs/verify.md, "Ground truth").

A ground truth (body poses on the IMU clock, tracker frame R) together with the raw tracker
samples implies the tracker's extrinsics and clock offset: at the offset o the per-sample lever
arms l_i(o) = R_RB(t_i + o)^T (p_RS,i - p_RB(t_i + o)) and rotations R_RB^T R_RS,i scatter about
their means, t_imp and R_imp (gt_tables.implied_T_BS). The implied offset is the one at which the
ground truth best explains the tracker: o_imp = o_fit(t) + delta, delta minimising the lever-arm
scatter sum_i |l_i - mean l|^2 (a grid over +-SEARCH_S, then Gauss-Newton with the numerical
derivative J_i = d l_i / d delta). align-groundtruth's free fit of the same IMU and tracker gives
T_BS and the offset with their robust covariance. The difference

    d = [Log(R_fit R_imp^T), t_fit - t_imp, -delta]       (7; a position tracker: the last 4)

has, under H0 (the shipped ground truth is what the IMU and the tracker support), covariance
P = blockdiag(P_T_BS, var o_fit) + P_imp: the fit's robust T_BS covariance, the variance of its
offset averaged with the weights of delta's least squares (the solver does not return the
cross-covariance of T_BS and offset, so the two blocks are taken as independent), and the
implied values' own variance by batch means (NUM_BLOCKS consecutive blocks of their linear
influence terms: robust to time-correlated tracker noise). The two estimates share the tracker
noise, so leaving out their (positive) cross-covariance overstates P: the test may be
conservative (measured close to nominal: mean X 6.7 on 7 dof over 29 exact ground truths).
X = d^T P^+ d is chi^2 on 7 (4) dof.
"""

from __future__ import annotations

import math

import numpy as np

from eurocalib import geometry, gt_tables
from eurocalib.errors import InputError
from eurocalib.verify.stats import check, quadratic_form, sigmas
from eurocalib.verify.tracker import ROTATION_LIMIT_DEG, TRANSLATION_LIMIT_MM, position_bound_mm

SENSOR = "state_groundtruth_estimate0"
SEARCH_S = 0.05  # the implied offset is sought within 50 ms of the fit's
GRID_S = 5e-3  # step of that search's grid: Gauss-Newton takes it from the basin it finds
STEP_S = 1e-3  # the finite-difference step of J_i
MIN_SAMPLES = 200  # tracker samples inside the shipped ground truth
NUM_BLOCKS = 20  # batch means of the implied values' variance
OFFSET_LIMIT_MS = 2.0  # beyond this std the offset is not excited (verify's camera offset limit)
TEST = ("Wald test of the T_BS and clock offset the shipped ground truth implies with the raw tracker samples "
        "against align-groundtruth's free fit (robust covariance)")
SUPPORTED_NOTE = ("eurocalib align-groundtruth DATASET -o OUT writes the ground truth these data support "
                  "(OUT/mav0/state_groundtruth_estimate0/data.csv) with this T_BS and offset")


def _levers(shipped: dict, trk_t, tv, offsets, keep) -> tuple[np.ndarray, np.ndarray, dict]:
    """The lever arms (and rotations) of the tracker samples KEEP at OFFSETS (full-length arrays,
    NaN where a sample falls outside the ground truth) and implied_T_BS's result."""
    imp = gt_tables.implied_T_BS(shipped["t_ns"], shipped["values"], trk_t[keep], tv[keep], offsets[keep])
    n = int(keep.sum())
    lever, rot = np.full((n, 3), np.nan), np.full((n, 3), np.nan)
    lever[imp["used"]] = imp["lever_m"]
    if imp["rotation_rad"] is not None:
        rot[imp["used"]] = imp["rotation_rad"]
    return lever, rot, imp


def _scatter(lever) -> float:
    ok = np.all(np.isfinite(lever), axis=1)
    return float(np.sum(np.var(lever[ok], axis=0))) if ok.sum() >= MIN_SAMPLES else math.inf


def implied(result, shipped: dict) -> dict | None:
    """The shipped ground truth's implied T_BS, offset shift delta [s] (relative to the fit's
    offset curve) and their covariance P_imp (7x7: rotation, translation, delta), or None when
    fewer than MIN_SAMPLES tracker samples fall inside it."""
    trk_t = np.asarray(result.inputs.tracker_table["t_ns"], np.int64)
    tv = np.asarray(result.inputs.tracker_values, float)
    base = result.offset.at(trk_t)
    g_t = np.asarray(shipped["t_ns"], np.int64)
    # Samples that stay inside the ground truth's span over the whole search: one sample set for
    # every delta (a set that changed with delta would make the scatter jump).
    margin = int((SEARCH_S + 2 * STEP_S) * 1e9)
    t_gt = trk_t + np.round(base * 1e9).astype(np.int64)
    keep = (t_gt > g_t[0] + margin) & (t_gt < g_t[-1] - margin)
    if keep.sum() < MIN_SAMPLES:
        return None
    grid = np.arange(-SEARCH_S, SEARCH_S + GRID_S / 2, GRID_S)
    costs = [_scatter(_levers(shipped, trk_t, tv, base + dl, keep)[0]) for dl in grid]
    if not np.isfinite(min(costs)):
        return None
    delta = float(grid[int(np.argmin(costs))])
    for _ in range(4):  # Gauss-Newton on the scatter, linear in delta near its minimum
        lever, rot, imp = _levers(shipped, trk_t, tv, base + delta, keep)
        lp, rp, ip = _levers(shipped, trk_t, tv, base + delta + STEP_S, keep)
        lm, rm, im = _levers(shipped, trk_t, tv, base + delta - STEP_S, keep)
        ok = np.all(np.isfinite(lever) & np.isfinite(lp) & np.isfinite(lm), axis=1)
        J = (lp - lm)[ok] / (2 * STEP_S)
        e, g = lever[ok] - lever[ok].mean(0), J - J.mean(0)
        S = float(np.sum(g * g))
        step = -float(np.sum(g * e)) / S
        if abs(step) < 1e-7:  # 0.1 us: far below any offset std
            break
        delta += step
    n = int(ok.sum())
    # Linear influence of each sample on (rotation, translation, delta): delta's from the normal
    # equation, the means' directly plus their dependence on delta (dt/ddelta = mean J).
    psi_d = -np.sum(g * e, axis=1) / S
    psi_t = e / n + np.outer(psi_d, J.mean(0))
    cols = [psi_t, psi_d[:, None]]
    if imp["R_BS"] is not None:
        dR = geometry.rot_to_rotvec(ip["R_BS"] @ im["R_BS"].T) / (2 * STEP_S)
        r = rot[ok] - np.nanmean(rot[ok], axis=0)
        cols.insert(0, r / n + np.outer(psi_d, dR))
    psi = np.hstack(cols)
    blocks = np.array([b.sum(0) for b in np.array_split(psi, NUM_BLOCKS)])
    blocks -= blocks.mean(0)
    P = NUM_BLOCKS / (NUM_BLOCKS - 1) * blocks.T @ blocks
    w = np.sum(g * g, axis=1) / S  # delta's least-squares weights per sample
    return {"R_BS": imp["R_BS"], "t_BS": imp["t_BS"], "delta_s": delta, "cov": P, "num_samples": n,
            "scatter_mm": (imp["t_BS_scatter_m"] * 1e3).tolist(), "t_ns": trk_t[keep][ok], "weights": w}


def _offset_variance(offset, t_ns, weights) -> float:
    """Variance of the fit's offset curve averaged with WEIGHTS over stamps T_NS: j P j^T with
    j = sum_i w_i d offset(t_i) / d params (the offset is linear in its parameters)."""
    if offset.cov.shape != (len(offset.params),) * 2:
        return math.inf
    j = np.asarray(weights) @ offset.jacobian(t_ns)
    return float(j @ offset.cov @ j)


def effects(result, shipped: dict) -> tuple[dict, dict]:
    """Posyaw-aligned position / rotation / velocity errors of the shipped ground truth against
    ours, and the mean bias differences (shipped minus ours) over the span both cover; and the
    comparison (with its per-row series, for the plot)."""
    # ours at the shipped stamps: a shipped table on another clock or rate still matches row by row
    t_ours, ours_rows = gt_tables.resample(result.state_t_ns, result.groundtruth, shipped["t_ns"])
    c = gt_tables.compare_groundtruth(t_ours, ours_rows, shipped["t_ns"], shipped["values"])
    lo = max(int(result.state_t_ns[0]), int(shipped["t_ns"][0]))
    hi = min(int(result.state_t_ns[-1]), int(shipped["t_ns"][-1]))

    def biases(t, v):
        sel = (np.asarray(t) >= lo) & (np.asarray(t) <= hi)
        return gt_tables.bias_statistics(np.asarray(v)[sel])

    ours, theirs = biases(result.state_t_ns, result.groundtruth), biases(shipped["t_ns"], shipped["values"])
    e = {k: c[k] for k in ("position_rmse_mm", "position_max_mm", "rotation_rmse_deg", "rotation_max_deg",
                           "velocity_rmse_m_s", "num_matched")}
    for k in ("gyro_rad_s", "accel_m_s2"):
        e[f"{k.split('_')[0]}_bias_difference_{k.split('_', 1)[1]}"] = (
            np.subtract(theirs[k]["mean"], ours[k]["mean"]).tolist())
    return e, c


def check_groundtruth(result, shipped: dict) -> tuple[dict, dict | None]:
    """The groundtruth check of the shipped table SHIPPED (read_shipped_groundtruth) against the
    free fit RESULT (groundtruth.AlignmentResult), and the comparison for the plot (None when
    untestable before it was computed)."""
    pose = result.pose
    if result.problems:
        return check(SENSOR, "groundtruth", test=TEST,
                     reason="the free fit cannot be trusted: " + "; ".join(result.problems)), None
    try:
        effect, comparison = effects(result, shipped)
    except InputError as e:
        return check(SENSOR, "groundtruth", test=TEST, reason=f"too few rows overlap: {e}"), None
    imp = implied(result, shipped)
    if imp is None or effect["num_matched"] < MIN_SAMPLES:
        return check(SENSOR, "groundtruth", test=TEST, effect=effect,
                     reason=f"too few rows overlap: fewer than {MIN_SAMPLES} tracker samples or ground-truth rows "
                            "inside both the shipped ground truth and our fit"), comparison
    T_fit = np.asarray(result.T_BS, float)
    o = result.offset
    o_var = _offset_variance(o, imp["t_ns"], imp["weights"])
    d_t = T_fit[:3, 3] - imp["t_BS"]
    d = np.concatenate([d_t, [-imp["delta_s"]]])
    P = np.zeros((4, 4))
    P[:3, :3] = np.asarray(result.T_BS_covariance, float)[3:, 3:]
    P[3, 3] = o_var
    if pose:
        d_r = geometry.rot_to_rotvec(T_fit[:3, :3] @ imp["R_BS"].T)
        d = np.concatenate([d_r, d])
        P = np.zeros((7, 7))
        P[:6, :6] = np.asarray(result.T_BS_covariance, float)
        P[6, 6] = o_var
    P_total = P + imp["cov"]
    std = np.sqrt(np.maximum(0.0, np.diag(P_total)))
    rot = float(np.linalg.norm(d[:3])) if pose else 0.0
    trans = float(np.linalg.norm(d_t))
    n = sigmas(d, std)
    diff = {"rotation_deg": math.degrees(rot) if pose else None, "translation_mm": 1e3 * trans,
            "time_offset_ms": 1e3 * float(d[-1]), "translation_axis_mm": (1e3 * d_t).tolist(),
            "rotation_axis_deg": np.degrees(d[:3]).tolist() if pose else None,
            "n_sigma": n, "n_sigma_max": max((abs(v) for v in n if v is not None), default=None),
            "sign": "our fit minus what the shipped ground truth implies (rotation: R_fit = Exp(d) R_implied, "
                    "body frame)"}
    speed = np.linalg.norm(np.asarray(shipped["values"])[:, 7:10], axis=1)
    effect.update(position_bound_mm(rot, trans))
    effect["offset_motion_mm_p95"] = 1e3 * abs(float(d[-1])) * float(np.percentile(speed, 95))
    T_imp = np.eye(4)
    T_imp[:3, :3] = imp["R_BS"] if pose else T_fit[:3, :3]
    T_imp[:3, 3] = imp["t_BS"]
    ref = o.reference_ns
    given = {"T_BS": T_imp.tolist(), "time_offset_s": float(o.at(ref)) + imp["delta_s"],
             "lever_arm_scatter_mm": imp["scatter_mm"], "num_tracker_samples": imp["num_samples"],
             "note": "implied by the shipped ground truth with the raw tracker samples"}
    fit_std = np.sqrt(np.maximum(0.0, np.diag(result.T_BS_covariance)))
    supported = {"T_BS": T_fit.tolist(), "std": (fit_std if pose else fit_std[3:]).tolist(),
                 "std_units": "rad x3, m x3" if pose else "m x3", "time_offset_s": float(o.at(ref)),
                 "time_offset_std_s": float(o.std_at(ref)[0]), "note": SUPPORTED_NOTE}
    rot_std = math.degrees(float(np.sqrt(np.sum(fit_std[:3] ** 2)))) if pose else 0.0
    trans_std = 1e3 * float(np.sqrt(np.sum(fit_std[3:] ** 2)))
    if not (rot_std <= ROTATION_LIMIT_DEG and trans_std <= TRANSLATION_LIMIT_MM
            and 1e3 * math.sqrt(o_var) <= OFFSET_LIMIT_MS):
        return check(SENSOR, "groundtruth", test=TEST, difference=diff, effect=effect, given=given,
                     supported=supported,
                     reason=f"not excited: the data determine T_BS to {rot_std:.3g} deg / {trans_std:.3g} mm and "
                            f"the offset to {1e3 * math.sqrt(o_var):.3g} ms"), comparison
    x, dof = quadratic_form(d, P_total)
    return check(SENSOR, "groundtruth", test=TEST, statistic=x, dof=dof, difference=diff, effect=effect,
                 given=given, supported=supported), comparison
