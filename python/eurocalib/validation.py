"""Checking a dataset against data_specs: `eurocalib validate` and its Python API.

SYNOPSIS

    >>> from eurocalib.validation import validate_dataset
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
from eurocalib._util import SPECS_DIR, resolve_mav0
from eurocalib.yamlio import YamlError, load_yaml_with_lines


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

def _png_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from the PNG IHDR chunk, without decoding; None if not a PNG."""
    with open(path, "rb") as f:
        head = f.read(24)
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    return struct.unpack(">II", head[16:24])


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
    factor = spec.get("gap_warning_factor")
    if factor:
        nominal = 1e9 / rate_hz if rate_hz else median_dt
        gaps = np.flatnonzero(dt > factor * nominal)
        if len(gaps):
            first = ", ".join(f"line {lines[i + 1]} ({dt[i] * 1e-9:.3g} s)" for i in gaps[:5])
            out.append(Issue("warning", path, int(lines[gaps[0] + 1]),
                             f"{len(gaps)} gaps longer than {factor:g} sample periods: {first}"
                             + (" ..." if len(gaps) > 5 else ""), "a regular stream"))


def _check_camera(sensor_dir: Path, sensor, summary: SensorSummary, out: list[Issue]) -> None:
    csv_path = sensor_dir / "data.csv"
    d = _core.read_camera_csv(str(csv_path), collect_issues=True)
    out.extend(Issue(*i) for i in d["issues"])
    spec = _csv_spec("camera")
    _check_time_series(csv_path, d["t_ns"], d["line"], spec, sensor.rate_hz if sensor else None, summary, out)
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
        if name.lower().endswith(".png") and resolution:
            size = _png_size(data_dir / name)
            if size is None:
                out.append(Issue("error", str(data_dir / name), 0, "not a PNG file (bad signature or header)",
                                 "a PNG image"))
            elif size != resolution:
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
