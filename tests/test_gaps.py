"""Gaps in the streams and results that check themselves: the right answer with the gap reported,
or a refusal naming the cause, never exit 0 with a wrong answer.

Synthetic vicon_room / imu_april sequences (no images) with rows cut out of a copy (the input is
never modified): a 2 s IMU gap for align-groundtruth on the sequence the splitting was developed
on, a held-out one (other seed, duration, gap position; a short first segment that must be
dropped), a tracker dropout, a tracker that contradicts the fit, and a 1.5 s IMU gap for
calibrate-imu-camera.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from conftest import run_cli
from test_faults import tree_hash

# Tolerances on T_BS of a marker (tolerances.md uses 0.2 deg / 5 mm for compare; a synthetic
# Vicon sequence of 10-15 s lands far inside): the error must also lie within 3 reported sigmas.
MAX_ROTATION_ERROR_DEG = 0.05
MAX_TRANSLATION_ERROR_MM = 5.0


def _synth(tmp_path_factory, scenario, seed, duration, **kw):
    from eurocalib import synthetic

    seq = tmp_path_factory.mktemp(f"{scenario}_{seed}") / "seq"
    synthetic.generate(seq, scenario, seed=seed, duration=duration, images=False, **kw)
    return seq


def _cut(seq, dst, sensor, kind, start_s, length_s):
    """A copy of SEQ with the rows of SENSOR stamped in [start, start + length) s after the first
    IMU stamp removed. Returns (copy, first IMU stamp, line of the last row kept before the cut)."""
    from eurocalib import _core

    shutil.copytree(seq, dst)
    t0 = int(_core.read_timed_table(str(seq / "mav0" / "imu0" / "data.csv"), "imu")["t_ns"][0])
    t = _core.read_timed_table(str(seq / "mav0" / sensor / "data.csv"), kind)
    s = (t["t_ns"] - t0) * 1e-9
    cut = (s >= start_s) & (s < start_s + length_s)
    _core.write_timed_table(str(dst / "mav0" / sensor / "data.csv"), kind, t["t_ns"][~cut], t["values"][~cut])
    before = int(np.flatnonzero(cut)[0]) - 1
    return dst, t0, int(t["line"][before])


def _gravity(seq):
    from eurocalib import synthetic

    return str(float(np.linalg.norm(synthetic.read_truth(seq)["gravity_world"])))


def _align(data, out, check=None):
    return run_cli("align-groundtruth", data, "-o", out, "--sensor", "vicon0", "--gravity", _gravity(data),
                   "--no-plots", check=check)


def _assert_T_BS_right(rep, data):
    from eurocalib import _core, geometry

    T = np.asarray(rep["T_BS"])
    T_true = np.asarray(_core.read_sensor_yaml(str(data / "truth" / "mav0" / "vicon0" / "sensor.yaml")).T_BS)
    rot_err = geometry.rotation_difference_deg(T[:3, :3], T_true[:3, :3])
    dt_mm = (T[:3, 3] - T_true[:3, 3]) * 1e3
    assert rot_err < MAX_ROTATION_ERROR_DEG, rot_err
    assert rot_err < 3 * np.linalg.norm(rep["T_BS_rotation_std_deg"]), (rot_err, rep["T_BS_rotation_std_deg"])
    assert np.linalg.norm(dt_mm) < MAX_TRANSLATION_ERROR_MM, dt_mm
    assert np.all(np.abs(dt_mm) < 3 * np.asarray(rep["T_BS_translation_std_mm"])), (dt_mm, rep["T_BS_translation_std_mm"])


def _aligned_right(data, out):
    """align-groundtruth on DATA into OUT: exit 0 and T_BS right. Returns (process, report)."""
    proc = _align(data, out)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rep = json.loads((out / "report.json").read_text())
    _assert_T_BS_right(rep, data)
    return proc, rep


def _one_gap(rep, stream, length_s, line):
    found = [g for g in rep["gaps"] if g["stream"] == stream]
    assert len(found) == 1, rep["gaps"]
    assert abs(found[0]["length_s"] - length_s) < 0.02, found  # the cut plus about one period
    assert found[0]["line"] == line, found
    return found[0]


@pytest.fixture(scope="module")
def vicon_10s(tmp_path_factory):
    return _synth(tmp_path_factory, "vicon_room", seed=7, duration=10.0, time_offset=0.2)


def test_gap_rule_on_stamps_with_lines():
    from eurocalib.io import gaps

    t = np.arange(0, 2_000_000_000, 5_000_000, dtype=np.int64)  # 200 Hz, 2 s
    t = np.delete(t, np.r_[np.arange(50, 53), np.arange(200, 260)])  # 3 samples lost (kept), 0.3 s gap
    lines = np.arange(len(t)) + 2
    g = gaps.find("imu0", t, lines)
    assert len(g) == 1
    assert g[0]["start_ns"] == 199 * 5_000_000 and abs(g[0]["length_s"] - 0.305) < 1e-9
    assert g[0]["line"] == int(lines[np.flatnonzero(t == 199 * 5_000_000)[0]])
    assert gaps.warning(g[0], t0_ns=0).startswith("imu0 has a 0.305 s gap at t=0.995 s (data.csv line")


def test_imu_gap_of_2_s_gives_the_right_T_BS_with_the_gap_reported(vicon_10s, tmp_path):
    """Bridged by one IMU step, this gap gave a T_BS 12.6 deg / 1390 mm off with status ok."""
    before = tree_hash(vicon_10s)
    data, t0, line = _cut(vicon_10s, tmp_path / "gappy", "imu0", "imu", 4.0, 2.0)
    gappy = tree_hash(data)
    proc, rep = _aligned_right(data, tmp_path / "out")  # refusing would be allowed; a wrong T_BS not
    assert tree_hash(vicon_10s) == before and tree_hash(data) == gappy  # inputs never modified
    g = _one_gap(rep, "imu0", 2.0, line)
    assert rep["status"] == "warning"
    assert f"imu0 has a {g['length_s']:.3f} s gap at t=" in proc.stdout and f"(data.csv line {line})" in proc.stdout
    segs = rep["groundtruth"]["segments"]
    assert [s["used"] for s in segs] == [True, True]
    assert segs[0]["last_ns"] == g["start_ns"]
    # No state inside the gap.
    from eurocalib import _core

    st = _core.read_timed_table(str(tmp_path / "out/mav0/state_groundtruth_estimate0/data.csv"), "groundtruth")["t_ns"]
    inside = (st > g["start_ns"]) & (st < g["start_ns"] + int(g["length_s"] * 1e9))
    assert not inside.any() and len(st) == rep["groundtruth"]["num_states"]


def test_held_out_imu_gap_with_a_short_first_segment(tmp_path_factory, tmp_path):
    """Another seed, duration and gap position, not used while developing: a 2.5 s gap 1.1 s
    after the start leaves a first segment too short to use, which is dropped and named."""
    seq = _synth(tmp_path_factory, "vicon_room", seed=31, duration=14.0, time_offset=-0.15)
    data, t0, line = _cut(seq, tmp_path / "gappy", "imu0", "imu", 1.1, 2.5)
    proc, rep = _aligned_right(data, tmp_path / "out")
    _one_gap(rep, "imu0", 2.5, line)
    segs = rep["groundtruth"]["segments"]
    assert [s["used"] for s in segs] == [False, True], segs
    assert "was dropped (no ground truth there)" in proc.stdout
    assert rep["groundtruth"]["first_ns"] == segs[1]["first_ns"]


def test_tracker_dropout_is_bridged_and_reported(vicon_10s, tmp_path):
    data, t0, line = _cut(vicon_10s, tmp_path / "dropout", "vicon0", "pose", 5.0, 1.0)
    proc, rep = _aligned_right(data, tmp_path / "out")
    _one_gap(rep, "vicon0", 1.0, line)
    assert "a tracker dropout, bridged by the IMU" in proc.stdout
    assert [s["used"] for s in rep["groundtruth"]["segments"]] == [True]  # no split for a dropout


def test_tracker_that_contradicts_the_fit_is_untrusted_and_says_so_in_its_files(vicon_10s, tmp_path):
    """The marker moves 30 cm on its body for 3 s (a re-seated marker): no T_BS explains both
    parts, so the residuals cannot be the tracker noise."""
    from eurocalib import _core

    data = tmp_path / "moved"
    shutil.copytree(vicon_10s, data)
    t = _core.read_timed_table(str(data / "mav0/vicon0/data.csv"), "pose")
    s = (t["t_ns"] - t["t_ns"][0]) * 1e-9
    v = t["values"].copy()
    v[(s > 4.0) & (s < 7.0), 0] += 0.3
    _core.write_timed_table(str(data / "mav0/vicon0/data.csv"), "pose", t["t_ns"], v)
    proc = _align(data, tmp_path / "out", check=1)
    assert "Traceback" not in proc.stderr
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["status"] == "untrusted"
    assert any("tracker" in r and ("noise" in r or "outliers" in r) for r in rep["status_reason"]), rep["status_reason"]
    assert rep["trust"]["tracker_position_rms_per_axis_mm"] > 10 or rep["trust"]["outlier_fraction"] > 0.1
    comment = _core.read_sensor_yaml(str(tmp_path / "out/mav0/vicon0/sensor.yaml")).comment
    assert comment.startswith("UNTRUSTED"), comment


def test_calibrate_imu_camera_reports_an_imu_gap(tmp_path_factory, tmp_path):
    """imu_april (no images; detections from the truth corners) with 1.5 s of IMU cut: the gap is
    in report.json and printed as a warning, and T_BS stays within the compare tolerances."""
    from eurocalib import _core, geometry, synthetic

    seq = _synth(tmp_path_factory, "imu_april", seed=23, duration=8.0)
    det = synthetic.noisy_detections(seq, tmp_path / "det", ["cam0"], sigma_px=0.2, seed=23, camera_folders=True)
    data, t0, line = _cut(seq, tmp_path / "gappy", "imu0", "imu", 3.0, 1.5)
    proc = run_cli("calibrate-imu-camera", data, "--target", data / "target.yaml", "--detections", det,
                   "--cameras", "cam0", "-o", tmp_path / "out", "--no-plots")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    g = _one_gap(rep, "imu0", 1.5, line)
    assert rep["status"] == "warning"
    assert f"imu0 has a {g['length_s']:.3f} s gap" in proc.stderr
    T = np.asarray(rep["cameras"][0]["T_BS"])
    T_true = np.asarray(_core.read_sensor_yaml(str(data / "truth/mav0/cam0/sensor.yaml")).T_BS)
    assert geometry.rotation_difference_deg(T[:3, :3], T_true[:3, :3]) < 0.2  # tolerances.md rotation_deg
    assert np.linalg.norm(T[:3, 3] - T_true[:3, 3]) * 1e3 < 5.0  # tolerances.md translation_mm


def test_validate_lists_gaps_as_warnings(vicon_10s, tmp_path):
    data, t0, line = _cut(vicon_10s, tmp_path / "gappy", "imu0", "imu", 4.0, 2.0)
    run_cli("validate", data, "-o", tmp_path / "v", check=0)
    rep = json.loads((tmp_path / "v" / "report.json").read_text())
    w = [i for i in rep["warnings"] if "gaps longer than" in i["message"]]
    assert len(w) == 1 and w[0]["path"].endswith("imu0/data.csv") and w[0]["line"] == line, rep["warnings"]
    assert rep["valid"]


def test_imu_with_no_usable_stretch_between_gaps_is_refused_naming_a_gap(vicon_10s, tmp_path):
    """Gaps every 1.5 s: no segment is long enough; exit 1 naming the longest gap, no output."""
    data, _, _ = _cut(vicon_10s, tmp_path / "a", "imu0", "imu", 1.5, 1.5)
    data, _, _ = _cut(data, tmp_path / "b", "imu0", "imu", 4.5, 1.5)
    data, _, line = _cut(data, tmp_path / "c", "imu0", "imu", 7.5, 1.5)
    proc = _align(data, tmp_path / "out", check=1)
    assert "Traceback" not in proc.stderr
    assert "no stretch between gaps" in proc.stderr and "imu0 has a 1.50" in proc.stderr, proc.stderr
    assert "data.csv line" in proc.stderr
    assert not (tmp_path / "out").exists()
