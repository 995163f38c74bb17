"""eurocalib verify on synthetic imu_april recordings (the generator's corner projections plus
0.3 px noise as detections, no images; tests/test_calibrate_imu_camera_synth.py) with the exact
truth written in as the calibration under test: it passes; each injected error (2 mm in cam0's
T_BS translation, 0.1 deg in its rotation, 0.3 % in its focal length, a 1 ms offset) is rejected;
bad input is refused with the file named; the report follows its schema; the recording as a bag
gives the checks of the folder. A synthetic Vicon flight
shipping its exact ground truth passes the groundtruth check, and each injected ground-truth error
(a 5 mm lever arm, 3 ms late stamps, 0.3 deg of orientation) is rejected. On the real data (skipped
without ../shared): V2_03's shipped vicon0 T_BS is rejected and our own align-groundtruth estimate
is consistent, its shipped ground truth is rejected (its clock) and the one align-groundtruth
writes is consistent, from one fit of its first 40 s; imu_april against the V1_01 reference gives
a verdict per camera for T_BS and offset with its effect."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
from test_calibrate_imu_camera_synth import _gravity, _make

from eurocalib.geometry import rotvec_to_rot

DURATION_S = 8.0  # short recordings: each verify run is one held camera-IMU solve and two camera fits
P_LIMIT = 0.01  # the verdict's level: a check is rejected at p < 0.01


def injected_calibration(seq, out, error: str | None):
    """seq/truth's mav0 copied to OUT with one error in cam0 (None: the exact truth)."""
    from eurocalib.io import dataset

    shutil.copytree(seq / "truth" / "mav0", out / "mav0")
    p = out / "mav0" / "cam0" / "sensor.yaml"
    s = dataset.read_sensor_yaml(str(p))
    T = np.array(s.T_BS, dtype=float)
    if error == "translation":  # 2 mm along body x
        T[0, 3] += 0.002
    elif error == "rotation":  # 0.1 deg about body z
        T[:3, :3] = rotvec_to_rot([0.0, 0.0, math.radians(0.1)]) @ T[:3, :3]
    elif error == "focal":  # 0.3 % in both focal lengths
        k = list(s.intrinsics)
        s.intrinsics = [k[0] * 1.003, k[1] * 1.003, k[2], k[3]]
    elif error == "offset":  # 1 ms
        s.time_offset_s = float(s.time_offset_s) + 0.001
    s.T_BS = T
    dataset.write_sensor_yaml(str(p), s)
    return out


GT_ERRORS = ("lever_arm", "stamps", "rotation")
FLIGHT_S = 15.0  # a short synthetic Vicon flight: the free fit takes a few seconds


def injected_groundtruth(table: dict, error: str | None) -> dict:
    """A ground-truth table (read_timed_table) with one error: the positions moved by a 5 mm lever
    arm along body x, the stamps 3 ms late, or the orientations turned 0.3 deg about body z
    (R_RB Exp(w)); None: unchanged."""
    from eurocalib import geometry

    t, v = np.array(table["t_ns"], np.int64), np.array(table["values"], float)
    R = geometry.quat_wxyz_to_rot(v[:, 3:7])
    if error == "lever_arm":
        v[:, :3] += R @ np.array([0.005, 0.0, 0.0])
    elif error == "stamps":
        t += 3_000_000
    elif error == "rotation":
        v[:, 3:7] = geometry.rot_to_quat_wxyz(R @ rotvec_to_rot([0.0, 0.0, math.radians(0.3)]))
    return {"t_ns": t, "values": v}


def flight_with_groundtruth(out, seed: int, duration: float = FLIGHT_S):
    """A synthetic vicon_room flight that ships its exact ground truth (the generator's
    truth/mav0/state_groundtruth_estimate0 copied into mav0) and the |g| it simulated."""
    from eurocalib import synthetic

    synthetic.generate(out, "vicon_room", seed=seed, duration=duration, images=False)
    shutil.copytree(out / "truth" / "mav0" / "state_groundtruth_estimate0", out / "mav0" / "state_groundtruth_estimate0")
    return out, float(np.linalg.norm(synthetic.read_truth(out)["gravity_world"]))


def _verify(seq, det, cal, **kw):
    from eurocalib import verify

    return verify.verify(seq, cal, target=seq / "target.yaml", detections=det, cameras=["cam0", "cam1"],
                         gravity=float(_gravity(seq)), imu_model="calibrated", **kw)


def _by(report, sensor, parameter):
    return next(c for c in report["checks"] if c["sensor"] == sensor and c["parameter"] == parameter)


def test_the_truth_passes_and_the_report_follows_its_schema(tmp_path, cli):
    import jsonschema
    from conftest import ROOT
    from report_browser import check_report

    seq, det = _make(tmp_path, 0.0, 3, duration=DURATION_S)
    cal = injected_calibration(seq, tmp_path / "cal", None)
    out = tmp_path / "out"
    proc = cli("verify", seq, "--calibration", cal, "--target", seq / "target.yaml", "--detections", det,
               "--cameras", "cam0,cam1", "--gravity", _gravity(seq), "--imu-model", "calibrated", "--strict", "-o", out,
               check=0)  # --strict: exit 0, nothing is rejected
    report = json.loads((out / "report.json").read_text())
    jsonschema.validate(report, json.loads((ROOT / "data_specs" / "schemas" / "verify_report.schema.json").read_text()))
    kinds = sorted((c["sensor"], c["parameter"]) for c in report["checks"])
    assert kinds == sorted((c, p) for c in ("cam0", "cam1") for p in ("intrinsics", "T_BS", "time_offset")), kinds
    for c in report["checks"]:
        assert c["verdict"] == "consistent" and c["p_value"] >= P_LIMIT, c
        assert c["effect"], c
    t = _by(report, "cam0", "T_BS")
    assert t["dof"] == 6 and t["effect"]["position_mm_at_5m"] is not None and t["effect"]["reprojection_px_p95"] >= 0
    assert _by(report, "cam0", "time_offset")["effect"]["motion_px_p95"] >= 0
    assert report["verdict"]["status"] == "consistent" and report["counts"]["consistent"] == 6
    assert proc.stdout.count("consistent") >= 6 and "cam0 T_BS: consistent (p = " in proc.stdout, proc.stdout
    check_report(out / "report.html", tmp_path, banner="Verdict: consistent", tables={"Verdicts": ["verdict", "p-value"]},
                 min_images=1, units=False)
    # an existing output is replaced only with --force
    again = cli("verify", seq, "--calibration", cal, "--target", seq / "target.yaml", "--detections", det,
                "--cameras", "cam0", "--no-intrinsics", "-o", out, check=1)
    assert "--force" in again.stderr, again.stderr


def test_verify_on_a_bag_gives_the_checks_of_the_folder(tmp_path, cli):
    """The recording as a ROS 1 bag (its IMU, written by rosbags' own writer; the detections come
    with --detections): the same checks, numbers and verdicts as on the folder, only the dataset
    path differs. A bag carries no IMU noise: without --imu-noise-from it is refused saying where
    to get it, before any fit."""
    from bag_fixtures import IMU, Factory, table, write_bag

    seq, det = _make(tmp_path, 0.0, 3, duration=DURATION_S)
    cal = injected_calibration(seq, tmp_path / "cal", None)
    f = Factory(ros2=False)
    t, v = table(seq / "mav0", "imu0", "imu")
    bag = write_bag(tmp_path / "rec.bag", "ros1", f, [("/imu0", IMU, int(ti), f.imu(int(ti), row))
                                                      for ti, row in zip(t.tolist(), v)])
    common = ["--calibration", cal, "--target", seq / "target.yaml", "--detections", det, "--cameras", "cam0,cam1",
              "--gravity", _gravity(seq), "--imu-model", "calibrated", "--no-plots"]
    p = cli("verify", bag, *common, "-o", tmp_path / "none", check=1)
    assert "a bag carries no IMU noise densities for imu0" in p.stderr and "--imu-noise-from" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr and not (tmp_path / "none").exists()
    noise = ["--imu-noise-from", seq / "mav0" / "imu0" / "sensor.yaml"]
    reports = {}
    for name, src in (("folder", seq), ("bag", bag)):
        cli("verify", src, *common, *noise, "-o", tmp_path / name, check=0)
        reports[name] = json.loads((tmp_path / name / "report.json").read_text())
    a, b = reports["folder"], reports["bag"]
    assert b["dataset"] == str(bag) and a["dataset"] == str(seq)
    assert len(a["checks"]) == 6 and all(c["verdict"] == "consistent" for c in a["checks"]), a["checks"]
    assert [(c["sensor"], c["parameter"], c["verdict"]) for c in b["checks"]] == [
        (c["sensor"], c["parameter"], c["verdict"]) for c in a["checks"]]
    drop = ("dataset", "seconds")
    _assert_same_numbers({k: v for k, v in b.items() if k not in drop}, {k: v for k, v in a.items() if k not in drop})
    # Both pages state the recording's length: the IMU's 8 s at 200 Hz (the cameras have no frame
    # list here, only --detections), read from the bag as from the folder.
    from report_browser import parse_page

    for name in ("folder", "bag"):
        rec = parse_page((tmp_path / name / "report.html").read_text()).tables["Recording"]
        assert rec.header == ["stream", "length [s]", "frames / samples"], rec.header
        assert rec.rows == [["imu0", f"{DURATION_S:g}", f"{int(DURATION_S * 200) + 1} samples"]], (name, rec.rows)


SAME_RTOL = 1e-9  # the same solves on the same numbers: identical but for a covariance's last bits


def _assert_same_numbers(a, b, where="report"):
    """A and B (JSON values) equal, their numbers to SAME_RTOL."""
    if isinstance(a, dict) and isinstance(b, dict):
        assert sorted(a) == sorted(b), (where, sorted(a), sorted(b))
        for k in a:
            _assert_same_numbers(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list) and isinstance(b, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same_numbers(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and isinstance(b, (int, float)) and not isinstance(b, bool):
        assert b == pytest.approx(a, rel=SAME_RTOL, abs=1e-300, nan_ok=True), where
    else:
        assert a == b, where


@pytest.mark.parametrize("error,parameter", [("translation", "T_BS"), ("rotation", "T_BS"), ("focal", "intrinsics"),
                                             ("offset", "time_offset")])
def test_an_injected_error_is_rejected(tmp_path, error, parameter):
    seq, det = _make(tmp_path, 0.0, 4, duration=DURATION_S)
    cal = injected_calibration(seq, tmp_path / "cal", error)
    report = _verify(seq, det, cal, intrinsics=error == "focal")
    c = _by(report, "cam0", parameter)
    assert c["verdict"] == "rejected" and c["p_value"] < P_LIMIT, c
    sup = c["supported"]
    if error == "translation":  # the estimate the data support is back near the truth: within 3 of its stds
        truth = np.asarray(c["given"])[0, 3] - 0.002
        assert abs(np.asarray(sup["T_BS"])[0, 3] - truth) < 3e-3 * sup["translation_axis_std_mm"][0], c
        assert abs(c["difference"]["translation_mm"] - 2.0) < 1.0 and c["effect"]["position_mm_at_1m"] > 1.0, c
    if error == "offset":
        assert abs(c["difference"]["time_offset_ms"] + 1.0) < 3e3 * sup["time_offset_std_s"], c
        assert c["effect"]["motion_px_p95"] > 0.1, c
    if error == "focal":
        assert abs(c["difference"]["focal_percent"] + 0.3) < 0.1, c
    # cam1 was not touched: its check of the same parameter passes (a 1 % test)
    other = _by(report, "cam1", parameter)
    assert other["verdict"] == "consistent", other


def test_bad_input_is_refused_naming_the_file(tmp_path, cli):
    seq, det = _make(tmp_path, 0.0, 3, duration=4.0)
    missing = tmp_path / "no_such_calibration"
    p = cli("verify", seq, "--calibration", missing, "--target", seq / "target.yaml", "--detections", det,
            "-o", tmp_path / "out", check=1)
    assert str(missing) in p.stderr and "Traceback" not in p.stderr and not (tmp_path / "out").exists(), p.stderr
    p = cli("verify", seq, "--calibration", seq / "truth", "--detections", det, "-o", tmp_path / "out", check=1)
    assert "--target" in p.stderr and "Traceback" not in p.stderr, p.stderr
    p = cli("verify", seq, "--calibration", seq / "truth", "--target", seq / "target.yaml", "--detections", det,
            "--threads", "0", "-o", tmp_path / "out", check=2)
    assert "--threads 0" in p.stderr, p.stderr
    broken = tmp_path / "broken"
    (broken / "cam0").mkdir(parents=True)
    (broken / "cam0" / "detections.csv").write_text("#timestamp [ns],corner_id,u [px],v [px]\n1,2,x,4\n")
    p = cli("verify", seq, "--calibration", seq / "truth", "--target", seq / "target.yaml", "--detections", broken,
            "--cameras", "cam0", "-o", tmp_path / "out", check=1)
    assert str(broken / "cam0" / "detections.csv") in p.stderr and "Traceback" not in p.stderr, p.stderr


@pytest.fixture(scope="module")
def v2_03_fit(v2_03_40s):
    """align-groundtruth's free fit on the first 40 s of V2_03: the vicon0 T_BS check and the
    groundtruth check share it (verify runs one fit for both)."""
    from eurocalib.verify import tracker

    return v2_03_40s, tracker.fit(v2_03_40s, "vicon0")


def test_v2_03_shipped_vicon_T_BS_is_rejected_and_our_estimate_is_consistent(v2_03_fit, tmp_path):
    from eurocalib import groundtruth
    from eurocalib.io import dataset
    from eurocalib.verify import gt, tracker

    ds, r = v2_03_fit
    shipped = dataset.read_sensor_yaml(str(ds / "mav0" / "vicon0" / "sensor.yaml")).T_BS
    c = tracker.check_tracker(r, shipped, "vicon0")
    assert c["verdict"] == "rejected" and c["p_value"] < 1e-6, c
    assert 2.5 < c["difference"]["rotation_deg"] < 4.5 and c["effect"]["position_mm_at_1m"] > 40, c
    groundtruth.write_outputs(tmp_path / "gt", r, plots=False)  # our estimate, given back as a calibration file
    ours = dataset.read_sensor_yaml(str(tmp_path / "gt" / "mav0" / "vicon0" / "sensor.yaml")).T_BS
    c = tracker.check_tracker(r, ours, "vicon0")
    assert c["verdict"] == "consistent" and c["p_value"] > 0.5, c
    # the ground truth align-groundtruth wrote, taken as the shipped one: what the data support
    from eurocalib import _core

    table = _core.read_timed_table(str(tmp_path / "gt" / "mav0" / gt.SENSOR / "data.csv"), "groundtruth")
    c, _ = gt.check_groundtruth(r, table)
    assert c["verdict"] == "consistent" and c["p_value"] > P_LIMIT, c


def test_v2_03_shipped_groundtruth_is_rejected_for_its_clock(v2_03_fit):
    """V2_03's shipped state_groundtruth_estimate0 against what its IMU and raw Vicon support: its
    marker rotation agrees with the gyroscope's (unlike the shipped sensor.yaml's, 3.5 deg off),
    but its stamps are about 9 ms early against the clock offset the IMU and the tracker
    determine, 18 of that offset's stds: rejected. After a posyaw alignment it lies within vicon2gt's 18 mm / 0.79 deg
    of ours."""
    from eurocalib import groundtruth
    from eurocalib.verify import gt

    ds, r = v2_03_fit
    c, comparison = gt.check_groundtruth(r, groundtruth.read_shipped_groundtruth(r))
    assert c["sensor"] == gt.SENSOR and c["parameter"] == "groundtruth" and c["dof"] == 7, c
    assert c["verdict"] == "rejected" and c["p_value"] < 1e-6, c
    d, e = c["difference"], c["effect"]
    max_implied_rotation_deg = 0.5  # the shipped ground truth's marker rotation is the gyroscope's
    assert d["rotation_deg"] < max_implied_rotation_deg, d
    assert 5.0 < d["time_offset_ms"] < 15.0 and abs(d["n_sigma"][-1]) > 10 and abs(d["n_sigma"][-1]) == d["n_sigma_max"], d
    assert 2.0 < e["position_rmse_mm"] < 18.0 and e["rotation_rmse_deg"] < 0.79, e
    assert abs(c["supported"]["time_offset_s"] - 0.2) < 0.01 and c["supported"]["time_offset_std_s"] < 1e-3, c
    assert "align-groundtruth" in c["supported"]["note"]
    assert len(comparison["t_ns"]) == e["num_matched"] > 5000


def test_imu_april_against_the_v1_01_reference(shared_data):
    from eurocalib import verify

    d = shared_data / "euroc"
    report = verify.verify(d / "imu_april", d / "V1_01_easy_excerpt", target=d / "imu_april" / "april_6x6.yaml",
                           detections=d / "imu_april" / "detections", intrinsics=False, threads=2)
    for cam in ("cam0", "cam1"):
        for p in ("T_BS", "time_offset"):
            c = _by(report, cam, p)
            assert c["verdict"] in ("consistent", "rejected") and c["p_value"] is not None, c
            print(verify.summary_line(c))
        t = _by(report, cam, "T_BS")
        assert t["effect"]["reprojection_px_p95"] is not None and t["effect"]["position_mm_at_1m"] is not None, t
        assert _by(report, cam, "time_offset")["effect"]["motion_px_p95"] is not None


def test_a_batch_step_runs_verify(tmp_path, cli):
    """The registry finds the command, so a batch plan can name it as a step."""
    seq, det = _make(tmp_path, 0.0, 3, duration=5.0)
    plan = tmp_path / "plan.yaml"
    plan.write_text(f"runs:\n  - name: r\n    dataset: {seq}\n    steps:\n      - verify: [--calibration, {seq / 'truth'}, "
                    f"--target, {seq / 'target.yaml'}, --detections, {det}, --cameras, cam0, --gravity, {_gravity(seq)}, "
                    f"--no-intrinsics, --no-plots]\n")
    cli("batch", plan, "-o", tmp_path / "out", check=0)
    report = json.loads((tmp_path / "out" / "r" / "01-verify" / "report.json").read_text())
    assert [c["parameter"] for c in report["checks"]] == ["T_BS", "time_offset"], report["checks"]
    assert "verify" in cli("--help", check=0).stdout


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    from eurocalib.verify import tracker

    seq, g = flight_with_groundtruth(tmp_path_factory.mktemp("flight") / "seq", seed=7)
    return seq, g, tracker.fit(seq, "vicon0", gravity=g)


def test_the_exact_groundtruth_is_consistent_and_each_injected_error_is_rejected(flight):
    from eurocalib import groundtruth
    from eurocalib.verify import gt

    seq, g, r = flight
    shipped = groundtruth.read_shipped_groundtruth(r)
    c, _ = gt.check_groundtruth(r, shipped)
    assert c["verdict"] == "consistent" and c["p_value"] >= P_LIMIT and c["dof"] == 7, c
    e = c["effect"]
    assert e["position_rmse_mm"] < 2.0 and e["rotation_rmse_deg"] < 0.1, e  # ours is close to the truth
    # each error moves its own component of the difference most: the lever arm t_x, the offset,
    # the rotation about body z
    component = {"lever_arm": 3, "stamps": 6, "rotation": 2}
    for error in GT_ERRORS:
        c, _ = gt.check_groundtruth(r, injected_groundtruth(shipped, error))
        assert c["verdict"] == "rejected" and c["p_value"] < P_LIMIT, (error, c)
        n = c["difference"]["n_sigma"]
        assert abs(n[component[error]]) == c["difference"]["n_sigma_max"], (error, n)
    c, _ = gt.check_groundtruth(r, injected_groundtruth(shipped, "stamps"))
    assert abs(c["difference"]["time_offset_ms"] + 3.0) < 0.3, c  # fit minus implied: the stamps are 3 ms late


def test_groundtruth_overlapping_too_little_is_untestable(flight):
    from eurocalib import groundtruth
    from eurocalib.verify import gt

    seq, g, r = flight
    shipped = groundtruth.read_shipped_groundtruth(r)
    short = {k: np.asarray(v)[:300] for k, v in shipped.items() if k in ("t_ns", "values")}  # 1.5 s
    c, _ = gt.check_groundtruth(r, short)
    assert c["verdict"] == "untestable" and c["reason"].startswith("too few rows overlap"), c


def test_verify_adds_the_groundtruth_check_to_a_flight_that_ships_one(flight, tmp_path, cli):
    """The CLI on the flight, its truth as the calibration: the vicon0 T_BS check and the
    groundtruth check, both consistent, from one fit; the report follows its schema and its
    page shows the ground-truth difference over time."""
    import jsonschema
    from conftest import ROOT
    from report_browser import check_report

    seq, g, _ = flight
    out = tmp_path / "out"
    proc = cli("verify", seq, "--calibration", seq / "truth", "--gravity", g, "--strict", "-o", out, check=0)
    report = json.loads((out / "report.json").read_text())
    jsonschema.validate(report, json.loads((ROOT / "data_specs" / "schemas" / "verify_report.schema.json").read_text()))
    assert [(c["sensor"], c["parameter"], c["verdict"]) for c in report["checks"]] == [
        ("vicon0", "T_BS", "consistent"), ("state_groundtruth_estimate0", "groundtruth", "consistent")], report["checks"]
    assert "groundtruth_check" in report["seconds"] and "_groundtruth_comparison" not in report
    assert "state_groundtruth_estimate0 groundtruth: consistent (p = " in proc.stdout, proc.stdout
    assert (out / "groundtruth_difference.png").stat().st_size > 1000
    check_report(out / "report.html", tmp_path, banner="Verdict: consistent",
                 tables={"Verdicts": ["verdict", "p-value"]}, min_images=2, units=False,
                 texts=["position + yaw alignment"])


def test_a_flight_without_a_shipped_groundtruth_gets_no_groundtruth_check(flight, tmp_path):
    """No state_groundtruth_estimate0: no groundtruth check; with the generator's placeholder
    vicon0 T_BS nothing needs the fit either, so none runs."""
    from eurocalib import verify

    seq, g, _ = flight
    bare = tmp_path / "bare"
    shutil.copytree(seq / "mav0", bare / "mav0", ignore=shutil.ignore_patterns("state_groundtruth_estimate0"))
    report = verify.verify(bare, gravity=g)
    assert [(c["sensor"], c["parameter"], c["verdict"]) for c in report["checks"]] == [
        ("vicon0", "T_BS", "untestable")], report["checks"]
    assert "placeholder" in report["checks"][0]["reason"] and "tracker_fit" not in report["seconds"], report


def test_verify_on_a_flight_bag_tests_the_tracker_with_the_noise_given(flight, tmp_path, cli):
    """The flight's IMU and Vicon poses as a ROS 1 bag (EuRoC's topics; a bag carries no ground
    truth, so no groundtruth check): the vicon0 T_BS check of the folder, its fit weighted by the
    --imu-noise-from noise (a bag has none of its own)."""
    from bag_fixtures import IMU, TRANSFORM, Factory, table, write_bag

    seq, g, _ = flight
    f = Factory(ros2=False)
    msgs = []
    for topic, sensor, kind, typ, make in (("/imu0", "imu0", "imu", IMU, f.imu),
                                           ("/vicon/firefly_sbx/firefly_sbx", "vicon0", "pose", TRANSFORM, f.transform)):
        t, v = table(seq / "mav0", sensor, kind)
        msgs += [(topic, typ, int(ti), make(int(ti), row)) for ti, row in zip(t.tolist(), v)]
    bag = write_bag(tmp_path / "flight.bag", "ros1", f, msgs)
    noise = ["--imu-noise-from", seq / "mav0" / "imu0" / "sensor.yaml"]
    checks = {}
    for name, src in (("folder", seq), ("bag", bag)):
        cli("verify", src, "--calibration", seq / "truth", "--gravity", g, *noise, "--no-plots", "-o", tmp_path / name,
            check=0)
        checks[name] = json.loads((tmp_path / name / "report.json").read_text())["checks"]
    assert [(c["sensor"], c["parameter"]) for c in checks["folder"]] == [
        ("vicon0", "T_BS"), ("state_groundtruth_estimate0", "groundtruth")], checks["folder"]
    assert len(checks["bag"]) == 1 and checks["bag"][0]["verdict"] == "consistent", checks["bag"]
    _assert_same_numbers(checks["bag"][0], checks["folder"][0], "vicon0 T_BS")
    from report_browser import parse_page  # the recording's length, the same from the bag

    rec = {n: parse_page((tmp_path / n / "report.html").read_text()).tables["Recording"].rows for n in checks}
    assert rec["bag"] == rec["folder"] and [r[0] for r in rec["bag"]] == ["vicon0", "imu0", "recording"], rec
    span, lengths = float(rec["bag"][-1][1]), [float(r[1]) for r in rec["bag"][:-1]]
    assert max(lengths) <= span <= sum(lengths) and lengths[1] == pytest.approx(FLIGHT_S), rec  # imu0: the 15 s
