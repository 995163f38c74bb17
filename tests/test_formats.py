"""Kalibr camchain and mrcal .cameramodel round trips on the shipped EuRoC V1_01 calibration."""

from __future__ import annotations

import numpy as np
import pytest

from eurocalib.errors import InputError
from eurocalib.io.formats import (
    Camera,
    camera_from_sensor_yaml,
    format_sensor_yaml_camera,
    read_kalibr_camchain,
    read_mrcal_cameramodel,
    write_kalibr_camchain,
    write_mrcal_cameramodel,
)


@pytest.fixture
def shipped_cams(shared_data):
    mav0 = shared_data / "euroc" / "V1_01_easy_excerpt" / "mav0"
    cams = [camera_from_sensor_yaml(mav0 / n / "sensor.yaml") for n in ("cam0", "cam1")]
    cams[1].time_offset_s = 0.0123456789
    return cams


def test_shipped_values_read(shipped_cams):
    c0 = shipped_cams[0]
    assert c0.name == "cam0" and c0.model == "pinhole-radtan"
    assert c0.intrinsics == [458.654, 457.296, 367.215, 248.375]
    assert c0.distortion == [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
    assert c0.resolution == [752, 480]
    assert c0.T_BS[1, 3] == -0.064676986768


def test_kalibr_imucam_round_trip_is_exact(shipped_cams, tmp_path):
    p = tmp_path / "camchain-imucam.yaml"
    write_kalibr_camchain(p, shipped_cams)
    text = p.read_text()
    assert "T_cam_imu" in text and "timeshift_cam_imu" in text and "T_cn_cnm1" in text
    back = read_kalibr_camchain(p)
    assert [c.name for c in back] == ["cam0", "cam1"]
    for a, b in zip(shipped_cams, back):
        assert a.intrinsics == b.intrinsics and a.distortion == b.distortion
        assert a.resolution == b.resolution and b.reference == "body"
        # T_cam_imu = [R^T, -R^T t] (Kalibr's rigid inverse), text is exact, and inverting back gives
        # [R, R R^T t]: R bit for bit, t off by (R R^T - I) t, i.e. by how far the shipped R is
        # from orthonormal (6e-13) times |t|
        R, t = a.T_BS[:3, :3], a.T_BS[:3, 3]
        np.testing.assert_array_equal(b.T_BS[:3, :3], R, err_msg="R survives the imucam file")
        off_so3 = np.abs(R @ R.T - np.eye(3)).max()
        assert 0 < off_so3 < 1e-12
        np.testing.assert_allclose(b.T_BS[:3, 3], t, rtol=0, atol=3 * off_so3 * np.linalg.norm(t) + 1e-16,
                                   err_msg="t survives the imucam file")
        assert (a.time_offset_s or 0.0) == b.time_offset_s
    assert back[0].cam_overlaps == [1] and back[1].rostopic == "/cam1/image_raw"
    # writing what was read drifts no further than the first trip did
    p2 = tmp_path / "again-imucam.yaml"
    write_kalibr_camchain(p2, back)
    again = read_kalibr_camchain(p2)
    for a, b in zip(back, again):
        np.testing.assert_array_equal(b.T_BS[:3, :3], a.T_BS[:3, :3])
        np.testing.assert_allclose(b.T_BS[:3, 3], a.T_BS[:3, 3], rtol=0, atol=3e-12 * np.linalg.norm(a.T_BS[:3, 3]))


def test_kalibr_T_cam_imu_is_inverse_T_BS_and_chain(shipped_cams, tmp_path):
    import yaml

    p = tmp_path / "camchain-imucam.yaml"
    write_kalibr_camchain(p, shipped_cams)
    d = yaml.safe_load(p.read_text())
    T0, T1 = shipped_cams[0].T_BS, shipped_cams[1].T_BS
    np.testing.assert_allclose(np.array(d["cam0"]["T_cam_imu"]) @ T0, np.eye(4), atol=1e-12)
    # T_cn_cnm1 maps cam0 points into cam1: inv(T_BS_cam1) @ T_BS_cam0
    np.testing.assert_allclose(np.array(d["cam1"]["T_cn_cnm1"]), np.linalg.inv(T1) @ T0, atol=1e-12)
    # EuRoC stereo baseline is about 11 cm
    assert 0.10 < np.linalg.norm(np.array(d["cam1"]["T_cn_cnm1"])[:3, 3]) < 0.12


def test_kalibr_camchain_without_imu_is_relative_to_cam0(shipped_cams, tmp_path):
    p = tmp_path / "camchain.yaml"
    write_kalibr_camchain(p, shipped_cams)
    assert "T_cam_imu" not in p.read_text()
    back = read_kalibr_camchain(p)
    assert [c.reference for c in back] == ["cam0", "cam0"] and back[1].time_offset_s is None
    np.testing.assert_allclose(back[0].T_BS, np.eye(4), atol=0)
    rel = np.linalg.inv(shipped_cams[0].T_BS) @ shipped_cams[1].T_BS
    np.testing.assert_allclose(back[1].T_BS, rel, atol=1e-14)


def test_mrcal_round_trip(shipped_cams, tmp_path):
    import mrcal

    for cam in shipped_cams:
        p = tmp_path / f"{cam.name}.cameramodel"
        write_mrcal_cameramodel(p, cam)
        m = mrcal.cameramodel(str(p))  # mrcal itself reads it
        assert m.intrinsics()[0] == "LENSMODEL_OPENCV4"
        assert list(m.intrinsics()[1]) == cam.intrinsics + cam.distortion
        # rt_cam_ref with ref = body: extrinsics_Rt_toref is body_from_cam = T_BS
        np.testing.assert_allclose(m.extrinsics_Rt_toref()[3], cam.T_BS[:3, 3], atol=1e-15)
        back = read_mrcal_cameramodel(p)
        assert back.name == cam.name and back.intrinsics == cam.intrinsics and back.distortion == cam.distortion
        assert back.resolution == cam.resolution and back.time_offset_s == cam.time_offset_s
        # the shipped rotation is orthonormal to 6e-13; mrcal's rt parametrisation re-orthonormalises
        np.testing.assert_allclose(back.T_BS, cam.T_BS, rtol=0, atol=1e-12)


def test_mrcal_projection_matches_opencv(shipped_cams, tmp_path):
    """OpenCV (k1,k2,p1,p2) and mrcal LENSMODEL_OPENCV4 project identically (field notes)."""
    import cv2
    import mrcal

    cam = shipped_cams[0]
    p = tmp_path / "cam0.cameramodel"
    write_mrcal_cameramodel(p, cam)
    m = mrcal.cameramodel(str(p))
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-0.6, 0.6, 50), rng.uniform(-0.4, 0.4, 50), np.ones(50)])
    uv_m = mrcal.project(pts, *m.intrinsics())
    uv_cv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.camera_matrix(), np.array(cam.distortion))
    np.testing.assert_allclose(uv_m, uv_cv.reshape(-1, 2), atol=1e-8)


def test_mrcal_refuses_equidistant(tmp_path):
    cam = Camera(name="c", model="pinhole-equi", intrinsics=[300, 300, 320, 240],
                 distortion=[0.1, 0.01, 0, 0], resolution=[640, 480], T_BS=np.eye(4))
    with pytest.raises(InputError, match="equidistant"):
        write_mrcal_cameramodel(tmp_path / "c.cameramodel", cam)
    assert not (tmp_path / "c.cameramodel").exists()


def test_equidistant_kalibr_round_trip(tmp_path):
    cam = Camera(name="cam0", model="pinhole-equi", intrinsics=[190.97847715128717, 190.9733070521226, 254.93170605935475, 256.8974428996504],
                 distortion=[0.0034823894022493434, 0.0007150348452162257, -0.0020532361418706202, 0.00020293673591811182],
                 resolution=[512, 512], T_BS=np.eye(4), time_offset_s=-0.001)
    p = tmp_path / "camchain-imucam.yaml"
    write_kalibr_camchain(p, [cam])
    assert "distortion_model: equidistant" in p.read_text()
    back = read_kalibr_camchain(p)[0]
    assert back.model == "pinhole-equi" and back.distortion == cam.distortion and back.time_offset_s == -0.001


def test_sensor_yaml_writer_round_trip(shipped_cams, tmp_path):
    p = tmp_path / "cam1" / "sensor.yaml"
    p.parent.mkdir()
    p.write_text(format_sensor_yaml_camera(shipped_cams[1], rate_hz=20))
    back = camera_from_sensor_yaml(p)
    assert back.intrinsics == shipped_cams[1].intrinsics and back.time_offset_s == shipped_cams[1].time_offset_s
    np.testing.assert_array_equal(back.T_BS, shipped_cams[1].T_BS)


_GOOD_CAM0 = {"camera_model": "pinhole", "intrinsics": "[1, 1, 2, 3]", "distortion_model": "radtan",
              "distortion_coeffs": "[0, 0, 0, 0]", "resolution": "[752, 480]"}


@pytest.mark.parametrize("key,value,message", [
    ("intrinsics", "[1, 2, 3]", r"camchain\.yaml:3: intrinsics"),
    ("camera_model", "omni", r"camchain\.yaml:2: camera_model 'omni'"),
    ("distortion_model", "fov", r"camchain\.yaml:4: distortion_model 'fov'"),
])
def test_bad_kalibr_files_name_file_and_line(tmp_path, key, value, message):
    p = tmp_path / "camchain.yaml"
    p.write_text("cam0:\n" + "".join(f"  {k}: {value if k == key else v}\n" for k, v in _GOOD_CAM0.items()))
    with pytest.raises(InputError, match=message):
        read_kalibr_camchain(p)


def test_kalibr_syntax_error_names_the_line(tmp_path):
    p = tmp_path / "camchain.yaml"
    p.write_text("cam0: [1, 2\n")
    with pytest.raises(InputError, match=r"camchain\.yaml:2: YAML syntax error"):
        read_kalibr_camchain(p)


def test_inconsistent_imucam_chain_is_refused(shipped_cams, tmp_path):
    import yaml

    p = tmp_path / "camchain-imucam.yaml"
    write_kalibr_camchain(p, shipped_cams)
    d = yaml.safe_load(p.read_text())
    d["cam1"]["T_cn_cnm1"][0][3] += 0.01  # 10 mm off the T_cam_imu pair
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(InputError, match="disagrees"):
        read_kalibr_camchain(p)
