"""Reading a calibration of any supported kind into sensors and cameras, with the uncertainties its
report.json states (data_specs/compare_report.md)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from eurocalib import _core
from eurocalib.errors import InputError
from eurocalib.geometry import invert_T
from eurocalib.io.formats import Camera, camera_from_sensor, read_kalibr_camchain, read_mrcal_cameramodel
from eurocalib.io.yamlio import load_yaml_with_lines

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
