"""Projection difference of two camera models, and reprojection of shared detections through
both (C++: calib/eval/projection_diff.h)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from eurocalib import _core
from eurocalib._solver import set_options
from eurocalib.errors import InputError
from eurocalib.io.formats import Camera

# ----------------------------------------------------------------------------------------------
# Projection difference (C++: calib/eval/projection_diff.h)


def projection_options(**fields) -> _core.ProjectionDiffOptions:
    """ProjectionDiffOptions with the given fields (None keeps the C++ default); OptionError names
    a refused field."""
    return set_options(_core.ProjectionDiffOptions(), **fields)


def projection_difference(reference: Camera, candidate: Camera, fit_rotation: bool,
                          grid_width: int | None = None) -> dict:
    """Projection difference of candidate against reference over the reference imager (grid_width
    None: ProjectionDiffOptions' default).

    Returns dict(grid_u (W,), grid_v (H,), diff_px (H, W), median, p95, max, rms, num_valid,
    num_points, fitted_rotation_deg). See calib/eval/projection_diff.h for the definition.
    """
    try:
        return _core.projection_difference(reference.model, list(reference.params), reference.resolution,
                                           candidate.model, list(candidate.params), candidate.resolution,
                                           fit_rotation, grid_width)
    except (ValueError, RuntimeError) as e:
        raise InputError(f"projection difference {candidate.name}: {e}") from None


# ----------------------------------------------------------------------------------------------
# Reprojection on shared detections


def solve_target_pose(cam: Camera, pts: np.ndarray, uv: np.ndarray, model=None):
    """cam_from_target (4x4) fitted to the corners uv of target points pts with cam fixed, and
    the pixel residual norm of every corner; None when the pose cannot be solved.

    The core's one target-pose estimator (calib/solvers/pose_init.h: IPPE on unprojected rays,
    then Gauss-Newton on the pixel residuals), with no RMS limit: a poor calibration must show
    its large residuals, not lose its frames. model: cam.core_model(), when the caller has it.
    """
    model = cam.core_model() if model is None else model
    pose = _core.estimate_planar_target_pose(model, uv, pts, max_rms_px=math.inf)
    if pose is None:
        return None
    T = np.asarray(pose["cam_from_target"])
    proj, ok = model.project(pts @ T[:3, :3].T + T[:3, 3])
    if not ok.all():
        return None
    return T, np.linalg.norm(proj - uv, axis=1)


def reprojection_comparison(cand: Camera, ref: Camera, detections_csv: Path, target_yaml: Path,
                            min_corners: int = 8, max_frames: int | None = None) -> dict:
    """RMS of each calibration on the same detected corners, with only the target poses re-solved.

    Frames with fewer than min_corners corners, or where either pose solve fails, are left out of
    both; so both numbers are over exactly the same corners. max_frames: evenly subsample the
    frames (None = all).
    """
    from eurocalib.util import progress

    path = Path(detections_csv)
    d = _core.read_detections_csv(str(path))
    t_ns, ids, uv = np.asarray(d["t_ns"]), np.asarray(d["corner_id"]), np.asarray(d["uv"], dtype=float)
    pts_all = np.asarray(_core.read_target_yaml(str(target_yaml)).points(), dtype=float)
    if ids.size and (ids.min() < 0 or ids.max() >= len(pts_all)):
        raise InputError(f"{path}: corner_id {int(ids.max())} outside the target's {len(pts_all)} points ({target_yaml})")
    order = np.argsort(t_ns, kind="stable")
    t_ns, ids, uv = t_ns[order], ids[order], uv[order]
    starts = np.flatnonzero(np.r_[True, t_ns[1:] != t_ns[:-1]])
    ends = np.r_[starts[1:], len(t_ns)]
    frames = [(s, e) for s, e in zip(starts, ends) if e - s >= min_corners]
    if max_frames is not None and len(frames) > max_frames:
        frames = [frames[i] for i in np.linspace(0, len(frames) - 1, max_frames).round().astype(int)]
    res_c, res_r, used = [], [], 0
    same = cand.model == ref.model and np.array_equal(cand.params, ref.params)  # solve once
    model_c, model_r = cand.core_model(), ref.core_model()
    for s, e in progress(frames, desc=f"reprojection {cand.name}", unit="frame"):
        pts, q = pts_all[ids[s:e]], uv[s:e]
        a = solve_target_pose(cand, pts, q, model_c)
        b = a if same else solve_target_pose(ref, pts, q, model_r)
        if a is None or b is None:
            continue
        res_c.append(a[1])
        res_r.append(b[1])
        used += 1
    if not used:
        return {"detections": str(path), "frames": 0, "corners": 0, "candidate": None, "reference": None,
                "note": "no frame with a solvable target pose"}
    rc, rr = np.concatenate(res_c), np.concatenate(res_r)

    def stats(r):
        return {"rms_px": float(np.sqrt(np.mean(r ** 2))), "median_px": float(np.median(r)),
                "p95_px": float(np.percentile(r, 95)), "max_px": float(r.max())}

    return {"detections": str(path), "frames": used, "frames_skipped": len(frames) - used,
            "corners": int(rc.size), "candidate": stats(rc), "reference": stats(rr)}
