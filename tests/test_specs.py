"""data_specs agree with the code: column specs vs the C++ readers, schemas vs the shipped files."""

from __future__ import annotations

import json
import re

import jsonschema
import pytest
from conftest import run_cli

from eurocalib import _core
from eurocalib.io.yamlio import load_yaml_with_lines
from eurocalib.util import SPECS_DIR


def bare(name: str) -> str:
    return re.sub(r"\[.*?\]|\s", "", name)


@pytest.mark.parametrize("kind", ["camera", "imu", "position", "pose", "groundtruth", "detections"])
def test_column_specs_match_the_core_readers(kind):
    spec = json.loads((SPECS_DIR / "csv" / f"{kind}.json").read_text())
    assert [c["name"] for c in spec["columns"]] == _core.csv_header(kind)


def test_every_schema_is_a_valid_json_schema():
    schemas = sorted((SPECS_DIR / "schemas").glob("*.schema.json"))
    assert len(schemas) >= 4
    for p in schemas:
        jsonschema.Draft7Validator.check_schema(json.loads(p.read_text()))


def test_shipped_sensor_yaml_files_satisfy_the_schema(shared_data):
    schema = json.loads((SPECS_DIR / "schemas" / "sensor_yaml.schema.json").read_text())
    files = sorted((shared_data / "euroc").rglob("sensor.yaml"))
    assert len(files) >= 10
    for f in files:
        data, _ = load_yaml_with_lines(f)
        jsonschema.validate(data, schema)


def test_shipped_target_files_satisfy_the_schema(shared_data):
    schema = json.loads((SPECS_DIR / "schemas" / "target_yaml.schema.json").read_text())
    for f in sorted((shared_data / "euroc").rglob("april_6x6.yaml")):
        data, _ = load_yaml_with_lines(f)
        jsonschema.validate(data, schema)


def test_written_yaml_reads_back_in_pyyaml_as_numbers(tmp_path, shared_data):
    """Kalibr-era readers use PyYAML (YAML 1.1): '2e-05' would be a string there."""
    import yaml

    s = _core.read_sensor_yaml(str(shared_data / "euroc/V1_01_easy_excerpt/mav0/cam0/sensor.yaml"))
    s.time_offset_s = 2e-05
    s.distortion_coefficients = [1e-5, -3e-7, 0.0, 1.0]
    text = _core.format_sensor_yaml(s)
    data = yaml.safe_load(text)
    assert data["time_offset_s"] == 2e-05
    assert data["distortion_coefficients"] == [1e-5, -3e-7, 0.0, 1.0]
    assert data["T_BS"]["data"][0] == 0.0148655429818


def test_validate_report_matches_its_schema(shared_data, tmp_path):
    run_cli("validate", shared_data / "euroc" / "cam_april", "-o", tmp_path, check=0)
    schema = json.loads((SPECS_DIR / "schemas" / "validate_report.schema.json").read_text())
    report = json.loads((tmp_path / "report.json").read_text())
    jsonschema.validate(report, schema)
    assert report["valid"] and report["num_warnings"] == 2


def test_yaml_loader_reads_asl_quirks_and_names_lines(tmp_path):
    """The one YAML reader: YAML 1.2 numbers, OpenCV's %YAML line and tags, CRLF; key lines."""
    from eurocalib.errors import InputError
    from eurocalib.io.yamlio import YamlError

    p = tmp_path / "a.yaml"
    p.write_bytes(b"%YAML:1.0\r\ncam0:\r\n  intrinsics: [1e-3, 2]\r\n  K: !!opencv-matrix\r\n    rows: 1\r\n")
    data, line_of = load_yaml_with_lines(p)
    assert data == {"cam0": {"intrinsics": [0.001, 2], "K": {"rows": 1}}}
    assert line_of(["cam0"]) == 2 and line_of(["cam0", "intrinsics"]) == 3 and line_of(["cam0", "K", "rows"]) == 5
    assert line_of(["cam0", "intrinsics", 1]) == 3 and line_of(["cam0", "missing", "deeper"]) == 2
    p.write_text("a: 1\nb: [1, 2\nc: 3\n")
    with pytest.raises(YamlError) as e:
        load_yaml_with_lines(p)
    assert isinstance(e.value, InputError) and e.value.line == 3 and "a.yaml:3: YAML syntax error" in str(e.value)
    p.write_bytes(b"\x00\xff: [\n")
    with pytest.raises(YamlError, match="a.yaml: YAML syntax error: unacceptable character"):
        load_yaml_with_lines(p)
    with pytest.raises(YamlError, match="cannot read"):
        load_yaml_with_lines(tmp_path / "missing.yaml")
    p.write_text("")
    assert load_yaml_with_lines(p)[0] is None
