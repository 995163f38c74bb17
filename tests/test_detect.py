"""`eurocalib detect` and eurocalib.detection on the real frames in ../shared and on copies made here."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

FRAMES = ["cam0_1403709395937837056.png", "cam0_unknown_time_aprilgrid-rs.png", "cam0_unknown_time_yac.png",
          "cam1_1403709395937837056.png"]
T0 = 1403709395937837056


@pytest.fixture
def april_dataset(shared_data, tmp_path) -> Path:
    """A one-camera dataset of the 4 real EuRoC AprilGrid frames (each twice), a truncated image and
    a data.csv row whose image is missing; CRLF line endings as in the shipped files."""
    src = shared_data / "euroc" / "cam_april"
    root = tmp_path / "ds"
    cam = root / "mav0" / "cam0"
    (cam / "data").mkdir(parents=True)
    shutil.copy(src / "mav0" / "cam0" / "sensor.yaml", cam / "sensor.yaml")
    rows = ["#timestamp [ns],filename"]
    names = FRAMES + FRAMES
    for i, name in enumerate(names):
        t = T0 + i * 50_000_000
        shutil.copy(src / "frames" / name, cam / "data" / f"{t}.png")
        rows.append(f"{t},{t}.png")
    t_cut = T0 + len(names) * 50_000_000
    data = (src / "frames" / FRAMES[0]).read_bytes()
    (cam / "data" / f"{t_cut}.png").write_bytes(data[: len(data) // 2])
    rows.append(f"{t_cut},{t_cut}.png")
    t_missing = t_cut + 50_000_000
    rows.append(f"{t_missing},{t_missing}.png")
    (cam / "data.csv").write_text("\r\n".join(rows) + "\r\n")
    return root


def read_csv(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", comments="#", ndmin=2)


def test_detect_real_frames_end_to_end(april_dataset, shared_data, tmp_path):
    import jsonschema

    from eurocalib.util import SPECS_DIR

    target = shared_data / "euroc" / "cam_april" / "april_6x6.yaml"  # indented keys, comments
    out1, out2 = tmp_path / "out1", tmp_path / "out2"
    p = run_cli("detect", april_dataset, "--target", target, "-o", out1, "--jobs", "1", "--draw", "3", check=0)
    assert "cam0: 8/10 frames with the target" in p.stdout
    run_cli("detect", april_dataset, "--target", target, "-o", out2, "--jobs", "2", "--cameras", "cam0", check=0)

    # Identical rows for any number of jobs (the files are compared byte for byte).
    a = (out1 / "cam0" / "detections.csv").read_bytes()
    assert a == (out2 / "cam0" / "detections.csv").read_bytes()
    rows = read_csv(out1 / "cam0" / "detections.csv")
    assert rows.shape == (8 * 144, 4)  # all 36 tags, 144 corners, on every real frame
    assert a.startswith(b"#timestamp [ns],corner_id,u [px],v [px]\n")

    report = json.loads((out1 / "report.json").read_text())
    jsonschema.validate(report, json.loads((SPECS_DIR / "schemas" / "detect_report.schema.json").read_text()))
    cam = report["cameras"]["cam0"]
    assert cam["frames_total"] == 10
    assert cam["frames_read"] == 8
    assert cam["frames_with_target"] == 8
    assert cam["frames_skipped"]["unreadable"] == 1
    assert cam["frames_skipped"]["missing"] == 1
    assert {b["status"] for b in cam["skipped_images"]} == {"unreadable", "missing"}
    assert all(Path(b["file"]).name in b["message"] for b in cam["skipped_images"])
    assert cam["corners_by_frame"] == [144] * 8 + [0, 0]
    assert cam["tags_per_frame"]["min"] == 36
    assert cam["image_size"] == [752, 480]
    assert 0.2 < cam["coverage_fraction"] < 1.0
    assert len(cam["drawn_frames"]) == 3
    for rel in cam["drawn_frames"] + [cam["coverage_png"]]:
        assert (out1 / rel).stat().st_size > 1000
    # The inputs are never modified and the output may not go inside the dataset.
    assert not (april_dataset / "mav0" / "cam0" / "detections.csv").exists()
    bad = run_cli("detect", april_dataset, "--target", target, "-o", april_dataset / "mav0" / "out", check=1)
    assert "inside the input" in bad.stderr


def test_detect_rejects_bad_arguments(april_dataset, shared_data, tmp_path):
    target = shared_data / "euroc" / "cam_april" / "april_6x6.yaml"
    p = run_cli("detect", april_dataset, "--target", target, "-o", tmp_path / "o", "--cameras", "cam7", check=1)
    assert "cam7" in p.stderr and "cam0" in p.stderr
    p = run_cli("detect", april_dataset, "--target", tmp_path / "none.yaml", "-o", tmp_path / "o", check=1)
    assert "none.yaml" in p.stderr
    broken = tmp_path / "broken.yaml"
    broken.write_text("target_type: 'aprilgrid'\ntagCols: six\n")
    p = run_cli("detect", april_dataset, "--target", broken, "-o", tmp_path / "o", check=1)
    assert "broken.yaml" in p.stderr
    run_cli("detect", april_dataset, "--target", target, "-o", tmp_path / "o", "--jobs", "-1", check=2)
    run_cli("detect", april_dataset, "-o", tmp_path / "o", check=2)  # --target is required


def test_frame_detector_16bit_tumvi(shared_data):
    import cv2

    from eurocalib import detection

    target = detection.read_target(shared_data / "euroc" / "cam_april" / "april_6x6.yaml")
    det = detection.FrameDetector(target)
    files = sorted((shared_data / "aprilgrid_photos" / "tumvi").glob("*.png"))
    assert len(files) == 6
    for f in files:
        img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
        assert img.dtype == np.uint16
        r = det.detect(img)
        assert r["status"] == "ok", f
        assert r["num_tags"] == 36, f
        assert r["uv"].shape == (144, 2)
    # A colour copy of a frame gives the same corners as the grey original.
    grey = cv2.imread(str(shared_data / "euroc" / "cam_april" / "frames" / FRAMES[1]), cv2.IMREAD_GRAYSCALE)
    a = det.detect(grey)
    b = det.detect(cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR))
    assert np.array_equal(a["corner_id"], b["corner_id"])
    assert np.abs(a["uv"] - b["uv"]).max() < 1e-9
