"""Camera intrinsics and rig extrinsics from target corners (the library behind
`eurocalib calibrate-cameras`).

SYNOPSIS

    >>> from eurocalib import camera_calibration as cc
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

    def residuals(self, i: int):
        """(uv, residual, inlier, t_ns) of camera i's corners; residual = predicted - observed."""
        sel = np.asarray(self.raw["obs_camera"]) == i
        return (self.raw["obs_uv"][sel], self.raw["obs_residual"][sel],
                np.asarray(self.raw["obs_inlier"])[sel], np.asarray(self.raw["obs_t_ns"])[sel])


def make_options(model: str = "pinhole-radtan", **kw):
    """CameraCalibrationOptions with the model and any field by name (see camera_calibration.h)."""
    from eurocalib import _core

    if model not in MODELS:
        raise InputError(f"model {model!r} (expected one of {', '.join(MODELS)})")
    return _solver.set_options(_core.CameraCalibrationOptions(), model=model, **kw)


def calibrate(observations: dict, target, model: str = "pinhole-radtan", options=None,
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


def projection_std_px(result: CalibrationResult, i: int, uv: np.ndarray) -> np.ndarray:
    """1-sigma projection uncertainty (px, norm of the 2-D std) of camera i at pixels uv, from the
    intrinsics covariance, by finite differences of the projection of the fixed rays."""
    cam = result.camera_model(i)
    rays, ok = cam.unproject(np.asarray(uv, float))
    P = np.asarray(result.cameras[i]["params"], float)
    cov = result.raw["covariance"][8 * i:8 * i + 8, 8 * i:8 * i + 8]
    from eurocalib import _core

    J = np.zeros((len(uv), 2, 8))
    base, _ = cam.project(rays)
    for k in range(8):
        h = 1e-6 * max(1.0, abs(P[k]))
        Q = P.copy()
        Q[k] += h
        c2 = _core.CameraModel(cam.model, cam.width, cam.height, Q.tolist())
        J[:, :, k] = (c2.project(rays)[0] - base) / h
    C = np.einsum("nik,kl,njl->nij", J, cov, J)
    return np.sqrt(np.trace(C, axis1=1, axis2=2))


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


def build_report(ds, names, target, result: CalibrationResult, obs: dict, body_is_cam0: bool,
                 T_BS: dict) -> dict:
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
            "intrinsics": list(map(float, c["params"])),
            "intrinsics_std": list(map(float, c["params_std"])),
            "T_BS": T_BS[c["name"]].tolist(),
        }
        # Difference to the calibration the input dataset ships, over the corners we used.
        s = ds.sensor(c["name"])
        if s.intrinsics and s.distortion_coefficients and len(s.intrinsics) == 4:
            from eurocalib import _core, formats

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
        extr[c["name"]] = {
            "T": T.tolist(),
            "rotation_deg": geometry.rotation_angle_deg(T[:3, :3]),
            "baseline_m": float(np.linalg.norm(T[:3, 3])),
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
    return report


def write_plots(out: Path, result: CalibrationResult) -> list:
    """Residual scatter, residual norm vs radius, per-frame RMS over time, coverage; per camera."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from eurocalib._util import save_figure

    paths = []
    for i, c in enumerate(result.cameras):
        name = c["name"]
        uv, res, inl, t = result.residuals(i)
        ok = inl & np.isfinite(res).all(axis=1)
        cam = result.camera_model(i)
        fig, ax = plt.subplots(1, 4, figsize=(20, 4.6))
        r = res[ok]
        ax[0].scatter(r[:, 0], r[:, 1], s=1, alpha=0.2)
        bad = (~inl) & np.isfinite(res).all(axis=1)
        if bad.any():
            ax[0].scatter(res[bad, 0], res[bad, 1], s=4, c="r", label=f"outliers ({bad.sum()})")
            ax[0].legend(loc="upper right")
        lim = max(1.0, float(np.percentile(np.abs(r), 99.9))) if len(r) else 1.0
        ax[0].set(xlim=(-lim, lim), ylim=(-lim, lim), aspect="equal", xlabel="du [px]", ylabel="dv [px]",
                  title=f"{name}: residuals (RMS {c['reprojection_rms_px']:.3f} px)")
        rad = np.hypot(uv[ok, 0] - cam.params[2], uv[ok, 1] - cam.params[3])
        ax[1].scatter(rad, np.linalg.norm(r, axis=1), s=1, alpha=0.2)
        ax[1].set(xlabel="distance from the principal point [px]", ylabel="|residual| [px]",
                  title="residual vs radius")
        t0 = int(t.min()) if len(t) else 0
        frames, inv = np.unique(t[ok], return_inverse=True)
        sq = np.bincount(inv, weights=(r ** 2).sum(axis=1))
        n = np.bincount(inv)
        ax[2].plot((frames - t0) * 1e-9, np.sqrt(sq / np.maximum(n, 1)), ".", ms=2)
        ax[2].set(xlabel="time [s]", ylabel="frame RMS [px]", title="per-frame RMS")
        ax[3].scatter(uv[ok, 0], uv[ok, 1], s=1, alpha=0.1)
        ax[3].set(xlim=(0, cam.width), ylim=(cam.height, 0), aspect="equal",
                  title=f"corner coverage ({100 * c['coverage']:.0f}% of cells)", xlabel="u [px]", ylabel="v [px]")
        p = out / "plots" / f"{name}_residuals.png"
        save_figure(fig, p)
        paths.append((p, f"{name}: residual scatter, residual vs radius, per-frame RMS, coverage"))
    return paths


def write_outputs(out: Path, ds, names, target, result: CalibrationResult, obs: dict, plots: bool = True) -> dict:
    """Write sensor.yaml files, camchain.yaml, .cameramodel files (usable results only),
    report.json / report.html and plots (always). Returns the report dict."""
    from eurocalib import _core, formats
    from eurocalib._util import mark_T_BS_estimated, write_json

    out = Path(out)
    cam0_yaml = ds.mav0 / names[0] / "sensor.yaml"
    body_is_cam0 = not _has_T_BS(cam0_yaml)
    T_BS0 = np.eye(4) if body_is_cam0 else np.asarray(ds.sensor(names[0]).T_BS, float)
    T_BS = {}
    for c in result.cameras:
        # body_from_cam = body_from_cam0 * cam0_from_cam
        T_BS[c["name"]] = T_BS0 @ geometry.invert_T(c["cam_from_cam0"])
    T_BS[names[0]] = T_BS0
    report = build_report(ds, names, target, result, obs, body_is_cam0, T_BS)
    images = write_plots(out, result) if plots else []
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
    try:
        from eurocalib.report import Table, command_line, write_html_report

        rows = [[n, e["reprojection_rms_px"], e["frames_used"], e["frames_rejected"], e["corners_used"],
                 e["corners_rejected"], e["coverage"]] for n, e in report["cameras"].items()]
        tables = [Table("Cameras", ["camera", "RMS [px]", "frames", "rejected", "corners", "rejected", "coverage"], rows)]
        for n, e in report["cameras"].items():
            tables.append(Table(f"{n} intrinsics", ["parameter", "value", "std"],
                                [[k, v, s] for k, v, s in zip(e["parameter_names"], e["intrinsics"], e["intrinsics_std"])]))
        write_html_report(out, "calibrate-cameras", report, images=images, tables=tables, command=command_line())
    except ImportError:  # pragma: no cover - report.py is part of the package
        pass
    return report
