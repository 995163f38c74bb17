"""import-bag and export-bag on bags written by rosbags from synthetic data: stamps, pixels and
values must come through exactly (data_specs/bags.md)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import jsonschema
import numpy as np
import pytest
from bag_fixtures import (
    COMPRESSED,
    IMAGE,
    IMU,
    POINT,
    POSE,
    TRANSFORM,
    Factory,
    camera_frames,
    cli,
    euroc_messages,
    receive_times,
    synth_sequence,
    table,
    write_bag,
)
from conftest import run_cli

from eurocalib import _core
from eurocalib.io import bags
from eurocalib.io.validation import validate_dataset
from eurocalib.util import SPECS_DIR


@pytest.fixture(scope="session")
def imu_april(tmp_path_factory) -> Path:
    return synth_sequence(tmp_path_factory, "imu_april", 3)


@pytest.fixture(scope="session")
def vicon_room(tmp_path_factory) -> Path:
    return synth_sequence(tmp_path_factory, "vicon_room", 4)


@pytest.fixture(scope="session")
def machine_hall(tmp_path_factory) -> Path:
    return synth_sequence(tmp_path_factory, "machine_hall", 5)


def assert_valid(dataset: Path):
    result = validate_dataset(dataset)
    assert result.ok, "\n".join(map(str, result.errors))


def assert_cameras_equal(src_mav0: Path, out_mav0: Path, pairs):
    for src_cam, out_cam in pairs:
        t0, imgs0 = camera_frames(src_mav0, src_cam)
        t1, imgs1 = camera_frames(out_mav0, out_cam)
        np.testing.assert_array_equal(t1, t0, err_msg=f"{out_cam}: stamps")
        for a, b in zip(imgs0, imgs1):
            assert b is not None and b.dtype == a.dtype and np.array_equal(a, b), f"{out_cam}: pixels differ"


def assert_table_equal(src_mav0, src, out_mav0, out, kind):
    t0, v0 = table(src_mav0, src, kind)
    t1, v1 = table(out_mav0, out, kind)
    np.testing.assert_array_equal(t1, t0, err_msg=f"{out}: stamps")
    assert np.array_equal(v0, v1), f"{out}: values differ (max {np.abs(v0 - v1).max()})"


def test_held_out_ros1_bag_with_euroc_topics(imu_april, tmp_path):
    """EuRoC's topic names, Image mono8 + Imu, received 1-9 ms after the stamps (IMU messages
    arrive out of stamp order): the import carries the header stamps, the pixels and the values."""
    rng = np.random.default_rng(11)
    f = Factory(ros2=False)
    msgs = euroc_messages(f, imu_april / "mav0", rng)
    bag = write_bag(tmp_path / "rec.bag", "ros1", f, msgs)
    imu_in_bag_order = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                        for _, typ, _, m in sorted(msgs, key=lambda m: m[2]) if typ == IMU]
    assert np.any(np.diff(imu_in_bag_order) < 0), "the test must exercise stamps out of receive order"

    out = tmp_path / "ds"
    proc = run_cli("import-bag", bag, "-o", out, check=0)
    for topic, sensor in (("/cam0/image_raw", "cam0"), ("/cam1/image_raw", "cam1"), ("/imu0", "imu0")):
        assert re.search(rf"^  {topic} +-> {sensor} ", proc.stdout, re.M), proc.stdout
    run_cli("validate", out, check=0)
    mav0 = imu_april / "mav0"
    assert_cameras_equal(mav0, out / "mav0", [("cam0", "cam0"), ("cam1", "cam1")])
    assert_table_equal(mav0, "imu0", out / "mav0", "imu0", "imu")

    cam = _core.read_sensor_yaml(str(out / "mav0" / "cam0" / "sensor.yaml"))
    t_cam = camera_frames(mav0, "cam0")[0]
    assert cam.sensor_type == "camera" and tuple(cam.resolution) == (752, 480)
    assert cam.rate_hz == pytest.approx(1e9 / np.median(np.diff(t_cam)), rel=1e-6)
    assert np.array_equal(cam.T_BS, np.eye(4)) and "placeholder" in cam.comment
    assert cam.extra == [("T_BS_placeholder", "true")]
    imu = _core.read_sensor_yaml(str(out / "mav0" / "imu0" / "sensor.yaml"))
    assert np.array_equal(imu.T_BS, np.eye(4)) and imu.extra == [] and "body frame" in imu.comment
    n = imu.imu_noise
    assert imu.rate_hz == pytest.approx(200.0, rel=1e-6)
    assert (n.gyroscope_noise_density, n.gyroscope_random_walk, n.accelerometer_noise_density,
            n.accelerometer_random_walk) == (0.0, 0.0, 0.0, 0.0)

    report = json.loads((out / "import_report.json").read_text())
    jsonschema.validate(report, json.loads((SPECS_DIR / "schemas" / "import_bag_report.schema.json").read_text()))
    delay = report["sensors"]["imu0"]["receive_minus_stamp_ms"]
    assert 1.0 <= delay["min"] <= delay["median"] <= delay["max"] < 9.0
    assert report["bag_format"] == "ros1" and report["stamps"] == "header"

    # --stamps receive: the bag's receive times instead.
    out_r = tmp_path / "ds_receive"
    bags.import_bag(bag, out_r, topics={"/cam0/image_raw": "cam0"}, stamps="receive", show_progress=False)
    t_recv = sorted(tr for topic, _, tr, _ in msgs if topic == "/cam0/image_raw")
    np.testing.assert_array_equal(camera_frames(out_r / "mav0", "cam0")[0], t_recv)


def test_held_out_ros2_mcap_with_other_names_and_png_compressed_images(imu_april, tmp_path, capsys):
    """ROS 2 mcap, topics named by the rig, CompressedImage PNG, receive times != stamps: the
    default mapping goes by type in sorted topic order and the data comes through exactly."""
    rng = np.random.default_rng(12)
    f = Factory(ros2=True)
    mav0 = imu_april / "mav0"
    msgs = []
    for cam, topic in (("cam0", "/rig/left/image_raw/compressed"), ("cam1", "/rig/right/image_raw/compressed")):
        t, imgs = camera_frames(mav0, cam)
        for ti, tr, img in zip(t.tolist(), receive_times(t, rng).tolist(), imgs):
            png = cv2.imencode(".png", img)[1].tobytes()
            msgs.append((topic, COMPRESSED, tr, f.compressed(ti, png, "mono8; png compressed ")))
    t, v = table(mav0, "imu0", "imu")
    msgs += [("/rig/imu", IMU, tr, f.imu(ti, row))
             for ti, tr, row in zip(t.tolist(), receive_times(t, rng).tolist(), v)]
    msgs.append(("/rig/status", "std_msgs/msg/String", 10**18, f.T["std_msgs/msg/String"](data="ok")))
    bag = write_bag(tmp_path / "rig", "mcap", f, msgs)

    out = tmp_path / "ds"
    proc = cli(capsys, "import-bag", bag, "-o", out, check=0)
    for topic, sensor in (("/rig/left/image_raw/compressed", "cam0"), ("/rig/right/image_raw/compressed", "cam1"),
                          ("/rig/imu", "imu0")):
        assert re.search(rf"^  {topic} +-> {sensor} ", proc.stdout, re.M), proc.stdout
    assert "/rig/status" in proc.stdout and "unsupported message type" in proc.stdout
    cli(capsys, "validate", out, check=0)
    assert_cameras_equal(mav0, out / "mav0", [("cam0", "cam0"), ("cam1", "cam1")])
    assert_table_equal(mav0, "imu0", out / "mav0", "imu0", "imu")
    report = json.loads((out / "import_report.json").read_text())
    assert report["bag_format"] == "ros2" and report["sensors"]["cam0"]["encodings"] == {"png": 56}


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3", "mcap", "ros1-lz4", "ros1-bz2", "sqlite3-zstd", "mcap-zstd"])
def test_every_table_message_type_becomes_its_sensor(fmt, vicon_room, machine_hall, tmp_path):
    """Imu -> imu0, TransformStamped and PoseStamped -> vicon, PointStamped -> leica, in ROS 1
    and both ROS 2 storages, plain and compressed, values bit for bit."""
    rng = np.random.default_rng(13)
    f = Factory(ros2=not fmt.startswith("ros1"))
    vm, mm = vicon_room / "mav0", machine_hall / "mav0"
    msgs = []
    for topic, typ, make, mav0, sensor, kind in (
            ("/imu0", IMU, f.imu, vm, "imu0", "imu"),
            ("/vicon/firefly_sbx/firefly_sbx", TRANSFORM, f.transform, vm, "vicon0", "pose"),
            ("/mocap/body/pose", POSE, f.pose, vm, "vicon0", "pose"),
            ("/leica/position", POINT, f.point, mm, "leica0", "position")):
        t, v = table(mav0, sensor, kind)
        msgs += [(topic, typ, tr, make(ti, row)) for ti, tr, row in zip(t.tolist(), receive_times(t, rng).tolist(), v)]
    bag = write_bag(tmp_path / ("rec.bag" if fmt.startswith("ros1") else "rec"), fmt, f, msgs)

    out = tmp_path / "ds"
    report = bags.import_bag(bag, out, show_progress=False)
    assert {k: v["topic"] for k, v in report["sensors"].items()} == {
        "imu0": "/imu0", "vicon0": "/vicon/firefly_sbx/firefly_sbx", "vicon1": "/mocap/body/pose",
        "leica0": "/leica/position"}
    assert_valid(out)
    assert_table_equal(vm, "imu0", out / "mav0", "imu0", "imu")
    assert_table_equal(vm, "vicon0", out / "mav0", "vicon0", "pose")
    assert_table_equal(vm, "vicon0", out / "mav0", "vicon1", "pose")
    assert_table_equal(mm, "leica0", out / "mav0", "leica0", "position")
    types = {s: _core.read_sensor_yaml(str(out / "mav0" / s / "sensor.yaml")).sensor_type for s in report["sensors"]}
    assert types == {"imu0": "imu", "vicon0": "pose", "vicon1": "pose", "leica0": "position"}


def _mosaic(rgb: np.ndarray, pattern: str) -> np.ndarray:
    """A Bayer mosaic as ROS names it: the pattern's four letters are the 2 x 2 cell row by row."""
    ch = {"r": 0, "g": 1, "b": 2}
    m = np.zeros(rgb.shape[:2], rgb.dtype)
    for k, (dy, dx) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):
        m[dy::2, dx::2] = rgb[dy::2, dx::2, ch[pattern[k]]]
    return m


def test_image_encodings_become_documented_grey(tmp_path, shared_data):
    """Every raw encoding, JPEG and 16-bit PNG CompressedImages: grey as data_specs/bags.md says."""
    rng = np.random.default_rng(14)
    f = Factory(ros2=False)
    h, w = 48, 64
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    luma = np.rint(rgb @ np.array([0.299, 0.587, 0.114]))
    grey_rgb = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    assert np.abs(grey_rgb - luma).max() <= 1  # OpenCV's fixed-point BT.601
    rgb16 = rgb.astype(np.uint16) * 257
    flat = np.zeros((h, w, 3), np.uint8)  # two flat colours: demosaicing recovers them inside
    flat[:, : w // 2], flat[:, w // 2:] = (200, 50, 10), (10, 100, 220)
    grey_flat = cv2.cvtColor(flat, cv2.COLOR_RGB2GRAY)
    mono16 = rng.integers(0, 65536, (h, w), dtype=np.uint16)
    padded = np.zeros((h, w + 16), np.uint8)
    padded[:, :w] = grey_rgb
    padded[:, w:] = 255  # padding bytes must not leak into the image
    uyvy = np.zeros((h, w, 2), np.uint8)
    uyvy[:, :, 0] = rng.integers(0, 256, (h, w))  # U/V
    uyvy[:, :, 1] = grey_rgb  # Y
    tum = sorted((shared_data / "aprilgrid_photos" / "tumvi").glob("*.png"))[0]
    tum16 = cv2.imread(str(tum), cv2.IMREAD_UNCHANGED)
    assert tum16.dtype == np.uint16
    bgr_jpeg = cv2.imencode(".jpg", rgb[:, :, ::-1].copy(), [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()
    grey_jpeg = cv2.cvtColor(cv2.imdecode(np.frombuffer(bgr_jpeg, np.uint8), cv2.IMREAD_UNCHANGED), cv2.COLOR_BGR2GRAY)

    cases = {  # topic: (message factory, expected grey)
        "/rgb8": (lambda t: f.image(t, rgb, "rgb8", width=w, height=h, step=3 * w), grey_rgb),
        "/bgr8": (lambda t: f.image(t, rgb[:, :, ::-1].copy(), "bgr8", width=w, height=h, step=3 * w), grey_rgb),
        "/rgba8": (lambda t: f.image(t, np.dstack([rgb, np.full((h, w), 7, np.uint8)]), "rgba8", width=w, height=h,
                                     step=4 * w), grey_rgb),
        "/bgra8": (lambda t: f.image(t, np.dstack([rgb[:, :, ::-1], np.full((h, w), 7, np.uint8)]), "bgra8", width=w,
                                     height=h, step=4 * w), grey_rgb),
        "/rgb16": (lambda t: f.image(t, rgb16, "rgb16", width=w, height=h, step=6 * w),
                   cv2.cvtColor(rgb16, cv2.COLOR_RGB2GRAY)),
        "/mono16_bigendian": (lambda t: f.image(t, mono16.astype(">u2"), "mono16", width=w, height=h, step=2 * w,
                                                bigendian=1), mono16),
        "/mono8_padded": (lambda t: f.image(t, padded, "mono8", width=w, height=h, step=w + 16), grey_rgb),
        "/uyvy": (lambda t: f.image(t, uyvy, "yuv422", width=w, height=h, step=2 * w), grey_rgb),
        "/jpeg": (lambda t: f.compressed(t, bgr_jpeg, "rgb8; jpeg compressed bgr8"), grey_jpeg),
        "/png16": (lambda t: f.compressed(t, cv2.imencode(".png", tum16)[1].tobytes(), "png"), tum16),
    }
    for pattern in ("rggb", "bggr", "gbrg", "grbg"):
        m = _mosaic(flat, pattern)
        cases[f"/bayer_{pattern}8"] = (lambda t, m=m, p=pattern: f.image(t, m, f"bayer_{p}8", width=w, height=h,
                                                                         step=w), None)
    msgs = []
    t0 = 1_600_000_000_000_000_000
    for topic, (make, _) in cases.items():
        for k in range(3):
            t = t0 + k * 50_000_000
            msgs.append((topic, IMAGE if topic not in ("/jpeg", "/png16") else COMPRESSED, t + 1000, make(t)))
    bag = write_bag(tmp_path / "enc.bag", "ros1", f, msgs)
    out = tmp_path / "ds"
    report = bags.import_bag(bag, out, show_progress=False)
    assert_valid(out)
    by_topic = {s["topic"]: name for name, s in report["sensors"].items()}
    assert set(by_topic) == set(cases)
    for topic, (_, expected) in cases.items():
        _, imgs = camera_frames(out / "mav0", by_topic[topic])
        assert len(imgs) == 3
        if topic.startswith("/bayer"):
            inner = np.s_[4:-4, 4: w // 2 - 4], np.s_[4:-4, w // 2 + 4: -4]
            for region in inner:
                assert np.abs(imgs[0][region].astype(int) - grey_flat[region]).max() <= 1, topic
            continue
        assert imgs[0].dtype == expected.dtype and np.array_equal(imgs[0], expected), topic
    # Swapped R and B (a wrong pattern) would be far off: the check above can fail.
    wrong = cv2.cvtColor(_mosaic(flat, "rggb"), cv2.COLOR_BayerBGGR2GRAY)
    assert np.abs(wrong[4:-4, 4:28].astype(int) - grey_flat[4:-4, 4:28]).max() > 20
    assert np.mean(np.abs(grey_jpeg.astype(int) - grey_rgb)) < 8  # the JPEG is the image


@pytest.mark.parametrize("ros2", [False, True])
def test_export_bag_has_euroc_topics_types_and_counts(ros2, imu_april, vicon_room, machine_hall, tmp_path, capsys):
    from rosbags.highlevel import AnyReader

    expected = {}
    for name, seq in (("imu_april", imu_april), ("vicon_room", vicon_room), ("machine_hall", machine_hall)):
        out = tmp_path / (name if ros2 else f"{name}.bag")
        cli(capsys, "export-bag", seq, "-o", out, *(["--ros2"] if ros2 else []), check=0)
        mav0 = seq / "mav0"
        with AnyReader([out]) as reader:
            assert reader.is2 == ros2
            topics = {t: (i.msgtype, i.msgcount) for t, i in reader.topics.items()}
            if name == "imu_april":
                n = len(camera_frames(mav0, "cam0")[0])
                expected = {"/cam0/image_raw": (IMAGE, n), "/cam1/image_raw": (IMAGE, n),
                            "/imu0": (IMU, len(table(mav0, "imu0", "imu")[0]))}
            elif name == "vicon_room":
                expected = {"/imu0": (IMU, len(table(mav0, "imu0", "imu")[0])),
                            "/vicon/firefly_sbx/firefly_sbx": (TRANSFORM, len(table(mav0, "vicon0", "pose")[0]))}
            else:
                expected = {"/imu0": (IMU, len(table(mav0, "imu0", "imu")[0])),
                            "/leica/position": (POINT, len(table(mav0, "leica0", "position")[0]))}
            assert topics == expected
            # Stamps (header = receive time) and contents, message by message.
            got = {t: [] for t in topics}
            last = 0
            for con, t_recv, raw in reader.messages():
                msg = reader.deserialize(raw, con.msgtype)
                t = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                assert t == t_recv and t_recv >= last
                last = t_recv
                if con.msgtype == IMAGE:
                    assert msg.encoding == "mono8" and msg.step == msg.width
                    got[con.topic].append((t, msg.data.reshape(msg.height, msg.width).copy()))
                else:
                    got[con.topic].append((t, bags.message_values(msg, con.msgtype)))
        for topic, rows in got.items():
            sensor = {"/cam0/image_raw": "cam0", "/cam1/image_raw": "cam1", "/imu0": "imu0",
                      "/vicon/firefly_sbx/firefly_sbx": "vicon0", "/leica/position": "leica0"}[topic]
            if topic.endswith("image_raw"):
                t, imgs = camera_frames(mav0, sensor)
                assert [r[0] for r in rows] == t.tolist()
                assert all(np.array_equal(a, r[1]) for a, r in zip(imgs, rows))
            else:
                kind = {"imu0": "imu", "vicon0": "pose", "leica0": "position"}[sensor]
                t, v = table(mav0, sensor, kind)
                assert [r[0] for r in rows] == t.tolist()
                assert np.array_equal(np.array([r[1] for r in rows]), v)


def test_export_then_import_gives_the_dataset_back(imu_april, tmp_path):
    bag = tmp_path / "seq.bag"
    bags.export_bag(imu_april, bag, show_progress=False)
    out = tmp_path / "back"
    bags.import_bag(bag, out, show_progress=False)
    assert_valid(out)
    mav0 = imu_april / "mav0"
    assert_cameras_equal(mav0, out / "mav0", [("cam0", "cam0"), ("cam1", "cam1")])
    for cam in ("cam0", "cam1"):  # the image lists are the same bytes
        assert (mav0 / cam / "data.csv").read_bytes() == (out / "mav0" / cam / "data.csv").read_bytes()
    assert_table_equal(mav0, "imu0", out / "mav0", "imu0", "imu")
