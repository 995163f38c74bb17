"""Checking a dataset against data_specs: `eurocalib validate` and its Python API.

SYNOPSIS

    >>> from eurocalib.io.validation import validate_dataset
    >>> result = validate_dataset("../shared/data/euroc/V2_03_difficult")   # doctest: +SKIP
    >>> result.ok, len(result.errors), len(result.warnings)                # doctest: +SKIP
    (True, 0, 0)
    >>> for issue in result.errors: print(issue)                           # doctest: +SKIP

Every problem is an Issue printed as ``path:line: what is wrong (expected ...)``. Errors make
a dataset invalid; warnings (gaps in a stream, a sensor without data) do not. The checks are
driven by the machine-readable specs in data_specs/: the JSON Schemas of sensor.yaml and
body.yaml, and the column specs in data_specs/csv/*.json (columns, rate tolerance, gap factor,
unit-quaternion columns). Parsing is done by the C++ core, which reports every bad row.
"""

from __future__ import annotations

import json
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from eurocalib import _core
from eurocalib.io.yamlio import YamlError, load_yaml_with_lines
from eurocalib.util import SPECS_DIR, resolve_mav0


@dataclass
class Issue:
    severity: str  # "error" | "warning"
    path: str
    line: int  # 1-based; 0 = the whole file
    message: str
    expected: str = ""

    def __str__(self) -> str:
        loc = f"{self.path}:{self.line}" if self.line else self.path
        return f"{loc}: {self.message}" + (f" (expected {self.expected})" if self.expected else "")


@dataclass
class SensorSummary:
    name: str
    sensor_type: str | None = None
    rows: int = 0
    duration_s: float = 0.0
    measured_rate_hz: float | None = None


@dataclass
class ValidationResult:
    dataset: str
    issues: list[Issue] = field(default_factory=list)
    sensors: list[SensorSummary] = field(default_factory=list)

    @property
    def errors(self) -> list[Issue]:
        return [i for i in self.issues if i.severity == "error"]

    @property
    def warnings(self) -> list[Issue]:
        return [i for i in self.issues if i.severity == "warning"]

    @property
    def ok(self) -> bool:
        return not self.errors

    def to_json(self) -> dict:
        return {
            "dataset": self.dataset,
            "valid": self.ok,
            "num_errors": len(self.errors),
            "num_warnings": len(self.warnings),
            "errors": [vars(i) | {"text": str(i)} for i in self.errors],
            "warnings": [vars(i) | {"text": str(i)} for i in self.warnings],
            "sensors": [vars(s) for s in self.sensors],
        }


def _schema(name: str) -> dict:
    return json.loads((SPECS_DIR / "schemas" / f"{name}.schema.json").read_text())


def _csv_spec(kind: str) -> dict:
    return json.loads((SPECS_DIR / "csv" / f"{kind}.json").read_text())


def _check_yaml_schema(path: Path, schema_name: str, out: list[Issue]) -> dict | None:
    import jsonschema

    try:
        data, line_of = load_yaml_with_lines(path)
    except YamlError as e:
        out.append(Issue("error", e.path, e.line, e.problem, e.expected))
        return None
    validator = jsonschema.Draft7Validator(_schema(schema_name))
    for err in sorted(validator.iter_errors(data), key=lambda e: list(map(str, e.absolute_path))):
        where = ".".join(map(str, err.absolute_path)) or "file"
        out.append(Issue("error", str(path), line_of(list(err.absolute_path)),
                         f"{where}: {err.message}", f"see data_specs/{schema_name.replace('_yaml', '_yaml.md')}"))
    return data if isinstance(data, dict) else None


# ---------------------------------------------------------------------------------------------

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"  # the empty IEND chunk with its CRC: every PNG ends so


def _png_header(path: Path) -> tuple[tuple[int, int] | None, bool]:
    """((width, height) from the IHDR chunk or None if not a PNG, whether the file ends with the
    IEND chunk), without decoding: a file cut short (an interrupted copy) lacks its IEND."""
    with open(path, "rb") as f:
        head = f.read(24)
        if len(head) < 24 or head[:8] != PNG_SIGNATURE or head[12:16] != b"IHDR":
            return None, False
        f.seek(0, 2)
        if f.tell() >= 24 + len(PNG_IEND):
            f.seek(-len(PNG_IEND), 2)
            complete = f.read() == PNG_IEND
        else:
            complete = False
    return struct.unpack(">II", head[16:24]), complete


def _check_time_series(csv_path: Path, t_ns: np.ndarray, lines: np.ndarray, spec: dict,
                       rate_hz: float | None, summary: SensorSummary, out: list[Issue]) -> None:
    path = str(csv_path)
    summary.rows = int(len(t_ns))
    if len(t_ns) == 0:
        out.append(Issue("warning", path, 0, "no data rows", "at least one row"))
        return
    dt = np.diff(t_ns)
    summary.duration_s = float((t_ns[-1] - t_ns[0]) * 1e-9)
    if spec.get("unique_timestamps", True):
        for i in np.flatnonzero(dt < 0)[:20]:
            out.append(Issue("error", path, int(lines[i + 1]),
                             f"timestamp {t_ns[i + 1]} is earlier than the previous row's {t_ns[i]}",
                             "strictly increasing timestamps"))
        for i in np.flatnonzero(dt == 0)[:20]:
            out.append(Issue("error", path, int(lines[i + 1]),
                             f"duplicate timestamp {t_ns[i + 1]} (also on line {lines[i]})",
                             "strictly increasing timestamps"))
        bad = int(np.count_nonzero(dt <= 0))
        if bad > 40:
            out.append(Issue("error", path, 0, f"{bad} rows out of order or duplicated in all", ""))
    positive = dt[dt > 0]
    if len(positive) == 0:
        return
    median_dt = float(np.median(positive))
    summary.measured_rate_hz = 1e9 / median_dt
    if spec.get("rate_check") and rate_hz:
        rel = abs(summary.measured_rate_hz / rate_hz - 1.0)
        if rel > spec.get("rate_tolerance", 0.1):
            out.append(Issue("error", path, 0,
                             f"median rate {summary.measured_rate_hz:.4g} Hz disagrees with rate_hz {rate_hz:g} "
                             "of sensor.yaml",
                             f"within {100 * spec.get('rate_tolerance', 0.1):g} % of rate_hz"))
    if spec.get("gap_warning"):
        from eurocalib import _core
        from eurocalib.io import gaps

        found = gaps.find(csv_path.parent.name, t_ns, lines)
        if found:
            threshold = _core.find_gaps(t_ns)["threshold_s"]
            first = ", ".join(f"after line {g['line']} ({g['length_s']:.3g} s)" for g in found[:5])
            out.append(Issue("warning", path, found[0]["line"],
                             f"{len(found)} gaps longer than {threshold:.3g} s (max(5 median periods, 20 ms)): {first}"
                             + (" ..." if len(found) > 5 else ""), "a regular stream"))


def _check_camera(sensor_dir: Path, sensor, summary: SensorSummary, out: list[Issue]) -> None:
    csv_path = sensor_dir / "data.csv"
    d = _core.read_camera_csv(str(csv_path), collect_issues=True)
    out.extend(Issue(*i) for i in d["issues"])
    # The camera-list reader reports duplicate and backward stamps itself (the same message every
    # command gives), so the time-series check does not repeat them.
    spec = dict(_csv_spec("camera"), unique_timestamps=False)
    _check_time_series(csv_path, d["t_ns"], d["line"], spec, sensor.rate_hz if sensor else None, summary, out)
    _check_detections_frames(sensor_dir, d["t_ns"], out)
    data_dir = sensor_dir / "data"
    listed = set(d["filename"])
    present = {p.name for p in data_dir.iterdir()} if data_dir.is_dir() else set()
    missing = 0
    resolution = tuple(sensor.resolution) if sensor is not None and sensor.resolution else None
    wrong_size = 0
    for name, line in zip(d["filename"], d["line"]):
        if name not in present:
            missing += 1
            if missing <= 20:
                out.append(Issue("error", str(csv_path), int(line), f"image data/{name} is listed but missing",
                                 f"a file {data_dir / name}"))
            continue
        if name.lower().endswith(".png"):
            try:
                size, complete = _png_header(data_dir / name)
            except OSError as e:
                out.append(Issue("error", str(data_dir / name), 0, f"cannot read: {e.strerror}", "a readable file"))
                continue
            if size is None:
                out.append(Issue("error", str(data_dir / name), 0, "not a PNG file (bad signature or header)",
                                 "a PNG image"))
            elif not complete:
                out.append(Issue("error", str(data_dir / name), 0, "PNG cut short: the file does not end with "
                                 "the IEND chunk", "a complete PNG file"))
            elif resolution and size != resolution:
                wrong_size += 1
                if wrong_size <= 20:
                    out.append(Issue("error", str(data_dir / name), 0,
                                     f"image is {size[0]}x{size[1]} px, sensor.yaml resolution is "
                                     f"{resolution[0]}x{resolution[1]}", "images of the stated resolution"))
    if missing > 20:
        out.append(Issue("error", str(csv_path), 0, f"{missing} listed images missing in all", ""))
    if wrong_size > 20:
        out.append(Issue("error", str(data_dir), 0, f"{wrong_size} images of the wrong size in all", ""))
    unlisted = present - listed
    if unlisted:
        out.append(Issue("warning", str(data_dir), 0,
                         f"{len(unlisted)} files in data/ not listed in data.csv (e.g. {sorted(unlisted)[0]})",
                         "every image listed once"))


def _check_detections_frames(sensor_dir: Path, frames_t_ns: np.ndarray, out: list[Issue]) -> None:
    """A detections.csv kept beside a camera's data.csv must name only frames of that list."""
    path = sensor_dir / "detections.csv"
    if not path.is_file():
        return
    from eurocalib.errors import InputError
    from eurocalib.io.dataset import frames_not_in_list

    try:
        d = _core.read_detections_csv(str(path))
    except InputError as e:
        out.append(_issue_from_text(str(e), str(path)))
        return

    extra = frames_not_in_list(d["t_ns"], frames_t_ns)
    if len(extra):
        out.append(Issue("error", str(path), 0,
                         f"{len(extra)} detection timestamps are not frames of {sensor_dir / 'data.csv'} "
                         f"(first: {extra[0]})", "detections made on this dataset's frames"))


def _check_camera_values(yaml_path: Path, sensor, out: list[Issue]) -> None:
    """Values a schema cannot judge: focal lengths > 0, the principal point inside the image."""
    if sensor is None or len(sensor.intrinsics) != 4:
        return
    _, line_of = load_yaml_with_lines(yaml_path)
    fu, fv, cu, cv = sensor.intrinsics
    for i, (name, f) in enumerate((("fu", fu), ("fv", fv))):
        if not f > 0:
            out.append(Issue("error", str(yaml_path), line_of(["intrinsics", i]),
                             f"intrinsics: focal length {name} = {f:g}", "a focal length > 0 px"))
    if sensor.resolution:
        w, h = sensor.resolution
        # Pixel centres run from 0 to w - 1: the image spans [-0.5, w - 0.5] x [-0.5, h - 0.5].
        if not (-0.5 <= cu <= w - 0.5 and -0.5 <= cv <= h - 0.5):
            out.append(Issue("error", str(yaml_path), line_of(["intrinsics", 2]),
                             f"intrinsics: principal point ({cu:g}, {cv:g}) is outside the {w}x{h} image",
                             f"cu in [-0.5, {w - 0.5:g}], cv in [-0.5, {h - 0.5:g}]"))


def _check_imu_values(yaml_path: Path, sensor, out: list[Issue]) -> None:
    """A zero noise density is a warning: not measured yet (a solver weighting by it would trust
    the IMU infinitely). Negative ones are errors of the sensor.yaml reader."""
    if sensor is None or sensor.imu_noise is None:
        return
    _, line_of = load_yaml_with_lines(yaml_path)
    for key in ("gyroscope_noise_density", "gyroscope_random_walk", "accelerometer_noise_density",
                "accelerometer_random_walk"):
        if float(getattr(sensor.imu_noise, key)) == 0:
            out.append(Issue("warning", str(yaml_path), line_of([key]), f"{key} = 0: not measured yet",
                             "the IMU's measured noise density before calibrating with it"))


def _check_numeric(sensor_dir: Path, kind: str, sensor, summary: SensorSummary, out: list[Issue]) -> None:
    csv_path = sensor_dir / "data.csv"
    spec = _csv_spec(kind)
    d = _core.read_timed_table(str(csv_path), kind, collect_issues=True)
    out.extend(Issue(*i) for i in d["issues"])
    _check_time_series(csv_path, d["t_ns"], d["line"], spec, sensor.rate_hz if sensor else None, summary, out)
    cols = spec.get("unit_quaternion_columns")
    if cols and len(d["values"]):
        q = d["values"][:, [c - 1 for c in cols]]
        norm_err = np.abs(np.linalg.norm(q, axis=1) - 1.0)
        bad = np.flatnonzero(norm_err > spec["unit_quaternion_tolerance"])
        for i in bad[:10]:
            out.append(Issue("error", str(csv_path), int(d["line"][i]),
                             f"quaternion norm {np.linalg.norm(q[i]):.6g}", "a unit quaternion (w, x, y, z)"))
        if len(bad) > 10:
            out.append(Issue("error", str(csv_path), 0, f"{len(bad)} non-unit quaternions in all", ""))


def _check_sensor(sensor_dir: Path, out: list[Issue]) -> SensorSummary:
    summary = SensorSummary(sensor_dir.name)
    yaml_path = sensor_dir / "sensor.yaml"
    has_csv = (sensor_dir / "data.csv").is_file()
    has_ply = (sensor_dir / "data.ply").is_file()
    if not yaml_path.is_file():
        if has_csv or has_ply:
            out.append(Issue("error", str(sensor_dir / ("data.csv" if has_csv else "data.ply")), 0,
                             "data without a sensor.yaml", f"{yaml_path} describing the sensor"))
        else:
            out.append(Issue("warning", str(sensor_dir), 0, "folder without sensor.yaml ignored",
                             "mav0/<sensor>/sensor.yaml"))
        return summary
    schema_issues: list[Issue] = []
    data = _check_yaml_schema(yaml_path, "sensor_yaml", schema_issues)
    out.extend(schema_issues)
    # The core checks what a schema cannot (a rigid T_BS, finite numbers); skip lines the schema
    # already reported so one mistake gives one message.
    reported = {i.line for i in schema_issues}
    core_issues = [Issue(*i) for i in _core.check_sensor_yaml(str(yaml_path))]
    out.extend(i for i in core_issues if i.line not in reported and not (schema_issues and i.line == 0))
    sensor = None
    if not core_issues:
        sensor = _core.read_sensor_yaml(str(yaml_path))
    if sensor is not None and sensor.sensor_type == "camera":
        _check_camera_values(yaml_path, sensor, out)
    if sensor is not None and sensor.sensor_type == "imu":
        _check_imu_values(yaml_path, sensor, out)
    sensor_type = sensor.sensor_type if sensor else (data or {}).get("sensor_type")
    summary.sensor_type = sensor_type if isinstance(sensor_type, str) else None
    kind = {"imu": "imu", "position": "position", "pose": "pose", "visual-inertial": "groundtruth",
            "camera": "camera"}.get(summary.sensor_type)
    if summary.sensor_type == "pointcloud":
        if has_ply:
            try:
                cloud = _core.read_ply(str(sensor_dir / "data.ply"))
                summary.rows = int(cloud.vertices.shape[0])
            except Exception as e:  # InputError from the core
                out.append(_issue_from_text(str(e), str(sensor_dir / "data.ply")))
        else:
            out.append(Issue("warning", str(sensor_dir), 0, "pointcloud sensor without data.ply", "data.ply"))
        return summary
    if kind is None:
        return summary
    if not has_csv:
        out.append(Issue("warning", str(sensor_dir), 0, "sensor has no data.csv (calibration-only folder)",
                         "data.csv with the sensor's measurements"))
        return summary
    if kind == "camera":
        _check_camera(sensor_dir, sensor, summary, out)
    else:
        _check_numeric(sensor_dir, kind, sensor, summary, out)
    return summary


def _issue_from_text(text: str, default_path: str) -> Issue:
    m = re.match(r"^(.*?):(\d+): (.*?)(?: \(expected (.*)\))?$", text)
    if m:
        return Issue("error", m.group(1), int(m.group(2)), m.group(3), m.group(4) or "")
    m = re.match(r"^(.*?): (.*?)(?: \(expected (.*)\))?$", text)
    if m:
        return Issue("error", m.group(1), 0, m.group(2), m.group(3) or "")
    return Issue("error", default_path, 0, text)


def validate_dataset(path, progress=None) -> ValidationResult:
    """Check every file of DATASET; never modifies it. progress: optional callable(sensor_name)."""
    mav0 = resolve_mav0(path)
    result = ValidationResult(str(path))
    sensor_dirs = sorted(p for p in mav0.iterdir() if p.is_dir())
    if (mav0 / "body.yaml").is_file():
        _check_yaml_schema(mav0 / "body.yaml", "body_yaml", result.issues)
    if not sensor_dirs:
        result.issues.append(Issue("error", str(mav0), 0, "no sensor folders", "mav0/<sensor>/sensor.yaml"))
    for d in sensor_dirs:
        if progress:
            progress(d.name)
        result.sensors.append(_check_sensor(d, result.issues))
    return result


def validate_input(src, progress=None) -> ValidationResult:
    """validate_dataset for an input of eurocalib.io.sources. A dataset folder is checked as it is.
    A bag is checked as the dataset import-bag would write from it, with the same issues: its
    non-image sensors as files, each camera's stamps as its data.csv (rate, gaps), and every frame
    converted to grey and its size compared with the resolution; paths are named under BAG/mav0/.
    progress: optional callable(sensor_name)."""
    from eurocalib.errors import InputError
    from eurocalib.util import progress as progress_bar

    if src.kind == "dataset":
        return validate_dataset(src.path, progress)
    result = validate_dataset(src.mav0, progress)
    cameras = set(src.cameras())
    # A bag's cameras have no data.csv in the temporary folder: their frames are checked below.
    result.issues = [i for i in result.issues
                     if not (Path(i.path).parent == src.mav0 and Path(i.path).name in cameras
                             and i.message.startswith("sensor has no data.csv"))]
    ds = src.dataset()
    for summary in result.sensors:
        if summary.name not in cameras:
            continue
        sensor = ds.sensor(summary.name)
        t = np.unique(src.frame_stamps(summary.name))  # the data.csv import-bag writes: sorted, one row a stamp
        spec = dict(_csv_spec("camera"), unique_timestamps=False)
        csv = src.mav0 / summary.name / "data.csv"
        _check_time_series(csv, t, np.arange(len(t)) + 2, spec, sensor.rate_hz, summary, result.issues)
        with progress_bar(total=len(t), desc=f"check {summary.name}", unit="frame") as bar:
            try:
                for _ in src.frames(summary.name):
                    bar.update(1)
            except InputError as e:
                result.issues.append(_issue_from_text(str(e), str(src.path)))
    # Issues in the order validate_dataset gives them for a folder: by sensor, body.yaml first.
    order = {s.name: k for k, s in enumerate(result.sensors)}

    def sensor_index(issue):
        rel = Path(issue.path).relative_to(src.mav0).parts if Path(issue.path).is_relative_to(src.mav0) else ()
        return order.get(rel[0], -1) if rel else -1

    result.issues.sort(key=sensor_index)
    for i in result.issues:
        i.path, i.message, i.expected = src.shown(i.path), src.shown(i.message), src.shown(i.expected)
    result.dataset = str(src.path)
    return result
