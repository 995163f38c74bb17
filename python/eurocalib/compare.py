"""Compare two calibrations: intrinsics by projection difference, extrinsics, time offsets.

A calibration is a dataset-shaped folder of sensor.yaml files (a shipped EuRoC sequence, our
outputs, synth's truth folder), a Kalibr camchain.yaml / camchain-imucam.yaml, one mrcal
.cameramodel or a folder of them, or a single sensor.yaml. Sensors are matched by name.
The report layout is data_specs/compare_report.md (schema data_specs/schemas/compare_report.schema.json).

SYNOPSIS

    >>> from eurocalib.compare import compare
    >>> res = compare("out/calib", "../shared/data/euroc/V1_01_easy_excerpt",
    ...               out_dir="out/cmp", tolerances={"rotation_deg": 0.5})          # doctest: +SKIP
    >>> res.report["cameras"]["cam0"]["projection_diff_px"]["fitted"]["p95"]       # doctest: +SKIP
    0.083
    >>> res.heatmaps["cam0"][1]["diff_px"].shape     # fitted map, numpy (rows, cols)  # doctest: +SKIP
    (38, 60)

or step by step: load_calibration -> compare_calibrations -> apply_tolerances -> write_outputs,
format_table for the terminal.

Conventions (data_specs/conventions.md): T_BS = body_from_sensor; a rotation difference is the
angle of R_BS,candidate * R_BS,reference^T; translation differences are candidate - reference in
the body frame; time offsets satisfy t_body = t_sensor + time_offset_s, and a sensor without one
is taken as 0.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from eurocalib import _core
from eurocalib.detection import locate_detections
from eurocalib.errors import InputError
from eurocalib.formats import Camera, camera_from_sensor, read_kalibr_camchain, read_mrcal_cameramodel
from eurocalib.geometry import invert_T, transform_difference
from eurocalib.yamlio import load_yaml_with_lines

REPORT_FORMAT = "eurocalib-compare-report"
REPORT_VERSION = 1
PARAM_NAMES = {
    "pinhole-radtan": ["fu", "fv", "cu", "cv", "k1", "k2", "p1", "p2"],
    "pinhole-equi": ["fu", "fv", "cu", "cv", "k1", "k2", "k3", "k4"],
}


# ----------------------------------------------------------------------------------------------
# Loading


@dataclass
class Sensor:
    """One sensor of a calibration: extrinsics, time offset and (for cameras) the camera model."""

    name: str
    sensor_type: str  # camera | imu | pose | position | visual-inertial | pointcloud | ...
    T_BS: np.ndarray  # 4x4 body_from_sensor
    reference: str = "body"  # frame T_BS maps into ("cam0" for a Kalibr camchain without IMU)
    time_offset_s: float | None = None
    camera: Camera | None = None  # when intrinsics are known


@dataclass
class Calibration:
    """What one input says about its sensors."""

    path: Path
    kind: str  # dataset | kalibr | mrcal | sensor_yaml
    sensors: dict = field(default_factory=dict)  # name -> Sensor, sorted by name
    intrinsics_std: dict = field(default_factory=dict)  # camera name -> list of 8 std devs
    std_source: str | None = None  # the report.json they came from


def _sensor_from_yaml(path: Path, name: str) -> Sensor:
    """One sensor.yaml, parsed by the io layer; a camera with intrinsics gets its Camera."""
    s = _core.read_sensor_yaml(str(path))
    cam = camera_from_sensor(s, name, path) if s.sensor_type == "camera" and s.intrinsics else None
    return Sensor(name=name, sensor_type=s.sensor_type, T_BS=np.array(s.T_BS, dtype=float),
                  time_offset_s=s.time_offset_s, camera=cam)


def _sensors_from_cameras(cams) -> dict:
    return {c.name: Sensor(name=c.name, sensor_type="camera", T_BS=c.T_BS, reference=c.reference,
                           time_offset_s=c.time_offset_s, camera=c) for c in cams}


def _yaml_kind(path: Path) -> str:
    """'kalibr' (keys cam0, cam1, ...) or 'sensor_yaml' (has sensor_type); InputError otherwise."""
    data, _ = load_yaml_with_lines(path)
    if isinstance(data, dict) and data:
        if all(isinstance(k, str) and k.startswith("cam") and k[3:].isdigit() for k in data):
            return "kalibr"
        if "sensor_type" in data:
            return "sensor_yaml"
    raise InputError(f"{path}: neither a Kalibr camchain (cam0: ...) nor a sensor.yaml (sensor_type: ...)")


def load_calibration(path) -> Calibration:
    """Read a calibration of any supported kind (see module docstring); the kind is detected.

    Raises InputError when the path is none of them, naming what was expected.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file or folder (expected a dataset folder, a Kalibr camchain or an mrcal .cameramodel)")
    if p.is_file():
        if p.suffix == ".cameramodel":
            c = read_mrcal_cameramodel(p)
            cal = Calibration(p, "mrcal", _sensors_from_cameras([c]))
        elif p.suffix in (".yaml", ".yml"):
            if _yaml_kind(p) == "kalibr":
                cal = Calibration(p, "kalibr", _sensors_from_cameras(read_kalibr_camchain(p)))
            else:
                name = p.parent.name
                cal = Calibration(p, "sensor_yaml", {name: _sensor_from_yaml(p, name)})
        else:
            raise InputError(f"{p}: unknown file kind (expected .yaml camchain / sensor.yaml or .cameramodel)")
        _attach_std(cal, [p.parent])
        return cal
    # a folder
    mav0 = p / "mav0" if (p / "mav0").is_dir() else p
    sensor_dirs = sorted(c for c in mav0.iterdir() if c.is_dir() and (c / "sensor.yaml").is_file())
    if sensor_dirs:
        sensors = {c.name: _sensor_from_yaml(c / "sensor.yaml", c.name) for c in sensor_dirs}
        cal = Calibration(p, "dataset", sensors)
        _attach_std(cal, [p, mav0, p.parent])
        return cal
    models = sorted(p.glob("*.cameramodel"))
    if models:
        cal = Calibration(p, "mrcal", _sensors_from_cameras([read_mrcal_cameramodel(m) for m in models]))
        _attach_std(cal, [p])
        return cal
    chains = sorted(p.glob("*camchain-imucam.yaml")) or sorted(p.glob("*camchain.yaml"))
    if chains:
        if len(chains) > 1:
            raise InputError(f"{p}: several camchains ({', '.join(c.name for c in chains)}); name one file")
        cal = Calibration(chains[0], "kalibr", _sensors_from_cameras(read_kalibr_camchain(chains[0])))
        _attach_std(cal, [p])
        return cal
    raise InputError(f"{p}: no mav0/<sensor>/sensor.yaml, no *.cameramodel and no *camchain*.yaml "
                     f"(expected a dataset folder, a Kalibr camchain or mrcal camera models)")


def _find_std(obj, names) -> dict:
    """camera name -> intrinsics_std from a report.json of any of our commands.

    Accepted shapes: {"cameras": {"cam0": {"intrinsics_std": [...]}}} or
    {"cameras": [{"name": "cam0", "intrinsics_std": [...]}]}, at any depth.
    """
    out = {}

    def walk(o, key=None):
        if isinstance(o, dict):
            std = o.get("intrinsics_std")
            nm = o.get("name", key)
            if std is not None and nm in names and isinstance(std, list):
                out.setdefault(nm, std)
            for k, v in o.items():
                walk(v, k)
        elif isinstance(o, list):
            for v in o:
                walk(v, key)

    walk(obj)
    return out


def _attach_std(cal: Calibration, folders) -> None:
    names = {n for n, s in cal.sensors.items() if s.camera is not None}
    for f in folders:
        rj = Path(f) / "report.json"
        if rj.is_file():
            try:
                obj = json.loads(rj.read_text())
            except (OSError, ValueError):
                continue  # an unreadable report only costs the sigma column
            std = _find_std(obj, names)
            good = {}
            for n, s in std.items():
                try:
                    vals = [float(v) for v in s]
                except (TypeError, ValueError):
                    continue
                if len(vals) in (4, 8) and all(math.isfinite(v) and v >= 0 for v in vals):
                    good[n] = vals
            if good:
                cal.intrinsics_std, cal.std_source = good, str(rj)
                return


# ----------------------------------------------------------------------------------------------
# Projection difference (C++: calib/eval/projection_diff.h)


def projection_difference(reference: Camera, candidate: Camera, fit_rotation: bool, grid_width: int = 60) -> dict:
    """Projection difference of candidate against reference over the reference imager.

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
    from eurocalib._util import progress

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


# ----------------------------------------------------------------------------------------------
# Comparison


@dataclass
class CompareResult:
    """report: the report.json dict; heatmaps: camera -> (intrinsics_only, fitted) result dicts."""

    report: dict
    heatmaps: dict = field(default_factory=dict)


def _camera_entry(cand: Camera, ref: Camera, std: list | None, grid_width: int, heat: dict) -> dict:
    entry: dict[str, Any] = {"model": {"candidate": cand.model, "reference": ref.model},
                             "resolution": {"candidate": cand.resolution, "reference": ref.resolution}}
    notes = []
    if cand.model == ref.model:
        names = PARAM_NAMES[cand.model]
        rows = []
        for i, n in enumerate(names):
            c, r = float(cand.params[i]), float(ref.params[i])
            row = {"name": n, "candidate": c, "reference": r, "difference": c - r,
                   "relative": (c - r) / abs(r) if r != 0 else None}
            if std is not None and i < len(std):
                row["candidate_std"] = std[i]
                row["difference_sigma"] = (c - r) / std[i] if std[i] > 0 else None
            rows.append(row)
        entry["parameters"] = rows
    else:
        entry["parameters"] = None
        notes.append("different lens models: parameters not comparable, projection difference only")
    if cand.resolution != ref.resolution:
        entry["projection_diff_px"] = None
        notes.append(f"resolutions differ ({cand.resolution} vs {ref.resolution}): no projection difference")
    else:
        pd = {}
        raw = projection_difference(ref, cand, False, grid_width)
        fit = projection_difference(ref, cand, True, grid_width)
        for key, r in (("intrinsics_only", raw), ("fitted", fit)):
            pd[key] = {k: float(r[k]) for k in ("median", "p95", "max", "rms")}
            pd[key].update(num_valid=int(r["num_valid"]), num_points=int(r["num_points"]))
        pd["fitted"]["rotation_deg"] = float(fit["fitted_rotation_deg"])
        pd["grid"] = {"width": int(len(raw["grid_u"])), "height": int(len(raw["grid_v"]))}
        entry["projection_diff_px"] = pd
        heat[cand.name] = (raw, fit)
    if notes:
        entry["notes"] = notes
    return entry


def _sensor_entry(sc: Sensor, sr: Sensor, relative_only: bool) -> dict:
    """T_BS and time-offset differences of one sensor (candidate sc, reference sr)."""
    entry: dict[str, Any] = {"sensor_type": sr.sensor_type or sc.sensor_type}
    if relative_only:
        return entry
    if sc.reference == sr.reference == "body":
        entry.update(transform_difference(sc.T_BS, sr.T_BS))
    else:
        entry["extrinsics_note"] = (f"not compared: extrinsics relative to {sc.reference} (candidate) and "
                                    f"{sr.reference} (reference); see camera_pairs")
    tc, tr = sc.time_offset_s, sr.time_offset_s
    if tc is not None or tr is not None:
        entry["time_offset_ms"] = {"candidate": None if tc is None else tc * 1e3,
                                   "reference": None if tr is None else tr * 1e3,
                                   "difference": ((tc or 0.0) - (tr or 0.0)) * 1e3}
    return entry


def _camera_pairs(candidate: Calibration, reference: Calibration, common: list) -> list:
    """Relative rotation and baseline of every pair of cameras, each side from its own T_BS (so the
    pair compares even when the two sides tie their cameras to different frames)."""
    cams = [n for n in common if candidate.sensors[n].sensor_type == "camera"]
    pairs = []
    for i, a in enumerate(cams):
        for b in cams[i + 1:]:
            Tc = invert_T(candidate.sensors[a].T_BS) @ candidate.sensors[b].T_BS  # a_from_b
            Tr = invert_T(reference.sensors[a].T_BS) @ reference.sensors[b].T_BS
            d = transform_difference(Tc, Tr)
            bc, br = np.linalg.norm(Tc[:3, 3]) * 1e3, np.linalg.norm(Tr[:3, 3]) * 1e3
            pairs.append({
                "pair": [a, b], "relative_rotation_deg": d["rotation_deg"],
                "baseline_mm": {"candidate": float(bc), "reference": float(br), "difference": float(bc - br)},
                "relative_translation_mm": d["translation_mm"]["total"],
            })
    return pairs


def _reprojection(candidate: Calibration, reference: Calibration, cameras, detections, target,
                  max_frames: int | None) -> tuple[dict, list]:
    """reprojection_comparison of every camera with detections in the folder detections; returns
    (camera -> result, notes on the cameras without detections)."""
    det = Path(detections)
    if not det.is_dir():
        raise InputError(f"{det}: detections folder not found (expected <camera>/detections.csv inside)")
    rep, missing = {}, []
    for n in cameras:
        try:
            path = locate_detections(det, n)
        except InputError as e:  # a camera without detections is compared without reprojection
            missing.append(str(e))
            continue
        rep[n] = reprojection_comparison(candidate.sensors[n].camera, reference.sensors[n].camera, path,
                                         Path(target), max_frames=max_frames)
    if not rep:
        raise InputError(f"no detections for any compared camera ({', '.join(cameras)}): " + "; ".join(missing))
    return rep, [f"no reprojection comparison: {m}" for m in missing]


def compare_calibrations(candidate: Calibration, reference: Calibration, *, detections=None,
                         target=None, grid_width: int = 60, max_frames: int | None = None,
                         relative_only: bool = False) -> CompareResult:
    """Compare candidate with reference; returns a CompareResult (report dict + heatmap arrays).

    detections/target: a folder of <camera>/detections.csv and a Kalibr target yaml; with both,
    each calibration's reprojection RMS on those corners is computed (target poses re-solved).
    relative_only: do not compare T_BS or time offsets (which tie sensors to the body/IMU), only
    cameras relative to each other: for camera-only calibrations whose body frame is a placeholder.
    """
    if (detections is None) != (target is None):
        raise InputError("--detections and --target go together (corners need the target geometry)")
    names_c, names_r = set(candidate.sensors), set(reference.sensors)
    common = sorted(names_c & names_r)
    if not common:
        raise InputError(f"no sensor names in common between {candidate.path} ({', '.join(sorted(names_c)) or 'none'}) "
                         f"and {reference.path} ({', '.join(sorted(names_r)) or 'none'})")
    report: dict[str, Any] = {
        "format": REPORT_FORMAT, "version": REPORT_VERSION, "status": "compared",
        "candidate": {"path": str(candidate.path), "kind": candidate.kind, "std_source": candidate.std_source},
        "reference": {"path": str(reference.path), "kind": reference.kind},
        "grid_width": grid_width,
        "relative_only": bool(relative_only),
        "matched": common,
        "unmatched": {"candidate_only": sorted(names_c - names_r), "reference_only": sorted(names_r - names_c)},
        "cameras": {}, "sensors": {}, "camera_pairs": [], "notes": [],
    }
    heat: dict = {}
    for n in common:
        sc, sr = candidate.sensors[n], reference.sensors[n]
        if sc.camera is not None and sr.camera is not None:
            report["cameras"][n] = _camera_entry(sc.camera, sr.camera, candidate.intrinsics_std.get(n), grid_width, heat)
        report["sensors"][n] = _sensor_entry(sc, sr, relative_only)
    report["camera_pairs"] = _camera_pairs(candidate, reference, common)
    if detections is not None:
        report["reprojection"], notes = _reprojection(candidate, reference, list(report["cameras"]), detections,
                                                      target, max_frames)
        report["notes"] += notes
    if relative_only:
        report["notes"].append("relative only: T_BS and time offsets not compared (cameras compared with each other)")
    if candidate.intrinsics_std:
        report["notes"].append(f"parameter sigmas from {candidate.std_source}")
    if any(candidate.sensors[n].time_offset_s is None or reference.sensors[n].time_offset_s is None
           for n in common if "time_offset_ms" in report["sensors"][n]):
        report["notes"].append("a missing time_offset_s is taken as 0 in time_offset_ms.difference")
    return CompareResult(report, heat)


# ----------------------------------------------------------------------------------------------
# Tolerances


def load_tolerances(path) -> dict:
    """Read a tolerances YAML (data_specs/tolerances.md) into a normalised dict.

    Keys (all optional; a number or a mapping):
      projection_diff_px: number -> p95 of both intrinsics_only and fitted; or
                          {intrinsics_only: {median|p95|max: px}, fitted: {...}}
      rotation_deg, translation_mm, time_offset_ms, baseline_mm, relative_rotation_deg: number
      reprojection_rms_increase_px: number (candidate RMS - reference RMS)
      parameter_sigma: number (|difference| in candidate sigmas)
    """
    p = Path(path)
    data, line_of = load_yaml_with_lines(p)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise InputError(f"{p}: expected a mapping of tolerance names to numbers")
    scalar_keys = ("rotation_deg", "translation_mm", "time_offset_ms", "baseline_mm", "relative_rotation_deg",
                   "reprojection_rms_increase_px", "parameter_sigma")
    out: dict = {}

    def where(*key) -> str:
        return f"{p}:{line_of(key)}"

    def num(v, key: tuple):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise InputError(f"{where(*key)}: {'.'.join(key)} is {v!r} (expected a number >= 0)")
        return float(v)

    for k, v in data.items():
        if k in scalar_keys:
            out[k] = num(v, (k,))
        elif k == "projection_diff_px":
            if isinstance(v, dict):
                pdt = {}
                for mode, stats in v.items():
                    if mode not in ("intrinsics_only", "fitted") or not isinstance(stats, dict):
                        raise InputError(f"{where(k, mode)}: projection_diff_px.{mode} "
                                         f"(expected intrinsics_only or fitted, each a mapping of median/p95/max)")
                    for stat, lim in stats.items():
                        if stat not in ("median", "p95", "max", "rms"):
                            raise InputError(f"{where(k, mode, stat)}: projection_diff_px.{mode}.{stat} "
                                             f"(expected median, p95, max or rms)")
                        pdt.setdefault(mode, {})[stat] = num(lim, (k, mode, stat))
                out[k] = pdt
            else:
                lim = num(v, (k,))
                out[k] = {"intrinsics_only": {"p95": lim}, "fitted": {"p95": lim}}
        else:
            raise InputError(f"{where(k)}: unknown tolerance {k!r} (expected one of "
                             f"projection_diff_px, {', '.join(scalar_keys)})")
    return out


def check_tolerances(report: dict, tol: dict) -> list[dict]:
    """Every check of report against tol: [{quantity, value, limit, exceeded}], in report order."""
    checks = []

    def add(q, v, lim):
        if v is None or lim is None:
            return
        checks.append({"quantity": q, "value": float(v), "limit": float(lim), "exceeded": bool(abs(v) > lim)})

    for n, c in report.get("cameras", {}).items():
        pd = c.get("projection_diff_px")
        if pd:
            for mode, stats in tol.get("projection_diff_px", {}).items():
                for stat, lim in stats.items():
                    add(f"{n} projection_diff_px.{mode}.{stat}", pd[mode][stat], lim)
        if "parameter_sigma" in tol and c.get("parameters"):
            for row in c["parameters"]:
                add(f"{n} {row['name']} difference_sigma", row.get("difference_sigma"), tol["parameter_sigma"])
    for n, s in report.get("sensors", {}).items():
        add(f"{n} rotation_deg", s.get("rotation_deg"), tol.get("rotation_deg"))
        if "translation_mm" in s:
            add(f"{n} translation_mm", s["translation_mm"]["total"], tol.get("translation_mm"))
        if "time_offset_ms" in s:
            add(f"{n} time_offset_ms", s["time_offset_ms"]["difference"], tol.get("time_offset_ms"))
    for p in report.get("camera_pairs", []):
        nm = "-".join(p["pair"])
        add(f"{nm} relative_rotation_deg", p["relative_rotation_deg"], tol.get("relative_rotation_deg"))
        add(f"{nm} baseline_mm", p["baseline_mm"]["difference"], tol.get("baseline_mm"))
    for n, r in (report.get("reprojection") or {}).items():
        if r.get("candidate") and r.get("reference"):
            add(f"{n} reprojection_rms_increase_px", r["candidate"]["rms_px"] - r["reference"]["rms_px"],
                tol.get("reprojection_rms_increase_px"))
    return checks


def apply_tolerances(report: dict, tol: dict) -> bool:
    """Add tolerance_checks and status ok/exceeded to report; True when all are within limits."""
    checks = check_tolerances(report, tol)
    report["tolerance_checks"] = checks
    bad = [c for c in checks if c["exceeded"]]
    report["status"] = "exceeded" if bad else "ok"
    report["status_reason"] = [f"{c['quantity']} = {c['value']:.4g} > {c['limit']:.4g}" for c in bad]
    return not bad


def compare(candidate, reference, *, out_dir=None, tolerances=None, detections=None, target=None,
            grid_width: int = 60, max_frames: int | None = None, relative_only: bool = False) -> CompareResult:
    """Load, compare, check tolerances and (with out_dir) write report.json/report.html/heatmaps.

    candidate, reference: paths of any supported kind (module docstring). tolerances: a dict as
    returned by load_tolerances, or a path of a tolerances YAML; then result.report["status"] is
    "ok" or "exceeded". Returns the CompareResult (report dict; heatmaps as numpy arrays).
    """
    tol = load_tolerances(tolerances) if isinstance(tolerances, (str, Path)) else tolerances
    result = compare_calibrations(load_calibration(candidate), load_calibration(reference), detections=detections,
                                  target=target, grid_width=grid_width, max_frames=max_frames,
                                  relative_only=relative_only)
    if tol is not None:
        apply_tolerances(result.report, tol)
    if out_dir is not None:
        write_outputs(out_dir, result)
    return result


# ----------------------------------------------------------------------------------------------
# Output


def _f(v, fmt="{:.3f}"):
    return "-" if v is None else fmt.format(v)


def format_table(report: dict) -> str:
    """A compact plain-text table of the comparison, for the terminal."""
    lines = []
    if report["cameras"]:
        lines.append(f"{'camera':<10} {'proj. diff intrinsics-only [px]':>33} {'proj. diff fitted [px]':>27}")
        lines.append(f"{'':<10} {'median':>11}{'p95':>11}{'max':>11} {'median':>9}{'p95':>9}{'max':>9}")
        for n, c in report["cameras"].items():
            pd = c.get("projection_diff_px")
            if pd is None:
                lines.append(f"{n:<10} {'(not comparable)':>33}")
                continue
            a, b = pd["intrinsics_only"], pd["fitted"]
            lines.append(f"{n:<10} {a['median']:>11.4f}{a['p95']:>11.4f}{a['max']:>11.4f} "
                         f"{b['median']:>9.4f}{b['p95']:>9.4f}{b['max']:>9.4f}")
        lines.append("")
    rows = [(n, s) for n, s in report["sensors"].items() if "rotation_deg" in s or "time_offset_ms" in s]
    if rows:
        lines.append(f"{'sensor':<28} {'rot [deg]':>10} {'trans [mm]':>11} {'x':>8} {'y':>8} {'z':>8} {'dt [ms]':>9}")
        for n, s in rows:
            t = s.get("translation_mm") or {}
            dt = (s.get("time_offset_ms") or {}).get("difference")
            lines.append(f"{n:<28} {_f(s.get('rotation_deg'), '{:.4f}'):>10} {_f(t.get('total'), '{:.3f}'):>11} "
                         f"{_f(t.get('x'), '{:.2f}'):>8} {_f(t.get('y'), '{:.2f}'):>8} {_f(t.get('z'), '{:.2f}'):>8} "
                         f"{_f(dt, '{:.3f}'):>9}")
        lines.append("")
    for p in report["camera_pairs"]:
        lines.append(f"pair {p['pair'][0]}-{p['pair'][1]}: relative rotation {p['relative_rotation_deg']:.4f} deg, "
                     f"baseline {p['baseline_mm']['candidate']:.2f} vs {p['baseline_mm']['reference']:.2f} mm "
                     f"(diff {p['baseline_mm']['difference']:+.3f} mm)")
    for n, r in (report.get("reprojection") or {}).items():
        if r.get("candidate"):
            lines.append(f"reprojection {n}: RMS candidate {r['candidate']['rms_px']:.4f} px, reference "
                         f"{r['reference']['rms_px']:.4f} px over {r['corners']} corners in {r['frames']} frames")
    if report["unmatched"]["candidate_only"] or report["unmatched"]["reference_only"]:
        lines.append(f"unmatched: candidate only {report['unmatched']['candidate_only']}, "
                     f"reference only {report['unmatched']['reference_only']}")
    for c in report.get("tolerance_checks", []):
        if c["exceeded"]:
            lines.append(f"EXCEEDED {c['quantity']}: {c['value']:.4g} > {c['limit']:.4g}")
    if "tolerance_checks" in report:
        lines.append(f"tolerances: {report['status']} ({len(report['tolerance_checks'])} checks)")
    return "\n".join(lines).rstrip() + "\n"


def save_heatmap(path, name: str, raw: dict, fit: dict) -> None:
    """PNG with the intrinsics-only and fitted projection-difference maps side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from eurocalib._util import save_figure

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), constrained_layout=True)
    u, v = raw["grid_u"], raw["grid_v"]
    extent = [u[0], u[-1], v[-1], v[0]]
    vmax = float(np.nanmax(raw["diff_px"])) if np.isfinite(raw["diff_px"]).any() else 1.0
    vmax = max(vmax, 1e-6)
    for ax, r, title in ((axes[0], raw, "intrinsics only"), (axes[1], fit, f"fitted (rotation {fit['fitted_rotation_deg']:.3f} deg)")):
        im = ax.imshow(r["diff_px"], extent=extent, origin="upper", cmap="viridis", vmin=0, vmax=vmax,
                       interpolation="nearest", aspect="equal")
        ax.set_title(f"{name}: {title}\nmedian {r['median']:.3g}, p95 {r['p95']:.3g}, max {r['max']:.3g} px", fontsize=9)
        ax.set_xlabel("u [px]")
        ax.set_ylabel("v [px]")
    fig.colorbar(im, ax=axes, shrink=0.9, label="projection difference [px]")
    save_figure(fig, path)


def write_outputs(out_dir, result: CompareResult, title: str | None = None, command: str | None = None) -> dict:
    """Write OUT/report.json, OUT/projection_diff_<cam>.png and OUT/report.html; returns paths."""
    from eurocalib._util import write_json
    from eurocalib.report import write_html_report

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report = result.report
    images = []
    for n, (raw, fit) in result.heatmaps.items():
        png = out / f"projection_diff_{n}.png"
        save_heatmap(png, n, raw, fit)
        report["cameras"][n]["heatmap_png"] = png.name
        images.append((png, f"{n}: projection difference over the imager (candidate vs reference)"))
    write_json(out / "report.json", report)
    html = write_html_report(out, title or "eurocalib compare", report, images=images, tables=html_tables(report),
                             notes=report.get("notes", []), command=command)
    return {"json": out / "report.json", "html": html, "heatmaps": [i[0] for i in images]}


def html_tables(report: dict) -> list:
    """The tables of OUT/report.html (eurocalib.report.Table), from the report dict."""
    from eurocalib.report import Table

    tables = []
    crow = []
    for n, c in report["cameras"].items():
        pd = c.get("projection_diff_px")
        if pd:
            a, b = pd["intrinsics_only"], pd["fitted"]
            crow.append([n, a["median"], a["p95"], a["max"], b["median"], b["p95"], b["max"], b["rotation_deg"]])
    if crow:
        tables.append(Table("Projection difference [px]", ["camera", "intr. median", "intr. p95", "intr. max",
                                                            "fitted median", "fitted p95", "fitted max", "fit rot [deg]"],
                            crow, note="Over a grid on the reference imager; 'fitted' first fits the rotation implied "
                                       "by the two intrinsics (points at infinity), which can hide a principal-point shift."))
    for n, c in report["cameras"].items():
        if c.get("parameters"):
            has_sigma = any("difference_sigma" in r for r in c["parameters"])
            cols = ["parameter", "candidate", "reference", "difference"] + (["sigma", "diff / sigma"] if has_sigma else [])
            rows = [[r["name"], r["candidate"], r["reference"], r["difference"]]
                    + ([r.get("candidate_std"), r.get("difference_sigma")] if has_sigma else []) for r in c["parameters"]]
            tables.append(Table(f"{n} parameters", cols, rows, digits=9))
    srows = []
    for n, s in report["sensors"].items():
        t = s.get("translation_mm") or {}
        srows.append([n, s.get("sensor_type"), s.get("rotation_deg"), t.get("total"), t.get("x"), t.get("y"), t.get("z"),
                      (s.get("time_offset_ms") or {}).get("difference")])
    if srows:
        tables.append(Table("Extrinsics T_BS and time offsets (candidate - reference)",
                            ["sensor", "type", "rotation [deg]", "translation [mm]", "x [mm]", "y [mm]", "z [mm]",
                             "time offset [ms]"], srows))
    if report["camera_pairs"]:
        tables.append(Table("Camera pairs", ["pair", "relative rotation [deg]", "baseline cand. [mm]",
                                             "baseline ref. [mm]", "baseline diff [mm]", "rel. translation [mm]"],
                            [["-".join(p["pair"]), p["relative_rotation_deg"], p["baseline_mm"]["candidate"],
                              p["baseline_mm"]["reference"], p["baseline_mm"]["difference"],
                              p["relative_translation_mm"]] for p in report["camera_pairs"]]))
    if report.get("reprojection"):
        tables.append(Table("Reprojection on shared detections (target poses re-solved)",
                            ["camera", "frames", "corners", "RMS cand. [px]", "RMS ref. [px]", "median cand.", "median ref."],
                            [[n, r["frames"], r["corners"], (r["candidate"] or {}).get("rms_px"),
                              (r["reference"] or {}).get("rms_px"), (r["candidate"] or {}).get("median_px"),
                              (r["reference"] or {}).get("median_px")] for n, r in report["reprojection"].items()]))
    if report.get("tolerance_checks"):
        tc = report["tolerance_checks"]
        tables.append(Table("Tolerance checks", ["quantity", "value", "limit", "exceeded"],
                            [[c["quantity"], c["value"], c["limit"], c["exceeded"]] for c in tc],
                            exceeded={(i, 3) for i, c in enumerate(tc) if c["exceeded"]}))
    inputs = Table("Inputs", ["", "path", "kind"],
                   [["candidate", report["candidate"]["path"], report["candidate"]["kind"]],
                    ["reference", report["reference"]["path"], report["reference"]["kind"]],
                    ["matched", ", ".join(report["matched"]), ""],
                    ["candidate only", ", ".join(report["unmatched"]["candidate_only"]), ""],
                    ["reference only", ", ".join(report["unmatched"]["reference_only"]), ""]])
    return [inputs] + tables
