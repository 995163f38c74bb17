"""`eurocalib validate` on the real EuRoC pieces and on small corrupted copies made here."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

DATASETS = ["V1_01_easy_excerpt", "V2_03_difficult", "cam_april", "imu_april"]


def tree_digest(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        h.update(str(p.relative_to(root)).encode())
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.mark.parametrize("name", DATASETS)
def test_real_datasets_validate_and_are_not_modified(shared_data, name, tmp_path):
    root = shared_data / "euroc" / name
    before = tree_digest(root)
    proc = run_cli("validate", root, "-o", tmp_path / "out", check=0)
    assert "valid (0 errors" in proc.stdout
    assert (tmp_path / "out" / "report.json").is_file()
    assert tree_digest(root) == before
    # mav0 itself is accepted too
    run_cli("validate", root / "mav0", check=0)


@pytest.fixture
def small_dataset(shared_data, tmp_path) -> Path:
    """V1_01 excerpt plus a 3-image camera, copied into tmp; valid as made."""
    import cv2

    root = tmp_path / "ds"
    shutil.copytree(shared_data / "euroc" / "V1_01_easy_excerpt", root)
    for p in root.rglob("*"):
        p.chmod(0o755 if p.is_dir() else 0o644)
    cam = root / "mav0" / "cam0"
    (cam / "data").mkdir()
    rows = ["#timestamp [ns],filename"]
    t0 = 1403715273262142976
    for i in range(3):
        t = t0 + i * 50_000_000
        cv2.imwrite(str(cam / "data" / f"{t}.png"), np.full((480, 752), 128, np.uint8))
        rows.append(f"{t},{t}.png")
    (cam / "data.csv").write_text("\r\n".join(rows) + "\r\n")
    shutil.rmtree(root / "mav0" / "cam1")
    run_cli("validate", root, check=0)
    return root


def edit(path: Path, old: str, new: str, count: int = 1) -> None:
    text = path.read_text()
    assert old in text, f"{old!r} not in {path}"
    path.write_text(text.replace(old, new, count))


def edit_line(path: Path, line_no: int, fn) -> None:
    lines = path.read_text().splitlines(keepends=True)
    lines[line_no - 1] = fn(lines[line_no - 1])
    path.write_text("".join(lines))


def expect_invalid(root: Path, *fragments: str) -> str:
    proc = run_cli("validate", root, check=1)
    errors = [l for l in proc.stdout.splitlines() if l.startswith("error:")]
    assert errors, proc.stdout
    for frag in fragments:
        assert any(frag in l for l in errors), f"{frag!r} not in errors:\n" + "\n".join(errors)
    return proc.stdout


IMU = "mav0/imu0/data.csv"
IMU_YAML = "mav0/imu0/sensor.yaml"
CAM_YAML = "mav0/cam0/sensor.yaml"


def test_unknown_sensor_type(small_dataset):
    edit(small_dataset / IMU_YAML, "sensor_type: imu", "sensor_type: gyro")
    expect_invalid(small_dataset, "sensor.yaml:2:", "gyro")


def test_missing_sensor_type(small_dataset):
    edit(small_dataset / IMU_YAML, "sensor_type: imu\n", "\n")
    expect_invalid(small_dataset, "'sensor_type' is a required property")


def test_tbs_not_4x4(small_dataset):
    edit(small_dataset / CAM_YAML, "rows: 4", "rows: 3")
    expect_invalid(small_dataset, "cam0/sensor.yaml:8:", "T_BS.rows")


def test_tbs_not_rigid(small_dataset):
    edit(small_dataset / CAM_YAML, "0.0148655429818", "0.5148655429818")
    expect_invalid(small_dataset, "cam0/sensor.yaml:9:", "not a rigid transform")


def test_missing_column(small_dataset):
    p = small_dataset / IMU
    lines = p.read_text().splitlines()
    p.write_text("\n".join(",".join(l.split(",")[:-1]) for l in lines) + "\n")
    expect_invalid(small_dataset, "imu0/data.csv:1:", "header has 6 columns")


def test_extra_column(small_dataset):
    edit_line(small_dataset / IMU, 5, lambda l: l.rstrip("\r\n") + ",1.0\r\n")
    expect_invalid(small_dataset, "imu0/data.csv:5:", "8 fields, expected 7")


@pytest.mark.parametrize("bad,what", [("abc", "is not a finite number"), ("nan", "'nan' is not a finite"),
                                      ("inf", "'inf' is not a finite"), ("", "'' is not a finite")])
def test_bad_values(small_dataset, bad, what):
    edit_line(small_dataset / IMU, 7, lambda l: ",".join(l.split(",")[:3] + [bad] + l.split(",")[4:]))
    expect_invalid(small_dataset, "imu0/data.csv:7:", what)


def test_non_monotonic_and_duplicate_timestamps(small_dataset):
    p = small_dataset / IMU
    lines = p.read_text().splitlines(keepends=True)
    lines[10], lines[11] = lines[11], lines[10]  # rows 11 and 12 swapped
    lines[20] = lines[19]  # row 21 duplicates row 20
    p.write_text("".join(lines))
    expect_invalid(small_dataset, "imu0/data.csv:12: timestamp", "imu0/data.csv:21: duplicate timestamp")


def test_rate_inconsistent_with_rate_hz(small_dataset):
    edit(small_dataset / IMU_YAML, "rate_hz: 200", "rate_hz: 100")
    expect_invalid(small_dataset, "imu0/data.csv: median rate 200 Hz disagrees with rate_hz 100")


def test_gap_is_a_warning_not_an_error(small_dataset):
    p = small_dataset / IMU
    lines = p.read_text().splitlines(keepends=True)
    del lines[30:40]
    p.write_text("".join(lines))
    proc = run_cli("validate", small_dataset, check=0)
    assert "warning:" in proc.stdout and "1 gaps longer than" in proc.stdout


def test_image_listed_but_missing(small_dataset):
    img = sorted((small_dataset / "mav0/cam0/data").iterdir())[1]
    img.unlink()
    expect_invalid(small_dataset, "cam0/data.csv:3:", f"image data/{img.name} is listed but missing")


def test_image_of_wrong_size(small_dataset):
    import cv2

    img = sorted((small_dataset / "mav0/cam0/data").iterdir())[0]
    cv2.imwrite(str(img), np.zeros((480, 640), np.uint8))
    expect_invalid(small_dataset, "image is 640x480 px, sensor.yaml resolution is 752x480")


def test_data_csv_without_sensor_yaml(small_dataset):
    (small_dataset / IMU_YAML).unlink()
    expect_invalid(small_dataset, "imu0/data.csv: data without a sensor.yaml")


def test_garbage_yaml_and_truncated_csv(small_dataset):
    (small_dataset / CAM_YAML).write_bytes(b"\x00\xff: [\n")
    p = small_dataset / IMU
    p.write_bytes(p.read_bytes()[:-25])
    out = expect_invalid(small_dataset, "cam0/sensor.yaml", "imu0/data.csv:92:")
    assert "Traceback" not in out


def test_not_a_dataset_is_a_clear_error(tmp_path):
    proc = run_cli("validate", tmp_path, check=1)
    assert "no mav0/ folder" in proc.stderr


def test_usage_error_exits_2():
    assert run_cli("validate").returncode == 2
    assert run_cli("no-such-command").returncode == 2


def test_pointcloud_and_body_yaml(small_dataset):
    pc = small_dataset / "mav0" / "pointcloud0"
    pc.mkdir()
    (pc / "sensor.yaml").write_text(
        "sensor_type: pointcloud\ncomment: Leica scan\nT_BS:\n  cols: 4\n  rows: 4\n"
        "  data: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]\n")
    (pc / "data.ply").write_text("ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\n"
                                 "property float y\nproperty float z\nend_header\n1 2 3\n4 5 6\n")
    (small_dataset / "mav0" / "body.yaml").write_text("comment: body = IMU\n")
    proc = run_cli("validate", small_dataset, check=0)
    assert "pointcloud0" in proc.stdout and "2 rows" in proc.stdout
    (pc / "data.ply").write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
                                 "property float y\nproperty float z\nend_header\n1 2 3\n")
    expect_invalid(small_dataset, "data.ply:9: file ends after 1 vertices")
    (small_dataset / "mav0" / "body.yaml").write_text("comment: [unclosed\n")
    expect_invalid(small_dataset, "body.yaml:2: YAML syntax error")
