"""Every shipped EuRoC file parses through the Python API, and writes round-trip losslessly."""

from __future__ import annotations

import numpy as np
import pytest

import eurocalib
from eurocalib.errors import InputError
from eurocalib.io import dataset as io


def test_every_shipped_file_parses(shared_data):
    euroc = shared_data / "euroc"
    n = 0
    for yaml_path in sorted(euroc.rglob("sensor.yaml")):
        s = io.read_sensor_yaml(str(yaml_path))
        assert s.T_BS.shape == (4, 4)
        csv = yaml_path.parent / "data.csv"
        if csv.is_file():
            kind = io.CSV_KIND_OF_SENSOR_TYPE[s.sensor_type]
            t = io.read_timed_table(str(csv), kind)
            assert t["t_ns"].dtype == np.int64 and len(t["t_ns"]) == t["values"].shape[0] > 0
            n += 1
    for csv in sorted((euroc / "format_samples").glob("*.csv")):
        d = io.read_camera_csv(str(csv))
        assert d["filename"][0].endswith(".png") and d["t_ns"][0] > 1.4e18
        n += 1
    for det in sorted(euroc.rglob("detections.csv")):
        d = io.read_detections_csv(str(det))
        assert d["uv"].shape == (len(d["t_ns"]), 2)
        n += 1
    for target in sorted(euroc.rglob("april_6x6.yaml")):
        t = io.read_target_yaml(str(target))
        assert t.num_points() == 144 and t.points().shape == (144, 3)
        n += 1
    assert n >= 14


def test_dataset_api(shared_data, tmp_path):
    ds = eurocalib.open_dataset(shared_data / "euroc" / "V1_01_easy_excerpt")
    assert ds.sensor_names() == ["cam0", "cam1", "imu0", "state_groundtruth_estimate0"]
    assert ds.sensor_names("camera") == ["cam0", "cam1"]
    cam0 = ds.sensor("cam0")
    assert cam0.intrinsics == [458.654, 457.296, 367.215, 248.375]
    assert list(cam0.resolution) == [752, 480]
    imu = ds.read_table("imu0")
    assert imu["values"].shape[1] == 6
    assert imu["t_ns"][0] == 1403715273262142976  # exact: int64 end to end
    with pytest.raises(InputError, match="no such file"):
        ds.sensor("cam7")
    # mav0 itself opens the same dataset
    assert eurocalib.open_dataset(ds.mav0).sensor_names() == ds.sensor_names()


def test_write_then_read_keeps_values_and_is_atomic(shared_data, tmp_path):
    src = shared_data / "euroc" / "V2_03_difficult" / "mav0" / "vicon0"
    s = io.read_sensor_yaml(str(src / "sensor.yaml"))
    s.time_offset_s = -0.2015
    out = tmp_path / "mav0" / "vicon0"
    io.write_sensor_yaml(str(out / "sensor.yaml"), s)
    back = io.read_sensor_yaml(str(out / "sensor.yaml"))
    assert np.array_equal(back.T_BS, s.T_BS) and back.time_offset_s == -0.2015
    t = io.read_timed_table(str(src / "data.csv"), "pose")
    io.write_timed_table(str(out / "data.csv"), "pose", t["t_ns"], t["values"])
    t2 = io.read_timed_table(str(out / "data.csv"), "pose")
    assert np.array_equal(t["t_ns"], t2["t_ns"]) and np.array_equal(t["values"], t2["values"])
    assert sorted(p.name for p in out.iterdir()) == ["data.csv", "sensor.yaml"]  # no temp files left


def test_errors_name_file_and_line(tmp_path):
    p = tmp_path / "data.csv"
    p.write_text("#timestamp [ns],w_RS_S_x,w_RS_S_y,w_RS_S_z,a_RS_S_x,a_RS_S_y,a_RS_S_z\n1,0,0,0,0,0,x\n")
    with pytest.raises(InputError, match=r"data\.csv:2: column 'a_RS_S_z': 'x' is not a finite number"):
        io.read_timed_table(str(p), "imu")
    with pytest.raises(InputError, match="cannot open file"):
        io.read_sensor_yaml(str(tmp_path / "missing.yaml"))


def test_detections_are_found_by_one_rule(tmp_path):
    """detect's layout DIR/<cam>/, then DIR/mav0/<cam>/; without DIR the dataset's mav0/<cam>/."""
    from eurocalib.detection import locate_detections

    ours, in_mav0, ds = tmp_path / "det", tmp_path / "kept", tmp_path / "ds" / "mav0"
    for p in (ours / "cam0", in_mav0 / "mav0" / "cam0", ds / "cam0"):
        p.mkdir(parents=True)
        (p / "detections.csv").write_text("#timestamp [ns],corner_id,u [px],v [px]\n")
    assert locate_detections(ours, "cam0") == ours / "cam0" / "detections.csv"
    assert locate_detections(in_mav0, "cam0") == in_mav0 / "mav0" / "cam0" / "detections.csv"
    assert locate_detections(None, "cam0", dataset_mav0=ds) == ds / "cam0" / "detections.csv"
    (ours / "mav0" / "cam0").mkdir(parents=True)
    (ours / "mav0" / "cam0" / "detections.csv").write_text("")
    assert locate_detections(ours, "cam0") == ours / "cam0" / "detections.csv", "detect's own layout first"
    assert locate_detections(ours, "cam0", dataset_mav0=ds).parent == ours / "cam0", "DIR wins over the dataset"
    with pytest.raises(InputError) as e:
        locate_detections(ours, "cam1")
    assert str(ours / "cam1" / "detections.csv") in str(e.value)
    assert str(ours / "mav0" / "cam1" / "detections.csv") in str(e.value)
    with pytest.raises(InputError, match=r"ds/mav0/cam1/detections\.csv: no such file"):
        locate_detections(None, "cam1", dataset_mav0=ds)
