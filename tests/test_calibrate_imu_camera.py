"""calibrate-imu-camera end to end: real EuRoC imu_april (real IMU, real detections) against the
shipped calibration and Basalt's, the report against its schema, and input errors.

Synthetic truth tests (truth -> noise -> solve -> compare, with 0.003 s and 0.3 s offsets) are
in calib/solvers/camera_imu_test.cc.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import ROOT

from eurocalib.geometry import quat_wxyz_to_rot, rotation_difference_deg


def _real(tmp_path_factory, shared_data, *extra):
    from conftest import run_cli

    d = shared_data / "euroc" / "imu_april"
    ref = shared_data / "euroc" / "V1_01_easy_excerpt"
    for p in (d / "mav0" / "imu0" / "data.csv", d / "detections" / "cam0" / "detections.csv", ref / "mav0"):
        if not p.exists():
            pytest.skip(f"real data not found: {p}")
    out = tmp_path_factory.mktemp("imucam_real")
    proc = run_cli("calibrate-imu-camera", d, "--target", d / "april_6x6.yaml", "--detections", d / "detections",
                   "--intrinsics-from", ref, "--cameras", "cam0,cam1", "-o", out, *extra)
    return proc, out, shared_data


@pytest.fixture(scope="module")
def real_run(tmp_path_factory, shared_data):
    """--imu-model auto: the score test's choice. Auto solves the calibrated model (the default)
    first and keeps that fit in its report (imu_model_selection.calibrated_fit), so one run
    answers for both models."""
    return _real(tmp_path_factory, shared_data, "--imu-model", "auto")


def _reference_T_BS(shared, i: int, name: str):
    """(shipped T_BS, Basalt's published T_imu_cam) of camera NAME, the i-th."""
    from eurocalib.io import dataset

    basalt = json.loads((shared / "references" / "basalt" / "euroc_ds_calib.json").read_text())["value0"]["T_imu_cam"]
    shipped = np.array(dataset.read_sensor_yaml(
        str(shared / "euroc" / "V1_01_easy_excerpt" / "mav0" / name / "sensor.yaml")).T_BS)
    b = basalt[i]
    Tb = np.eye(4)
    Tb[:3, :3] = quat_wxyz_to_rot([b["qw"], b["qx"], b["qy"], b["qz"]])
    Tb[:3, 3] = [b["px"], b["py"], b["pz"]]
    return shipped, Tb


def _differences(report, shared):
    """Per camera: (report entry, rotation deg and translation mm from the shipped T_BS, translation mm
    from Basalt's published T_imu_cam, message)."""
    rows = []
    for i, cam in enumerate(report["cameras"]):
        T = np.array(cam["T_BS"])
        shipped, Tb = _reference_T_BS(shared, i, cam["name"])
        rot_shipped = rotation_difference_deg(T[:3, :3], shipped[:3, :3])
        trans_shipped_mm = 1e3 * np.linalg.norm(shipped[:3, 3] - T[:3, 3])
        trans_basalt_mm = 1e3 * np.linalg.norm(Tb[:3, 3] - T[:3, 3])
        msg = (f"{cam['name']}: rotation {rot_shipped:.3f} deg / translation {trans_shipped_mm:.2f} mm from the "
               f"shipped T_BS (std {cam['rotation_std_deg']:.3f} deg / {cam['translation_std_mm']:.2f} mm), "
               f"{rotation_difference_deg(T[:3, :3], Tb[:3, :3]):.3f} deg / {trans_basalt_mm:.2f} mm from Basalt's; "
               f"time offset {cam['time_offset_s'] * 1e3:+.4f} +- {cam['time_offset_std_s'] * 1e3:.4f} ms")
        print(msg)
        rows.append((cam, rot_shipped, trans_shipped_mm, trans_basalt_mm, msg))
    return rows


def _common_checks(report):
    for cam in report["cameras"]:
        # Hardware-synchronised sensor: the offset is zero to well under a millisecond.
        assert abs(cam["time_offset_s"]) < 1e-3, cam
        assert 0 < cam["time_offset_std_s"] < 1e-3
        assert 0 < cam["rotation_std_deg"] < 0.1 and 0 < cam["translation_std_mm"] < 3.0
        assert cam["reprojection_rms_px"] < 1.0
    # Every axis was excited, and gravity's magnitude, estimated, is a local value on Earth
    # (9.78-9.83 m/s^2; Zurich's is 9.807): 0.3 % covers it and an accelerometer scale error the
    # calibrated model leaves in it.
    assert min(report["excitation"]["rotation_rms_rad_s"]) > 0.2
    imu = report["imu"]
    print(f"|g| {imu['gravity_magnitude_m_s2']:.5f} +- {imu['gravity_magnitude_std_m_s2']:.2g} m/s^2 ({imu['model']})")
    assert imu["gravity_magnitude_estimated"] and imu["gravity_magnitude_std_m_s2"] > 0, imu
    assert abs(np.linalg.norm(imu["gravity_in_target_m_s2"]) - imu["gravity_magnitude_m_s2"]) < 1e-9
    assert abs(imu["gravity_magnitude_m_s2"] - 9.807) < 0.03, imu["gravity_magnitude_m_s2"]


def test_real_imu_april_matches_the_shipped_calibration(real_run):
    """The issue's figures (0.25 deg, 6 mm from the shipped T_BS; shipped and Basalt differ by
    0.34 deg / 8 mm) with --imu-model auto: the score test finds the scale errors of this IMU (its
    gyro scales are 1.004, below) and auto solves them."""
    proc, out, shared = real_run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "ok", report["status_reason"]
    for _cam, rot, trans, trans_basalt, msg in _differences(report, shared):
        assert rot < 0.25, msg
        assert trans < 6.0, msg
        assert trans_basalt < 6.0, msg
    _common_checks(report)
    imu = report["imu"]
    sel = report["imu_model_selection"]
    assert report["imu_model"] == imu["model"] == "scale-misalignment", sel
    assert sel["requested"] == "auto" and not sel["skipped"] and sel["p_value"] < 1e-4 and sel["dof"] == 15, sel
    assert imu["model_check"]["misspecified"]  # the calibrated model's test, which chose
    assert sel["calibrated_fit"]["cameras"][0]["difference_to_chosen_T_BS"]["translation_mm"] > 1.0, sel
    # The target's size agrees with the accelerometer to a few percent (not named).
    assert not report["target_scale_check"]["wrong"], report["target_scale_check"]
    assert abs(report["target_scale_check"]["scale"] - 1) < 0.05, report["target_scale_check"]
    M, S = np.array(imu["gyro_matrix"]), np.array(imu["gyro_matrix_std"])
    print("gyro matrix", M.round(5).tolist(), "std", S.round(5).tolist())
    # The gyro scale errors that the calibrated model cannot represent, far beyond their std.
    assert np.max(np.abs(np.diag(M) - 1) / np.diag(S)) > 10


def test_real_calibrated_model_is_flagged_as_misspecified(real_run):
    """The calibrated model (the default) on the same data, as auto solved it first: a T_BS a few mm
    further from the shipped one and within 4 mm of Basalt's, and the score test that sees the IMU's
    scale errors (the default run's warning naming --imu-model scale-misalignment is
    calib/solvers/camera_imu_model_test.cc's)."""
    proc, out, shared = real_run
    report = json.loads((out / "report.json").read_text())
    check = report["imu"]["model_check"]
    # The decision is the correlation-robust score test's (p below the decision level); the white
    # statistic beside it is the one that was 2,323 before the time correlation was accounted for.
    assert check["misspecified"] and check["dof"] == 15 and check["statistic_white"] > 1000, check
    assert check["p_value"] < 1e-4, check
    fit = report["imu_model_selection"]["calibrated_fit"]
    for i, cam in enumerate(fit["cameras"]):
        T = np.array(cam["T_BS"])
        shipped, Tb = _reference_T_BS(shared, i, cam["name"])
        rot = rotation_difference_deg(T[:3, :3], shipped[:3, :3])
        trans, trans_basalt = (1e3 * np.linalg.norm(R[:3, 3] - T[:3, 3]) for R in (shipped, Tb))
        msg = f"{cam['name']} (calibrated): {rot:.3f} deg / {trans:.2f} mm from shipped, {trans_basalt:.2f} mm from Basalt"
        print(msg)
        assert rot < 0.25 and trans < 10.0 and trans_basalt < 4.0, msg


def test_real_outputs_and_schema(real_run):
    import jsonschema
    import yaml

    from eurocalib.io import dataset, formats

    proc, out, _ = real_run
    assert proc.returncode == 0, proc.stderr
    report = json.loads((out / "report.json").read_text())
    schema = json.loads((ROOT / "data_specs" / "schemas" / "calibrate_imu_camera_report.schema.json").read_text())
    jsonschema.validate(report, schema)
    for cam in report["cameras"]:
        s = dataset.read_sensor_yaml(str(out / "mav0" / cam["name"] / "sensor.yaml"))
        assert np.allclose(np.array(s.T_BS), np.array(cam["T_BS"]), atol=1e-12)
        assert s.time_offset_s == pytest.approx(cam["time_offset_s"], abs=1e-15)
        assert len(s.intrinsics) == 4
    assert dataset.read_sensor_yaml(str(out / "mav0" / "imu0" / "sensor.yaml")).imu_noise is not None
    chain = formats.read_kalibr_camchain(out / "camchain-imucam.yaml")
    for c, cam in zip(chain, report["cameras"]):
        assert np.allclose(c.T_BS, np.array(cam["T_BS"]), atol=1e-9)
        assert c.time_offset_s == pytest.approx(cam["time_offset_s"], abs=1e-12)
    raw = yaml.safe_load((out / "camchain-imucam.yaml").read_text())
    assert "T_cn_cnm1" in raw["cam1"] and "timeshift_cam_imu" in raw["cam0"]
    for png in ("gyro_measured_vs_predicted.png", "accel_residuals.png", "biases.png", "reprojection_cam1.png"):
        assert (out / png).stat().st_size > 1000
    assert (out / "report.html").is_file()


def test_missing_detections_name_the_file(tmp_path, shared_data, cli):
    d = shared_data / "euroc" / "imu_april"
    proc = cli("calibrate-imu-camera", d, "--target", d / "april_6x6.yaml", "--detections", tmp_path / "none",
               "--intrinsics-from", shared_data / "euroc" / "V1_01_easy_excerpt", "-o", tmp_path / "out", check=1)
    assert f"--detections {tmp_path / 'none'}: no such file or folder" in proc.stderr, proc.stderr
    (tmp_path / "empty").mkdir()  # a folder without <cam>/detections.csv: the file it lacks
    proc = cli("calibrate-imu-camera", d, "--target", d / "april_6x6.yaml", "--detections", tmp_path / "empty",
               "--intrinsics-from", shared_data / "euroc" / "V1_01_easy_excerpt", "-o", tmp_path / "out", check=1)
    assert "detections.csv: no such file" in proc.stderr and "--detections" in proc.stderr, proc.stderr


def test_camera_without_intrinsics_is_refused(tmp_path, shared_data, cli):
    # cam_april's camera sensor.yaml files have T_BS but no intrinsics.
    d = shared_data / "euroc" / "imu_april"
    proc = cli("calibrate-imu-camera", d, "--target", d / "april_6x6.yaml", "--detections", d / "detections",
               "--intrinsics-from", shared_data / "euroc" / "cam_april", "-o", tmp_path / "out", check=1)
    assert "intrinsics" in proc.stderr and "sensor.yaml" in proc.stderr


def test_bad_option_is_a_usage_error_naming_the_option(tmp_path, shared_data, cli):
    d = shared_data / "euroc" / "imu_april"
    proc = cli("calibrate-imu-camera", d, "--target", d / "april_6x6.yaml", "--detections", d / "detections",
               "--intrinsics-from", shared_data / "euroc" / "V1_01_easy_excerpt", "--spline-order", "9",
               "-o", tmp_path / "out", check=2)
    assert "--spline-order 9: " in proc.stderr and "spline_order" not in proc.stderr, proc.stderr
    assert not (tmp_path / "out").exists()
