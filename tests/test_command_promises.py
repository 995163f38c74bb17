"""The promises of the README's Commands section on commands that broke them: output folders
(non-empty, around an input, inside a dataset), inputs and option ranges checked before any long
work, usage errors naming the option with exit 2."""

from __future__ import annotations

import json
import time

import pytest
from conftest import run_cli


@pytest.fixture(scope="module")
def static_log(tmp_path_factory):
    from eurocalib import synthetic

    d = tmp_path_factory.mktemp("promises") / "static"
    synthetic.generate(d, "imu_static", seed=5, duration=240.0)
    return d


@pytest.fixture(scope="module")
def vicon(tmp_path_factory):
    from eurocalib import synthetic

    d = tmp_path_factory.mktemp("promises") / "vicon"
    synthetic.generate(d, "vicon_room", seed=2, duration=10.0, images=False)
    return d


@pytest.fixture(scope="module")
def april(tmp_path_factory):
    from eurocalib import synthetic

    d = tmp_path_factory.mktemp("promises") / "april"
    synthetic.generate(d, "imu_april", seed=3, duration=2.0)
    return d


def test_imu_noise_replaces_a_non_empty_output_only_with_force(static_log, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("an earlier file")
    p = run_cli("imu-noise", static_log, "-o", out, "--no-plots", check=1)
    assert "not empty (use --force" in p.stderr, p.stderr
    assert sorted(x.name for x in out.iterdir()) == ["keep.txt"]
    run_cli("imu-noise", static_log, "-o", out, "--no-plots", "--force", check=0)
    assert not (out / "keep.txt").exists() and (out / "report.json").is_file() and (out / "imu.yaml").is_file()
    assert not list(tmp_path.glob(".out.staging-*"))
    p = run_cli("imu-noise", static_log, "-o", static_log / "mav0" / "noise", "--no-plots", check=1)
    assert "inside the input" in p.stderr and not (static_log / "mav0" / "noise").exists()


def test_imu_noise_range_errors_are_usage_errors(static_log, tmp_path):
    """--taus-per-decade's range is ImuLogOptions' Check(), (0, 100]: its edges and beyond are
    usage errors naming the option; 100 runs; 0.5 passes the option check and is refused by the
    fit for too few taus on this log (exit 1, naming the file)."""
    for opt, value in (("--threads", "0"), ("--taus-per-decade", "500"), ("--taus-per-decade", "0"),
                       ("--taus-per-decade", "-1"), ("--taus-per-decade", "100.01"), ("--taus-per-decade", "nan")):
        p = run_cli("imu-noise", static_log, "-o", tmp_path / "o", opt, value, check=2)
        assert f"{opt} {value}" in p.stderr and "Options" not in p.stderr, p.stderr
    assert not (tmp_path / "o").exists()
    run_cli("imu-noise", static_log, "-o", tmp_path / "top", "--no-plots", "--taus-per-decade", "100", check=0)
    p = run_cli("imu-noise", static_log, "-o", tmp_path / "low", "--no-plots", "--taus-per-decade", "0.5", check=1)
    assert "usable points on the Allan curve" in p.stderr and "--taus-per-decade" not in p.stderr, p.stderr


def test_synth_refuses_to_write_inside_a_dataset(vicon, tmp_path):
    for out in (vicon / "inner", vicon / "mav0" / "inner"):
        p = run_cli("synth", out, "--scenario", "imu_static", "--duration", "10", check=1)
        assert "lies inside the dataset" in p.stderr and str(vicon) in p.stderr, p.stderr
        assert not out.exists()
    assert sorted(x.name for x in (vicon / "mav0").iterdir()) == ["imu0", "vicon0"]


def _plan(folder, dataset):
    folder.mkdir(parents=True, exist_ok=True)
    plan = folder / "plan.yaml"
    plan.write_text(f"runs:\n  - name: r\n    dataset: {dataset}\n    steps:\n      - validate\n")
    return plan


def test_batch_refuses_a_folder_of_other_files_and_one_around_its_inputs(vicon, tmp_path):
    plan = _plan(tmp_path / "plans", vicon)
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("not a batch output")
    p = run_cli("batch", plan, "-o", other, check=1)
    assert "holds no batch output" in p.stderr, p.stderr
    assert sorted(x.name for x in other.iterdir()) == ["notes.txt"]
    p = run_cli("batch", plan, "-o", tmp_path / "plans", check=1)  # the folder holding the plan
    assert "contains the input" in p.stderr, p.stderr
    p = run_cli("batch", plan, "-o", tmp_path, check=1)  # a folder around the plan and the dataset
    assert "contains the input" in p.stderr, p.stderr
    out = tmp_path / "out"
    run_cli("batch", plan, "-o", out, check=0)
    proc = run_cli("batch", plan, "-o", out, check=0)  # an earlier batch's output resumes
    assert "skipped (up to date)" in proc.stdout


def test_calibrate_imu_camera_option_ranges_exit_2_naming_the_option(april, tmp_path):
    out = tmp_path / "out"
    t = time.monotonic()
    for opt, value, needle in (("--knot-spacing", "5", "--knot-spacing 5.0: "), ("--spline-order", "5", "--spline-order 5: "),
                               ("--threads", "0", "--threads 0: must be >= 1"),
                               ("--jobs", "-2", "--jobs -2 (expected 0 for all cores")):
        p = run_cli("calibrate-imu-camera", april, "--target", april / "target.yaml", "-o", out, opt, value, check=2)
        assert needle in p.stderr and "Options" not in p.stderr, p.stderr
        assert "detecting" not in p.stderr and not out.exists()
    assert time.monotonic() - t < 60  # refused before any detection or solve


def test_calibrate_imu_camera_refuses_missing_intrinsics_before_detecting(april, tmp_path):
    """No detections.csv: the target would be detected in every image first; the intrinsics the
    solve needs are checked before that."""
    missing = tmp_path / "no_such_calibration"
    p = run_cli("calibrate-imu-camera", april, "--target", april / "target.yaml", "-o", tmp_path / "out",
                "--intrinsics-from", missing, check=1)
    assert str(missing) in p.stderr and "detecting" not in p.stderr, p.stderr
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / "mav0" / "cam0").mkdir(parents=True)
    (bare / "mav0" / "cam0" / "sensor.yaml").write_text("sensor_type: camera\nrate_hz: 20\n"
                                                        "T_BS:\n  cols: 4\n  rows: 4\n  data: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]\n")
    p = run_cli("calibrate-imu-camera", april, "--target", april / "target.yaml", "-o", tmp_path / "out",
                "--intrinsics-from", bare, "--cameras", "cam0", check=1)
    assert str(bare / "mav0" / "cam0" / "sensor.yaml") in p.stderr and "--intrinsics-from" in p.stderr, p.stderr
    assert "detecting" not in p.stderr and not (tmp_path / "out").exists()


def test_the_summary_names_compare_verdict(vicon, tmp_path):
    """summary.csv's compare.verdict is the verdict compare's report states (agree / differ)."""
    truth = vicon / "truth"
    plan = tmp_path / "plan.yaml"
    plan.write_text(f"runs:\n  - name: r\n    dataset: {truth}\n    steps:\n      - compare: [{truth}]\n")
    run_cli("batch", plan, "-o", tmp_path / "out", check=0)
    header, row = (tmp_path / "out" / "summary.csv").read_text().splitlines()[:2]
    summary = dict(zip(header.split(","), row.split(",")))
    report = json.loads((tmp_path / "out" / "r" / "01-compare" / "report.json").read_text())
    assert summary["compare.verdict"] == report["verdict"]["status"] == "agree", summary
