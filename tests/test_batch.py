"""eurocalib batch end to end: a plan of four runs on short synthetic sequences (made once per
session): two camera-IMU calibrations of 8 s imu_april sequences (no images; the generator's
corner projections plus 0.3 px noise as detections, intrinsics from the truth), each compared
with its truth; a ground-truth alignment of a 10 s vicon_room sequence compared with its truth;
and a run whose dataset does not exist.

Shown: with --jobs 2 the three good runs succeed and the bad one fails alone (exit 1, a summary
row per run naming the failure); the summary's figures are the reports' and the calibrations
land on the truth; a second identical call runs no step and changes no byte or mtime under OUT;
--engine dask on a local cluster of one worker writes byte-identical sensor.yaml and CSV files.
The synthetic world's |g| is read from its truth.yaml and passed with --gravity.
"""

from __future__ import annotations

import csv
import hashlib
import json
import re
import time
from pathlib import Path

import pytest
from conftest import run_cli

SPEC = Path(__file__).resolve().parent.parent / "data_specs" / "batch_summary.md"

PLAN = """\
runs:
  - name: imu-a
    dataset: imu_a/seq
    steps:
      - calibrate-imu-camera: [--target, imu_a/seq/target.yaml, --detections, imu_a/det,
                               --intrinsics-from, imu_a/seq/truth, --cameras, "cam0,cam1", --gravity, GRAVITY, --no-plots]
      - compare: [imu_a/seq/truth]
  - name: imu-b
    dataset: imu_b/seq
    steps:
      - calibrate-imu-camera: [--target, imu_b/seq/target.yaml, --detections, imu_b/det,
                               --intrinsics-from, imu_b/seq/truth, --cameras, "cam0,cam1", --gravity, GRAVITY, --no-plots]
      - compare: [imu_b/seq/truth]
  - name: vicon
    dataset: vicon
    steps:
      - align-groundtruth: [--gravity, GRAVITY, --no-plots]
      - compare: [vicon/truth]
  - name: missing
    dataset: no_such_dataset
    steps:
      - calibrate-imu-camera: [--target, imu_a/seq/target.yaml]
"""


@pytest.fixture(scope="session")
def plan_dir(tmp_path_factory) -> Path:
    from test_calibrate_imu_camera_synth import _make  # noisy truth corners as detections

    from eurocalib import synthetic

    d = tmp_path_factory.mktemp("batch_plan")
    for name, seed in (("imu_a", 1), ("imu_b", 2)):
        (d / name).mkdir()
        _make(d / name, 0.0, seed, duration=8.0)
    synthetic.generate(d / "vicon", "vicon_room", seed=5, duration=10.0, images=False, time_offset=0.2)
    gravity = float(sum(g * g for g in synthetic.read_truth(d / "vicon")["gravity_world"]) ** 0.5)
    plan = PLAN.replace("GRAVITY", repr(gravity))
    (d / "plan.yaml").write_text(plan)
    # the same without the compare steps (they write no sensor.yaml), to keep the dask test short
    (d / "plan_nocompare.yaml").write_text("".join(l + "\n" for l in plan.splitlines() if "- compare:" not in l))
    return d


def _batch(plan_dir, out, *extra, plan="plan.yaml", jobs=2):
    t = time.perf_counter()
    proc = run_cli("batch", plan_dir / plan, "-o", out, "--jobs", str(jobs), *extra)
    return proc, time.perf_counter() - t


@pytest.fixture(scope="module")
def first(plan_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("batch_out") / "out"
    proc, seconds = _batch(plan_dir, out)
    print(f"first call: {seconds:.1f} s")
    return out, proc, seconds


def _summary(out: Path) -> tuple[list, list]:
    with open(out / "summary.csv", newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], [dict(zip(rows[0], r)) for r in rows[1:]]


def _snapshot(root: Path) -> dict:
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_good_runs_succeed_and_the_bad_one_fails_alone(first, plan_dir):
    out, proc, _ = first
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    for step in ("imu-a/01-calibrate-imu-camera", "imu-a/02-compare", "imu-b/01-calibrate-imu-camera",
                 "imu-b/02-compare", "vicon/01-align-groundtruth", "vicon/02-compare"):
        assert f"{step}: start" in proc.stdout and re.search(rf"{step}: finished in [\d.]+ s", proc.stdout), proc.stdout
    assert "missing/01-calibrate-imu-camera: FAILED: dataset" in proc.stdout
    header, rows = _summary(out)
    assert header[:2] == ["name", "status"]
    assert [(r["name"], r["status"]) for r in rows] == [("imu-a", "ok"), ("imu-b", "ok"), ("vicon", "ok"),
                                                        ("missing", "failed")]
    bad = rows[3]
    assert bad["failed_step"] == "01-calibrate-imu-camera"
    assert "no_such_dataset does not exist" in bad["message"] and "plan.yaml:20" in bad["message"], bad["message"]
    assert not (out / "missing").exists()
    for r in rows[:3]:
        assert r["steps_finished"] == r["steps_total"] == "2" and r["failed_step"] == "" and r["message"] == ""
    manifest = json.loads((out / "manifest.json").read_text())
    assert sorted(manifest["steps"]) == ["imu-a/01-calibrate-imu-camera", "imu-a/02-compare",
                                         "imu-b/01-calibrate-imu-camera", "imu-b/02-compare",
                                         "vicon/01-align-groundtruth", "vicon/02-compare"]


def test_summary_figures_are_the_reports_and_land_on_the_truth(first, plan_dir):
    from eurocalib.io import dataset

    out = first[0]
    _, rows = _summary(out)
    for r, seq in zip(rows[:2], ("imu_a", "imu_b")):
        calib = json.loads((out / r["name"] / "01-calibrate-imu-camera" / "report.json").read_text())
        cmp_ = json.loads((out / r["name"] / "02-compare" / "report.json").read_text())
        assert cmp_["reference"]["path"].endswith(f"{seq}/seq/truth")
        for cam in calib["cameras"]:
            n = cam["name"]
            assert float(r[f"calibrate-imu-camera.{n}.time_offset_ms"]) == pytest.approx(cam["time_offset_s"] * 1e3, rel=1e-5)
            assert float(r[f"calibrate-imu-camera.{n}.reprojection_rms_px"]) == pytest.approx(cam["reprojection_rms_px"], rel=1e-5)
            s = cmp_["sensors"][n]
            rot, trans, dt = (float(r[f"compare.{n}.rotation_deg"]), float(r[f"compare.{n}.translation_mm"]),
                              float(r[f"compare.{n}.time_offset_diff_ms"]))
            assert rot == pytest.approx(s["rotation_deg"], rel=1e-5)
            # 8 s, 0.3 px: within a few reported sigmas of the truth (and small in absolute terms)
            assert rot < 0.1 and rot < 4 * cam["rotation_std_deg"], (n, rot, cam["rotation_std_deg"])
            assert trans < 2.0 and trans < 4 * cam["translation_std_mm"], (n, trans, cam["translation_std_mm"])
            assert abs(dt) < 0.1 and abs(dt) < 4 * cam["time_offset_std_s"] * 1e3, (n, dt)
        # the verdict itself, as compare's report states it (no --tolerances file: no tolerance status)
        assert r["compare.verdict"] == cmp_["verdict"]["status"] and r["compare.verdict"] in ("agree", "differ")
        assert r["compare.tolerances"] == ""
        assert r["calibrate-imu-camera.report"] == f"{r['name']}/01-calibrate-imu-camera/report.html"
    v = rows[2]
    truth = dataset.read_sensor_yaml(str(plan_dir / "vicon" / "truth" / "mav0" / "vicon0" / "sensor.yaml"))
    assert float(v["align-groundtruth.time_offset_ms"]) == pytest.approx(truth.time_offset_s * 1e3, abs=0.5)
    assert float(v["compare.vicon0.rotation_deg"]) < 0.2
    assert float(v["compare.vicon0.translation_mm"]) < 5.0
    # every link of the page resolves
    page = (out / "summary.html").read_text()
    links = re.findall(r'href="([^"]+)"', page)
    assert len(links) == 6 and all((out / link).is_file() for link in links), links


def test_every_summary_column_is_in_the_spec(first):
    header, _ = _summary(first[0])
    spec = SPEC.read_text()
    fixed_table = spec.split("Fixed columns")[1].split("Then the figure columns")[0]
    fixed = [c for cell in re.findall(r"^\| (.+?) \|", fixed_table, re.M) for c in re.findall(r"`([^`]+)`", cell)]
    assert header[:len(fixed)] == fixed
    allowed = {}
    for command, cell in re.findall(r"^\| `([a-z-]+)` \| (.+) \|$", spec, re.M):
        names = re.findall(r"`([^`]+)`", cell)
        allowed[command] = [re.compile(re.escape(n).replace(re.escape("<cam>"), r"[^.]+").replace(re.escape("<sensor>"), r"[^.]+") + "$")
                            for n in names] + [re.compile("report$")]
    for col in header[len(fixed):]:
        command, figure = col.split(".", 1)
        command = command.split("#")[0]
        assert any(p.match(figure) for p in allowed[command]), f"{col} is not documented in {SPEC.name}"


def test_second_identical_call_runs_nothing_and_changes_nothing(first, plan_dir):
    out, _, first_s = first
    before = _snapshot(out)
    proc, seconds = _batch(plan_dir, out)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert proc.stdout.count("skipped (up to date)") == 6 and "finished in" not in proc.stdout, proc.stdout
    assert _snapshot(out) == before
    print(f"second call {seconds:.2f} s = {100 * seconds / first_s:.1f} % of the first ({first_s:.1f} s)")


def test_dask_local_cluster_writes_identical_results(first, plan_dir, tmp_path):
    pytest.importorskip("distributed")
    out, _, _ = first
    out2 = tmp_path / "dask"
    # another engine and another job count than the first call
    proc, seconds = _batch(plan_dir, out2, "--engine", "dask", plan="plan_nocompare.yaml", jobs=1)
    print(f"dask local cluster: {seconds:.1f} s")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "dask local cluster, 1 worker " in proc.stdout
    files = sorted(p.relative_to(out2) for p in out2.rglob("*") if p.suffix in (".yaml", ".csv") and p.name != "summary.csv")
    assert sum(p.name == "sensor.yaml" for p in files) == 8  # cam0, cam1, imu0 twice; vicon0, ground truth
    for rel in files:
        assert (out2 / rel).read_bytes() == (out / rel).read_bytes(), rel
    _, rows1 = _summary(out)
    _, rows2 = _summary(out2)
    assert [r["status"] for r in rows2] == ["ok", "ok", "ok", "failed"]
    # the same figures of the first steps; compute times differ, and the bad dataset's plan line
    differ = ("seconds", "steps_total", "steps_finished", "message")
    for a, b in zip(rows1, rows2):
        assert {k: v for k, v in b.items() if k not in differ} == \
            {k: v for k, v in a.items() if not k.startswith("compare.") and k not in differ}
    assert "no_such_dataset does not exist" in rows2[3]["message"]
