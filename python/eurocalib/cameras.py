"""Camera intrinsics and rig extrinsics from target corners (the library behind
`eurocalib calibrate-cameras`).

SYNOPSIS

    >>> from eurocalib import cameras as cc
    >>> obs = cc.load_detections("DET", ["cam0", "cam1"], resolution={"cam0": (752, 480),
    ...                                                               "cam1": (752, 480)})  # doctest: +SKIP
    >>> target = cc.read_target("april_6x6.yaml")                                       # doctest: +SKIP
    >>> result = cc.calibrate(obs, target, model="pinhole-radtan")                      # doctest: +SKIP
    >>> result.cameras[0]["params"][:2], result.usable                                  # doctest: +SKIP
    ([460.3, 459.9], True)

The solve itself is C++ (calib/solvers/camera_calibration.h): Zhang initialisation, PnP, one
joint Ceres problem over every camera's intrinsics, the camera-to-cam0 transforms and one target
pose per frame, a robust pass that flags outliers, a least-squares pass, and the covariance of
the intrinsics and extrinsics with the target poses eliminated (Schur complement).

observations: dict camera name -> dict(width, height, t_ns int64[N], corner_id int[N],
uv float[N, 2]) in the detections.csv layout (data_specs/detections_csv.md).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eurocalib import _solver, geometry
from eurocalib.errors import InputError
from eurocalib.report.cameras import html_tables, write_plots

MODELS = ("pinhole-radtan", "pinhole-equi")
PARAM_NAMES = {
    "pinhole-radtan": ["fu", "fv", "cu", "cv", "k1", "k2", "p1", "p2"],
    "pinhole-equi": ["fu", "fv", "cu", "cv", "k1", "k2", "k3", "k4"],
}


def read_target(path: str | os.PathLike):
    """Kalibr target yaml -> TargetConfig (InputError naming the line if malformed)."""
    from eurocalib import _core

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such target file (expected a Kalibr target yaml)")
    return _core.read_target_yaml(str(p))


def load_detections(det_dir: str | os.PathLike, cameras, resolution: dict) -> dict:
    """Read DET/<cam>/detections.csv (the detect command's layout) for each camera.

    resolution: camera name -> (width, height) px (from the dataset's sensor.yaml).
    """
    from eurocalib import _core

    out = {}
    for name in cameras:
        path = Path(det_dir) / name / "detections.csv"
        if not path.is_file():
            raise InputError(f"{path}: no such file (expected the detect command's output for {name})")
        d = _core.read_detections_csv(str(path))
        w, h = resolution[name]
        out[name] = dict(width=int(w), height=int(h), **d)
    return out


@dataclass
class CalibrationResult(_solver.SolverResult):
    """What calibrate() returns: the C++ result dict (`raw`, SI units) with its trust
    (problems, warnings, usable, status) plus convenient views."""

    model: str

    @property
    def cameras(self) -> list:
        return self.raw["cameras"]

    @property
    def names(self) -> list:
        return list(self.raw["names"])

    def camera_model(self, i: int):
        return self.cameras[i]["camera"]

    def projection_uncertainty(self, i: int) -> dict:
        """Camera i's projection uncertainty map (C++ ProjectionUncertainty): dict(distance_m,
        grid_u (W,), grid_v (H,), std_px (H, W), median, p95, max), px; sqrt(trace Var(q)) of the
        projection of points at distance_m, propagated from the full covariance of the solve."""
        return self.cameras[i]["projection_uncertainty"]

    def projection_uncertainty_infinity(self, i: int) -> dict:
        """The same map of points at infinity: the counterpart of a projection difference with the
        implied rotation fitted (compare's, calib/eval/projection_diff.h)."""
        return self.cameras[i]["projection_uncertainty_infinity"]

    def projection_uncertainty_intrinsics_only(self, i: int) -> dict:
        """The same map of the intrinsics alone (their marginal covariance, rays held in the
        camera, no rotation fitted; distance_m inf): the counterpart of swapping in other
        intrinsics, compare's intrinsics-only projection difference."""
        return self.cameras[i]["projection_uncertainty_intrinsics_only"]

    def intrinsics_covariance(self, i: int) -> np.ndarray:
        """8x8 marginal covariance of camera i's intrinsics (CameraModel order, px and unitless),
        the extrinsics and target poses eliminated; NaN when the covariance was not computed."""
        cov = np.asarray(self.raw["covariance"], float)
        if cov.shape[0] < 8 * (i + 1):
            return np.full((8, 8), np.nan)
        return cov[8 * i:8 * i + 8, 8 * i:8 * i + 8]

    def extrinsics_covariance(self, i: int) -> np.ndarray:
        """6x6 covariance of camera i's cam_from_cam0 [rotation vector (rad, left, in camera i),
        translation (m)]; i >= 1."""
        e = 8 * len(self.cameras) + 6 * (i - 1)
        cov = np.asarray(self.raw["covariance"], float)
        if cov.shape[0] < e + 6:  # the run stopped before the covariance
            return np.full((6, 6), np.nan)
        return cov[e:e + 6, e:e + 6]

    def residuals(self, i: int):
        """(uv, residual, inlier, t_ns) of camera i's corners; residual = predicted - observed."""
        sel = np.asarray(self.raw["obs_camera"]) == i
        return (self.raw["obs_uv"][sel], self.raw["obs_residual"][sel],
                np.asarray(self.raw["obs_inlier"])[sel], np.asarray(self.raw["obs_t_ns"])[sel])


def make_options(model: str | None = None, **kw):
    """CameraCalibrationOptions with the model and any field by name (see camera_calibration.h);
    None keeps the C++ default."""
    from eurocalib import _core

    if model is not None and model not in MODELS:
        raise InputError(f"model {model!r} (expected one of {', '.join(MODELS)})")
    return _solver.set_options(_core.CameraCalibrationOptions(), model=model, **kw)


def calibrate(observations: dict, target, model: str | None = None, options=None,
              progress=None) -> CalibrationResult:
    """Solve the rig. observations: ordered dict name -> detections (cam0 first = reference).
    progress: optional callable given a dict per stage start and Ceres iteration (_solver.call)."""
    from eurocalib import _core

    o = options if options is not None else make_options(model)
    cams = [dict(name=n, **d) for n, d in observations.items()]
    for c in cams:
        if len(c["t_ns"]) == 0:
            raise InputError(f"{c['name']}: no corners detected (expected detections of the target)")
    raw = _solver.call(_core.calibrate_cameras, cams, np.asarray(target.points(), float), o, progress=progress)
    return CalibrationResult(raw=raw, model=o.model)


def split_frames(observations: dict, block_s: float):
    """Two disjoint halves of the frames for cross-validation: time blocks of block_s seconds
    from the first frame, even blocks in the first half, odd ones in the second (adjacent frames
    see the target from almost the same pose, so frame-by-frame interleaving would not give
    independent halves). Returns two observation dicts of the same layout."""
    if not block_s > 0:
        raise InputError(f"cross-validation block of {block_s} s (expected > 0)")
    t0 = min(int(np.min(d["t_ns"])) for d in observations.values() if len(d["t_ns"]))
    halves = ({}, {})
    for n, d in observations.items():
        block = (np.asarray(d["t_ns"], np.int64) - t0) // int(round(block_s * 1e9))
        for h in (0, 1):
            sel = block % 2 == h
            halves[h][n] = dict(d, t_ns=np.asarray(d["t_ns"])[sel], corner_id=np.asarray(d["corner_id"])[sel],
                                uv=np.asarray(d["uv"])[sel])
    return halves


def _stats(v) -> dict:
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    if not len(v):
        return {"median": None, "p95": None, "max": None}
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)), "max": float(v.max())}


def cross_validate(observations: dict, target, model: str | None = None, block_s: float = 2.0,
                   options=None, progress=None) -> dict:
    """mrcal's check for model error: calibrate two disjoint halves of the frames (split_frames)
    and difference their projections over each imager (calib/eval/projection_diff.h, the rotation
    the two intrinsics imply fitted, as compare does). Without model error the difference is noise:
    about sqrt(u_a^2 + u_b^2) of the halves' projection uncertainties u at infinity (where the
    fitted difference compares); much more means the model cannot describe the lens (or the data
    hold a systematic error).

    Returns dict(block_s, halves [{frames, status, problems}], cameras {name: {projection_diff_px
    {median, p95, max}, expected_px {median, p95, max}, grid_u, grid_v, diff_px (H, W)}}) with the
    maps as arrays (report.json keeps the statistics); a camera whose halves do not both solve has
    projection_diff_px None and a note.
    """
    from eurocalib import _core

    halves = split_frames(observations, block_s)
    results, info = [], []
    for h in halves:
        frames = len(np.unique(np.concatenate([np.asarray(d["t_ns"]) for d in h.values()])))
        try:
            r = calibrate(h, target, model=model, options=options, progress=progress)
        except InputError as e:
            results.append(None)
            info.append({"frames": int(frames), "status": "failed", "problems": [str(e)]})
            continue
        results.append(r)
        info.append({"frames": int(frames), "status": r.status, "problems": list(r.problems)})
    cams = {}
    for i, name in enumerate(observations):
        entry = {"projection_diff_px": None, "expected_px": None}
        ra, rb = results
        if ra is None or rb is None or not np.all(np.isfinite(ra.cameras[i]["params"] + rb.cameras[i]["params"])):
            entry["note"] = "a half did not solve"
            cams[name] = entry
            continue
        d = observations[name]
        res = [int(d["width"]), int(d["height"])]
        # The fitted difference is of points at infinity: so is its noise-only prediction.
        ua, ub = ra.projection_uncertainty_infinity(i), rb.projection_uncertainty_infinity(i)
        try:
            diff = _core.projection_difference(ra.model, list(ra.cameras[i]["params"]), res, rb.model,
                                               list(rb.cameras[i]["params"]), res, True, len(ua["grid_u"]) or 60)
        except (ValueError, RuntimeError) as e:
            entry["note"] = f"projection difference: {e}"
            cams[name] = entry
            continue
        entry["projection_diff_px"] = {k: float(diff[k]) for k in ("median", "p95", "max")}
        if np.shape(ua["std_px"]) == np.shape(diff["diff_px"]) == np.shape(ub["std_px"]):
            entry["expected_px"] = _stats(np.hypot(ua["std_px"], ub["std_px"]))
            entry["widening"] = uncertainty_widening(diff["diff_px"], np.hypot(ua["std_px"], ub["std_px"]),
                                                     len(ra.cameras[i]["params"]))
        if not (ra.usable and rb.usable):
            entry["note"] = "a half is untrusted: " + "; ".join(ra.problems + rb.problems)
        entry.update(grid_u=np.asarray(diff["grid_u"]), grid_v=np.asarray(diff["grid_v"]),
                     diff_px=np.asarray(diff["diff_px"]))
        cams[name] = entry
    return {"block_s": float(block_s), "halves": info, "cameras": cams}


# How far a cross-validation's halves may differ by noise alone before the stated uncertainty is
# widened: the 99th percentile of chi^2 / dof. The fitted difference of two 8-parameter
# calibrations has dof = 8 - 3 (the fitted rotation), its squared map summed over the imager
# behaves like a scaled chi^2 of that dof (the grid points are strongly correlated: a smooth map
# of few free parameters), so r^2 = sum D^2 / sum E^2 above chi2.ppf(0.99, 5) / 5 = 3.0
# (r > 1.74) happens by noise once in a hundred runs.
WIDENING_QUANTILE = 0.99


def uncertainty_widening(diff_px, expected_px, num_params: int) -> dict:
    """The factor s by which a cross-validation widens the stated uncertainty.

    Without model error the fitted difference D(q) of the halves at grid pixel q has
    E[D(q)^2] = E(q)^2 = u_a(q)^2 + u_b(q)^2 (the halves' uncertainties at infinity). Model error
    adds to each half an error m_h(q) of variance M(q) that depends on the frames it saw; for
    independent halves E[D^2] = E^2 + 2 M, so M = (D^2 - E^2) / 2. A systematic error does not
    average down with more frames of the same kind, so the whole recording carries the same M;
    its noise-only variance is u^2 = E^2 / 4 (each half has half the data: u_h^2 = 2 u^2). The
    honest variance u^2 + M, over the noise-only u^2, is then
        s^2 = 1 + 2 (D^2 - E^2) / E^2 = 2 r^2 - 1,   r^2 = D^2 / E^2,
    taken as one scale of the covariance (Sigma_honest = s^2 Sigma) with r measured two ways, the
    larger kept so that the image corners, where a lens model usually fails first, are covered:
      r_rms = sqrt(sum_q D(q)^2 / sum_q E(q)^2)   (the whole imager)
      r_p95 = p95_q D(q) / p95_q E(q)             (the worst 5 % of the imager)
    Widened (factor s) only when r exceeds the noise bound sqrt(chi2.ppf(WIDENING_QUANTILE, k) / k),
    k = num_params - 3; else factor 1. Cross-validation sees the part of the model error that
    differs between the halves, not a bias both share: s can still fall short of it.

    Returns dict(factor, rms_ratio, p95_ratio, threshold_ratio, widened)."""
    from scipy.stats import chi2

    D, E = np.asarray(diff_px, float), np.asarray(expected_px, float)
    ok = np.isfinite(D) & np.isfinite(E) & (E > 0)
    k = max(1, int(num_params) - 3)
    threshold = float(np.sqrt(chi2.ppf(WIDENING_QUANTILE, k) / k))
    if ok.sum() < 3:
        return {"factor": 1.0, "rms_ratio": None, "p95_ratio": None, "threshold_ratio": threshold, "widened": False}
    rms = float(np.sqrt(np.sum(D[ok] ** 2) / np.sum(E[ok] ** 2)))
    p95 = float(np.percentile(D[ok], 95) / np.percentile(E[ok], 95))
    r = max(rms, p95)
    widened = bool(r > threshold)
    return {"factor": float(np.sqrt(2 * r * r - 1)) if widened else 1.0, "rms_ratio": rms, "p95_ratio": p95,
            "threshold_ratio": threshold, "widened": widened}


def max_projection_difference(cam_a, cam_b, uv: np.ndarray) -> float:
    """Largest |pi_b(ray_a(uv)) - uv| over pixels uv (no fitted rotation), px."""
    rays, ok = cam_a.unproject(np.asarray(uv, float))
    p, ok2 = cam_b.project(rays[ok])
    d = np.linalg.norm(p - np.asarray(uv, float)[ok], axis=1)
    return float(np.nanmax(d)) if len(d) else float("nan")


# ----------------------------------------------------------------------------------------------
# Outputs of the command


def _has_T_BS(sensor_yaml: Path) -> bool:
    import re

    return bool(re.search(r"^\s*T_BS\s*:", sensor_yaml.read_text(errors="replace"), re.M))


def _finite_or_none(v):
    return float(v) if np.isfinite(v) else None


def build_report(ds, names, target, result: CalibrationResult, obs: dict, body_is_cam0: bool,
                 T_BS: dict, cross_validation: dict | None = None) -> dict:
    """report.json content (data_specs/calibrate_cameras_report.md)."""
    raw = result.raw
    pn = PARAM_NAMES[result.model]
    cams = {}
    for i, c in enumerate(result.cameras):
        entry = {
            "resolution": [obs[c["name"]]["width"], obs[c["name"]]["height"]],
            "reprojection_rms_px": c["reprojection_rms_px"],
            "frames_used": c["frames_used"],
            "frames_rejected": c["frames_rejected"],
            "corners_used": c["corners_used"],
            "corners_rejected": c["corners_rejected"],
            "coverage": c["coverage"],
            "parameter_names": pn,
        }
        # The stated uncertainty is the noise-only one widened by what cross-validation reveals
        # beyond the noise (uncertainty_widening; factor 1 without --cross-validate).
        cv = cross_validation["cameras"][c["name"]] if cross_validation is not None else {}
        wid = cv.get("widening") or {}
        s = float(wid.get("factor", 1.0))
        cov = result.intrinsics_covariance(i)
        entry.update({
            "intrinsics": list(map(float, c["params"])),
            "intrinsics_std": [float(v) * s for v in c["params_std"]],
            "intrinsics_covariance": (s * s * cov).tolist() if np.all(np.isfinite(cov)) else None,
            "T_BS": T_BS[c["name"]].tolist(),
        })
        noise_only = {}
        for key, u, extra in (("projection_uncertainty_px", result.projection_uncertainty(i), "fitted"),
                              ("projection_uncertainty_at_infinity_px", result.projection_uncertainty_infinity(i), "fitted"),
                              ("projection_uncertainty_intrinsics_only_px", result.projection_uncertainty_intrinsics_only(i),
                               "intrinsics_only")):
            if u["median"] is None or not np.isfinite(u["median"]):
                continue
            stats = {k: float(u[k]) for k in ("median", "p95", "max")}
            noise_only[key] = dict(stats)
            entry[key] = {k: v * s for k, v in stats.items()}
            if key == "projection_uncertainty_px":
                entry[key]["distance_m"] = float(u["distance_m"])
            # which projection difference of compare (compare_report.md) each map is the 1-sigma of
            entry[key]["comparison"] = extra
        if cross_validation is not None:
            entry["cross_validation"] = {k: cv[k] for k in ("projection_diff_px", "expected_px", "widening", "note")
                                         if k in cv}
            entry["intrinsics_std_noise_only"] = list(map(float, c["params_std"]))
            entry["projection_uncertainty_noise_only_px"] = noise_only
        # Difference to the calibration the input dataset ships, over the corners we used.
        s = ds.sensor(c["name"])
        if s.intrinsics and s.distortion_coefficients and len(s.intrinsics) == 4:
            from eurocalib import _core
            from eurocalib.io import formats

            try:
                m = formats.model_from_distortion(s.distortion_model)
            except Exception:
                m = None
            if m == result.model and len(s.distortion_coefficients) == 4 and s.resolution:
                shipped = _core.CameraModel(m, int(s.resolution[0]), int(s.resolution[1]),
                                            list(s.intrinsics) + list(s.distortion_coefficients))
                uv, _, inl, _ = result.residuals(i)
                entry["input_calibration"] = {
                    "intrinsics": list(s.intrinsics) + list(s.distortion_coefficients),
                    "max_projection_difference_px": max_projection_difference(
                        shipped, result.camera_model(i), uv[inl]) if inl.any() else None,
                }
        cams[c["name"]] = entry
    extr = {}
    for i, c in enumerate(result.cameras[1:], start=1):
        T = np.asarray(c["cam_from_cam0"])
        cov = result.extrinsics_covariance(i)
        # First order: the baseline |t| moves along t / |t|; the angle of Exp(phi) R along R's axis.
        t = T[:3, 3]
        axis = geometry.rot_to_rotvec(T[:3, :3])
        axis = axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 0 else axis
        extr[c["name"]] = {
            "T": T.tolist(),
            "rotation_deg": geometry.rotation_angle_deg(T[:3, :3]),
            "rotation_angle_std_deg": _finite_or_none(np.degrees(np.sqrt(np.maximum(0.0, axis @ cov[:3, :3] @ axis)))),
            "baseline_m": float(np.linalg.norm(t)),
            "baseline_std_m": _finite_or_none(np.sqrt(np.maximum(0.0, t @ cov[3:, 3:] @ t)) / np.linalg.norm(t))
            if np.linalg.norm(t) > 0 else None,
            "rotation_std_rad": list(map(float, c["rotation_std_rad"])),
            "rotation_std_deg": list(map(float, np.degrees(c["rotation_std_rad"]))),
            "translation_std_m": list(map(float, c["translation_std_m"])),
        }
    report = {
        "command": "calibrate-cameras",
        "status": result.status,
        "status_reason": result.status_reason,
        "model": result.model,
        "reference_camera": names[0],
        "body_frame": "cam0" if body_is_cam0 else "input",
        "target": {"type": str(target.type).split(".")[-1], "num_points": int(target.num_points())},
        "cameras": cams,
        "extrinsics": {f"T_{k}_{names[0]}": v for k, v in extr.items()},
        "solver": {
            "iterations": raw["solver_iterations"],
            "seconds": raw["solve_seconds"],
            "stage_seconds": {k: v for k, v in raw["stage_seconds"]},
            "residual_sigma_px": raw["residual_sigma_px"],
            "scaled_rcond": raw["scaled_rcond"],
            "frames": int(len(raw["frame_t_ns"])),
            "frames_used": int(np.count_nonzero(raw["frame_used"])),
        },
    }
    if len(names) > 1 and names[1] in extr:
        report["T_cam1_cam0"] = extr[names[1]]
    if cross_validation is not None:
        report["cross_validation"] = {"block_s": cross_validation["block_s"], "halves": cross_validation["halves"]}
        found = model_error_warnings(cams, result.model)
        report["notes"] = widening_notes(cams)
        report["status_reason"] = list(report["status_reason"]) + found
        if found and report["status"] == "ok":
            report["status"] = "warning"
    return report


# The halves of a cross-validation differ by noise alone when the lens model fits: expected_px is
# the two halves' projection uncertainties combined. A difference (median or p95) beyond this many
# times that is the data disagreeing with the model (the synthetic radtan cameras stay within it).
MODEL_ERROR_RATIO = 3.0


def model_error_warnings(cameras: dict, model: str) -> list[str]:
    """One warning per camera whose cross-validation halves differ, at the median or the p95, by
    more than MODEL_ERROR_RATIO times what the noise explains (report.json camera entries)."""
    out = []
    for name, e in cameras.items():
        cv = e.get("cross_validation") or {}
        d, x = cv.get("projection_diff_px"), cv.get("expected_px")
        if not d or not x or not x.get("median") or not x.get("p95"):
            continue
        # the median and the p95 each: model error is often confined to the image corners
        worst = max(("median", "p95"), key=lambda k: d[k] / x[k])
        if not d[worst] > MODEL_ERROR_RATIO * x[worst]:
            continue
        out.append(f"{name}: the calibrations of two disjoint halves of the frames differ by {d[worst]:.3f} px "
                   f"({worst}; median {d['median']:.3f} px), {d[worst] / x[worst]:.0f}x what the noise explains "
                   f"({x[worst]:.3f} px): the {model} model does not fit this lens everywhere (model error; "
                   f"the cross-validation map shows where); the noise alone would make the stated uncertainty "
                   f"optimistic, so it is widened (notes)")
    return out


def widening_notes(cameras: dict) -> list[str]:
    """A plain-words note per camera whose stated uncertainty a cross-validation widened."""
    out = []
    for name, e in cameras.items():
        w = (e.get("cross_validation") or {}).get("widening") or {}
        if not w.get("widened"):
            continue
        io = e.get("projection_uncertainty_intrinsics_only_px") or {}
        no = (e.get("projection_uncertainty_noise_only_px") or {}).get("projection_uncertainty_intrinsics_only_px") or {}
        out.append(f"{name}: the halves differ by {max(w['rms_ratio'], w['p95_ratio']):.1f}x what the noise explains "
                   f"(whole imager {w['rms_ratio']:.1f}x, worst 5 % {w['p95_ratio']:.1f}x; noise alone stays below "
                   f"{w['threshold_ratio']:.2f}x in 99 % of runs), so the stated uncertainties (intrinsics_std, "
                   f"intrinsics_covariance, the projection uncertainties) are widened {w['factor']:.1f}x to cover the "
                   f"model error" + (f": intrinsics-only p95 {io['p95']:.3f} px instead of the noise-only "
                                     f"{no['p95']:.3f} px" if io.get("p95") and no.get("p95") else "")
                   + "; the noise-only figures are kept under *_noise_only")
    return out


def write_outputs(out: Path, ds, names, target, result: CalibrationResult, obs: dict, plots: bool = True,
                  cross_validation: dict | None = None, recording=()) -> dict:
    """Write sensor.yaml files, camchain.yaml, .cameramodel files (usable results only),
    report.json / report.html and plots (always). cross_validation: cross_validate()'s result,
    reported when given; recording: the streams of the page's Recording table (io.sources'
    recording_streams). Returns the report dict."""
    from eurocalib import _core
    from eurocalib.io import formats
    from eurocalib.util import mark_T_BS_estimated, write_json

    out = Path(out)
    cam0_yaml = ds.mav0 / names[0] / "sensor.yaml"
    body_is_cam0 = not _has_T_BS(cam0_yaml)
    T_BS0 = np.eye(4) if body_is_cam0 else np.asarray(ds.sensor(names[0]).T_BS, float)
    T_BS = {}
    for c in result.cameras:
        # body_from_cam = body_from_cam0 * cam0_from_cam
        T_BS[c["name"]] = T_BS0 @ geometry.invert_T(c["cam_from_cam0"])
    T_BS[names[0]] = T_BS0
    report = build_report(ds, names, target, result, obs, body_is_cam0, T_BS, cross_validation)
    images = write_plots(out, result, cross_validation) if plots else []
    if result.usable:
        kalibr = []
        for c in result.cameras:
            name = c["name"]
            s = ds.sensor(name)
            s.camera_model = "pinhole"
            s.intrinsics = [float(v) for v in c["params"][:4]]
            s.distortion_model = "radial-tangential" if result.model == "pinhole-radtan" else "equidistant"
            s.distortion_coefficients = [float(v) for v in c["params"][4:]]
            s.resolution = [obs[name]["width"], obs[name]["height"]]
            s.T_BS = T_BS[name]
            if name != names[0]:  # cam0's T_BS is the input's; this one holds an estimate
                mark_T_BS_estimated(s, f"T_BS: {names[0]}'s composed with the {names[0]}-to-{name} transform "
                                       "estimated by eurocalib calibrate-cameras")
            if body_is_cam0:
                s.comment = (s.comment + " " if s.comment else "") + f"(T_BS: body frame = {names[0]}, no input T_BS)"
            _core.write_sensor_yaml(str(out / "mav0" / name / "sensor.yaml"), s)
            cam = formats.Camera(name=name, model=result.model, intrinsics=s.intrinsics,
                                 distortion=s.distortion_coefficients, resolution=s.resolution,
                                 T_BS=T_BS[name], reference="cam0" if body_is_cam0 else "body")
            kalibr.append(cam)
            if result.model == "pinhole-radtan":
                formats.write_mrcal_cameramodel(out / f"{name}.cameramodel", cam)
        formats.write_kalibr_camchain(out / "camchain.yaml", kalibr, imucam=False)
    write_json(out / "report.json", report)
    from eurocalib.report import command_line, recording_summary, write_html_report

    summary, tables = html_tables(report)
    summary = recording_summary(recording) + summary
    write_html_report(out, "calibrate-cameras", report, images=images, summary=summary, tables=tables,
                      command=command_line())
    return report
