"""Every command that takes DATASET, run on a bag written by rosbags' own writer from synthetic
data, gives what import-bag followed by the command on the folder gives (data_specs/bags.md, "A
bag where a command takes DATASET"); calibrate-imu-camera from images alone equals the run on
detect's output; a bag without what a command needs, and IMU noise never measured, are errors
that say what is missing and where to get it."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import jsonschema
import numpy as np
import pytest
from bag_fixtures import (
    COMPRESSED,
    IMU,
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

from eurocalib.io import bags
from eurocalib.io.dataset import read_sensor_yaml
from eurocalib.util import SPECS_DIR

NOISE_KEYS = ("gyroscope_noise_density", "gyroscope_random_walk", "accelerometer_noise_density",
              "accelerometer_random_walk")


def load(path: Path):
    return json.loads(Path(path).read_text())


def same_but_paths(a, b, a_path, b_path, drop=("seconds", "frames_per_second", "core_time_s", "wall_time_s")):
    """A and B (JSON objects) with the input path of each replaced by DATASET and timings dropped."""
    def clean(obj, path):
        text = json.dumps(obj).replace(str(path), "DATASET")
        return strip(json.loads(text))

    def strip(o):
        if isinstance(o, dict):
            return {k: strip(v) for k, v in o.items() if k not in drop and k != "stage_seconds"}
        if isinstance(o, list):
            return [strip(v) for v in o]
        return o

    return clean(a, a_path) == clean(b, b_path)


def recording_rows(out: Path) -> list:
    """The rows of OUT/report.html's Recording table (stream, length [s], frames / samples)."""
    from report_browser import parse_page

    return parse_page((out / "report.html").read_text()).tables["Recording"].rows


def kalibr_imu_yaml(path: Path, sensor_yaml: Path) -> Path:
    """A Kalibr imu.yaml with the noise densities of SENSOR_YAML (the synthetic IMU's truth)."""
    s = read_sensor_yaml(str(sensor_yaml))
    lines = ["rostopic: /imu0", "update_rate: 200.0"]
    lines += [f"{k}: {getattr(s.imu_noise, k)!r}" for k in NOISE_KEYS]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def april(tmp_path_factory):
    """(synthetic imu_april 3 s, a ROS 1 bag of it with EuRoC's topics, receive times 1-9 ms after
    the stamps and 7 cam0 frames lost (a gap validate warns about), that bag imported, a Kalibr
    imu.yaml with the IMU's true noise)."""
    seq = synth_sequence(tmp_path_factory, "imu_april", 3)
    root = tmp_path_factory.mktemp("bag_commands")
    f = Factory(ros2=False)
    msgs = euroc_messages(f, seq / "mav0", np.random.default_rng(5))
    lost = {id(m) for m in [m for m in msgs if m[0] == "/cam0/image_raw"][20:27]}
    bag = write_bag(root / "rec.bag", "ros1", f, [m for m in msgs if id(m) not in lost])
    imported = root / "imported"
    bags.import_bag(bag, imported, show_progress=False)
    imu_yaml = kalibr_imu_yaml(root / "imu.yaml", seq / "mav0" / "imu0" / "sensor.yaml")
    return seq, bag, imported, imu_yaml


def test_validate_on_a_bag_gives_the_issues_of_the_imported_folder(april, tmp_path, capsys):
    seq, bag, imported, _ = april
    cli(capsys, "validate", bag, "-o", tmp_path / "vb", check=0)
    cli(capsys, "validate", imported, "-o", tmp_path / "vf", check=0)
    a, b = load(tmp_path / "vb" / "report.json"), load(tmp_path / "vf" / "report.json")
    assert a["dataset"] == str(bag)
    assert same_but_paths(a, b, bag, imported)
    gaps = [w for w in a["warnings"] if "gaps" in w["message"]]
    assert [w["path"] for w in gaps] == [f"{bag}/mav0/cam0/data.csv"], a["warnings"]  # named as import writes it
    n = len(table(seq / "mav0", "imu0", "imu")[0])
    frames = len(camera_frames(seq / "mav0", "cam1")[0])
    assert {s["name"]: s["rows"] for s in a["sensors"]} == {"cam0": frames - 7, "cam1": frames, "imu0": n}


def test_detect_and_calibrate_cameras_on_a_bag_equal_import_then_run(april, tmp_path, capsys):
    seq, bag, imported, _ = april
    target = seq / "target.yaml"
    for src, out in ((bag, "db"), (imported, "df")):
        cli(capsys, "detect", src, "--target", target, "--draw", "2", "--jobs", "2", "-o", tmp_path / out, check=0)
    a, b = load(tmp_path / "db" / "report.json"), load(tmp_path / "df" / "report.json")
    assert a["dataset"] == str(bag.resolve()) and same_but_paths(a, b, bag.resolve(), imported.resolve())
    for cam in ("cam0", "cam1"):
        assert a["cameras"][cam]["frames_with_target"] > 40
        det = "detections.csv"
        assert (tmp_path / "db" / cam / det).read_bytes() == (tmp_path / "df" / cam / det).read_bytes()
        drawn = a["cameras"][cam]["drawn_frames"]
        assert len(drawn) == 2 and all((tmp_path / "db" / d).read_bytes() == (tmp_path / "df" / d).read_bytes()
                                       for d in drawn)

    codes = [cli(capsys, "calibrate-cameras", src, "--target", target, "--jobs", "2", "--no-plots",
                 "-o", tmp_path / out).returncode for src, out in ((bag, "cb"), (imported, "cf"))]
    assert codes[0] == codes[1] == 0
    for name in ("mav0/cam0/sensor.yaml", "mav0/cam1/sensor.yaml", "camchain.yaml", "cam0.cameramodel"):
        assert (tmp_path / "cb" / name).read_bytes() == (tmp_path / "cf" / name).read_bytes(), name
    a, b = load(tmp_path / "cb" / "report.json"), load(tmp_path / "cf" / "report.json")
    assert same_but_paths(a, b, bag, imported)
    rec = recording_rows(tmp_path / "cb"), recording_rows(tmp_path / "cf")
    frames = {c: len(camera_frames(imported / "mav0", c)[0]) for c in ("cam0", "cam1")}
    assert rec[0] == rec[1] and [r[2] for r in rec[0][:2]] == [f"{frames[c]} frames" for c in ("cam0", "cam1")], rec
    truth = read_sensor_yaml(str(seq / "truth" / "mav0" / "cam0" / "sensor.yaml")).intrinsics
    assert a["cameras"]["cam0"]["intrinsics"][:4] == pytest.approx(truth, rel=0.01)  # and it is a calibration
    # cam1's T_BS is an estimate (cam0's composed with cam0-to-cam1): no placeholder mark; cam0's is the input's.
    cam0, cam1 = (read_sensor_yaml(str(tmp_path / "cb" / "mav0" / c / "sensor.yaml")) for c in ("cam0", "cam1"))
    assert ("T_BS_placeholder", "true") in cam0.extra and "placeholder" in cam0.comment
    assert all(k != "T_BS_placeholder" for k, _ in cam1.extra) and "placeholder" not in cam1.comment.lower()
    assert "estimated by eurocalib calibrate-cameras" in cam1.comment


def test_calibrate_imu_camera_from_images_equals_the_run_on_detect_output(april, tmp_path, capsys):
    """Without --detections the command detects into OUT/detections; on the bag, on the imported
    folder and on the folder with detect's output given as --detections: the same corners, T_BS
    and offsets, within rounding, and close to the synthetic truth."""
    seq, bag, imported, imu_yaml = april
    common = ["--target", seq / "target.yaml", "--intrinsics-from", seq / "truth", "--imu-noise-from", imu_yaml,
              "--gravity", "9.81", "--jobs", "2", "--no-plots"]
    cli(capsys, "detect", imported, "--target", seq / "target.yaml", "--jobs", "2", "-o", tmp_path / "det", check=0)
    runs = {"bag": (bag, []), "folder": (imported, []), "detect": (imported, ["--detections", tmp_path / "det"])}
    reports = {}
    for name, (src, extra) in runs.items():
        proc = cli(capsys, "calibrate-imu-camera", src, *common, *extra, "-o", tmp_path / name, check=0)
        reports[name] = load(tmp_path / name / "report.json")
        if name != "detect":
            assert "detecting the target in the images of cam0, cam1" in proc.stderr
            assert reports[name]["detections"] == {"path": "detections", "detected": True}
            for cam in ("cam0", "cam1"):
                assert ((tmp_path / name / "detections" / cam / "detections.csv").read_bytes()
                        == (tmp_path / "det" / cam / "detections.csv").read_bytes())
            schema = load(SPECS_DIR / "schemas" / "detect_report.schema.json")
            jsonschema.validate(load(tmp_path / name / "detections" / "report.json"), schema)
    assert reports["bag"]["dataset"] == str(bag) and reports["bag"]["imu_noise_from"] == str(imu_yaml)
    rec = {n: recording_rows(tmp_path / n) for n in runs}
    assert rec["bag"] == rec["folder"] == rec["detect"], rec
    assert [r[0] for r in rec["bag"]] == ["cam0", "cam1", "imu0", "recording"], rec
    jsonschema.validate(reports["bag"], load(SPECS_DIR / "schemas" / "calibrate_imu_camera_report.schema.json"))
    for name in ("folder", "detect"):
        for a, b in zip(reports["bag"]["cameras"], reports[name]["cameras"]):
            np.testing.assert_allclose(a["T_BS"], b["T_BS"], rtol=0, atol=1e-12, err_msg=f"{name} {a['name']}")
            assert a["time_offset_s"] == pytest.approx(b["time_offset_s"], abs=1e-12), name
            assert a["rotation_std_deg"] == pytest.approx(b["rotation_std_deg"], rel=1e-9), name
    for c in reports["bag"]["cameras"]:
        truth = read_sensor_yaml(str(seq / "truth" / "mav0" / c["name"] / "sensor.yaml"))
        T, Tt = np.asarray(c["T_BS"]), np.asarray(truth.T_BS)
        rot_err = np.degrees(np.arccos(np.clip((np.trace(Tt[:3, :3].T @ T[:3, :3]) - 1) / 2, -1, 1)))
        assert rot_err < 4 * c["rotation_std_deg"] + 0.01, (c["name"], rot_err)
        assert 1e3 * np.linalg.norm(T[:3, 3] - Tt[:3, 3]) < 4 * c["translation_std_mm"] + 0.5, c["name"]
        assert abs(c["time_offset_s"] - truth.time_offset_s) < 4 * c["time_offset_std_s"] + 1e-5, c["name"]
        s = read_sensor_yaml(str(tmp_path / "bag" / "mav0" / c["name"] / "sensor.yaml"))
        assert all(k != "T_BS_placeholder" for k, _ in s.extra) and "placeholder" not in s.comment.lower()
    imu = read_sensor_yaml(str(tmp_path / "bag" / "mav0" / "imu0" / "sensor.yaml"))
    assert "not yet measured" not in imu.comment and "noise densities from" in imu.comment


def test_align_groundtruth_on_a_ros2_bag_with_other_topic_names(tmp_path_factory, tmp_path, capsys):
    """IMU and Vicon poses under other names in a ROS 2 mcap bag, read with --topic; the noise
    from a Kalibr imu.yaml: the files and numbers of import-bag then align-groundtruth."""
    seq = synth_sequence(tmp_path_factory, "vicon_room", 4)
    f = Factory(ros2=True)
    rng = np.random.default_rng(8)
    msgs = []
    for topic, sensor, kind, typ, make in (("/imu/data", "imu0", "imu", IMU, f.imu),
                                           ("/mocap/body", "vicon0", "pose", TRANSFORM, f.transform)):
        t, v = table(seq / "mav0", sensor, kind)
        msgs += [(topic, typ, tr, make(ti, row)) for ti, tr, row in zip(t.tolist(), receive_times(t, rng).tolist(), v)]
    bag = write_bag(tmp_path / "rig", "mcap", f, msgs)
    topics = ["--topic", "/imu/data=imu0", "--topic", "/mocap/body=vicon0"]
    imu_yaml = kalibr_imu_yaml(tmp_path / "imu.yaml", seq / "mav0" / "imu0" / "sensor.yaml")
    imported = tmp_path / "imported"
    cli(capsys, "import-bag", bag, *topics, "-o", imported, check=0)
    cli(capsys, "align-groundtruth", bag, *topics, "--imu-noise-from", imu_yaml, "--no-plots", "-o", tmp_path / "gb",
        check=0)
    cli(capsys, "align-groundtruth", imported, "--imu-noise-from", imu_yaml, "--no-plots", "-o", tmp_path / "gf", check=0)
    gt = "mav0/state_groundtruth_estimate0/data.csv"
    assert (tmp_path / "gb" / gt).read_bytes() == (tmp_path / "gf" / gt).read_bytes()
    a, b = load(tmp_path / "gb" / "report.json"), load(tmp_path / "gf" / "report.json")
    assert a["dataset"] == str(bag) and a["imu_noise_from"] == str(imu_yaml)
    rec = recording_rows(tmp_path / "gb"), recording_rows(tmp_path / "gf")
    assert rec[0] == rec[1] and [r[0] for r in rec[0]] == ["imu0", "vicon0", "recording"], rec
    jsonschema.validate(a, load(SPECS_DIR / "schemas" / "align_groundtruth_report.schema.json"))
    np.testing.assert_array_equal(a["T_BS"], b["T_BS"])
    assert a["time_offset"]["params"] == b["time_offset"]["params"]
    # Standard deviations agree to rounding (the covariance's last bits follow the process's heap layout).
    np.testing.assert_allclose(a["T_BS_translation_std_mm"], b["T_BS_translation_std_mm"], rtol=1e-9)
    vb, vf = (read_sensor_yaml(str(tmp_path / d / "mav0" / "vicon0" / "sensor.yaml")) for d in ("gb", "gf"))
    np.testing.assert_array_equal(vb.T_BS, vf.T_BS)
    assert vb.comment == vf.comment and "placeholder" not in vb.comment.lower()
    assert all(k != "T_BS_placeholder" for k, _ in vb.extra)
    truth = read_sensor_yaml(str(seq / "truth" / "mav0" / "vicon0" / "sensor.yaml"))
    assert 1e3 * np.linalg.norm(np.asarray(vb.T_BS)[:3, 3] - np.asarray(truth.T_BS)[:3, 3]) < 10.0


def test_imu_noise_on_a_bag_equals_import_then_run(tmp_path, capsys):
    from eurocalib import synthetic

    seq = tmp_path / "static"
    synthetic.generate(seq, "imu_static", seed=12, duration=240.0)
    f = Factory(ros2=False)
    t, v = table(seq / "mav0", "imu0", "imu")
    bag = write_bag(tmp_path / "static.bag", "ros1", f, [("/imu0", IMU, int(ti), f.imu(int(ti), row))
                                                        for ti, row in zip(t.tolist(), v)])
    imported = tmp_path / "imported"
    bags.import_bag(bag, imported, show_progress=False)
    cli(capsys, "imu-noise", bag, "--no-plots", "-o", tmp_path / "nb", check=0)
    cli(capsys, "imu-noise", imported, "--no-plots", "-o", tmp_path / "nf", check=0)
    a, b = load(tmp_path / "nb" / "report.json"), load(tmp_path / "nf" / "report.json")
    assert a["dataset"] == str(bag) and a["data_csv"] == f"{bag}/mav0/imu0/data.csv"
    assert recording_rows(tmp_path / "nb") == recording_rows(tmp_path / "nf") == [["imu0", "240", "48001 samples"]]
    assert same_but_paths(a, b, bag, imported)
    sb, sf = (read_sensor_yaml(str(tmp_path / d / "mav0" / "imu0" / "sensor.yaml")) for d in ("nb", "nf"))
    assert all(getattr(sb.imu_noise, k) == getattr(sf.imu_noise, k) > 0 for k in NOISE_KEYS)
    assert "not yet measured" not in sb.comment and "measured by eurocalib imu-noise" in sb.comment
    # The measured values feed calibrate-imu-camera and align-groundtruth through --imu-noise-from.
    from eurocalib.io.sources import read_imu_noise

    n, path = read_imu_noise(tmp_path / "nb")
    assert path == tmp_path / "nb" / "mav0" / "imu0" / "sensor.yaml"
    n2, _ = read_imu_noise(tmp_path / "nb" / "imu.yaml")  # the Kalibr file imu-noise writes beside it
    assert all(getattr(n, k) == pytest.approx(getattr(n2, k), rel=1e-6) for k in NOISE_KEYS)


# ---------------------------------------------------------------------------------------------
# What a bag lacks, and noise never measured


T0 = 1_500_000_000_000_000_000


def small_bag(path: Path, camera: bool, imu: bool, bad_png_at=None) -> Path:
    """A ROS 1 bag with a 20 Hz 64 x 48 camera (CompressedImage PNGs; frame BAD_PNG_AT undecodable),
    a 200 Hz IMU, and a std_msgs/String topic."""
    f = Factory(ros2=False)
    rng = np.random.default_rng(2)
    msgs = [("/chatter", "std_msgs/msg/String", T0, f.T["std_msgs/msg/String"](data="hello"))]
    for k in range(20 if camera else 0):
        t = T0 + k * 50_000_000
        png = cv2.imencode(".png", rng.integers(0, 256, (48, 64), dtype=np.uint8))[1].tobytes()
        if k == bad_png_at:
            png = png[:40]
        msgs.append(("/left/image", COMPRESSED, t + 1_000_000, f.compressed(t, png, "png")))
    for k in range(200 if imu else 0):
        t = T0 + k * 5_000_000
        msgs.append(("/imu0", IMU, t + 1_000_000, f.imu(t, rng.normal(size=6))))
    return write_bag(path, "ros1", f, msgs)


def assert_error(proc, *needles):
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    for n in needles:
        assert str(n) in proc.stderr, f"{n!r} not in:\n{proc.stderr}"
    assert "eurocalib-bag-" not in proc.stderr, "the temporary folder must not show"


def test_a_bag_without_what_the_command_needs_names_it(tmp_path, shared_data, capsys):
    imu_only = small_bag(tmp_path / "imu.bag", camera=False, imu=True)
    cam_only = small_bag(tmp_path / "cam.bag", camera=True, imu=False)
    target = shared_data / "euroc" / "imu_april" / "april_6x6.yaml"
    noise = ["--imu-noise-from", shared_data / "euroc" / "V1_01_easy_excerpt"]
    proc = cli(capsys, "detect", imu_only, "--target", target, "-o", tmp_path / "o1")
    assert_error(proc, f"{imu_only}: no camera topic", "sensor_msgs/Image or sensor_msgs/CompressedImage",
                 "/imu0 (sensor_msgs/msg/Imu) read as imu0", "/chatter (std_msgs/msg/String) skipped",
                 "--topic TOPIC=cam0")
    proc = cli(capsys, "detect", cam_only, "--target", target, "--cameras", "cam3", "-o", tmp_path / "o2")
    assert_error(proc, f"{cam_only}: no camera topic read as cam3", "/left/image", "--topic TOPIC=cam3")
    proc = cli(capsys, "calibrate-imu-camera", cam_only, "--target", target, *noise, "-o", tmp_path / "o3")
    assert_error(proc, f"{cam_only}: no IMU topic read as imu0", "sensor_msgs/Imu", "--topic TOPIC=imu0")
    proc = cli(capsys, "align-groundtruth", imu_only, *noise, "-o", tmp_path / "o4")
    assert_error(proc, f"{imu_only}: no pose tracker or position tracker topic",
                 "geometry_msgs/TransformStamped or geometry_msgs/PoseStamped or geometry_msgs/PointStamped",
                 "--topic TOPIC=vicon0")
    proc = cli(capsys, "calibrate-imu-camera", imu_only, "--target", target, "-o", tmp_path / "o5")
    assert_error(proc, f"{imu_only}: a bag carries no IMU noise densities for imu0 (/imu0)", "--imu-noise-from",
                 "eurocalib imu-noise", "Kalibr imu.yaml")
    proc = cli(capsys, "imu-noise", cam_only, "-o", tmp_path / "o6")
    assert_error(proc, f"{cam_only}: no IMU topic read as imu0")
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(("o", ".o"))], "no output, no staging"


def test_validate_checks_every_frame_of_a_bag(tmp_path, capsys):
    """import-bag decodes one compressed frame per camera for its size; validate decodes them all
    and names the one that is broken."""
    bag = small_bag(tmp_path / "cam.bag", camera=True, imu=True, bad_png_at=13)
    proc = cli(capsys, "validate", bag)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert f"error: {bag}: /left/image: image stamped {T0 + 13 * 50_000_000} ns" in proc.stdout, proc.stdout
    assert "cannot be decoded" in proc.stdout and "INVALID" in proc.stdout


def test_noise_never_measured_is_refused_with_where_to_get_it(april, tmp_path, capsys):
    seq, _, imported, imu_yaml = april
    common = ["--target", seq / "target.yaml", "--intrinsics-from", seq / "truth", "--no-plots"]
    proc = cli(capsys, "calibrate-imu-camera", imported, *common, "-o", tmp_path / "o1")
    assert_error(proc, f"{imported / 'mav0' / 'imu0' / 'sensor.yaml'}: gyroscope_noise_density = 0, i.e. not measured",
                 "--imu-noise-from", "`eurocalib imu-noise` output")
    bad = tmp_path / "bad.yaml"
    bad.write_text(imu_yaml.read_text().replace("gyroscope_random_walk", "gyroscope_walk"))
    proc = cli(capsys, "calibrate-imu-camera", imported, *common, "--imu-noise-from", bad, "-o", tmp_path / "o2")
    assert_error(proc, f"{bad}:1: no gyroscope_random_walk")
    lines = imu_yaml.read_text().splitlines()
    zero = tmp_path / "zero.yaml"
    zero.write_text("\n".join(l if not l.startswith("accelerometer_noise_density") else
                              "accelerometer_noise_density: 0.0" for l in lines) + "\n")
    proc = cli(capsys, "calibrate-imu-camera", imported, *common, "--imu-noise-from", zero, "-o", tmp_path / "o3")
    assert_error(proc, f"{zero}:5: accelerometer_noise_density = 0.0 (0: not measured)")
    assert not list(tmp_path.glob("*o[123]*"))


def test_export_bag_replaces_a_file_whole_or_not_at_all(april, tmp_path, capsys, monkeypatch):
    """export-bag's OUT.bag is staged beside OUT like every output folder: an existing file needs
    --force, and an interrupted export leaves the earlier bag as it was."""
    seq, _, _, _ = april
    out = tmp_path / "out.bag"
    out.write_bytes(b"earlier")
    proc = cli(capsys, "export-bag", seq, "-o", out)
    assert_error(proc, f"{out}: exists (use --force to replace it)")
    calls = []
    image = bags.exporter._Messages.image

    def interrupted(self, *a):
        calls.append(1)
        if len(calls) == 30:
            raise KeyboardInterrupt
        return image(self, *a)

    monkeypatch.setattr(bags.exporter._Messages, "image", interrupted)
    assert cli(capsys, "export-bag", seq, "-o", out, "--force").returncode == 130
    assert out.read_bytes() == b"earlier" and not list(tmp_path.glob(".out.bag.staging-*"))
    monkeypatch.undo()
    cli(capsys, "export-bag", seq, "-o", out, "--force", check=0)
    with bags.open_bag(out) as b:
        assert b.topics["/cam0/image_raw"][1] == len(camera_frames(seq / "mav0", "cam0")[0])
