"""Bad bags and bad requests: a clear error naming the bag and the topic, exit 1, no traceback,
and nothing left at the output (not even a staging folder)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from bag_fixtures import IMAGE, IMU, Factory, cli, write_bag
from conftest import run_cli

from eurocalib.errors import InputError
from eurocalib.io import bags
from eurocalib.io.validation import validate_dataset

T0 = 1_500_000_000_000_000_000


def small_messages(f: Factory, n_frames=20, n_imu=200, encoding="mono8", bad_from=None, stamp0=T0):
    """A 20 Hz camera (64 x 48 noise images) and a 200 Hz IMU; frames from BAD_FROM on carry
    ENCODING 32FC1."""
    rng = np.random.default_rng(1)
    msgs = []
    for k in range(n_frames):
        t = stamp0 + k * 50_000_000
        img = rng.integers(0, 256, (48, 64), dtype=np.uint8)
        enc = "32FC1" if bad_from is not None and k >= bad_from else encoding
        msgs.append(("/cam0/image_raw", IMAGE, t + 2_000_000, f.image(t, img, enc, width=64, height=48, step=64)))
    for k in range(n_imu):
        t = stamp0 + k * 5_000_000
        msgs.append(("/imu0", IMU, t + 1_000_000, f.imu(t, rng.normal(size=6))))
    return msgs


def assert_clean_failure(proc, out: Path, *needles):
    assert proc.returncode == 1, f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    assert "Traceback" not in proc.stderr, proc.stderr
    for n in needles:
        assert str(n) in proc.stderr, f"{n!r} not in:\n{proc.stderr}"
    assert not out.exists(), f"{out} was left behind"
    assert not list(out.parent.glob(f".{out.name}.staging-*")), "a staging folder was left behind"


@pytest.fixture
def ros1_bag(tmp_path):
    f = Factory(ros2=False)
    return write_bag(tmp_path / "ok.bag", "ros1", f, small_messages(f, n_frames=60))


@pytest.mark.parametrize("fmt", ["ros1", "mcap", "sqlite3"])
def test_truncated_bag(fmt, tmp_path, capsys):
    f = Factory(ros2=fmt != "ros1")
    bag = write_bag(tmp_path / ("rec.bag" if fmt == "ros1" else "rec"), fmt, f, small_messages(f, n_frames=60))
    data = bag if fmt == "ros1" else next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))
    raw = data.read_bytes()
    data.write_bytes(raw[: len(raw) * 6 // 10])
    out = tmp_path / "ds"
    proc = cli(capsys, "import-bag", bag, "-o", out)
    assert_clean_failure(proc, out, bag)


def test_not_a_bag(tmp_path, capsys):
    bag = tmp_path / "junk.bag"
    bag.write_bytes(b"this is not a bag\n" * 100)
    out = tmp_path / "ds"
    assert_clean_failure(run_cli("import-bag", bag, "-o", out), out, bag, "cannot open the bag")  # a real process
    folder = tmp_path / "folder"
    folder.mkdir()
    assert_clean_failure(cli(capsys, "import-bag", folder, "-o", out), out, folder, "metadata.yaml")
    assert_clean_failure(cli(capsys, "import-bag", tmp_path / "missing.bag", "-o", out), out, "missing.bag")


def test_unknown_encoding_midway_leaves_nothing(tmp_path, capsys):
    """32FC1 from frame 40 on: the error names the bag, the topic, the stamp and the encoding;
    the 40 PNGs already written vanish with the staging folder."""
    f = Factory(ros2=False)
    bag = write_bag(tmp_path / "rec.bag", "ros1", f, small_messages(f, n_frames=60, bad_from=40))
    out = tmp_path / "ds"
    proc = cli(capsys, "import-bag", bag, "-o", out, "--jobs", "2")
    assert_clean_failure(proc, out, bag, "/cam0/image_raw", "32FC1", f"{T0 + 40 * 50_000_000} ns")


def test_topic_that_does_not_exist(ros1_bag, tmp_path, capsys):
    out = tmp_path / "ds"
    proc = cli(capsys, "import-bag", ros1_bag, "-o", out, "--topic", "/cam9/image_raw=cam0")
    assert_clean_failure(proc, out, ros1_bag, "no topic /cam9/image_raw", "/cam0/image_raw, /imu0")


@pytest.mark.parametrize("mapping, needle", [
    ("/imu0=gyro0", "names no sensor kind"),
    ("/imu0", "expected TOPIC=SENSOR"),
    ("/imu0=cam0", "(sensor_type imu) but cam0 names sensor_type camera (expected imuN"),
])
def test_bad_topic_mapping(ros1_bag, tmp_path, mapping, needle, capsys):
    out = tmp_path / "ds"
    proc = cli(capsys, "import-bag", ros1_bag, "-o", out, "--topic", mapping)
    assert_clean_failure(proc, out, needle)


def test_a_mapping_reads_only_the_named_topics(ros1_bag, tmp_path, capsys):
    out = tmp_path / "ds"
    proc = cli(capsys, "import-bag", ros1_bag, "-o", out, "--topic", "/imu0=imu3", check=0)
    assert "/cam0/image_raw" in proc.stdout and "not named by --topic" in proc.stdout
    assert sorted(p.name for p in (out / "mav0").iterdir()) == ["imu3"]
    assert validate_dataset(out).ok


def test_default_mapping_reads_a_camera_once(tmp_path):
    """image_transport records T and T/compressed: the default mapping takes the raw topic only;
    a compressed topic without its raw one is a camera of its own."""
    import cv2

    f = Factory(ros2=False)
    msgs = small_messages(f)
    frames = [m for m in msgs if m[0] == "/cam0/image_raw"]
    for topic in ("/cam0/image_raw/compressed", "/left/compressed"):
        for _, _, t_recv, m in frames:
            png = cv2.imencode(".png", m.data.reshape(48, 64))[1].tobytes()
            msgs.append((topic, "sensor_msgs/msg/CompressedImage", t_recv, f.compressed(
                m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, png, "png")))
    bag = write_bag(tmp_path / "rec.bag", "ros1", f, msgs)
    with bags.open_bag(bag) as b:
        streams, skipped = bags.plan_streams(b)
    assert {s.topic: s.sensor for s in streams} == {"/cam0/image_raw": "cam0", "/left/compressed": "cam1",
                                                    "/imu0": "imu0"}
    assert skipped == [{"topic": "/cam0/image_raw/compressed", "msgtype": "sensor_msgs/msg/CompressedImage",
                        "reason": "image_transport copy of /cam0/image_raw"}]


def test_unset_header_stamps_ask_for_receive_times(tmp_path, capsys):
    f = Factory(ros2=True)
    msgs = [(topic, typ, t_recv, m) for topic, typ, t_recv, m in small_messages(f, stamp0=0)]
    bag = write_bag(tmp_path / "rec", "sqlite3", f, msgs)
    out = tmp_path / "ds"
    proc = cli(capsys, "import-bag", bag, "-o", out)
    assert_clean_failure(proc, out, bag, "header stamp 0", "--stamps receive")
    cli(capsys, "import-bag", bag, "-o", out, "--stamps", "receive", check=0)
    assert validate_dataset(out).ok


def test_existing_output_is_refused_unless_forced(ros1_bag, tmp_path, capsys):
    out = tmp_path / "ds"
    out.mkdir()
    (out / "precious.txt").write_text("keep")
    proc = cli(capsys, "import-bag", ros1_bag, "-o", out)
    assert proc.returncode == 1 and "not empty" in proc.stderr and "--force" in proc.stderr
    assert (out / "precious.txt").read_text() == "keep"
    cli(capsys, "import-bag", ros1_bag, "-o", out, "--force", check=0)
    assert not (out / "precious.txt").exists() and validate_dataset(out).ok
    # An empty folder is fine without --force.
    empty = tmp_path / "empty"
    empty.mkdir()
    cli(capsys, "import-bag", ros1_bag, "-o", empty, check=0)


def test_output_may_not_replace_the_bag(ros1_bag):
    with pytest.raises(InputError, match="contains the input"):
        bags.import_bag(ros1_bag, ros1_bag.parent, force=True, show_progress=False)
    assert ros1_bag.is_file()


def test_repeated_stamps_keep_the_first_message(tmp_path):
    f = Factory(ros2=False)
    msgs = small_messages(f)
    first = [m for m in msgs if m[0] == "/imu0"][5]
    dup = ("/imu0", IMU, first[2] + 100, f.imu(first[3].header.stamp.sec * 10**9 + first[3].header.stamp.nanosec,
                                               np.full(6, 99.0)))
    frame = [m for m in msgs if m[0] == "/cam0/image_raw"][3]
    dup_frame = ("/cam0/image_raw", IMAGE, frame[2] + 100, frame[3])
    bag = write_bag(tmp_path / "rec.bag", "ros1", f, msgs + [dup, dup_frame])
    report = bags.import_bag(bag, tmp_path / "ds", show_progress=False)
    assert report["sensors"]["imu0"]["repeated_stamps_dropped"] == 1
    assert report["sensors"]["cam0"]["repeated_stamps_dropped"] == 1
    assert report["sensors"]["imu0"]["rows"] == 200 and report["sensors"]["cam0"]["rows"] == 20
    from bag_fixtures import table

    _, v = table(tmp_path / "ds" / "mav0", "imu0", "imu")
    assert not np.any(v == 99.0)
    assert validate_dataset(tmp_path / "ds").ok


def test_export_with_a_missing_image_leaves_no_bag(tmp_path, ros1_bag, capsys):
    ds = tmp_path / "ds"
    bags.import_bag(ros1_bag, ds, show_progress=False)
    victim = sorted((ds / "mav0" / "cam0" / "data").iterdir())[7]
    victim.unlink()
    out = tmp_path / "out.bag"
    proc = cli(capsys, "export-bag", ds, "-o", out)
    assert_clean_failure(proc, out, victim, "missing")
    for bad, ros2, needle in ((tmp_path / "x.mcap", False, "ending in .bag"),
                              (tmp_path / "x.bag", True, "taken for ROS 1"),
                              (tmp_path / "x.mcap", True, "taken for one bare storage file"),
                              (tmp_path / "x.db3", True, "taken for one bare storage file")):
        proc = cli(capsys, "export-bag", ds, "-o", bad, *(["--ros2"] if ros2 else []))
        assert_clean_failure(proc, bad, needle)
        assert not bad.exists()


def test_bag_options_on_a_dataset_folder(tmp_path, ros1_bag):
    from eurocalib.io import sources

    ds = tmp_path / "ds"
    bags.import_bag(ros1_bag, ds, show_progress=False)
    with pytest.raises(InputError, match="bags only"):
        sources.open_input(ds, topics={"/imu0": "imu0"})
    with pytest.raises(InputError, match="bags only"):
        sources.open_input(ds, stamps="receive")


@pytest.mark.parametrize("jobs", [1, 2])
def test_an_interrupt_midway_leaves_nothing(ros1_bag, tmp_path, monkeypatch, jobs):
    """Ctrl-C while PNGs are being written (simulated on the 10th frame, in a worker thread
    when jobs > 1): the interrupt comes through and no output or staging folder is left."""
    calls = []
    encode = bags.encode_png

    def interrupted(grey):
        calls.append(1)
        if len(calls) == 10:
            raise KeyboardInterrupt
        return encode(grey)

    monkeypatch.setattr(bags.importer, "encode_png", interrupted)
    out = tmp_path / "ds"
    with pytest.raises(KeyboardInterrupt):
        bags.import_bag(ros1_bag, out, jobs=jobs, show_progress=False)
    assert not out.exists() and not list(tmp_path.glob(".ds.staging-*"))
