"""Intrinsics check of a given camera: a Wald test of the free fit against the given values.

The camera solver (calib/solvers/camera_calibration.h) has no held mode, so the test compares the
intrinsics theta^ fitted freely to the target detections (each camera alone, its target poses
free) with the given theta_0: X = (theta^ - theta_0)^T P^-1 (theta^ - theta_0), P the free fit's
marginal covariance of its 8 intrinsics (target poses eliminated). Under H0 (the given values are
the camera's) X is chi^2 on 8 dof, the Wald form of the same hypothesis the score test asks of the
extrinsics; the two agree to first order when the fit is near-linear over the difference.
"""

from __future__ import annotations

import math

import numpy as np

from eurocalib.verify.stats import check, quadratic_form, sigmas

MAX_FRAMES = 400  # frames per camera in the free fit (evenly spaced): its cost bounded on long recordings


def _subsample(d: dict, max_frames: int) -> dict:
    t = np.asarray(d["t_ns"], np.int64)
    stamps = np.unique(t)
    if len(stamps) <= max_frames:
        return d
    keep = stamps[np.linspace(0, len(stamps) - 1, max_frames).round().astype(int)]
    sel = np.isin(t, keep)
    return dict(d, t_ns=t[sel], corner_id=np.asarray(d["corner_id"])[sel], uv=np.asarray(d["uv"])[sel])


def effect_px(given_model, fitted_model, uv: np.ndarray) -> dict:
    """|pi_fit(ray_given(uv)) - uv| over the observed corners uv: how far the data's intrinsics
    move each observed corner's ray from where the given ones put it (no rotation fitted)."""
    rays, ok = given_model.unproject(np.asarray(uv, float))
    p, ok2 = fitted_model.project(rays[ok])
    d = np.linalg.norm(p[ok2] - np.asarray(uv, float)[ok][ok2], axis=1)
    if not len(d):
        return {"reprojection_px_median": None, "reprojection_px_p95": None, "reprojection_px_max": None}
    return {"reprojection_px_median": float(np.median(d)), "reprojection_px_p95": float(np.percentile(d, 95)),
            "reprojection_px_max": float(d.max())}


def check_camera(name: str, cam, detections: dict, target, max_frames: int = MAX_FRAMES) -> dict:
    """The intrinsics check of camera NAME (formats.Camera) on its detections (cameras.load_detections
    layout) of TARGET (cameras.read_target)."""
    from eurocalib import cameras
    from eurocalib.errors import InputError

    test = "Wald test of the free fit's intrinsics against the given ones"
    theta0 = cam.params
    if len(np.unique(detections["t_ns"])) < 3:
        return check(name, "intrinsics", test=test, given=theta0.tolist(),
                     reason="no observations: fewer than 3 frames of the target")
    obs = {name: _subsample(detections, max_frames)}
    try:
        r = cameras.calibrate(obs, target, model=cam.model)
    except InputError as e:
        return check(name, "intrinsics", test=test, given=theta0.tolist(), reason=f"the free fit failed: {e}")
    P = r.intrinsics_covariance(0)
    if not r.usable or not np.all(np.isfinite(P)):
        why = "; ".join(r.problems) or "no covariance"
        return check(name, "intrinsics", test=test, given=theta0.tolist(), reason=f"not excited: {why}")
    fitted = r.camera_model(0)
    theta = np.asarray(fitted.params, float)
    d = theta - theta0
    std = np.sqrt(np.diag(P))
    n = sigmas(d, std)
    names = cameras.PARAM_NAMES[cam.model]
    diff = {"parameters": dict(zip(names, d.tolist())), "n_sigma": n,
            "n_sigma_max": max((abs(v) for v in n if v is not None), default=None),
            "focal_percent": 100.0 * float(0.5 * (d[0] / theta0[0] + d[1] / theta0[1])),
            "sign": "fitted minus given"}
    effect = effect_px(cam.core_model(), fitted, np.asarray(obs[name]["uv"], float))
    x, dof = quadratic_form(d, P)
    return check(name, "intrinsics", test=test, statistic=x, dof=dof, difference=diff, effect=effect,
                 given=theta0.tolist(), supported={"intrinsics": theta.tolist(), "std": std.tolist(),
                                                   "reprojection_rms_px": _rms(r)})


def _rms(r) -> float | None:
    v = r.cameras[0].get("reprojection_rms_px") if isinstance(r.cameras[0], dict) else None
    return None if v is None or not math.isfinite(v) else float(v)
