"""Compare two calibrations: intrinsics by projection difference, extrinsics, time offsets.

A calibration is a dataset-shaped folder of sensor.yaml files (a shipped EuRoC sequence, our
outputs, synth's truth folder), a Kalibr camchain.yaml / camchain-imucam.yaml, one mrcal
.cameramodel or a folder of them, or a single sensor.yaml. Sensors are matched by name.
The report layout is data_specs/compare_report.md (schema data_specs/schemas/compare_report.schema.json).

SYNOPSIS

    >>> from eurocalib.compare import compare
    >>> res = compare("out/calib", "../shared/data/euroc/V1_01_easy_excerpt",
    ...               out_dir="out/cmp", tolerances={"rotation_deg": 0.5})          # doctest: +SKIP
    >>> res.report["verdict"]["status"], res.report["verdict"]["reasons"]            # doctest: +SKIP
    ('differ', ['cam0 T_BS rotation 0.61 deg > 0.2 deg (tolerances file)'])
    >>> res.report["cameras"]["cam0"]["projection_diff_px"]["fitted"]["p95"]       # doctest: +SKIP
    0.083
    >>> res.heatmaps["cam0"][1]["diff_px"].shape     # fitted map, numpy (rows, cols)  # doctest: +SKIP
    (38, 60)

or step by step: load_calibration -> compare_calibrations (which judges: report["verdict"]) ->
apply_tolerances (a --tolerances file) -> write_outputs, format_table for the terminal.

The verdict: every difference is judged against the combined standard deviation that the two
inputs' report.json files state (beyond 3 sigma: "differ"), else against DEFAULT_TOLERANCES
(data_specs/tolerances.md says why each value). A camera's intrinsics are tested jointly (one
chi^2 of the vector against the summed covariances, eurocalib.compare_stats), and a camera whose
intrinsics-only projection difference p95 is at most the practical tolerance (0.1 px by default,
agree_below_px) agrees whatever its sigma count, the significance reported beside it. A placeholder T_BS (import-bag's
`T_BS_placeholder: true`, a comment saying placeholder, an identity T_BS of a sensor other than
the IMU) and a cameras-only calibration (cameras tied to cam0) are recognised: their T_BS is not
compared with the body-frame one of the other side, with a note; camera pairs still are.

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

from eurocalib import _core, compare_stats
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
PARAM_UNITS = {"fu": "px", "fv": "px", "cu": "px", "cv": "px"}  # the distortion coefficients are dimensionless


# ----------------------------------------------------------------------------------------------
# Loading


@dataclass
class Sensor:
    """One sensor of a calibration: extrinsics, time offset and (for cameras) the camera model.

    reference: the frame T_BS maps into: "body" (the IMU), or a camera name when the calibration
    ties its cameras only to each other (a Kalibr camchain without IMU, a cameras-only
    calibration). placeholder: why T_BS says nothing about where the sensor is (None when it
    does); frame_note: why reference is a camera.
    """

    name: str
    sensor_type: str  # camera | imu | pose | position | visual-inertial | pointcloud | ...
    T_BS: np.ndarray  # 4x4 body_from_sensor
    reference: str = "body"
    time_offset_s: float | None = None
    camera: Camera | None = None  # when intrinsics are known
    placeholder: str | None = None
    frame_note: str | None = None


@dataclass
class Calibration:
    """What one input says about its sensors, and the uncertainties its report.json states.

    uncertainty: sensor name -> {intrinsics_std [8], projection_px {median, p95, max} (at infinity),
    rotation_axis_std_deg [3], translation_axis_std_mm [3] (body axes), time_offset_std_ms};
    pair_uncertainty: (reference camera, camera) -> {rotation_axis_std_deg [3],
    translation_axis_std_mm [3]} of camera_from_reference, in the axes of camera.
    """

    path: Path
    kind: str  # dataset | kalibr | mrcal | sensor_yaml
    sensors: dict = field(default_factory=dict)  # name -> Sensor, sorted by name
    intrinsics_std: dict = field(default_factory=dict)  # camera name -> list of 8 std devs
    std_source: str | None = None  # the report.json they came from
    uncertainty: dict = field(default_factory=dict)
    pair_uncertainty: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)


# Sensors that are the body frame by definition, so an identity T_BS is a fact, not a placeholder:
# the IMU (body = IMU, conventions.md) and the ground-truth estimate (the body's own pose).
_BODY_SENSOR_TYPES = ("imu", "visual-inertial")


def _is_identity(T) -> bool:
    return bool(np.allclose(np.asarray(T, float), np.eye(4), rtol=0.0, atol=1e-12))


def _placeholder_reason(T_BS, sensor_type: str, comment: str = "", extra=()) -> str | None:
    """Why a T_BS says nothing about the sensor's pose in the body frame, or None.

    The machine-readable key import-bag writes (`T_BS_placeholder: true`), a comment that says
    "placeholder" (synth, import-bag), or an identity T_BS of a sensor that cannot be the body
    frame (only the IMU and the body's ground-truth estimate are the body frame).
    """
    for k, v in extra:
        if k == "T_BS_placeholder" and str(v).strip().lower() in ("true", "yes", "1"):
            return "T_BS_placeholder: true"
    if "placeholder" in (comment or "").lower():
        return "its comment says placeholder"
    if sensor_type not in _BODY_SENSOR_TYPES and _is_identity(T_BS):
        return f"identity T_BS, and a {sensor_type} is not the body (IMU) frame"
    return None


def _sensor_from_yaml(path: Path, name: str) -> Sensor:
    """One sensor.yaml, parsed by the io layer; a camera with intrinsics gets its Camera."""
    s = _core.read_sensor_yaml(str(path))
    cam = camera_from_sensor(s, name, path) if s.sensor_type == "camera" and s.intrinsics else None
    T = np.array(s.T_BS, dtype=float)
    return Sensor(name=name, sensor_type=s.sensor_type, T_BS=T, time_offset_s=s.time_offset_s, camera=cam,
                  placeholder=_placeholder_reason(T, s.sensor_type, s.comment, s.extra))


def _sensors_from_cameras(cams) -> dict:
    return {c.name: Sensor(name=c.name, sensor_type="camera", T_BS=c.T_BS, reference=c.reference,
                           time_offset_s=c.time_offset_s, camera=c,
                           placeholder=_placeholder_reason(c.T_BS, "camera") if c.reference == "body" else None)
            for c in cams}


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

    The uncertainties come from a report.json beside it (_attach_uncertainty); placeholder T_BS
    and cameras tied only to each other are recognised (_resolve_frames).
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
        return _finish(cal, [p.parent])
    # a folder
    mav0 = p / "mav0" if (p / "mav0").is_dir() else p
    sensor_dirs = sorted(c for c in mav0.iterdir() if c.is_dir() and (c / "sensor.yaml").is_file())
    if sensor_dirs:
        sensors = {c.name: _sensor_from_yaml(c / "sensor.yaml", c.name) for c in sensor_dirs}
        return _finish(Calibration(p, "dataset", sensors), [p, mav0, p.parent])
    models = sorted(p.glob("*.cameramodel"))
    if models:
        return _finish(Calibration(p, "mrcal", _sensors_from_cameras([read_mrcal_cameramodel(m) for m in models])), [p])
    chains = sorted(p.glob("*camchain-imucam.yaml")) or sorted(p.glob("*camchain.yaml"))
    if chains:
        if len(chains) > 1:
            raise InputError(f"{p}: several camchains ({', '.join(c.name for c in chains)}); name one file")
        return _finish(Calibration(chains[0], "kalibr", _sensors_from_cameras(read_kalibr_camchain(chains[0]))), [p])
    raise InputError(f"{p}: no mav0/<sensor>/sensor.yaml, no *.cameramodel and no *camchain*.yaml "
                     f"(expected a dataset folder, a Kalibr camchain or mrcal camera models)")


def _finish(cal: Calibration, folders) -> Calibration:
    for f in folders:
        rj = Path(f) / "report.json"
        if rj.is_file():
            try:
                obj = json.loads(rj.read_text())
            except (OSError, ValueError):
                continue  # an unreadable report only costs the uncertainties
            if isinstance(obj, dict) and _attach_uncertainty(cal, obj, rj):
                break
    _resolve_frames(cal)
    return cal


def _find_std(obj, names) -> dict:
    """camera name -> (intrinsics_std, intrinsics or None) from a report.json of any command.

    Accepted shapes: {"cameras": {"cam0": {"intrinsics_std": [...]}}} or
    {"cameras": [{"name": "cam0", "intrinsics_std": [...]}]}, at any depth; an "intrinsics" beside
    the std says which values they belong to.
    """
    out = {}

    def walk(o, key=None):
        if isinstance(o, dict):
            std = o.get("intrinsics_std")
            nm = o.get("name", key)
            if std is not None and nm in names and isinstance(std, list):
                out.setdefault(nm, (std, o.get("intrinsics")))
            for k, v in o.items():
                walk(v, k)
        elif isinstance(o, list):
            for v in o:
                walk(v, key)

    walk(obj)
    return out


def _numbers(v, n: int | tuple) -> list | None:
    """v as a list of n finite numbers >= 0 (n: int or tuple of allowed lengths), else None."""
    try:
        vals = [float(x) for x in v]
    except (TypeError, ValueError):
        return None
    ok = len(vals) in (n if isinstance(n, tuple) else (n,))
    return vals if ok and all(math.isfinite(x) and x >= 0 for x in vals) else None


def _same(a, b) -> bool:
    """The report's copy of a value equals the calibration file's (written from the same doubles)."""
    try:
        a, b = np.asarray(a, float), np.asarray(b, float)
    except (TypeError, ValueError):
        return False
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=1e-9, atol=1e-12))


def _attach_uncertainty(cal: Calibration, obj: dict, rj: Path) -> bool:
    """Read the standard deviations a report.json states for this calibration; True when it had any.

    Known reports: calibrate-cameras (intrinsics_std, projection_uncertainty_at_infinity_px per camera;
    rotation/translation std of each T_<cam>_<ref>), calibrate-imu-camera (per camera T_BS axis
    stds in the body frame, time_offset_std_s), align-groundtruth (the tracker's T_BS and offset
    stds), and any object with intrinsics_std named after a camera. A value is only used when the
    report's copy of what it belongs to (intrinsics, T_BS) equals the file's, so a stale or foreign
    report.json cannot lend its sigmas. A T_BS the report states as an estimate is not a
    placeholder, whatever the sensor.yaml comment inherited from the input says.
    """
    unc: dict = {}
    pair: dict = {}
    stale = []
    sensors = cal.sensors
    cams = {n for n, s in sensors.items() if s.camera is not None}
    for n, (std, intr) in _find_std(obj, cams).items():
        vals = _numbers(std, (4, 8))
        if vals is None:
            continue
        if intr is not None and not _same(intr, sensors[n].camera.params):
            stale.append(f"{n} intrinsics")
            continue
        unc.setdefault(n, {})["intrinsics_std"] = vals
    fmt = str(obj.get("format", obj.get("command", "")))
    if fmt == "calibrate-cameras":
        for n, c in (obj.get("cameras") or {}).items():
            # At infinity: the counterpart of the rotation-fitted projection difference judged
            # below (the translations drop out of both); older reports state the observed distance.
            pu = (c.get("projection_uncertainty_at_infinity_px") or c.get("projection_uncertainty_px")
                  if isinstance(c, dict) else None)
            if n in cams and isinstance(pu, dict) and n in unc:  # only with verified intrinsics
                stats = {k: float(pu[k]) for k in ("median", "p95", "max") if _numbers([pu.get(k)], 1)}
                if "p95" in stats:
                    unc[n]["projection_px"] = stats
            cov = c.get("intrinsics_covariance") if isinstance(c, dict) else None
            if n in cams and n in unc and cov is not None:  # only with verified intrinsics
                k = len(unc[n]["intrinsics_std"])
                try:
                    m = np.asarray(cov, float)
                except (TypeError, ValueError):
                    m = None
                if m is not None and m.shape == (k, k) and np.all(np.isfinite(m)):
                    unc[n]["intrinsics_covariance"] = m.tolist()
        ref = obj.get("reference_camera")
        for key, e in (obj.get("extrinsics") or {}).items():
            cam = key[2:].rsplit("_", 1)[0] if key.startswith("T_") else None
            if cam not in sensors or ref not in sensors or not isinstance(e, dict):
                continue
            T = invert_T(sensors[ref].T_BS) @ sensors[cam].T_BS  # ref_from_cam as the files say
            if "T" in e and not _same(invert_T(np.asarray(e["T"], float)), T):
                stale.append(f"{key}")
                continue
            r, t = _numbers(e.get("rotation_std_rad"), 3), _numbers(e.get("translation_std_m"), 3)
            if r and t:
                pair[(ref, cam)] = {"rotation_axis_std_deg": [math.degrees(v) for v in r],
                                    "translation_axis_std_mm": [v * 1e3 for v in t]}
    elif fmt in ("eurocalib-calibrate-imu-camera-report", "eurocalib-align-groundtruth-report"):
        if fmt == "eurocalib-align-groundtruth-report":
            off = obj.get("time_offset") or {}
            items = [{"name": obj.get("sensor"), "T_BS": obj.get("T_BS"),
                      "rotation_axis_std_deg": obj.get("T_BS_rotation_std_deg") if obj.get("T_BS_rotation_estimated", True) else None,
                      "translation_axis_std_mm": obj.get("T_BS_translation_std_mm"),
                      "time_offset_std_s": off.get("offset_std_s") if isinstance(off, dict) else None}]
        else:
            items = [c for c in obj.get("cameras") or [] if isinstance(c, dict)]
        for c in items:
            n = c.get("name")
            if n not in sensors:
                continue
            if not _same(c.get("T_BS"), sensors[n].T_BS):
                stale.append(f"{n} T_BS")
                continue
            s = sensors[n]
            if s.placeholder:
                cal.notes.append(f"{n}: {rj} states its T_BS as an estimate, so the placeholder mark inherited "
                                 f"from the input ({s.placeholder}) is ignored")
                s.placeholder = None
            e = unc.setdefault(n, {})
            for k in ("rotation_axis_std_deg", "translation_axis_std_mm"):
                v = _numbers(c.get(k), 3)
                if v and all(x > 0 for x in v):  # a 0 is a quantity held fixed: no sigma
                    e[k] = v
            ts = _numbers([c.get("time_offset_std_s")], 1)
            if ts and ts[0] > 0:
                e["time_offset_std_ms"] = ts[0] * 1e3
    if stale:
        cal.notes.append(f"{rj} does not describe {cal.path} ({', '.join(stale)} differ): those uncertainties are not used")
    unc = {n: e for n, e in unc.items() if e}
    if not unc and not pair:
        return False
    cal.uncertainty, cal.pair_uncertainty, cal.std_source = unc, pair, str(rj)
    cal.intrinsics_std = {n: e["intrinsics_std"] for n, e in unc.items() if "intrinsics_std" in e}
    return True


def _resolve_frames(cal: Calibration) -> None:
    """Cameras tied only to each other: when the first camera's T_BS is a placeholder but other
    cameras have T_BS that are not, those were computed from it (calibrate-cameras: T_BS_cam =
    T_BS_cam0 * cam0_from_cam), so they hold cam0_from_cam: mark them relative to cam0. Cameras
    whose own T_BS is an identity placeholder stay placeholders."""
    cams = sorted(n for n, s in cal.sensors.items() if s.sensor_type == "camera")  # cam0 first
    if not cams:
        return
    first = cal.sensors[cams[0]]
    if first.reference != "body" or first.placeholder is None:
        return
    rel = [n for n in cams[1:] if not _is_identity(cal.sensors[n].T_BS) and cal.sensors[n].reference == "body"]
    if not rel:
        return
    why = f"a cameras-only calibration: {first.name}'s own T_BS is a placeholder, {first.placeholder}"
    for n in [first.name] + rel:
        s = cal.sensors[n]
        s.reference, s.placeholder, s.frame_note = first.name, None, why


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


def _combined(c, r):
    """Per-component sqrt(c^2 + r^2) of two independent standard deviations (either may be None),
    and which sides stated one: (values or None, ["candidate", "reference"])."""
    sides = [s for s, v in (("candidate", c), ("reference", r)) if v is not None]
    if not sides:
        return None, []
    c = np.zeros_like(np.asarray(r, float)) if c is None else np.asarray(c, float)
    r = np.zeros_like(c) if r is None else np.asarray(r, float)
    v = np.sqrt(c ** 2 + r ** 2)
    return (float(v) if v.ndim == 0 else [float(x) for x in v]), sides


def _camera_entry(cand: Camera, ref: Camera, unc_c: dict, unc_r: dict, grid_width: int, heat: dict) -> dict:
    entry: dict[str, Any] = {"model": {"candidate": cand.model, "reference": ref.model},
                             "resolution": {"candidate": cand.resolution, "reference": ref.resolution}}
    notes = []
    std_c, std_r = unc_c.get("intrinsics_std"), unc_r.get("intrinsics_std")
    if cand.model == ref.model:
        names = PARAM_NAMES[cand.model]
        rows = []
        for i, n in enumerate(names):
            c, r = float(cand.params[i]), float(ref.params[i])
            row = {"name": n, "unit": PARAM_UNITS.get(n, ""), "candidate": c, "reference": r, "difference": c - r,
                   "relative": (c - r) / abs(r) if r != 0 else None}
            sc = std_c[i] if std_c is not None and i < len(std_c) else None
            sr = std_r[i] if std_r is not None and i < len(std_r) else None
            if sc is not None:
                row["candidate_std"] = sc
            if sr is not None:
                row["reference_std"] = sr
            if sc is not None or sr is not None:
                s = math.hypot(sc or 0.0, sr or 0.0)
                row["difference_sigma"] = (c - r) / s if s > 0 else None
            rows.append(row)
        entry["parameters"] = rows
        joint = compare_stats.joint_intrinsics_test([r["difference"] for r in rows], unc_c, unc_r, sigma_radius)
        if joint is not None:
            entry["parameters_joint"] = joint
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
        pu_c, pu_r = unc_c.get("projection_px"), unc_r.get("projection_px")
        if pu_c or pu_r:
            entry["projection_uncertainty_px"] = {"candidate": pu_c, "reference": pu_r}
    if notes:
        entry["notes"] = notes
    return entry


def _not_comparable(sc: Sensor, sr: Sensor) -> str | None:
    """Why the T_BS of one sensor cannot be compared (candidate sc, reference sr), or None."""
    why = []
    for side, s in (("candidate", sc), ("reference", sr)):
        if s.placeholder:
            why.append(f"the {side}'s T_BS is a placeholder ({s.placeholder})")
        elif s.reference != "body":
            why.append(f"the {side}'s T_BS is relative to {s.reference}, not to the IMU"
                       + (f" ({s.frame_note})" if s.frame_note else ""))
    if not why:
        return None
    tail = "; the camera pairs are compared instead" if sc.sensor_type == "camera" else ""
    return "T_BS and time offset not compared: " + "; ".join(why) + tail


def _sensor_entry(sc: Sensor, sr: Sensor, relative_only: bool, unc_c: dict, unc_r: dict) -> dict:
    """T_BS and time-offset differences of one sensor (candidate sc, reference sr), with the
    combined standard deviations when either side states them."""
    entry: dict[str, Any] = {"sensor_type": sr.sensor_type or sc.sensor_type}
    if relative_only:
        return entry
    why = _not_comparable(sc, sr)
    if why:
        entry["extrinsics_note"] = why
        return entry
    entry.update(transform_difference(sc.T_BS, sr.T_BS))
    tc, tr = sc.time_offset_s, sr.time_offset_s
    if tc is not None or tr is not None:
        entry["time_offset_ms"] = {"candidate": None if tc is None else tc * 1e3,
                                   "reference": None if tr is None else tr * 1e3,
                                   "difference": ((tc or 0.0) - (tr or 0.0)) * 1e3}
    std, sides = {}, set()
    keys = [("rotation_axis_std_deg", "rotation_axis_deg"), ("translation_axis_std_mm", "translation_axis_mm")]
    if "time_offset_ms" in entry:
        keys.append(("time_offset_std_ms", "time_offset_ms"))
    for k, out in keys:
        v, s = _combined(unc_c.get(k), unc_r.get(k))
        if v is not None:
            std[out] = v
            sides.update(s)
    if std:
        entry["std"] = {**std, "from": sorted(sides)}
    return entry


def _camera_pairs(candidate: Calibration, reference: Calibration, common: list) -> tuple[list, list]:
    """Relative rotation and baseline of every pair of cameras, each side from its own T_BS (so the
    pair compares even when the two sides tie their cameras to different frames); a pair with a
    placeholder T_BS is left out. Returns (pairs, notes)."""
    cams = [n for n in common if candidate.sensors[n].sensor_type == "camera"]
    pairs, notes = [], []
    for i, a in enumerate(cams):
        for b in cams[i + 1:]:
            held = [f"{side} {n}" for side, cal in (("candidate", candidate), ("reference", reference))
                    for n in (a, b) if cal.sensors[n].placeholder]
            if held:
                notes.append(f"camera pair {a}-{b} not compared: placeholder T_BS ({', '.join(held)})")
                continue
            Tc = invert_T(candidate.sensors[a].T_BS) @ candidate.sensors[b].T_BS  # a_from_b
            Tr = invert_T(reference.sensors[a].T_BS) @ reference.sensors[b].T_BS
            d = transform_difference(Tc, Tr)
            # the same rotation difference in the axes of b (of b_from_a, perturbed on the left):
            # where calibrate-cameras states the std of T_<b>_<a>
            d_b = transform_difference(invert_T(Tc), invert_T(Tr))
            bc, br = np.linalg.norm(Tc[:3, 3]) * 1e3, np.linalg.norm(Tr[:3, 3]) * 1e3
            p = {"pair": [a, b], "relative_rotation_deg": d["rotation_deg"],
                 "relative_rotation_vector_deg": d_b["rotation_vector_deg"],
                 "baseline_mm": {"candidate": float(bc), "reference": float(br), "difference": float(bc - br)},
                 "relative_translation_mm": d["translation_mm"]["total"]}
            uc, ur = candidate.pair_uncertainty.get((a, b)), reference.pair_uncertainty.get((a, b))
            if uc or ur:
                rot, sides = _combined((uc or {}).get("rotation_axis_std_deg"), (ur or {}).get("rotation_axis_std_deg"))
                # sigma of |t| along t (b_from_a translation, axes of b): sqrt(sum (u_i s_i)^2)
                t_ba = invert_T(Tc)[:3, 3]
                u = t_ba / max(np.linalg.norm(t_ba), 1e-12)
                sb = [float(np.linalg.norm(u * np.asarray(x["translation_axis_std_mm"]))) if x else None for x in (uc, ur)]
                base, _ = _combined(*sb)
                p["std"] = {"rotation_axis_deg": rot, "baseline_mm": base, "from": sides}
            pairs.append(p)
    return pairs, notes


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


def _input_entry(cal: Calibration) -> dict:
    cams = {s.reference for s in cal.sensors.values() if s.sensor_type == "camera"} - {"body"}
    return {"path": str(cal.path), "kind": cal.kind, "std_source": cal.std_source,
            "placeholder_T_BS": {n: s.placeholder for n, s in cal.sensors.items() if s.placeholder},
            "cameras_relative_to": min(cams) if cams else None}


def compare_calibrations(candidate: Calibration, reference: Calibration, *, detections=None,
                         target=None, grid_width: int = 60, max_frames: int | None = None,
                         relative_only: bool = False, agree_below_px: float | None = None) -> CompareResult:
    """Compare candidate with reference and judge the differences (judge: report["verdict"]);
    returns a CompareResult (report dict + heatmap arrays).

    detections/target: a folder of <camera>/detections.csv and a Kalibr target yaml; with both,
    each calibration's reprojection RMS on those corners is computed (target poses re-solved).
    relative_only: do not compare T_BS or time offsets (which tie sensors to the body/IMU), only
    cameras relative to each other. Placeholder T_BS and cameras-only calibrations are detected
    without it (load_calibration). agree_below_px: the practical tolerance of the cameras
    (compare_stats; default DEFAULT_TOLERANCES["projection_agree_px"]).
    """
    if agree_below_px is not None and not (math.isfinite(agree_below_px) and agree_below_px >= 0):
        raise InputError(f"agree below {agree_below_px} px (expected a number >= 0)")
    if (detections is None) != (target is None):
        raise InputError("--detections and --target go together (corners need the target geometry)")
    names_c, names_r = set(candidate.sensors), set(reference.sensors)
    common = sorted(names_c & names_r)
    if not common:
        raise InputError(f"no sensor names in common between {candidate.path} ({', '.join(sorted(names_c)) or 'none'}) "
                         f"and {reference.path} ({', '.join(sorted(names_r)) or 'none'})")
    report: dict[str, Any] = {
        "format": REPORT_FORMAT, "version": REPORT_VERSION, "status": "compared",
        "candidate": _input_entry(candidate), "reference": _input_entry(reference),
        "grid_width": grid_width,
        "relative_only": bool(relative_only),
        "projection_agree_px": float(DEFAULT_TOLERANCES["projection_agree_px"] if agree_below_px is None
                                     else agree_below_px),
        "matched": common,
        "unmatched": {"candidate_only": sorted(names_c - names_r), "reference_only": sorted(names_r - names_c)},
        "cameras": {}, "sensors": {}, "camera_pairs": [], "notes": [],
    }
    heat: dict = {}
    for n in common:
        sc, sr = candidate.sensors[n], reference.sensors[n]
        uc, ur = candidate.uncertainty.get(n, {}), reference.uncertainty.get(n, {})
        if sc.camera is not None and sr.camera is not None:
            report["cameras"][n] = _camera_entry(sc.camera, sr.camera, uc, ur, grid_width, heat)
        report["sensors"][n] = _sensor_entry(sc, sr, relative_only, uc, ur)
    report["camera_pairs"], pair_notes = _camera_pairs(candidate, reference, common)
    report["notes"] += pair_notes
    if detections is not None:
        report["reprojection"], notes = _reprojection(candidate, reference, list(report["cameras"]), detections,
                                                      target, max_frames)
        report["notes"] += notes
    if relative_only:
        report["notes"].append("relative only: T_BS and time offsets not compared (cameras compared with each other)")
    for side, cal in (("candidate", candidate), ("reference", reference)):
        report["notes"] += [f"{side}: {m}" for m in cal.notes]
        if cal.std_source:
            report["notes"].append(f"{side} standard deviations from {cal.std_source}")
    if any(candidate.sensors[n].time_offset_s is None or reference.sensors[n].time_offset_s is None
           for n in common if "time_offset_ms" in report["sensors"][n]):
        report["notes"].append("a missing time_offset_s is taken as 0 in time_offset_ms.difference")
    judge(report)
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
      parameter_sigma: number (|difference| in sigmas): per-parameter tests in place of the joint one
      projection_agree_px: number: the practical tolerance of the cameras (not a limit)
    """
    p = Path(path)
    data, line_of = load_yaml_with_lines(p)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise InputError(f"{p}: expected a mapping of tolerance names to numbers")
    scalar_keys = ("rotation_deg", "translation_mm", "time_offset_ms", "baseline_mm", "relative_rotation_deg",
                   "reprojection_rms_increase_px", "parameter_sigma", "projection_agree_px")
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
    """Add tolerance_checks and status ok/exceeded to report, and judge the verdict again with the
    file's limits in place of the defaults and uncertainties for the quantities it names. Returns
    True when every limit of the file holds (the exit status rule: the verdict may still say
    differ on a quantity the file does not name)."""
    checks = check_tolerances(report, tol)
    report["tolerance_checks"] = checks
    bad = [c for c in checks if c["exceeded"]]
    report["status"] = "exceeded" if bad else "ok"
    report["status_reason"] = [f"{c['quantity']} = {c['value']:.4g} > {c['limit']:.4g}" for c in bad]
    judge(report, tol)
    return not bad


def compare(candidate, reference, *, out_dir=None, tolerances=None, detections=None, target=None,
            grid_width: int = 60, max_frames: int | None = None, relative_only: bool = False,
            agree_below_px: float | None = None) -> CompareResult:
    """Load, compare, check tolerances and (with out_dir) write report.json/report.html/heatmaps.

    candidate, reference: paths of any supported kind (module docstring). result.report["verdict"]
    is always set (judge). tolerances: a dict as returned by load_tolerances, or a path of a
    tolerances YAML; then result.report["status"] is "ok" or "exceeded" and the verdict uses its
    limits. Returns the CompareResult (report dict; heatmaps as numpy arrays).
    """
    tol = load_tolerances(tolerances) if isinstance(tolerances, (str, Path)) else tolerances
    result = compare_calibrations(load_calibration(candidate), load_calibration(reference), detections=detections,
                                  target=target, grid_width=grid_width, max_frames=max_frames,
                                  relative_only=relative_only, agree_below_px=agree_below_px)
    if tol is not None:
        apply_tolerances(result.report, tol)
    if out_dir is not None:
        write_outputs(out_dir, result)
    return result


# ----------------------------------------------------------------------------------------------
# Verdict (data_specs/compare_report.md "verdict", data_specs/tolerances.md)

# What a difference is judged against when no stated uncertainty applies (tolerances.md explains
# each value). A --tolerances file replaces the entries it names.
DEFAULT_TOLERANCES = {
    "projection_diff_px": {"intrinsics_only": {"p95": 1.0}, "fitted": {"p95": 0.5}},
    "rotation_deg": 0.2,
    "translation_mm": 5.0,
    "time_offset_ms": 1.0,
    "relative_rotation_deg": 0.1,
    "baseline_mm": 1.0,
    "reprojection_rms_increase_px": 0.1,
    # not a limit: a camera whose intrinsics-only projection difference p95 is at most this agrees
    # whatever its significance (compare_stats)
    "projection_agree_px": compare_stats.DEFAULT_AGREE_BELOW_PX,
}
N_SIGMA = 3.0  # a difference beyond 3 combined standard deviations differs


def sigma_radius(dof: int) -> float:
    """N_SIGMA generalised to a dof-dimensional difference: the radius, in Mahalanobis units, of
    the ellipsoid holding the same probability as +-3 sigma in one dimension (99.73 %):
    sqrt(chi2.ppf(erf(3 / sqrt 2), dof)); 3 for dof 1, 3.76 for dof 3."""
    if dof == 1:
        return N_SIGMA
    from scipy.stats import chi2

    return float(math.sqrt(chi2.ppf(math.erf(N_SIGMA / math.sqrt(2.0)), dof)))


def _sigma_along(d, std) -> float | None:
    """Standard deviation along the difference vector d of a Gaussian with independent per-axis
    std: |d| / sqrt(sum (d_i / std_i)^2), so |d| <= k * that <=> Mahalanobis distance <= k. For
    d = 0, the rms std. None when an axis has no positive std."""
    d, s = np.asarray(d, float), np.asarray(std, float)
    if s.shape != d.shape or not np.all(s > 0):
        return None
    m = float(np.sqrt(np.sum((d / s) ** 2)))
    n = float(np.linalg.norm(d))
    return n / m if m > 0 else float(np.sqrt(np.mean(s ** 2)))


_BASIS_FILE, _BASIS_DEFAULT, _BASIS_SIGMA = "tolerances file", "default tolerance", "uncertainty"


def _fmt(v) -> str:
    a = abs(v)
    return f"{v:.3g}" if a == 0 or 1e-3 <= a < 1e4 else f"{v:.2e}"


def describe_check(c: dict) -> str:
    """One line for a check: "cam0 T_BS rotation 0.5 deg > 0.2 deg (default tolerance)"."""
    u = f" {c['unit']}" if c["unit"] else ""
    op = "<=" if c["passed"] else ">"
    if c["basis"] == _BASIS_SIGMA:
        who = " and ".join(c["sigma_from"])
        k = "3σ" if c["dof"] == 1 else f"the 3σ-equivalent {c['dof']}-D ellipsoid"
        basis = f"{k} of the uncertainty stated by the {who}: {c['n_sigma']:.2g}σ"
    else:
        basis = c["basis"]
    line = f"{c['quantity']} {_fmt(c['value'])}{u} {op} {_fmt(c['limit'])}{u} ({basis})"
    if c.get("below_practical_tolerance") and c.get("significant"):
        b = c["below_practical_tolerance"]
        line = (f"{c['quantity']} {_fmt(c['value'])}{u} > {_fmt(c['limit'])}{u} ({basis}): statistically "
                f"distinguishable, but the intrinsics-only projection difference p95 {_fmt(b['projection_diff_p95_px'])} px "
                f"<= {_fmt(b['limit_px'])} px: agrees in practice")
    return line


def judge(report: dict, tolerances: dict | None = None) -> dict:
    """Set report["verdict"] = {status, reasons, checks, skipped} and return it.

    Each difference is judged against the combined standard deviation the inputs' report.json
    files state (beyond 3 sigma: differ), else against DEFAULT_TOLERANCES; a quantity named in
    tolerances (load_tolerances) is judged against that limit instead. status: "agree" (every
    check passed), "differ" (any failed; reasons lists them) or "inconclusive" (nothing could be
    judged; skipped says why).
    """
    tol = tolerances or {}
    checks: list[dict] = []
    skipped: list[str] = []

    def add(subject, quantity, key, value, unit, limit, basis, sigma=None, sides=(), dof=1):
        c = {"subject": subject, "quantity": f"{subject} {quantity}", "key": key, "value": float(value),
             "unit": unit, "limit": float(limit), "basis": basis, "passed": bool(abs(value) <= limit)}
        if sigma is not None:
            c.update(sigma=float(sigma), n_sigma=float(abs(value) / sigma) if sigma > 0 else math.inf,
                     sigma_from=list(sides), dof=dof)
        checks.append(c)

    def scalar(subject, quantity, key, value, unit, std=None, sides=()):
        if key in tol:
            add(subject, quantity, key, value, unit, tol[key], _BASIS_FILE)
        elif std is not None and std > 0:
            add(subject, quantity, key, value, unit, N_SIGMA * std, _BASIS_SIGMA, std, sides)
        else:
            add(subject, quantity, key, value, unit, DEFAULT_TOLERANCES[key], _BASIS_DEFAULT)

    def vector(subject, quantity, key, norm, vec, unit, std, sides):
        s = _sigma_along(vec, std) if key not in tol and std is not None else None
        if s is not None:
            add(subject, quantity, key, norm, unit, sigma_radius(len(vec)) * s, _BASIS_SIGMA, s, sides, len(vec))
        else:
            scalar(subject, quantity, key, norm, unit)

    for n, c in report.get("cameras", {}).items():
        pd = c.get("projection_diff_px")
        if not pd:
            skipped.append(f"{n} projection difference: " + "; ".join(c.get("notes", ["not comparable"])))
        else:
            file_pd = tol.get("projection_diff_px", {})
            for mode, label in (("intrinsics_only", "projection difference, intrinsics only"),
                                ("fitted", "projection difference, rotation fitted")):
                if mode in file_pd:
                    for stat, lim in file_pd[mode].items():
                        add(n, f"{label}, {stat}", f"projection_diff_px.{mode}.{stat}", pd[mode][stat], "px", lim,
                            _BASIS_FILE)
                    continue
                pu = c.get("projection_uncertainty_px") or {}
                s, sides = _combined(*[(pu.get(k) or {}).get("p95") for k in ("candidate", "reference")])
                if mode == "fitted" and s:
                    add(n, f"{label}, p95", f"projection_diff_px.{mode}.p95", pd[mode]["p95"], "px", N_SIGMA * s,
                        _BASIS_SIGMA, s, sides)
                else:
                    for stat, lim in DEFAULT_TOLERANCES["projection_diff_px"][mode].items():
                        add(n, f"{label}, {stat}", f"projection_diff_px.{mode}.{stat}", pd[mode][stat], "px", lim,
                            _BASIS_DEFAULT)
        if "parameter_sigma" in tol:  # the file asks for per-parameter tests
            for row in c.get("parameters") or []:
                ds = row.get("difference_sigma")
                if ds is None:  # no positive std on either side
                    continue
                s = math.hypot(row.get("candidate_std") or 0.0, row.get("reference_std") or 0.0)
                sides = [side for side in ("candidate", "reference") if f"{side}_std" in row]
                add(n, row["name"], "parameter_sigma", row["difference"], row.get("unit", ""),
                    tol["parameter_sigma"] * s, _BASIS_FILE, s, sides)
        elif c.get("parameters_joint"):
            j = c["parameters_joint"]
            add(n, f"intrinsics ({j['dof']} parameters jointly, Mahalanobis distance)", "intrinsics_joint",
                j["mahalanobis"], "σ", j["limit"], _BASIS_SIGMA, 1.0, j["from"], j["dof"])
        # Statistically distinguishable is not different in practice: below the practical
        # tolerance the camera's uncertainty-based checks pass, their significance kept.
        agree = compare_stats.practical_agreement(
            pd, tol.get("projection_agree_px", report.get("projection_agree_px",
                                                          DEFAULT_TOLERANCES["projection_agree_px"])))
        if agree is not None:
            c["practical_agreement"] = agree
            for chk in checks:
                if chk["subject"] == n and chk["basis"] == _BASIS_SIGMA:
                    chk["significant"] = not chk["passed"]
                    if agree["agree"] and not chk["passed"]:
                        chk["passed"] = True
                        chk["below_practical_tolerance"] = {k: agree[k] for k in ("projection_diff_p95_px", "limit_px")}
    held: dict = {}  # note -> sensors, so one reason shared by several sensors is said once
    for n, s in report.get("sensors", {}).items():
        if "extrinsics_note" in s:
            held.setdefault(s["extrinsics_note"], []).append(n)
            continue
        if "rotation_deg" not in s:
            continue  # relative_only
        std, sides = s.get("std", {}), s.get("std", {}).get("from", [])
        if s.get("sensor_type") != "position":  # a position tracker's T_BS has no rotation
            vector(n, "T_BS rotation", "rotation_deg", s["rotation_deg"], s["rotation_vector_deg"], "deg",
                   std.get("rotation_axis_deg"), sides)
        t = s["translation_mm"]
        vector(n, "T_BS translation", "translation_mm", t["total"], [t["x"], t["y"], t["z"]], "mm",
               std.get("translation_axis_mm"), sides)
        if "time_offset_ms" in s:
            scalar(n, "time offset", "time_offset_ms", s["time_offset_ms"]["difference"], "ms",
                   std.get("time_offset_ms"), sides)
    skipped += [f"{', '.join(names)}: {note}" for note, names in held.items()]
    if report.get("relative_only"):
        skipped.append("T_BS and time offsets: not compared (--relative-only)")
    for p in report.get("camera_pairs", []):
        nm = "-".join(p["pair"])
        std = p.get("std") or {}
        vector(nm, "relative rotation", "relative_rotation_deg", p["relative_rotation_deg"],
               p.get("relative_rotation_vector_deg", [p["relative_rotation_deg"]]), "deg",
               std.get("rotation_axis_deg"), std.get("from", []))
        scalar(nm, "baseline", "baseline_mm", p["baseline_mm"]["difference"], "mm", std.get("baseline_mm"),
               std.get("from", []))
    for note in report.get("notes", []):
        if note.startswith("camera pair ") and "not compared" in note:
            skipped.append(note)
    for n, r in (report.get("reprojection") or {}).items():
        if r.get("candidate") and r.get("reference"):
            scalar(n, "reprojection RMS increase", "reprojection_rms_increase_px",
                   r["candidate"]["rms_px"] - r["reference"]["rms_px"], "px")
    um = report.get("unmatched", {})
    for side in ("candidate_only", "reference_only"):
        if um.get(side):
            skipped.append(f"{', '.join(um[side])}: only in the {side.split('_')[0]}")
    bad = [c for c in checks if not c["passed"]]
    status = "differ" if bad else ("agree" if checks else "inconclusive")
    report["verdict"] = {"status": status, "reasons": [describe_check(c) for c in bad], "checks": checks,
                         "skipped": skipped}
    return report["verdict"]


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
    v = report.get("verdict")
    if v:
        by = {}
        for c in v["checks"]:
            by[c["basis"]] = by.get(c["basis"], 0) + 1
        lines.append("")
        lines.append(f"verdict: {v['status']} ({len(v['checks'])} checks: "
                     + ", ".join(f"{k} against {'the stated uncertainty' if b == _BASIS_SIGMA else 'the ' + b}"
                                 for b, k in by.items()) + ")")
        lines += [f"  differs: {r}" for r in v["reasons"]]
        lines += [f"  not compared: {s}" for s in v["skipped"]]
    return "\n".join(lines).rstrip() + "\n"


def _projection_limits(report: dict, camera: str) -> dict:
    """mode -> (limit px, "stat <= limit px (basis)") of the check that judged that map."""
    out = {}
    for c in (report.get("verdict") or {}).get("checks", []):
        if c["subject"] != camera or not c["key"].startswith("projection_diff_px."):
            continue
        _, mode, stat = c["key"].split(".")
        if mode not in out or stat == "p95":
            basis = "3σ of the stated uncertainty" if c["basis"] == _BASIS_SIGMA else c["basis"]
            out[mode] = (c["limit"], f"limit: {stat} ≤ {c['limit']:.3g} px ({basis})")
    return out


def heatmap_scale(raw: dict, fit: dict, limits: dict) -> float:
    """Upper end of the heatmaps' fixed colour scale, px: twice the larger limit, or the observed
    99th percentile of the two maps when that is larger, so a map far inside its limit stays dark
    and one beyond it does not saturate."""
    lim = max([v[0] for v in limits.values()] or [DEFAULT_TOLERANCES["projection_diff_px"]["fitted"]["p95"]])
    vals = np.concatenate([np.ravel(raw["diff_px"]), np.ravel(fit["diff_px"])])
    vals = vals[np.isfinite(vals)]
    p99 = float(np.percentile(vals, 99)) if vals.size else 0.0
    return max(2.0 * lim, p99)


def save_heatmap(path, name: str, raw: dict, fit: dict, limits: dict | None = None) -> float:
    """PNG with the intrinsics-only and fitted projection-difference maps side by side, on one
    fixed colour scale (heatmap_scale) with each map's limit drawn as a contour and marked on the
    colour bar. limits: mode -> (limit px, label), as _projection_limits; default tolerances when
    None. Returns the top of the colour scale (px)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from eurocalib._util import save_figure

    if limits is None:
        limits = {m: (v["p95"], f"limit: p95 ≤ {v['p95']:.3g} px (default tolerance)")
                  for m, v in DEFAULT_TOLERANCES["projection_diff_px"].items()}
    vmax = heatmap_scale(raw, fit, limits)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.3), constrained_layout=True)
    u, v = raw["grid_u"], raw["grid_v"]
    extent = [u[0], u[-1], v[-1], v[0]]
    for ax, mode, r, title in ((axes[0], "intrinsics_only", raw, "intrinsics only"),
                               (axes[1], "fitted", fit, f"rotation fitted ({fit['fitted_rotation_deg']:.3f} deg)")):
        im = ax.imshow(r["diff_px"], extent=extent, origin="upper", cmap="viridis", vmin=0, vmax=vmax,
                       interpolation="nearest", aspect="equal")
        lim = limits.get(mode)
        d = np.asarray(r["diff_px"], float)
        if lim and np.isfinite(d).any() and np.nanmax(d) > lim[0] > np.nanmin(d):
            ax.contour(u, v, d, levels=[lim[0]], colors="red", linewidths=1.5)
        ax.set_title(f"{name}: {title}\nmedian {r['median']:.3g}, p95 {r['p95']:.3g}, max {r['max']:.3g} px"
                     + (f"\n{lim[1]}" if lim else ""), fontsize=9)
        ax.set_xlabel("u [px]")
        ax.set_ylabel("v [px]")
    cb = fig.colorbar(im, ax=axes, shrink=0.9, label="projection difference [px]")
    marks: dict = {}  # limit -> the maps it belongs to
    for mode, (lim, _) in limits.items():
        if lim <= vmax:
            marks.setdefault(lim, []).append("intr. only" if mode == "intrinsics_only" else "fitted")
            cb.ax.axhline(lim, color="red", linewidth=2)
    ticks = [t for t in cb.get_ticks() if 0 <= t <= vmax and all(abs(t - m) > 0.06 * vmax for m in marks)]
    every = sorted(ticks + list(marks))
    cb.set_ticks(every)
    cb.set_ticklabels([f"{t:.3g}: limit" + ("" if len(marks) == 1 else f", {' + '.join(marks[t])}") if t in marks
                       else f"{t:.3g}" for t in every])
    fig.suptitle(f"colour scale fixed at 0 to {vmax:.3g} px (twice the limit, or the 99th percentile when larger); "
                 f"red: the limit", fontsize=9)
    save_figure(fig, path)
    return vmax


def write_outputs(out_dir, result: CompareResult, title: str | None = None, command: str | None = None) -> dict:
    """Write OUT/report.json, OUT/projection_diff_<cam>.png and OUT/report.html; returns paths."""
    from eurocalib._util import write_json
    from eurocalib.report import write_html_report

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report = result.report
    if "verdict" not in report:
        judge(report)
    images = []
    for n, (raw, fit) in result.heatmaps.items():
        png = out / f"projection_diff_{n}.png"
        limits = _projection_limits(report, n)
        vmax = save_heatmap(png, n, raw, fit, limits or None)
        report["cameras"][n]["heatmap_png"] = png.name
        report["cameras"][n]["heatmap_scale_px"] = vmax
        lim_text = "; ".join(f"{m.replace('_', ' ')}: {t}" for m, (_, t) in limits.items())
        images.append((png, f"{n}: projection difference over the imager (candidate vs reference); colour scale "
                            f"fixed at 0 to {vmax:.3g} px; red contour and colour-bar mark: the limit ({lim_text})"))
    write_json(out / "report.json", report)
    v = report["verdict"]
    notes = [f"Not compared: {s}" for s in v["skipped"]] + list(report.get("notes", []))
    html = write_html_report(out, title or "eurocalib compare", report, images=images, summary=summary_table(report),
                             notes=notes, details=html_tables(report), command=command)
    return {"json": out / "report.json", "html": html, "heatmaps": [i[0] for i in images]}


def summary_table(report: dict):
    """The verdict's checks as the page's summary: one row per check (a camera's parameters as
    one row, the one furthest out in sigmas), each with its unit, limit, basis and pass/fail."""
    from eurocalib.report import Table

    rows, passed, failed = [], set(), set()
    v = report.get("verdict") or judge(report)
    params: dict = {}
    for c in v["checks"]:
        if c["key"] == "parameter_sigma":
            w = params.get(c["subject"])
            if w is None or c["n_sigma"] > w[0]["n_sigma"]:
                params[c["subject"]] = (c, (w[1] if w else 0) + 1)
            else:
                params[c["subject"]] = (w[0], w[1] + 1)
    seen = set()
    order = {}  # rows grouped by sensor, in the order the sensors first appear
    for c in v["checks"]:
        order.setdefault(c["subject"], len(order))
    for c in sorted(v["checks"], key=lambda c: order[c["subject"]]):
        if c["key"] == "parameter_sigma":
            if c["subject"] in seen:
                continue
            seen.add(c["subject"])
            c, n = params[c["subject"]]
        u = f" {c['unit']}" if c["unit"] else ""
        if c["key"] == "parameter_sigma":
            fails = sum(1 for x in v["checks"] if x["subject"] == c["subject"] and x["key"] == "parameter_sigma"
                        and not x["passed"])
            quantity = f"intrinsics: {n} parameters, furthest out: {c['quantity'].split()[-1]}"
            diff = f"{_fmt(c['value'])}{u} ({c['n_sigma']:.2g}σ)"
            limit = f"{_fmt(c['limit'])}{u} ({c['limit'] / c['sigma']:.2g}σ)"
            ok = fails == 0
        else:
            quantity = c["quantity"][len(c["subject"]) + 1:] + f" [{c['unit']}]"
            diff, limit, ok = f"{_fmt(c['value'])}{u}", f"{_fmt(c['limit'])}{u}", c["passed"]
        if c["basis"] == _BASIS_SIGMA:
            k = "3σ" if c["dof"] == 1 else f"3σ-equivalent ({c['dof']}-D)"
            basis = f"{k} of the stated uncertainty, σ = {_fmt(c['sigma'])}{u} ({' + '.join(c['sigma_from'])})"
        else:
            basis = c["basis"]
        (passed if ok else failed).add((len(rows), 5))
        result = "pass" if ok else "FAIL"
        if ok and c.get("significant") and c.get("below_practical_tolerance"):
            b = c["below_practical_tolerance"]
            result = (f"pass: distinguishable, but p95 {_fmt(b['projection_diff_p95_px'])} px <= "
                      f"{_fmt(b['limit_px'])} px")
        rows.append([c["subject"], quantity, diff, limit, basis, result])
    note = ("Differences are candidate minus reference. Each is judged against the standard deviations the inputs' "
            "report.json files state (beyond 3 combined σ: differ; a camera's intrinsics jointly, as one χ² of the "
            "vector), else against the default tolerances of data_specs/tolerances.md; a --tolerances file overrides "
            "both for the quantities it names. A camera whose intrinsics-only projection difference p95 is at most "
            f"{_fmt(report.get('projection_agree_px', DEFAULT_TOLERANCES['projection_agree_px']))} px agrees whatever "
            "its σ count (statistically distinguishable is not different in practice).")
    return Table(f"Summary: {v['status']}", ["sensor", "quantity", "difference", "limit", "judged by", "result"],
                 rows, note=note, exceeded=failed, passed=passed)


def html_tables(report: dict) -> list:
    """The detail tables of OUT/report.html (eurocalib.report.Table), from the report dict."""
    from eurocalib.report import Table

    tables = []
    crow = []
    for n, c in report["cameras"].items():
        pd = c.get("projection_diff_px")
        if pd:
            for mode, label in (("intrinsics_only", "intrinsics only"), ("fitted", "rotation fitted")):
                s = pd[mode]
                crow.append([n, label, s["median"], s["p95"], s["max"], s["rms"], f"{s['num_valid']} / {s['num_points']}",
                             s.get("rotation_deg")])
    if crow:
        tables.append(Table("Projection difference over the imager",
                            ["camera", "mode", "median [px]", "p95 [px]", "max [px]", "rms [px]", "valid grid points",
                             "fitted rotation [deg]"], crow,
                            note="Over a grid on the reference imager; 'rotation fitted' first fits the rotation implied "
                                 "by the two intrinsics (points at infinity), which can hide a principal-point shift."))
    for n, c in report["cameras"].items():
        if c.get("parameters"):
            ps = c["parameters"]
            has_c = any("candidate_std" in r for r in ps)
            has_r = any("reference_std" in r for r in ps)
            cols = (["parameter", "unit", "candidate", "reference", "difference"] + (["σ candidate"] if has_c else [])
                    + (["σ reference"] if has_r else []) + (["difference [σ]"] if has_c or has_r else []))
            rows, bad = [], set()
            k = len(cols) - 1
            for i, r in enumerate(ps):
                row = [r["name"], r.get("unit") or "1", r["candidate"], r["reference"],
                       r["difference"]]
                row += ([r.get("candidate_std")] if has_c else []) + ([r.get("reference_std")] if has_r else [])
                if has_c or has_r:
                    ds = r.get("difference_sigma")
                    row.append(ds)
                    if ds is not None and abs(ds) > N_SIGMA:
                        bad.add((i, k))
                rows.append(row)
            tables.append(Table(f"{n} intrinsics parameters", cols, rows, digits=9, exceeded=bad,
                                note="unit '1': dimensionless distortion coefficient. difference [σ] per parameter is "
                                     "for reading: the verdict tests the vector jointly against the full covariance "
                                     "(parameters_joint), as the parameters are correlated."))
    srows = []
    for n, s in report["sensors"].items():
        if "rotation_deg" not in s:
            continue
        t = s.get("translation_mm") or {}
        to = s.get("time_offset_ms") or {}
        srows.append([n, s.get("sensor_type"), s.get("rotation_deg"), t.get("total"), t.get("x"), t.get("y"), t.get("z"),
                      to.get("candidate"), to.get("reference"), to.get("difference")])
    if srows:
        tables.append(Table("Extrinsics T_BS and time offsets (candidate - reference)",
                            ["sensor", "type", "rotation [deg]", "translation [mm]", "x [mm]", "y [mm]", "z [mm]",
                             "offset cand. [ms]", "offset ref. [ms]", "offset diff. [ms]"], srows))
    if report["camera_pairs"]:
        tables.append(Table("Camera pairs", ["pair", "relative rotation [deg]", "baseline cand. [mm]",
                                             "baseline ref. [mm]", "baseline diff. [mm]", "rel. translation [mm]"],
                            [["-".join(p["pair"]), p["relative_rotation_deg"], p["baseline_mm"]["candidate"],
                              p["baseline_mm"]["reference"], p["baseline_mm"]["difference"],
                              p["relative_translation_mm"]] for p in report["camera_pairs"]]))
    if report.get("reprojection"):
        tables.append(Table("Reprojection on shared detections (target poses re-solved)",
                            ["camera", "frames", "corners", "RMS cand. [px]", "RMS ref. [px]", "median cand. [px]",
                             "median ref. [px]"],
                            [[n, r["frames"], r["corners"], (r["candidate"] or {}).get("rms_px"),
                              (r["reference"] or {}).get("rms_px"), (r["candidate"] or {}).get("median_px"),
                              (r["reference"] or {}).get("median_px")] for n, r in report["reprojection"].items()]))

    def frames(side):
        e = report[side]
        ph = e.get("placeholder_T_BS") or {}
        parts = [f"{n}: {why}" for n, why in ph.items()]
        if e.get("cameras_relative_to"):
            parts.append(f"cameras relative to {e['cameras_relative_to']}")
        return "; ".join(parts) or "every T_BS relative to the body"

    inputs = Table("Inputs", ["", "path", "kind", "uncertainties from", "frames"],
                   [["candidate", report["candidate"]["path"], report["candidate"]["kind"],
                     report["candidate"].get("std_source") or "none", frames("candidate")],
                    ["reference", report["reference"]["path"], report["reference"]["kind"],
                     report["reference"].get("std_source") or "none", frames("reference")]])
    matched = Table("Sensors", ["", "names"],
                    [["matched", ", ".join(report["matched"])],
                     ["candidate only", ", ".join(report["unmatched"]["candidate_only"])],
                     ["reference only", ", ".join(report["unmatched"]["reference_only"])]])
    return tables + [inputs, matched]
