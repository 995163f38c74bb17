"""eurocalib imu-noise: Allan deviation against allantools, the fit against synthetic truth and
imu_utils' published ADIS16448 numbers, the static/gap/saturation checks, the outputs' specs."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
import yaml
from conftest import run_cli

AXES = ["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"]


@pytest.fixture(scope="module")
def static_30min(tmp_path_factory):
    """A 30 min imu_static log (seed 11) and its imu-noise output."""
    from eurocalib import synthetic

    root = tmp_path_factory.mktemp("imu_static")
    seq = root / "seq"
    synthetic.generate(seq, "imu_static", seed=11, duration=1800.0)
    out = root / "out"
    run_cli("imu-noise", seq, "-o", out, check=0)
    return seq, out


def _truth(seq):
    return {a["axis"]: a for a in yaml.safe_load((seq / "truth" / "truth.yaml").read_text())["imu0"]["per_axis"]}


def _csv_values(seq):
    return np.loadtxt(seq / "mav0" / "imu0" / "data.csv", delimiter=",", comments="#")


def test_allan_deviation_matches_allantools_at_our_taus(static_30min):
    allantools = pytest.importorskip("allantools")
    seq, out = static_30min
    report = json.loads((out / "report.json").read_text())
    data = _csv_values(seq)
    rate = report["recording"]["rate_hz"]
    for c, a in enumerate(report["per_axis"]):
        tau = np.asarray(a["allan"]["tau_s"])
        taus, adev, _, _ = allantools.oadev(data[:, c + 1], rate=rate, data_type="freq", taus=tau)
        np.testing.assert_allclose(taus, tau, rtol=1e-9, err_msg="allantools chose other taus")
        # Same estimator, same numbers: rounding only (the CSV's 9 decimals are read by both).
        np.testing.assert_allclose(a["allan"]["adev"], adev, rtol=1e-6, err_msg=a["axis"])


def test_same_numbers_whatever_the_thread_count(static_30min):
    from eurocalib import _core

    seq, out = static_30min
    csv = str(seq / "mav0" / "imu0" / "data.csv")
    options = [_core.ImuLogOptions(), _core.ImuLogOptions()]
    options[0].num_threads, options[1].num_threads = 1, 2
    one, two = (_core.imu_analyse_log(csv, o) for o in options)
    assert np.array_equal(one["allan"]["adev"], two["allan"]["adev"])
    report = json.loads((out / "report.json").read_text())  # written with the default, 1 thread
    assert np.array_equal(np.asarray(report["per_axis"][0]["allan"]["adev"]), np.asarray(two["allan"]["adev"])[:, 0])


def test_progress_sees_each_stage_in_order(static_30min):
    """analyse's progress callable gets the solvers' dict at each stage start (what the CLI's
    terminal display shows): reading and the Allan deviation, then one fit per axis."""
    from eurocalib import imu_noise

    seen = []
    imu_noise.analyse(static_30min[0], progress=seen.append)
    assert [p["stage"] for p in seen] == ["read and Allan deviation"] + [f"fit {a}" for a in imu_noise.AXES]
    assert [p["stage_index"] for p in seen] == list(range(7)) and all(p["num_stages"] == 7 for p in seen)


def test_fit_recovers_the_noise_of_a_synthetic_static_imu(static_30min):
    seq, out = static_30min
    report = json.loads((out / "report.json").read_text())
    truth = _truth(seq)
    assert [a["axis"] for a in report["per_axis"]] == AXES
    for a in report["per_axis"]:
        t = truth[a["axis"]]
        assert abs(a["noise_density"] / t["noise_density"] - 1) < 0.03, (a["axis"], a["noise_density"], t)
        # 30 min pins the white noise to a few 0.1 %; the stated std must cover the error.
        assert abs(a["noise_density"] - t["noise_density"]) < 4 * a["noise_density_std"] + 1e-3 * t["noise_density"]
        assert abs(a["random_walk"] - t["random_walk"]) < 3 * a["random_walk_std"], (a["axis"], a["random_walk"],
                                                                                       a["random_walk_std"], t)


def test_outputs_follow_their_specs(static_30min):
    import jsonschema

    from eurocalib.io import dataset
    from eurocalib.util import SPECS_DIR

    seq, out = static_30min
    report = json.loads((out / "report.json").read_text())
    jsonschema.validate(report, json.loads((SPECS_DIR / "schemas" / "imu_noise_report.schema.json").read_text()))
    truth = yaml.safe_load((seq / "truth" / "truth.yaml").read_text())
    jsonschema.validate(truth, json.loads((SPECS_DIR / "schemas" / "imu_static_truth.schema.json").read_text()))
    sensor_schema = json.loads((SPECS_DIR / "schemas" / "sensor_yaml.schema.json").read_text())
    written = yaml.safe_load((out / "mav0" / "imu0" / "sensor.yaml").read_text())
    jsonschema.validate(written, sensor_schema)
    s = dataset.read_sensor_yaml(str(out / "mav0" / "imu0" / "sensor.yaml"))
    keys = ["gyroscope_noise_density", "gyroscope_random_walk", "accelerometer_noise_density",
            "accelerometer_random_walk"]
    for k in keys:
        assert getattr(s.imu_noise, k) == pytest.approx(report["sensor_yaml"][k], rel=1e-12)
    # Per sensor the largest of its three axes.
    gyro = [a for a in report["per_axis"] if a["axis"].startswith("gyro")]
    assert s.imu_noise.gyroscope_noise_density == pytest.approx(max(a["noise_density"] for a in gyro), rel=1e-12)
    kalibr = yaml.safe_load((out / "imu.yaml").read_text())
    for k in keys:
        assert kalibr[k] == pytest.approx(report["sensor_yaml"][k], rel=1e-6)
    assert kalibr["update_rate"] == 200.0
    assert (out / "allan.png").stat().st_size > 10000 and (out / "report.html").is_file()
    assert report["status"] != "untrusted", report["status_reason"]  # 30 min may be short for K: a warning
    assert "no temperature column" in report["checks"]["temperature"]
    run_cli("validate", seq, check=0)


def test_for_calibration_writes_inflated_values_with_the_reason(static_30min, tmp_path):
    from eurocalib import imu_noise

    seq, out = static_30min
    run_cli("imu-noise", seq, "-o", tmp_path, "--for-calibration", "--no-plots", check=0)
    plain = json.loads((out / "report.json").read_text())["sensor_yaml"]
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["for_calibration"]["enabled"] and report["for_calibration"]["reason"]
    for k, f in imu_noise.INFLATION.items():
        assert report["sensor_yaml"][k] == pytest.approx(f * plain[k], rel=1e-12)
    text = (tmp_path / "mav0" / "imu0" / "sensor.yaml").read_text()
    assert "--for-calibration" in text and "because" in text


def test_calibrate_imu_camera_takes_the_noise_from_an_imu_noise_output(static_30min, shared_data):
    from eurocalib import camera_imu

    _, out = static_30min
    ds = shared_data / "euroc" / "imu_april"
    p = camera_imu.load_problem(ds, ds / "april_6x6.yaml", detections=ds / "detections",
                                intrinsics_from=shared_data / "euroc" / "V1_01_easy_excerpt", imu_noise_from=out)
    written = json.loads((out / "report.json").read_text())["sensor_yaml"]
    for k, v in p["noise"].items():
        assert v == pytest.approx(written[k], rel=1e-12)
    p = run_cli("calibrate-imu-camera", ds, "--target", ds / "april_6x6.yaml", "-o", out / "x",
                "--imu-noise-from", out / "nowhere")
    assert p.returncode == 1 and "nowhere" in p.stderr


def _rewrite(seq, dst, edit):
    """Copy seq to dst with data.csv rows changed by edit(values) -> values (t_ns kept)."""
    from eurocalib.io import dataset

    shutil.copytree(seq / "mav0", dst / "mav0")
    t = dataset.read_timed_table(str(seq / "mav0" / "imu0" / "data.csv"), "imu")
    t_ns, values = edit(np.asarray(t["t_ns"], dtype=np.int64), np.array(t["values"]))
    dataset.write_timed_table(str(dst / "mav0" / "imu0" / "data.csv"), "imu", t_ns, values)
    return dst


def test_a_tilt_change_is_not_static_and_names_the_line(static_30min, tmp_path):
    seq, _ = static_30min

    def tilt(t_ns, v):
        # At sample 180000 (line 180002) the IMU is turned by 0.5 deg about x within 0.5 s.
        k0, k1 = 180000, 180100
        angle = np.radians(0.5)
        rate = angle / ((k1 - k0) * 0.005)
        v[k0:k1, 0] += rate
        c, s = math.cos(angle), math.sin(angle)
        ay, az = v[k1:, 4].copy(), v[k1:, 5].copy()
        v[k1:, 4], v[k1:, 5] = c * ay - s * az, s * ay + c * az
        return t_ns, v

    d = _rewrite(seq, tmp_path / "tilted", tilt)
    p = run_cli("imu-noise", d, "-o", tmp_path / "out", "--no-plots")
    assert p.returncode == 1, p.stdout + p.stderr
    assert "not static" in p.stderr and "data.csv:180002" in p.stderr, p.stderr
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["status"] == "untrusted" and not report["checks"]["static"]["ok"]
    e = report["checks"]["static"]["events"][0]
    assert e["tilt_change_deg"] == pytest.approx(0.5, abs=0.05)
    assert "UNTRUSTED" in (tmp_path / "out" / "mav0" / "imu0" / "sensor.yaml").read_text()


def test_saturation_and_gaps_are_found_with_their_lines(static_30min, tmp_path):
    seq, _ = static_30min

    def clip(t_ns, v):
        v[5000:5010, 2] = v[:, 2].max() + 0.01  # gyro_z stuck at a rail for 10 samples from line 5002
        return t_ns, v

    d = _rewrite(seq, tmp_path / "clipped", clip)
    p = run_cli("imu-noise", d, "-o", tmp_path / "out1", "--no-plots")
    assert p.returncode == 1 and "data.csv:5002: gyro_z stays at" in p.stderr and "saturated" in p.stderr, p.stderr

    def drop(t_ns, v):
        keep = np.ones(len(t_ns), bool)
        keep[100000:100040] = False  # 0.2 s missing: a warning, the result stands
        return t_ns[keep], v[keep]

    d = _rewrite(seq, tmp_path / "gappy", drop)
    p = run_cli("imu-noise", d, "-o", tmp_path / "out2", "--no-plots", check=0)
    assert "data.csv:100002: 1 gap(s)" in p.stderr, p.stderr
    report = json.loads((tmp_path / "out2" / "report.json").read_text())
    assert report["status"] == "warning" and report["checks"]["gaps"]["first"][0]["missing_samples"] == 40


def test_too_short_for_the_random_walk_says_how_short(tmp_path):
    from eurocalib import synthetic

    synthetic.generate(tmp_path / "short", "imu_static", seed=12, duration=240.0)
    p = run_cli("imu-noise", tmp_path / "short", "-o", tmp_path / "out", "--no-plots", check=0)
    assert "too short for the random walk" in p.stderr and "would give +-25 %" in p.stderr, p.stderr
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["status"] == "warning"
    # The written random walk is an upper limit: value + 2 std of the chosen axis.
    gyro = [a for a in report["per_axis"] if a["axis"].startswith("gyro")]
    uppers = [a["random_walk"] + 2 * a["random_walk_std"] if a["random_walk_std"] > 0.5 * a["random_walk"]
              else a["random_walk"] for a in gyro]
    assert report["sensor_yaml"]["gyroscope_random_walk"] == pytest.approx(max(uppers), rel=1e-12)
    truth = _truth(tmp_path / "short")
    assert report["sensor_yaml"]["gyroscope_random_walk"] >= max(truth[a]["random_walk"] for a in AXES[:3])


def test_a_moving_recording_is_refused(shared_data, tmp_path):
    """EuRoC's imu_april: 72 s of a hand-held rig waved at a target."""
    p = run_cli("imu-noise", shared_data / "euroc" / "imu_april", "-o", tmp_path, "--no-plots")
    assert p.returncode == 1 and "not static" in p.stderr, p.stderr
    assert (tmp_path / "report.json").is_file()


def test_bad_input_names_the_file_and_line(tmp_path, shared_data):
    (tmp_path / "empty").mkdir()
    p = run_cli("imu-noise", tmp_path / "empty", "-o", tmp_path / "out")
    assert p.returncode == 1 and "mav0" in p.stderr and not (tmp_path / "out").exists()
    d = tmp_path / "ds" / "mav0" / "imu0"
    d.mkdir(parents=True)
    shutil.copy(shared_data / "euroc" / "V1_01_easy_excerpt" / "mav0" / "imu0" / "sensor.yaml", d)
    lines = ["#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
             "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"]
    lines += [f"{1403715000000000000 + 5000000 * i},0.001,0.002,0.003,0.1,0.2,9.8" for i in range(200)]
    lines[57] = lines[57].replace(",0.002,", ",x,")
    (d / "data.csv").write_text("\n".join(lines) + "\n")
    p = run_cli("imu-noise", tmp_path / "ds", "-o", tmp_path / "out")
    assert p.returncode == 1 and "data.csv:58:" in p.stderr and "Traceback" not in p.stderr, p.stderr
    p = run_cli("imu-noise", tmp_path / "ds", "-o", tmp_path / "out", "--imu", "imu9")
    assert p.returncode == 1 and "imu9" in p.stderr and "imu0" in p.stderr


def test_imu_utils_adis16448_curves_against_its_published_numbers(shared_data):
    """imu_utils' own ADIS16448 Allan curves (2 h at 200 Hz, its 16448.launch), fitted by our fit.

    imu_utils reads its fitted curve at tau = 1 s for `_n` and takes the curve's minimum for `_w`
    (bias instability, not the random walk sensor.yaml asks for). Our model at 1 s and its
    minimum must land near those; our N, free of the other terms at 1 s, below `_n`."""
    from eurocalib.imu_noise import allan_fit

    ref_dir = shared_data / "references" / "imu_utils_adis16448" / "data"
    ref = yaml.safe_load((ref_dir / "16448_imu_param.yaml").read_text().replace("%YAML:1.0", ""))
    tau = np.loadtxt(ref_dir / "data_16448_gyr_t.txt")
    dt, n = 0.005, int(120 * 60 / 0.005)
    for sensor, key, pre in (("gyr", "Gyr", "gyr"), ("acc", "Acc", "acc")):
        for ax in "xyz":
            adev = np.loadtxt(ref_dir / f"data_16448_{sensor}_{ax}.txt")
            if sensor == "gyr":
                adev = adev / (57.3 * 3600)  # imu_utils stores deg/h, converted with its own 57.3
            fit = allan_fit.fit_curve(tau, adev, np.floor(n / np.round(tau / dt)), dt=dt)
            published = ref[key][f"{ax}-axis"]
            at_1s = math.sqrt(allan_fit.model_avar(np.array([1.0]), fit["params"])[0])
            minimum = float(np.sqrt(allan_fit.model_avar(tau, fit["params"])).min())
            where = f"{sensor} {ax}: N {fit['noise_density']:.4g}, model at 1 s {at_1s:.4g}, _n {published[pre + '_n']:.4g}"
            assert abs(at_1s / published[pre + "_n"] - 1) < 0.16, where
            assert fit["noise_density"] < published[pre + "_n"], where
            assert abs(minimum / published[pre + "_w"] - 1) < 0.15, where + f", min {minimum:.4g} _w {published[pre + '_w']:.4g}"
            # `_w` is the floor of the curve, not a random walk: K is several times smaller there.
            assert fit["random_walk"] < 0.5 * published[pre + "_w"], where
            assert fit["chi2"] / fit["dof"] < 10, where
