"""align-groundtruth: real V2_03_difficult (trimmed to keep the test short), synthetic truth, bad input."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from conftest import V2_03, run_cli


@pytest.fixture(scope="module")
def v2_03_run(v2_03_40s, tmp_path_factory):
    data = v2_03_40s
    out = tmp_path_factory.mktemp("v203_out")
    proc = run_cli("align-groundtruth", data, "-o", out, "--sensor", "vicon0")
    return data, out, proc


def test_v2_03_offset_and_ground_truth_match_the_shipped_solution(v2_03_run):
    data, out, proc = v2_03_run
    assert proc.returncode == 0, proc.stderr + proc.stdout
    rep = json.loads((out / "report.json").read_text())
    # Raw Vicon stamps trail the IMU clock by about 0.2 s (data README; paper section 5.2).
    assert abs(rep["time_offset"]["offset_s"] - 0.2) < 0.01
    assert rep["time_offset"]["offset_std_s"] < 1e-3
    # Our ground truth vs the shipped one after position + yaw alignment: better than vicon2gt's
    # 0.79 deg / 18 mm on this sequence.
    c = rep["reference"]["shipped_groundtruth"]
    assert c["num_matched"] > 5000
    assert c["rotation_rmse_deg"] < 0.79
    assert c["position_rmse_mm"] < 18.0
    # The gyroscope prefers our marker rotation to the shipped one.
    s = rep["reference"]["shipped_T_BS"]
    assert s["supported_by_gyro"] == "ours"
    assert s["angular_rate_rms_ours_rad_s"] < s["angular_rate_rms_shipped_rad_s"]
    # ... and says so in one plain sentence with the evidence, printed and in report.html
    sentence = (f"gyro residual RMS {s['angular_rate_rms_shipped_rad_s']:.4f} rad/s with the input rotation, "
                f"{s['angular_rate_rms_ours_rad_s']:.4f} with ours: the gyroscope supports ours")
    assert sentence in proc.stdout, proc.stdout
    assert sentence in (out / "report.html").read_text()


def test_v2_03_outputs_follow_the_specs(v2_03_run):
    import jsonschema

    from eurocalib import _core
    from eurocalib.util import SPECS_DIR

    data, out, proc = v2_03_run
    rep = json.loads((out / "report.json").read_text())
    schema = json.loads((SPECS_DIR / "schemas" / "align_groundtruth_report.schema.json").read_text())
    jsonschema.validate(rep, schema)
    gt = out / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    shipped_header = (data / "mav0" / "state_groundtruth_estimate0" / "data.csv").read_text().splitlines()[0]
    assert gt.read_text().splitlines()[0] == shipped_header
    t = _core.read_timed_table(str(gt), "groundtruth")
    assert t["values"].shape[1] == 16 and len(t["t_ns"]) == rep["groundtruth"]["num_states"]
    imu_t = _core.read_timed_table(str(data / "mav0" / "imu0" / "data.csv"), "imu")["t_ns"]
    assert np.isin(t["t_ns"], imu_t).all()  # states at the IMU stamps
    s = _core.read_sensor_yaml(str(out / "mav0" / "vicon0" / "sensor.yaml"))
    assert s.sensor_type == "pose"
    np.testing.assert_allclose(s.T_BS, rep["T_BS"], atol=1e-12)
    assert abs(s.time_offset_s - rep["time_offset"]["offset_s"]) < 1e-12
    keys = dict(s.extra)
    assert keys["time_offset_model"] == "linear"
    assert int(keys["time_offset_reference_ns"]) == rep["time_offset"]["reference_ns"]
    for f in ("offset_search.png", "offset_over_time.png", "residuals.png", "trajectory.png"):
        assert (out / f).stat().st_size > 1000


def test_v2_03_report_html_shows_T_BS_and_the_offset(v2_03_run, tmp_path):
    """report.html in Chromium: the status, the T_BS matrix, the time offset with its std and
    unit, the plots; every numeric column says its unit (the whitened residual RMS are in
    sigmas, which their keys do not name)."""
    from report_browser import check_report

    data, out, proc = v2_03_run
    rep = json.loads((out / "report.json").read_text())
    page = check_report(out / "report.html", tmp_path, banner=f"Status: {rep['status']}", min_images=4,
                        tables={"T_BS": ["R col 1 [-]", "t [m]"], "time offset": ["value", "unit"]},
                        ignore_units=("residuals",), window=(1280, 7000))  # tall: the white stds sit beside the stated ones
    np.testing.assert_allclose([float(v) for v in page.tables["T_BS"].column("t [m]")], np.asarray(rep["T_BS"])[:, 3],
                               atol=1e-6)
    off = {r[0]: r[1:] for r in page.tables["time offset"].rows}
    assert off["offset_s"][1] == "s" and abs(float(off["offset_s"][0]) - rep["time_offset"]["offset_s"]) < 1e-4
    assert abs(float(off["offset_std_s"][0]) / rep["time_offset"]["offset_std_s"] - 1) < 1e-3


def _truth_T_BS(synth_out, sensor):
    from eurocalib import _core

    return np.asarray(_core.read_sensor_yaml(str(synth_out / "truth" / "mav0" / sensor / "sensor.yaml")).T_BS)


def _gravity(synth_out):
    """|g| the generator simulated with, from its truth.yaml."""
    from eurocalib import synthetic

    return float(np.linalg.norm(synthetic.read_truth(synth_out)["gravity_world"]))


# The Leica runs at 20 Hz with 1 ms stamp jitter and no orientation: it needs the scenario's full
# 60 s to pin the offset to 0.2 ms; the 100 Hz Vicon does it in 30 s.
@pytest.mark.parametrize("scenario,sensor,duration", [("vicon_room", "vicon0", 30.0), ("machine_hall", "leica0", 60.0)])
def test_synthetic_truth_is_recovered_within_tolerances_and_reported_sigmas(tmp_path, scenario, sensor, duration):
    from eurocalib import geometry, groundtruth, synthetic

    seq = tmp_path / "seq"
    synthetic.generate(seq, scenario, seed=3, duration=duration, images=False, time_offset=0.2)
    truth = synthetic.read_truth(seq)[sensor]
    r = groundtruth.align(seq, sensor=sensor, offset_model="linear", gravity=_gravity(seq))
    assert r.usable, r.problems
    T = r.T_BS
    T_true = _truth_T_BS(seq, sensor)
    cov = r.T_BS_covariance
    dt = T[:3, 3] - T_true[:3, 3]
    assert np.linalg.norm(dt) < 1e-3, dt  # max_translation_error_m
    assert np.all(np.abs(dt) < 3 * np.sqrt(np.diag(cov)[3:])), (dt, np.sqrt(np.diag(cov)[3:]))
    if sensor == "vicon0":
        rot_err = geometry.rotation_difference_deg(T[:3, :3], T_true[:3, :3])
        assert rot_err < 0.05  # max_rotation_error_deg
        rot_std = np.degrees(np.sqrt(np.sum(np.diag(cov)[:3])))
        assert rot_err < 3 * rot_std, (rot_err, rot_std)
    else:
        assert r.residuals["tracker_rotation_rad"]["count"] == 0  # a prism has no orientation
    ref_ns = int(truth["clock_reference_ns"])
    trk_t = r.inputs.tracker_table["t_ns"]
    for frac in (0.1, 0.5, 0.9):
        t_ns = np.int64(trk_t[int(frac * (len(trk_t) - 1))])
        want = truth["time_offset_s"] + truth["clock_drift"] * (t_ns - ref_ns) * 1e-9
        got = float(r.offset.at(t_ns))
        std = float(r.offset.std_at(t_ns)[0])
        assert abs(got - want) < 2e-4, (frac, got, want)  # max_offset_error_s
        assert abs(got - want) < 3 * std, (frac, got, want, std)
    drift, drift_std = r.offset.params[1], np.sqrt(r.offset.cov[1, 1])
    assert abs(drift - truth["clock_drift"]) < 3 * drift_std, (drift, truth["clock_drift"], drift_std)


def _estimate_shifts(r, ref) -> dict:
    """r's estimates minus ref's, each in r's stated stds: T_BS rotation and translation per axis
    (body frame), the offset at its reference and the drift."""
    from eurocalib.cross_validation import rotation_difference_rad

    sd = np.sqrt(np.diag(r.T_BS_covariance))
    o_std = np.sqrt(np.diag(r.offset.cov))
    return {"rotation": np.abs(rotation_difference_rad(r.T_BS[:3, :3], ref.T_BS[:3, :3])) / sd[:3],
            "translation": np.abs(r.T_BS[:3, 3] - ref.T_BS[:3, 3]) / sd[3:],
            "offset": np.abs(r.offset.params - ref.offset.params) / o_std}


# 0.035 % and 0.27 % from standard gravity: about 50 deg latitude, and the equator.
@pytest.mark.parametrize("local_gravity", [9.81, 9.78])
def test_local_gravity_is_estimated_and_moves_no_estimate_beyond_its_std(tmp_path, local_gravity):
    """A world whose |g| is not the standard 9.80655: the default run (|g| estimated from the
    standard value) lands where a run told the exact |g| and holding it does, within a stated std
    for every estimate, and states |g| within 3 of its stds."""
    from eurocalib import groundtruth, synthetic

    seq = tmp_path / "seq"
    synthetic.generate(seq, "vicon_room", seed=11, duration=20.0, images=False, time_offset=0.1,
                       gravity_magnitude=local_gravity)
    exact = groundtruth.align(seq, sensor="vicon0", gravity=local_gravity, estimate_gravity=False)
    r = groundtruth.align(seq, sensor="vicon0")
    assert r.usable and exact.usable, (r.problems, exact.problems)
    g = r.gravity_magnitude
    assert g["estimated"] and not exact.gravity_magnitude["estimated"]
    assert abs(g["value_m_s2"] - local_gravity) < 3 * g["std_m_s2"], g
    assert g["std_m_s2"] < 0.01, g  # a tenth of the 0.27 % a local gravity can differ by
    shifts = _estimate_shifts(r, exact)
    for name, n_sigma in shifts.items():
        assert np.all(n_sigma < 1.0), (name, n_sigma)


def test_bad_inputs_exit_1_with_a_message(tmp_path, shared_data):
    data = tmp_path / "d"
    (data / "mav0" / "vicon0").mkdir(parents=True)
    (data / "mav0" / "imu0").mkdir(parents=True)
    src = shared_data / V2_03 / "mav0"
    shutil.copy(src / "vicon0" / "sensor.yaml", data / "mav0" / "vicon0" / "sensor.yaml")
    (data / "mav0" / "vicon0" / "data.csv").write_text("#timestamp [ns],p_RS_R_x [m]\n1,2\n")
    shutil.copy(src / "imu0" / "sensor.yaml", data / "mav0" / "imu0" / "sensor.yaml")
    shutil.copy(src / "imu0" / "data.csv", data / "mav0" / "imu0" / "data.csv")
    p = run_cli("align-groundtruth", data, "-o", tmp_path / "out", check=1)
    assert "vicon0" in p.stderr and "data.csv" in p.stderr
    p = run_cli("align-groundtruth", data, "-o", data / "mav0" / "x", check=1)
    assert "inside the input" in p.stderr
    p = run_cli("align-groundtruth", data, "-o", tmp_path / "out", "--sensor", "imu0", check=1)
    assert "expected pose or position" in p.stderr
    p = run_cli("align-groundtruth", data, "-o", tmp_path / "out", "--search-range", "0.5", check=2)
    assert "--search-range" in p.stderr


@pytest.fixture(scope="module")
def short_vicon(tmp_path_factory):
    from eurocalib import synthetic

    seq = tmp_path_factory.mktemp("short_vicon") / "seq"
    synthetic.generate(seq, "vicon_room", seed=5, duration=10.0, images=False, time_offset=0.1)
    return seq


def test_result_is_deterministic_and_progress_sees_every_stage(short_vicon):
    from eurocalib import groundtruth

    seen = []
    a = groundtruth.align(short_vicon, sensor="vicon0", progress=seen.append)
    b = groundtruth.align(short_vicon, sensor="vicon0")
    np.testing.assert_array_equal(a.T_BS, b.T_BS)
    np.testing.assert_array_equal(a.offset.params, b.offset.params)
    np.testing.assert_array_equal(a.T_BS_covariance, b.T_BS_covariance)
    # progress: each stage starts once, in order, solver iterations in between.
    assert all(set(p) == {"stage", "stage_index", "num_stages", "iteration", "max_iterations", "cost"} for p in seen)
    starts = [p["stage"] for p in seen if p["iteration"] < 0]
    assert starts == list(a.solver["stage_seconds"]) and len(starts) == seen[0]["num_stages"]
    assert [p["stage_index"] for p in seen if p["iteration"] < 0] == list(range(len(starts)))
    iterations = [p for p in seen if p["iteration"] >= 0]
    assert len(iterations) >= a.solver["iterations"] and all(p["cost"] > 0 for p in iterations)


def test_an_exception_in_progress_stops_the_solve_and_reaches_the_caller(short_vicon):
    from eurocalib import groundtruth

    class Stop(Exception):
        pass

    def progress(p):
        if p["stage"] == "robust solve" and p["iteration"] >= 1:
            raise Stop(p["stage"])

    with pytest.raises(Stop, match="robust solve"):
        groundtruth.align(short_vicon, sensor="vicon0", progress=progress)


def test_ctrl_c_during_the_solve_raises_keyboard_interrupt(short_vicon, python_sigint):
    # SIGINT arrives while the solver runs in C++ (50 ms after the first solver iteration was
    # reported; an iteration takes longer): the solver stops at its next poll and Python sees
    # KeyboardInterrupt. Should the signal be late, the next report waits for it, so it always
    # arrives before align() could return.
    import os
    import signal
    import threading

    from eurocalib import groundtruth

    sender = []
    sent = threading.Event()

    def send():
        sent.wait(0.05)
        os.kill(os.getpid(), signal.SIGINT)
        sent.set()

    def progress(p):
        if sender:
            sent.wait(10.0)
        elif p["stage"] == "robust solve" and p["iteration"] == 0:
            sender.append(threading.Thread(target=send))
            sender[0].start()

    with pytest.raises(KeyboardInterrupt):
        groundtruth.align(short_vicon, sensor="vicon0", progress=progress)


# A known IMU scale/misalignment (w_meas = M_g w + b_g, a_meas = M_a a + b_a, M_a upper triangular).
# The gyroscope defines the body frame in the smoother: M_G lower triangular, M_A full (its
# rotation part, about 0.4 deg, the accelerometer's misalignment to the gyroscope).
M_G = np.array([[1.012, 0.0, 0.0], [-0.003, 0.992, 0.0], [0.007, -0.002, 1.008]])
M_A = np.array([[1.01, 0.005, -0.004], [-0.002, 0.993, 0.006], [0.003, -0.007, 1.007]])


def test_auto_imu_model_keeps_calibrated_on_a_synthetic_imu(short_vicon, tmp_path):
    """synth's IMU has no scale errors: auto runs the score test and keeps the calibrated model."""
    import jsonschema

    from eurocalib.util import SPECS_DIR

    out = tmp_path / "out"
    p = run_cli("align-groundtruth", short_vicon, "-o", out, "--sensor", "vicon0", "--imu-model", "auto",
                "--gravity", str(_gravity(short_vicon)), "--no-plots")
    rep = json.loads((out / "report.json").read_text())
    jsonschema.validate(rep, json.loads((SPECS_DIR / "schemas" / "align_groundtruth_report.schema.json").read_text()))
    sel = rep["imu_model_selection"]
    assert rep["imu_model"] == "calibrated", sel
    assert not sel["skipped"] and not sel["rejected"] and sel["dof"] == 15 and sel["p_value"] > 1e-4, sel
    assert np.array_equal(rep["imu_intrinsics"]["gyro_matrix"], np.eye(3))
    assert f"IMU model calibrated: {sel['reason']}" in p.stdout
    if "shipped_T_BS" in rep["reference"]:  # the summary and report.html state the gyro check
        from eurocalib import groundtruth

        line = groundtruth.shipped_T_BS_sentence(rep["reference"]["shipped_T_BS"])
        assert line in p.stdout and "the gyroscope supports" in line
        assert line in (out / "report.html").read_text()


def with_imu_errors(short_vicon, tmp_path):
    """A copy of short_vicon whose IMU samples have M_G and M_A applied (the input is never modified)."""
    from eurocalib import _core

    seq = tmp_path / "seq"
    shutil.copytree(short_vicon, seq)
    path = seq / "mav0" / "imu0" / "data.csv"
    t = _core.read_timed_table(str(path), "imu")
    v = np.asarray(t["values"], float).copy()
    v[:, :3], v[:, 3:] = v[:, :3] @ M_G.T, v[:, 3:] @ M_A.T
    _core.write_timed_table(str(path), "imu", t["t_ns"], v)
    return seq


def test_scale_misalignment_is_recovered_from_an_imu_with_injected_errors(short_vicon, tmp_path):
    """The synthetic IMU samples with M_G, M_A applied (in a copy): scale-misalignment recovers them."""
    from eurocalib import groundtruth

    seq = with_imu_errors(short_vicon, tmp_path)
    # The white form decides: the default robust one has too little power for these 1 % errors on
    # 10 s (test_the_robust_score_test_misses_one_percent_scale_errors_on_10_s).
    r = groundtruth.align(seq, sensor="vicon0", imu_model="auto", gravity=_gravity(seq), imu_model_check_robust=False)
    assert r.usable, r.problems
    m = r.imu_model
    assert m["model"] == "scale-misalignment" and m["selection"]["rejected"], m["selection"]
    # 10 s of motion determines the off-diagonal terms to about 1.5e-3 (1 sigma).
    max_gyro_matrix_error, max_accel_matrix_error = 6e-3, 6e-3
    assert np.abs(m["gyro_matrix"] - M_G).max() < max_gyro_matrix_error, m["gyro_matrix"] - M_G
    assert np.abs(m["accel_matrix"] - M_A).max() < max_accel_matrix_error, m["accel_matrix"] - M_A
    lower = np.tril(np.ones((3, 3), bool))
    assert np.all(np.abs(m["gyro_matrix"] - M_G)[lower] < 4 * m["gyro_matrix_std"][lower])
    assert np.all(np.abs(m["accel_matrix"] - M_A) < 4 * m["accel_matrix_std"])
    T_true = _truth_T_BS(seq, "vicon0")
    from eurocalib import geometry

    rot_err = geometry.rotation_difference_deg(r.T_BS[:3, :3], T_true[:3, :3])
    rot_std = np.degrees(np.sqrt(np.sum(np.diag(r.T_BS_covariance)[:3])))
    assert rot_err < 0.3 and rot_err < 3 * rot_std, (rot_err, rot_std)  # max_rotation_error_deg


@pytest.mark.xfail(strict=True, reason=(
    "the correlation-robust score test (its Newey-West middle term estimated at the calibrated fit, whose "
    "residuals a real scale error makes smooth) has too little power for 1 % scale errors on 10 s: chi^2 15 "
    "on 15 dof (2075 white), p 0.39, above the 1e-4 decision level"))
def test_the_robust_score_test_misses_one_percent_scale_errors_on_10_s(short_vicon, tmp_path):
    from eurocalib import groundtruth

    seq = with_imu_errors(short_vicon, tmp_path)
    r = groundtruth.align(seq, sensor="vicon0", imu_model="auto", gravity=_gravity(seq))
    assert r.imu_model["selection"]["rejected"], r.imu_model["selection"]


def test_tracker_noise_option_sets_the_trust_limit(short_vicon, tmp_path):
    """--tracker-noise is the noise the trust check holds the residuals to: synth's tracker
    (about 1 mm) claimed to be 20 um precise is contradicted by its residuals (untrusted, exit 1,
    the limit named), and a malformed value is an error naming the option."""
    from conftest import run_cli

    out = tmp_path / "tight"
    p = run_cli("align-groundtruth", short_vicon, "-o", out, "--sensor", "vicon0", "--gravity",
                str(_gravity(short_vicon)), "--no-plots", "--tracker-noise", "0.02,0.01", check=1)
    rep = json.loads((out / "report.json").read_text())
    assert rep["status"] == "untrusted", rep["status_reason"]
    assert any("0.02 mm" in r and "contradict" in r for r in rep["status_reason"]), rep["status_reason"]
    assert "0.02 mm" in p.stderr
    assert rep["trust"]["limits"]["tracker_position_sigma_mm"] == pytest.approx(0.02)
    bad = run_cli("align-groundtruth", short_vicon, "-o", tmp_path / "bad", "--tracker-noise", "1mm", check=2)
    assert "--tracker-noise '1mm'" in bad.stderr and "MM,DEG" in bad.stderr
    assert not (tmp_path / "bad").exists()
