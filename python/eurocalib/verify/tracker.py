"""Tracker check of a given calibration: the marker (pose tracker) or prism (position tracker)
T_BS, by a Wald test of align-groundtruth's free fit against the given value.

The ground-truth smoother (calib/solvers/groundtruth_alignment.h) has no held mode, so the given
T_BS is compared with the free estimate: d = [Log(R_fit R_given^T), t_fit - t_given] (the fit's
left tangent) and X = d^T P^+ d, P its robust (sandwich) covariance; chi^2 on 6 dof (3 for a
position tracker, whose rotation the data cannot see) under H0. A value that is the free fit
itself (align-groundtruth's own output given back) is consistent by construction: the test then
checks only that the output was written and read back faithfully.
"""

from __future__ import annotations

import math

import numpy as np

from eurocalib import geometry
from eurocalib.verify.stats import check, quadratic_form, sigmas

ROTATION_LIMIT_DEG = 0.5
TRANSLATION_LIMIT_MM = 10.0


def fit(dataset, sensor: str | None, imu: str = "imu0", gravity: float | None = None):
    """align-groundtruth's free fit (offset model linear, IMU model auto)."""
    from eurocalib import groundtruth

    return groundtruth.align(dataset, sensor=sensor, imu=imu, gravity=gravity, imu_model="auto")


def position_bound_mm(d_rot_rad: float, d_trans_m: float) -> dict:
    """The largest displacement of a point at 1 m and 5 m from the sensor origin between the two
    T_BS: |dt| + r |dR|, r the range (a rotation by angle a moves a point at range r by at most
    2 r sin(a / 2) <= r a)."""
    return {f"position_mm_at_{r:g}m": 1e3 * (abs(d_trans_m) + r * abs(d_rot_rad)) for r in (1.0, 5.0)}


def check_tracker(result, T_given, name: str) -> dict:
    """The T_BS check of tracker NAME: the free fit RESULT (groundtruth.AlignmentResult) against
    T_given (4x4)."""
    test = "Wald test of align-groundtruth's free T_BS against the given one (robust covariance)"
    T_given = np.asarray(T_given, float)
    T_fit = np.asarray(result.T_BS, float)
    P = np.asarray(result.T_BS_covariance, float)
    R_given = geometry.nearest_rotation(T_given[:3, :3])
    d = np.concatenate([geometry.rot_to_rotvec(T_fit[:3, :3] @ R_given.T), T_fit[:3, 3] - T_given[:3, 3]])
    if not result.pose:  # a prism has no orientation: only its position is tested
        d, P = d[3:], P[3:, 3:]
    std = np.sqrt(np.maximum(0.0, np.diag(P)))
    n = sigmas(d, std)
    rot = float(np.linalg.norm(d[:3])) if result.pose else 0.0
    trans = float(np.linalg.norm(d[-3:]))
    diff = {"rotation_deg": math.degrees(rot) if result.pose else None, "translation_mm": 1e3 * trans,
            "n_sigma": n, "n_sigma_max": max((abs(v) for v in n if v is not None), default=None),
            "sign": "fitted minus given (rotation: R_fit = Exp(d) R_given, body frame)"}
    supported = {"T_BS": T_fit.tolist(), "std": std.tolist(),
                 "std_units": "rad x3, m x3" if result.pose else "m x3"}
    effect = position_bound_mm(rot, trans)
    if result.problems:
        return check(name, "T_BS", test=test, difference=diff, effect=effect, given=T_given.tolist(),
                     supported=supported, reason="the free fit cannot be trusted: " + "; ".join(result.problems))
    rot_std = math.degrees(float(np.sqrt(np.sum(std[:3] ** 2)))) if result.pose else 0.0
    trans_std = 1e3 * float(np.sqrt(np.sum(std[-3:] ** 2)))
    if not (rot_std <= ROTATION_LIMIT_DEG and trans_std <= TRANSLATION_LIMIT_MM):
        return check(name, "T_BS", test=test, difference=diff, effect=effect, given=T_given.tolist(),
                     supported=supported, reason=f"not excited: the data determine T_BS to {rot_std:.3g} deg / "
                                                 f"{trans_std:.3g} mm")
    x, dof = quadratic_form(d, P)
    return check(name, "T_BS", test=test, statistic=x, dof=dof, difference=diff, effect=effect,
                 given=T_given.tolist(), supported=supported)
