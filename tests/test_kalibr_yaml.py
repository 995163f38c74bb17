"""Every Kalibr-format yaml we write opens in both of its readers, PyYAML (Kalibr, Python users)
and OpenCV's cv::FileStorage (OpenVINS), and both read the same numbers (data_specs/kalibr_yaml.md)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from eurocalib import geometry, imu_noise
from eurocalib.io import formats
from eurocalib.util import mark_untrusted

# EuRoC's shipped cam0/cam1 (V1_01_easy), so the files hold the sizes of numbers real ones do.
T_BS_CAM0 = np.array([[0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
                      [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
                      [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949],
                      [0.0, 0.0, 0.0, 1.0]])
T_BS_CAM1 = np.array([[0.0125552670891, -0.999755099723, 0.0182237714554, -0.0198435579556],
                      [0.999598781151, 0.0130119051815, 0.0251588363115, 0.0453689425024],
                      [-0.0253898008918, 0.0179005838253, 0.999517347078, 0.00786212447038],
                      [0.0, 0.0, 0.0, 1.0]])


def cameras(reference="body"):
    return [formats.Camera(name="cam0", model="pinhole-radtan", intrinsics=[458.654, 457.296, 367.215, 248.375],
                           distortion=[-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05], resolution=[752, 480],
                           T_BS=T_BS_CAM0, reference=reference, time_offset_s=0.0041),
            formats.Camera(name="cam1", model="pinhole-radtan", intrinsics=[457.587, 456.134, 379.999, 255.238],
                           distortion=[-0.28368365, 0.07451284, -0.00010473, -3.55590700e-05],
                           resolution=[752, 480], T_BS=T_BS_CAM1, reference=reference, time_offset_s=-2e-05)]


def both_readers(path):
    """(PyYAML's dict, OpenCV's root node) of path; fails when either refuses it."""
    with open(path) as f:
        data = yaml.safe_load(f)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)  # raises cv2.error (a SystemError) if refused
    assert fs.isOpened(), f"OpenCV cannot open {path}"
    return data, fs


def assert_same(py, node, where):
    """Every value PyYAML read equals what OpenCV reads at the same place."""
    if isinstance(py, dict):
        assert node.isMap(), f"{where}: OpenCV reads no mapping"
        assert set(node.keys()) == set(map(str, py)), f"{where}: keys differ"
        for k, v in py.items():
            assert_same(v, node.getNode(str(k)), f"{where}.{k}")
    elif isinstance(py, list):
        assert node.isSeq() and node.size() == len(py), f"{where}: OpenCV reads no sequence of {len(py)}"
        for i, v in enumerate(py):
            assert_same(v, node.at(i), f"{where}[{i}]")
    elif isinstance(py, bool) or isinstance(py, str):
        assert node.isString() and node.string() == str(py), f"{where}: {node.string()!r} != {py!r}"
    else:
        assert isinstance(py, (int, float)), f"{where}: PyYAML reads {py!r} ({type(py).__name__}), not a number"
        assert node.isReal() or node.isInt(), f"{where}: OpenCV reads no number"
        assert node.real() == float(py), f"{where}: OpenCV {node.real()!r} != PyYAML {py!r}"


def check(path):
    data, fs = both_readers(path)
    try:
        assert_same(data, fs.root(), path.name)
    finally:
        fs.release()
    return data


@pytest.mark.parametrize("name, imucam", [("camchain.yaml", False), ("camchain-imucam.yaml", True)])
def test_camchains_open_in_opencv_and_pyyaml(tmp_path, name, imucam):
    path = tmp_path / name
    formats.write_kalibr_camchain(path, cameras("body"), imucam=imucam)
    data = check(path)
    assert list(data) == ["cam0", "cam1"]
    np.testing.assert_array_equal(np.array(data["cam1"]["T_cn_cnm1"]),
                                  np.r_[(geometry.invert_T(T_BS_CAM1) @ T_BS_CAM0)[:3], [[0, 0, 0, 1]]])
    if imucam:
        np.testing.assert_array_equal(np.array(data["cam0"]["T_cam_imu"]), geometry.invert_T(T_BS_CAM0))
        assert data["cam1"]["timeshift_cam_imu"] == -2e-05
    assert data["cam0"]["distortion_coeffs"][3] == 1.76187114e-05
    # our own reader gives back what was written, bit for bit
    back = formats.read_kalibr_camchain(path)
    np.testing.assert_array_equal(back[1].distortion, cameras()[1].distortion)
    # an untrusted result keeps both readers: the note goes after the header
    assert mark_untrusted(tmp_path, ["rotation about z not observable"]) == [path]
    text = path.read_text()
    assert text.startswith("%YAML 1.1\n---\n# UNTRUSTED RESULT (eurocalib): rotation about z")
    assert check(path) == data


def test_imu_chain_opens_in_opencv_and_pyyaml(tmp_path):
    path = tmp_path / "kalibr_imu_chain.yaml"
    noise = {"accelerometer_noise_density": 2.0e-3, "accelerometer_random_walk": 3.0e-3,
             "gyroscope_noise_density": 1.6968e-4, "gyroscope_random_walk": 1.9393e-05}
    Mg = np.array([[1.002, 0.001, -0.0005], [0.0012, 0.998, 0.0003], [-0.0004, 0.0002, 1.001]])
    Ma = np.array([[0.999, 0.0, 0.0], [0.002, 1.001, 0.0], [-0.001, 0.0007, 1.0004]])
    formats.write_kalibr_imu_chain(path, noise, 200.0, Mg, Ma, comment="eurocalib calibrate-imu-camera\nsecond line")
    data = check(path)["imu0"]
    assert data["gyroscope_random_walk"] == 1.9393e-05 and data["update_rate"] == 200.0
    m = formats.openvins_imu_intrinsics(Mg, Ma)
    for k in ("Tw", "R_IMUtoGYRO", "Ta", "R_IMUtoACC", "Tg"):
        np.testing.assert_array_equal(np.array(data[k]), m[k], err_msg=k)


def test_imu_yaml_of_imu_noise_opens_in_opencv_and_pyyaml(tmp_path):
    values = {"accelerometer_noise_density": 1.86e-3, "accelerometer_random_walk": 4.33e-4,
              "gyroscope_noise_density": 1.87e-4, "gyroscope_random_walk": 2.66e-6}
    text = imu_noise._kalibr_imu_yaml({"imu": "imu0"}, values, {"status": "ok", "recording": {"rate_hz": 200.0}},
                                      for_calibration=False)
    path = tmp_path / "imu.yaml"
    path.write_text(text)
    data = check(path)
    assert data["rostopic"] == "/imu0" and data["update_rate"] == 200.0
    for k, v in values.items():
        assert data[k] == pytest.approx(v, rel=1e-6), k  # written to 7 significant digits
