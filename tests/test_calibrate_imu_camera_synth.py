"""calibrate-imu-camera against synthetic truth from `eurocalib synth --scenario imu_april`:
12 s sequences (the tests stay short), two cameras, EuRoC IMU noise, the generator's noise-free
corner projections plus 0.3 px Gaussian noise as detections (no images rendered), intrinsics and
the camera chain from the truth folder. Offsets: the generator's default 4 ms, and 0.3 s more
made by shifting the camera stamps by -0.3 s (the generator allows +-0.1 s): t_body = t_cam +
offset holds with offset = truth + 0.3 s for the same recorded motion.
The magnitude of gravity the generator simulated with (truth.yaml's gravity_world) is passed with
--gravity.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from eurocalib.geometry import rotation_difference_deg

PIXEL_NOISE_PX = 0.3


def _gravity(seq) -> str:
    """|gravity_world| of the sequence's truth.yaml, as the --gravity argument."""
    from eurocalib import synthetic

    return repr(float(np.linalg.norm(synthetic.read_truth(seq)["gravity_world"])))


def _make(tmp_path, shift, seed, duration=12.0):
    from eurocalib import synthetic

    seq = tmp_path / "seq"
    synthetic.generate(seq, "imu_april", seed=seed, duration=duration, images=False)
    det_dir = synthetic.noisy_detections(seq, tmp_path / "det", sigma_px=PIXEL_NOISE_PX, seed=seed, shift_s=shift)
    return seq, det_dir


@pytest.mark.parametrize("shift,seed", [(0.0, 1), (0.3, 2)])
def test_synthetic_truth(tmp_path, cli, shift, seed):
    from eurocalib.io import dataset

    seq, det = _make(tmp_path, shift, seed)
    out = tmp_path / "out"
    cli("calibrate-imu-camera", seq, "--target", seq / "target.yaml", "--detections", det,
        "--intrinsics-from", seq / "truth", "--cameras", "cam0,cam1", "--gravity", _gravity(seq), "--no-plots",
        "--imu-model", "auto", "-o", out, check=0)
    report = json.loads((out / "report.json").read_text())
    for cam in report["cameras"]:
        truth = dataset.read_sensor_yaml(str(seq / "truth" / "mav0" / cam["name"] / "sensor.yaml"))
        T, Tt = np.array(cam["T_BS"]), np.array(truth.T_BS)
        rot_err = rotation_difference_deg(T[:3, :3], Tt[:3, :3])
        trans_err_mm = 1e3 * np.linalg.norm(T[:3, 3] - Tt[:3, 3])
        true_offset = truth.time_offset_s + shift
        off_err = abs(cam["time_offset_s"] - true_offset)
        msg = (f"{cam['name']} offset {true_offset}: errors {rot_err:.4f} deg, {trans_err_mm:.3f} mm, "
               f"{off_err * 1e3:.4f} ms; reported std {cam['rotation_std_deg']:.4f} deg, "
               f"{cam['translation_std_mm']:.3f} mm, {cam['time_offset_std_s'] * 1e3:.4f} ms")
        print(msg)
        assert rot_err < 0.03, msg
        assert trans_err_mm < 2.0, msg
        assert off_err < 1e-4, msg
        assert rot_err < 3 * cam["rotation_std_deg"], msg
        assert trans_err_mm < 3 * cam["translation_std_mm"], msg
        assert off_err < 3 * cam["time_offset_std_s"], msg
    assert report["status"] == "ok", report["status_reason"]
    # An ideal synthetic IMU: the calibrated model passes its score test, and auto keeps it; the target size agrees with the accelerometer.
    assert not report["imu"]["model_check"]["misspecified"], report["imu"]["model_check"]
    sel = report["imu_model_selection"]
    assert report["imu_model"] == "calibrated" and sel["requested"] == "auto" and not sel["skipped"], sel
    assert sel["p_value"] > 1e-4 and sel["dof"] == 15 and sel["calibrated_fit"] is None, sel
    assert not report["target_scale_check"]["wrong"], report["target_scale_check"]
    assert abs(report["target_scale_check"]["scale"] - 1) < 0.01, report["target_scale_check"]


def test_synthetic_refined_chain_and_imu_intrinsics(tmp_path, cli):
    """--refine-camera-chain and --imu-model scale-misalignment together: every camera's T_BS is
    free, and the IMU matrices (identity in the simulation) come back within their sigmas."""
    from eurocalib.io import dataset

    seq, det = _make(tmp_path, 0.0, 3)
    out = tmp_path / "out"
    cli("calibrate-imu-camera", seq, "--target", seq / "target.yaml", "--detections", det,
        "--intrinsics-from", seq / "truth", "--cameras", "cam0,cam1", "--gravity", _gravity(seq), "--no-plots",
        "--refine-camera-chain", "--imu-model", "scale-misalignment", "-o", out, check=0)
    report = json.loads((out / "report.json").read_text())
    for cam in report["cameras"]:
        Tt = np.array(dataset.read_sensor_yaml(str(seq / "truth" / "mav0" / cam["name"] / "sensor.yaml")).T_BS)
        T = np.array(cam["T_BS"])
        rot_err = rotation_difference_deg(T[:3, :3], Tt[:3, :3])
        trans_err_mm = 1e3 * np.linalg.norm(T[:3, 3] - Tt[:3, 3])
        assert rot_err < 3 * cam["rotation_std_deg"] and rot_err < 0.1, (rot_err, cam["rotation_std_deg"])
        assert trans_err_mm < 3 * cam["translation_std_mm"] and trans_err_mm < 2.0, (trans_err_mm, cam)
    imu = report["imu"]
    assert imu["model"] == "scale-misalignment"
    for key in ("gyro_matrix", "accel_matrix"):
        M, S = np.array(imu[key]), np.array(imu[key + "_std"])
        estimated = S > 0  # the accelerometer matrix is lower triangular
        assert estimated.sum() == (9 if key == "gyro_matrix" else 6)
        assert np.all(np.abs(M - np.eye(3))[estimated] < 4 * S[estimated] + 1e-5), (key, M, S)
        assert np.all(S[estimated] < 2e-3)


def test_result_does_not_depend_on_the_thread_count(tmp_path, cli):
    seq, det = _make(tmp_path, 0.0, 4, duration=5.0)
    from eurocalib import _core

    assert _core.CameraImuOptions().num_threads > 1  # the default run (no --threads) is a threaded one
    reports = []
    for threads in (1, None):
        out = tmp_path / f"out{threads}"
        cli("calibrate-imu-camera", seq, "--target", seq / "target.yaml", "--detections", det,
            "--intrinsics-from", seq / "truth", "--cameras", "cam0,cam1", "--gravity", _gravity(seq), "--no-plots",
            *(["--threads", str(threads)] if threads else []),
            "-o", out, check=0)
        reports.append(json.loads((out / "report.json").read_text()))
    # Identical in practice (bitwise in every run so far); Ceres sums the cost over threads in
    # scheduling order, so rounding-level differences are allowed, nothing more.
    for a, b in zip(reports[0]["cameras"], reports[1]["cameras"]):
        for key in ("T_BS", "time_offset_s", "rotation_std_deg", "translation_std_mm", "time_offset_std_s"):
            np.testing.assert_allclose(np.asarray(b[key]), np.asarray(a[key]), rtol=1e-9, atol=1e-15, err_msg=key)
    np.testing.assert_allclose(reports[1]["imu"]["gravity_in_target_m_s2"], reports[0]["imu"]["gravity_in_target_m_s2"],
                               rtol=1e-9)


def test_progress_sees_the_stages_and_ctrl_c_interrupts(tmp_path, python_sigint):
    """Through the binding: the progress callable gets every stage start and Ceres iteration in
    order, an exception it raises stops the solve and propagates, and SIGINT during the solve
    raises KeyboardInterrupt (the solvers' one interrupt exception, translated in _core)."""
    import os
    import signal

    from eurocalib import camera_imu

    seq, det = _make(tmp_path, 0.0, 5, duration=6.0)
    problem = camera_imu.load_problem(seq, seq / "target.yaml", detections=det, intrinsics_from=seq / "truth",
                                      cameras=["cam0", "cam1"])

    class Stop(Exception):
        pass

    seen = []

    def stop_at_full_solve(p):
        seen.append(p)
        if p["stage"] == "full solve" and p["iteration"] >= 0:
            raise Stop

    with pytest.raises(Stop):
        camera_imu.calibrate(problem, progress=stop_at_full_solve)
    starts = [p["stage"] for p in seen if p["iteration"] < 0]
    assert starts == ["target poses (PnP)", "time offset and rotation", "spline initialisation", "trajectory solve",
                      "full solve"]
    # auto (the default) may solve again with scale-misalignment, but the plan counts only the
    # stages certain to run until the score test decides on more.
    assert all(p["num_stages"] == 6 and p["stage_index"] == starts.index(p["stage"]) for p in seen)
    iterations = [p for p in seen if p["stage"] == "trajectory solve" and p["iteration"] >= 0]
    assert iterations and all(p["max_iterations"] > 0 and p["cost"] > 0 for p in iterations)
    # Run to the end: the score test keeps the calibrated model (synth's IMU has no scale
    # errors), and the last stage reads "6/6", not "6/8".
    seen.clear()
    camera_imu.calibrate(problem, progress=seen.append)
    starts = [p["stage"] for p in seen if p["iteration"] < 0]
    assert starts[-1] == "covariance" and seen[-1]["num_stages"] == len(starts) == 6, (starts, seen[-1])

    def ctrl_c(p):
        if p["stage"] == "trajectory solve" and p["iteration"] == 0:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        camera_imu.calibrate(problem, progress=ctrl_c)


# EuRoC-like IMU intrinsics (the magnitudes imu_april shows), in the solver's convention
# w_raw = M_g w + b_g, a_raw = M_a f + b_a, M_a lower triangular.
GYRO_MATRIX = np.array([[1.0044, 0.0032, 0.0026], [-0.0039, 1.0041, -0.0003], [0.0016, 0.0017, 0.9980]])
ACCEL_MATRIX = np.array([[1.0030, 0.0, 0.0], [0.0020, 0.9975, 0.0], [-0.0015, 0.0025, 1.0020]])


def test_auto_model_and_the_written_imu_intrinsics(tmp_path, cli):
    """A synthetic IMU given scale/misalignment errors: auto rejects the calibrated model and
    solves with scale-misalignment; the matrices written to sensor.yaml, applied to the raw
    samples as data_specs/sensor_yaml.md states (w = M_g^-1 (w_raw - b_g)), give back the
    error-free samples, and OpenVINS' Tw R_IMUtoGYRO / Ta R_IMUtoACC (read with OpenCV, as
    OpenVINS does) are the same matrices."""
    import cv2

    from eurocalib.io import dataset

    seq, det = _make(tmp_path, 0.0, 6, duration=10.0)
    data = seq / "mav0" / "imu0" / "data.csv"
    lines = data.read_text().splitlines()
    rows = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    clean = rows[:, 1:7].copy()
    raw = rows.copy()
    raw[:, 1:4] = clean[:, :3] @ GYRO_MATRIX.T
    raw[:, 4:7] = clean[:, 3:] @ ACCEL_MATRIX.T
    data.write_text("\n".join([lines[0]] + [f"{int(r[0])}," + ",".join(repr(v) for v in r[1:]) for r in raw]) + "\n")
    out = tmp_path / "out"
    proc = cli("calibrate-imu-camera", seq, "--target", seq / "target.yaml", "--detections", det,
               "--intrinsics-from", seq / "truth", "--cameras", "cam0,cam1", "--gravity", _gravity(seq), "--no-plots",
               "--imu-model", "auto", "-o", out, check=0)
    assert "imu model: scale-misalignment" in proc.stdout, proc.stdout
    report = json.loads((out / "report.json").read_text())
    sel = report["imu_model_selection"]
    assert report["imu_model"] == "scale-misalignment" and sel["p_value"] < 1e-4 and not sel["skipped"], sel
    assert sel["calibrated_fit"] is not None and len(sel["calibrated_fit"]["cameras"]) == 2
    assert report["status"] == "ok", report["status_reason"]
    for cam in report["cameras"]:
        Tt = np.array(dataset.read_sensor_yaml(str(seq / "truth" / "mav0" / cam["name"] / "sensor.yaml")).T_BS)
        T = np.array(cam["T_BS"])
        assert rotation_difference_deg(T[:3, :3], Tt[:3, :3]) < 0.05
        assert 1e3 * np.linalg.norm(T[:3, 3] - Tt[:3, 3]) < 3.0
    # The written convention reproduces the error-free samples: the matrices agree with the
    # injected ones within the solver's std (a transposed or inverted matrix would be off by
    # the misalignment, 10+ std).
    from eurocalib import camera_imu

    written = camera_imu.read_imu_intrinsics(out / "mav0" / "imu0" / "sensor.yaml")
    assert written["imu_model"] == "scale-misalignment"
    Mg, Ma = written["gyroscope_matrix"], written["accelerometer_matrix"]
    assert np.array_equal(Mg, np.array(report["imu"]["gyro_matrix"]))
    assert np.array_equal(Ma, np.array(report["imu"]["accel_matrix"]))
    for M, truth, S in ((Mg, GYRO_MATRIX, report["imu"]["gyro_matrix_std"]),
                        (Ma, ACCEL_MATRIX, report["imu"]["accel_matrix_std"])):
        S = np.array(S)
        assert np.all(np.abs(M - truth) <= 4 * S + 1e-12), (M, truth, S)
    corrected_w = np.linalg.solve(Mg, raw[:, 1:4].T).T
    corrected_a = np.linalg.solve(Ma, raw[:, 4:7].T).T
    assert np.abs(corrected_w - clean[:, :3]).max() < 4 * np.abs(np.array(report["imu"]["gyro_matrix_std"])).max() * \
        np.abs(clean[:, :3]).max() * 3
    assert np.abs(corrected_a - clean[:, 3:]).max() < 0.02  # m/s^2, against 0.3% errors of ~10 m/s^2 (0.03+)
    assert np.abs(raw[:, 4:7] - clean[:, 3:]).max() > 0.03
    fs = cv2.FileStorage(str(out / "kalibr_imu_chain.yaml"), cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    imu0 = fs.getNode("imu0")
    # OpenVINS' parser reads each matrix as a sequence of rows of reals.
    m = {k: np.array([[imu0.getNode(k).at(i).at(j).real() for j in range(3)] for i in range(3)])
         for k in ("Tw", "R_IMUtoGYRO", "Ta", "R_IMUtoACC", "Tg")}
    assert imu0.getNode("model").string() == "kalibr"
    assert imu0.getNode("gyroscope_noise_density").real() > 0
    fs.release()
    np.testing.assert_allclose(m["Tw"] @ m["R_IMUtoGYRO"], Mg, atol=1e-12)
    np.testing.assert_allclose(m["Ta"] @ m["R_IMUtoACC"], Ma, atol=1e-15)
    # OpenVINS' kalibr model keeps only the lower triangle of Dw = Tw^-1 and Da = Ta^-1.
    for k in ("Tw", "Ta"):
        assert np.abs(np.triu(np.linalg.inv(m[k]), 1)).max() < 1e-15, k
    np.testing.assert_allclose(m["R_IMUtoGYRO"] @ m["R_IMUtoGYRO"].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(m["R_IMUtoGYRO"]) > 0 and not m["Tg"].any()


@pytest.mark.parametrize("factor", [0.5, 1000.0])
def test_wrong_target_size_is_named(tmp_path, cli, factor):
    """tagSize halved: the accelerometer sees twice the acceleration the camera poses imply; the
    run names the target (exit 1) and does not blame the IMU model. tagSize x1000 (millimetres
    as metres) fails when target.yaml is read, with its line."""
    import re

    seq, det = _make(tmp_path, 0.0, 7, duration=5.0)
    target = seq / "target.yaml"
    text = target.read_text()
    size = float(re.search(r"tagSize:\s*([0-9.eE+-]+)", text).group(1))
    bad = tmp_path / "target_bad.yaml"
    bad.write_text(re.sub(r"tagSize:\s*[0-9.eE+-]+", f"tagSize: {size * factor!r}", text))
    out = tmp_path / "out"
    proc = cli("calibrate-imu-camera", seq, "--target", bad, "--detections", det, "--intrinsics-from", seq / "truth",
               "--cameras", "cam0,cam1", "--gravity", _gravity(seq), "--no-plots", "-o", out, check=1)
    assert "Traceback" not in proc.stderr
    if factor > 1:
        line = next(i for i, l in enumerate(bad.read_text().splitlines(), 1) if l.startswith("tagSize"))
        assert f"{bad}:{line}: tagSize" in proc.stderr and "millimetres" in proc.stderr, proc.stderr
        assert not out.exists()
        return
    assert "the target appears 2.0x the size in target.yaml: check tagSize" in proc.stderr, proc.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "untrusted"
    assert report["target_scale_check"]["wrong"] and abs(report["target_scale_check"]["scale"] - 2.0) < 0.05
    assert report["imu_model"] == "calibrated", report["imu_model_selection"]


def test_align_groundtruth_applies_the_written_imu_intrinsics(tmp_path, cli):
    """align-groundtruth --imu-intrinsics-from: an IMU given scale/misalignment errors, corrected
    with the matrices as calibrate-imu-camera writes them (imu0/sensor.yaml), aligns as the
    error-free IMU does; the report states what was applied. A folder without them is refused,
    named."""
    from eurocalib import _core, synthetic
    from eurocalib.io import formats

    seq = tmp_path / "seq"
    synthetic.generate(seq, "vicon_room", seed=5, duration=10.0, images=False, time_offset=0.1)
    clean = tmp_path / "clean"
    shutil.copytree(seq, clean)
    data = seq / "mav0" / "imu0" / "data.csv"
    lines = data.read_text().splitlines()
    rows = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    rows[:, 1:4] = rows[:, 1:4] @ GYRO_MATRIX.T
    rows[:, 4:7] = rows[:, 4:7] @ ACCEL_MATRIX.T
    data.write_text("\n".join([lines[0]] + [f"{int(r[0])}," + ",".join(repr(v) for v in r[1:]) for r in rows]) + "\n")
    calib = tmp_path / "calib" / "mav0" / "imu0"
    calib.mkdir(parents=True)
    s = _core.read_sensor_yaml(str(seq / "mav0" / "imu0" / "sensor.yaml"))
    p = cli("align-groundtruth", seq, "-o", tmp_path / "refused", "--no-plots", "--imu-intrinsics-from",
            tmp_path / "calib", check=1)
    assert "imu0/sensor.yaml: no such file" in p.stderr and "Traceback" not in p.stderr
    _core.write_sensor_yaml(str(calib / "sensor.yaml"), s)
    p = cli("align-groundtruth", seq, "-o", tmp_path / "refused", "--no-plots", "--imu-intrinsics-from",
            tmp_path / "calib", check=1)
    assert "no imu_model, gyroscope_matrix, accelerometer_matrix" in p.stderr
    s.extra = list(s.extra) + [("imu_model", "scale-misalignment"),
                               ("gyroscope_matrix", formats.yaml_flow(GYRO_MATRIX.ravel())),
                               ("accelerometer_matrix", formats.yaml_flow(ACCEL_MATRIX.ravel()))]
    _core.write_sensor_yaml(str(calib / "sensor.yaml"), s)
    cli("align-groundtruth", seq, "-o", tmp_path / "corrected", "--no-plots", "--imu-intrinsics-from",
        tmp_path / "calib", check=None)
    cli("align-groundtruth", clean, "-o", tmp_path / "reference", "--no-plots", check=None)
    a = json.loads((tmp_path / "corrected" / "report.json").read_text())
    b = json.loads((tmp_path / "reference" / "report.json").read_text())
    applied = a["imu_intrinsics_applied"]
    assert applied["imu_model"] == "scale-misalignment" and applied["from"].endswith("calib/mav0/imu0/sensor.yaml")
    np.testing.assert_array_equal(applied["gyroscope_matrix"], GYRO_MATRIX)
    np.testing.assert_array_equal(applied["accelerometer_matrix"], ACCEL_MATRIX)
    # The correction undoes the errors to rounding: the same alignment as the error-free IMU.
    T, Tref = np.array(a["T_BS"]), np.array(b["T_BS"])
    assert rotation_difference_deg(T[:3, :3], Tref[:3, :3]) < 1e-6
    assert np.linalg.norm(T[:3, 3] - Tref[:3, 3]) < 1e-6  # m; the CSV rounding differs
    assert abs(a["time_offset"]["offset_s"] - b["time_offset"]["offset_s"]) < 1e-9
