"""calibrate-imu-camera against synthetic truth from `eurocalib synth --scenario imu_april`:
20 s sequences (the tests stay short), two cameras, EuRoC IMU noise, the generator's noise-free
corner projections plus 0.3 px Gaussian noise as detections (no images rendered), intrinsics and
the camera chain from the truth folder. Offsets: the generator's default 4 ms, and 0.3 s more
made by shifting the camera stamps by -0.3 s (the generator allows +-0.1 s): t_body = t_cam +
offset holds with offset = truth + 0.3 s for the same recorded motion.
The magnitude of gravity the generator simulated with (truth.yaml's gravity_world) is passed with
--gravity.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from eurocalib.geometry import rotation_difference_deg

PIXEL_NOISE_PX = 0.3


def _gravity(seq) -> str:
    """|gravity_world| of the sequence's truth.yaml, as the --gravity argument."""
    from eurocalib import synthetic

    return repr(float(np.linalg.norm(synthetic.read_truth(seq)["gravity_world"])))


def _make(tmp_path, shift, seed, duration=20.0):
    from eurocalib import dataset, synthetic

    seq = tmp_path / "seq"
    synthetic.generate(seq, "imu_april", seed=seed, duration=duration, images=False)
    rng = np.random.default_rng(seed)
    det_dir = tmp_path / "det"
    for cam in ("cam0", "cam1"):
        d = dataset.read_detections_csv(str(seq / "truth" / "mav0" / cam / "corners.csv"))
        uv = np.asarray(d["uv"]) + rng.normal(0.0, PIXEL_NOISE_PX, size=np.shape(d["uv"]))
        (det_dir / cam).mkdir(parents=True)
        t_ns = np.asarray(d["t_ns"], dtype=np.int64) - np.int64(round(shift * 1e9))
        dataset.write_detections_csv(str(det_dir / cam / "detections.csv"), t_ns, d["corner_id"], uv)
    return seq, det_dir


@pytest.mark.parametrize("shift,seed", [(0.0, 1), (0.3, 2)])
def test_synthetic_truth(tmp_path, cli, shift, seed):
    from eurocalib import dataset

    seq, det = _make(tmp_path, shift, seed)
    out = tmp_path / "out"
    cli("calibrate-imu-camera", seq, "--target", seq / "target.yaml", "--detections", det,
        "--intrinsics-from", seq / "truth", "--cameras", "cam0,cam1", "--gravity", _gravity(seq), "--no-plots",
        "-o", out, check=0)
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
    # An ideal synthetic IMU: the calibrated model passes its score test.
    assert not report["imu"]["model_check"]["misspecified"], report["imu"]["model_check"]


def test_synthetic_refined_chain_and_imu_intrinsics(tmp_path, cli):
    """--refine-camera-chain and --imu-model scale-misalignment together: every camera's T_BS is
    free, and the IMU matrices (identity in the simulation) come back within their sigmas."""
    from eurocalib import dataset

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
        estimated = S > 0  # the accelerometer matrix is upper triangular
        assert estimated.sum() == (9 if key == "gyro_matrix" else 6)
        assert np.all(np.abs(M - np.eye(3))[estimated] < 4 * S[estimated] + 1e-5), (key, M, S)
        assert np.all(S[estimated] < 2e-3)


def test_result_does_not_depend_on_the_thread_count(tmp_path, cli):
    seq, det = _make(tmp_path, 0.0, 4, duration=8.0)
    reports = []
    for threads in (1, 2):
        out = tmp_path / f"out{threads}"
        cli("calibrate-imu-camera", seq, "--target", seq / "target.yaml", "--detections", det,
            "--intrinsics-from", seq / "truth", "--cameras", "cam0,cam1", "--gravity", _gravity(seq), "--no-plots",
            "--threads", str(threads),
            "-o", out, check=0)
        reports.append(json.loads((out / "report.json").read_text()))
    # Identical in practice (bitwise in every run so far); Ceres sums the cost over threads in
    # scheduling order, so rounding-level differences are allowed, nothing more.
    for a, b in zip(reports[0]["cameras"], reports[1]["cameras"]):
        for key in ("T_BS", "time_offset_s", "rotation_std_deg", "translation_std_mm", "time_offset_std_s"):
            np.testing.assert_allclose(np.asarray(b[key]), np.asarray(a[key]), rtol=1e-9, atol=1e-15, err_msg=key)
    np.testing.assert_allclose(reports[1]["imu"]["gravity_in_target_m_s2"], reports[0]["imu"]["gravity_in_target_m_s2"],
                               rtol=1e-9)


def test_progress_sees_the_stages_and_ctrl_c_interrupts(tmp_path):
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
    assert all(p["num_stages"] == 6 and p["stage_index"] == starts.index(p["stage"]) for p in seen)
    iterations = [p for p in seen if p["stage"] == "trajectory solve" and p["iteration"] >= 0]
    assert iterations and all(p["max_iterations"] > 0 and p["cost"] > 0 for p in iterations)

    def ctrl_c(p):
        if p["stage"] == "trajectory solve" and p["iteration"] == 0:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        camera_imu.calibrate(problem, progress=ctrl_c)
