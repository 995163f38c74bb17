"""A bag where a command takes DATASET (eurocalib.io.sources): the same files, frames, detections and
intrinsics as import-bag followed by the command on the folder."""

from __future__ import annotations

import numpy as np
import pytest
from bag_fixtures import Factory, camera_frames, euroc_messages, synth_sequence, write_bag

from eurocalib import cameras as camera_calibration
from eurocalib import detection
from eurocalib.io import bags, sources
from eurocalib.io.dataset import read_sensor_yaml, write_detections_csv


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """(synthetic imu_april 3 s, a ROS 1 bag of it with receive times 1-9 ms after the stamps,
    the bag imported)."""
    root = tmp_path_factory.mktemp("bag_sources")
    seq = synth_sequence(tmp_path_factory, "imu_april", 3)
    f = Factory(ros2=False)
    bag = write_bag(root / "rec.bag", "ros1", f, euroc_messages(f, seq / "mav0", np.random.default_rng(21)))
    imported = root / "imported"
    bags.import_bag(bag, imported, show_progress=False)
    return seq, bag, imported


def test_bag_input_gives_the_imported_files_and_frames(recorded):
    seq, bag, imported = recorded
    with sources.open_input(bag, show_progress=False) as src:
        tmp = src.mav0
        assert src.kind == "bag" and src.cameras() == ["cam0", "cam1"]
        assert sorted(p.name for p in src.mav0.iterdir()) == ["cam0", "cam1", "imu0"]
        # Non-image sensors: the imported files, byte for byte; cameras: sensor.yaml only.
        for name in ("imu0/data.csv", "imu0/sensor.yaml", "cam0/sensor.yaml"):
            a = (src.mav0 / name).read_text().replace(str(src.mav0), "")
            assert a == (imported / "mav0" / name).read_text(), name
        assert not (src.mav0 / "cam0" / "data.csv").exists() and not (src.mav0 / "cam0" / "data").exists()
        ds = src.dataset()
        assert ds.sensor("cam0").resolution == [752, 480] and len(ds.read_table("imu0")["t_ns"]) == 601
        t, imgs = camera_frames(imported / "mav0", "cam0")
        got = list(src.frames("cam0", jobs=2))
        assert [g[0] for g in got] == t.tolist() == src.frame_stamps("cam0").tolist()
        assert all(np.array_equal(a, g[1]) and g[1].flags.writeable for a, g in zip(imgs, got))
    assert not tmp.exists(), "the temporary folder must go with the input"


def test_temporary_folder_goes_on_an_exception(recorded):
    _, bag, _ = recorded
    with pytest.raises(RuntimeError):
        with sources.open_input(bag, show_progress=False) as src:
            tmp = src.mav0
            raise RuntimeError("a command failed")
    assert not tmp.exists()


def test_dataset_input_frames_are_the_pngs(recorded):
    seq, _, _ = recorded
    with sources.open_input(seq) as src:
        assert src.kind == "dataset" and src.cameras() == ["cam0", "cam1"] and src.mav0 == seq / "mav0"
        t, imgs = camera_frames(seq / "mav0", "cam1")
        got = list(src.frames("cam1"))
        assert [g[0] for g in got] == t.tolist() and all(np.array_equal(a, g[1]) for a, g in zip(imgs, got))


def test_detections_and_intrinsics_from_the_bag_equal_those_of_the_imported_folder(recorded, tmp_path):
    """Detecting on frames streamed from the bag writes the same detections.csv as detecting on
    the imported PNGs, and calibrate-cameras' solve on either gives the same intrinsics."""
    seq, bag, imported = recorded
    target = detection.read_target(seq / "target.yaml")
    options = detection.make_options(jobs=2)
    obs_bag = {}
    with sources.open_input(bag, show_progress=False) as src:
        for cam in src.cameras():
            r = detection.detect_frames(src.frames(cam), target, options)
            write_detections_csv(str(tmp_path / f"bag_{cam}.csv"), r["t_ns"], r["corner_id"], r["uv"])
            w, h = src.dataset().sensor(cam).resolution
            obs_bag[cam] = dict(width=w, height=h, t_ns=r["t_ns"], corner_id=r["corner_id"], uv=r["uv"])
            assert len(r["t_ns"]) > 1000, f"{cam}: the target must be seen for the comparison to mean something"
            assert [f["t_ns"] for f in r["frames"]] == src.frame_stamps(cam).tolist()
    with sources.open_input(imported) as src:
        obs_dir = detection.detect_cameras(src, target, ["cam0", "cam1"], options)  # detect_camera, on the PNGs
    for cam, r in obs_dir.items():
        write_detections_csv(str(tmp_path / f"dir_{cam}.csv"), r["t_ns"], r["corner_id"], r["uv"])
        assert (tmp_path / f"bag_{cam}.csv").read_bytes() == (tmp_path / f"dir_{cam}.csv").read_bytes()
        assert (r["width"], r["height"]) == (obs_bag[cam]["width"], obs_bag[cam]["height"])

    res_bag = camera_calibration.calibrate(obs_bag, target)
    res_dir = camera_calibration.calibrate(obs_dir, target)
    for a, b in zip(res_bag.cameras, res_dir.cameras):
        assert np.array_equal(a["params"], b["params"])
    truth_fu = read_sensor_yaml(str(seq / "truth" / "mav0" / "cam0" / "sensor.yaml")).intrinsics[0]
    assert res_bag.cameras[0]["params"][0] == pytest.approx(truth_fu, rel=0.01)  # and it is a calibration
