"""eurocalib synth: every scenario validates, the truth sits outside mav0 and matches the data.

These tests check the generator without any of our solvers: OpenCV's own decoder and corner
refinement, and the analytic trajectory, are the references.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from conftest import run_cli


def _generate(tmp_path, scenario, **kw):
    from eurocalib import synthetic

    out = tmp_path / scenario
    summary = synthetic.generate(out, scenario, **kw)
    return out, summary


@pytest.mark.parametrize(
    "scenario, kw",
    [
        ("cam_april", dict(duration=0.6, supersampling=2)),
        ("cam_checkerboard", dict(duration=0.6, supersampling=2, cameras=1)),
        ("imu_april", dict(duration=0.6, supersampling=2)),
        ("vicon_room", dict(duration=2.0)),
        ("machine_hall", dict(duration=2.0)),
    ],
)
def test_every_scenario_validates_and_keeps_the_truth_apart(tmp_path, scenario, kw):
    import json

    import jsonschema

    from eurocalib.util import SPECS_DIR

    out, s = _generate(tmp_path, scenario, seed=3, **kw)
    run_cli("validate", out, check=0)
    truth = yaml.safe_load((out / "truth" / "truth.yaml").read_text())
    jsonschema.validate(truth, json.loads((SPECS_DIR / "schemas" / "truth.schema.json").read_text()))
    sensor_schema = json.loads((SPECS_DIR / "schemas" / "sensor_yaml.schema.json").read_text())
    for f in (out / "truth" / "mav0").rglob("sensor.yaml"):
        jsonschema.validate(yaml.safe_load(f.read_text()), sensor_schema)
    assert truth["scenario"] == scenario and truth["seed"] == 3
    # Nothing of the truth under mav0: no intrinsics, no time offsets, identity placeholders.
    for f in (out / "mav0").rglob("sensor.yaml"):
        y = yaml.safe_load(f.read_text())
        assert "intrinsics" not in y and "time_offset_s" not in y, f
        assert np.allclose(np.reshape(y["T_BS"]["data"], (4, 4)), np.eye(4)), f
    assert not list((out / "mav0").rglob("truth*"))
    for cam in range(s.num_cameras):
        t = yaml.safe_load((out / "truth" / "mav0" / f"cam{cam}" / "sensor.yaml").read_text())
        assert t["resolution"] == [752, 480] and t["rate_hz"] == 20.0
        assert 450 < t["intrinsics"][0] < 466 and -0.3 < t["distortion_coefficients"][0] < -0.26
    if scenario == "imu_april":
        assert truth["cameras"]["cam0"]["time_offset_s"] == 0.004
        cam0 = yaml.safe_load((out / "truth/mav0/cam0/sensor.yaml").read_text())
        cam1 = yaml.safe_load((out / "truth/mav0/cam1/sensor.yaml").read_text())
        baseline = np.linalg.norm(np.reshape(cam0["T_BS"]["data"], (4, 4))[:3, 3]
                                  - np.reshape(cam1["T_BS"]["data"], (4, 4))[:3, 3])
        assert abs(baseline - 0.11) < 0.01
    if scenario in ("vicon_room", "machine_hall"):
        name = "vicon0" if scenario == "vicon_room" else "leica0"
        t = yaml.safe_load((out / "truth" / "mav0" / name / "sensor.yaml").read_text())
        assert t["time_offset_s"] == 0.2
        assert (out / "truth/mav0/state_groundtruth_estimate0/data.csv").is_file()


def test_the_python_scenario_list_is_the_generators():
    from eurocalib import _core, synthetic

    # imu_static has its own streaming writer (imu_static.h), after the generator's scenarios.
    assert synthetic.SCENARIOS == tuple(_core.synth_scenarios()) + ("imu_static",)


def test_cli_synth_with_preview_and_bad_options(tmp_path):
    out = tmp_path / "seq"
    run_cli("synth", out, "--scenario", "cam_april", "--duration", "0.5", "--supersampling", "1",
            "--preview", check=0)
    assert (out / "preview.png").stat().st_size > 10000
    p = run_cli("synth", tmp_path / "x", "--scenario", "vicon_room", "--cameras", "2")
    assert p.returncode == 1 and "no target" in p.stderr
    p = run_cli("synth", tmp_path / "y", "--scenario", "vicon_room", "--time-offset", "0.8")
    assert p.returncode == 1 and "0.5" in p.stderr
    p = run_cli("synth", tmp_path / "z", "--scenario", "nope")
    assert p.returncode == 2
    # An earlier output is replaced whole with --force only (no stale frames); any other
    # non-empty folder is refused too.
    before = len(list((out / "mav0/cam0/data").glob("*.png")))
    p = run_cli("synth", out, "--scenario", "cam_april", "--duration", "0.3", "--supersampling", "1")
    assert p.returncode == 1 and "use --force" in p.stderr
    run_cli("synth", out, "--scenario", "cam_april", "--duration", "0.3", "--supersampling", "1", "--force", check=0)
    listed = len((out / "mav0/cam0/data.csv").read_text().splitlines()) - 1
    assert len(list((out / "mav0/cam0/data").glob("*.png"))) == listed < before
    assert not (out / "preview.png").exists()
    foreign = tmp_path / "foreign"
    (foreign / "mav0" / "cam0").mkdir(parents=True)
    p = run_cli("synth", foreign, "--scenario", "cam_april", "--duration", "0.3")
    assert p.returncode == 1 and "not empty" in p.stderr and (foreign / "mav0/cam0").is_dir()


def test_measure_imu_is_the_library_sensor_model_per_axis():
    """synthetic.measure_imu (the studies' IMU errors) draws the library simulator's per-axis white
    noise at density / sqrt(dt), starts the bias at initial_bias, repeats itself for a seed and
    refuses a negative density."""
    from eurocalib import synthetic
    from eurocalib.errors import InputError

    n, period_ns = 40000, 5_000_000
    density = np.array([1e-4, 2e-4, 3e-4, 1e-3, 2e-3, 0.0])
    bias = np.array([0.01, 0.0, -0.01, 0.1, 0.0, 0.2])
    rates = np.tile(np.array([0.5, -0.2, 0.1, 0.0, 0.0, 9.8]), (n, 1))
    m = synthetic.measure_imu(rates, period_ns, noise_density=density, random_walk=None, initial_bias=bias, seed=4)
    white = m - rates - bias
    sd = white.std(axis=0)
    expected = density / np.sqrt(period_ns * 1e-9)
    four_sigma_of_the_estimate = 4.0 / np.sqrt(2.0 * n)
    assert np.all(np.abs(sd[:5] / expected[:5] - 1.0) < four_sigma_of_the_estimate), sd / np.maximum(expected, 1e-30)
    assert np.all(m[:, 5] == rates[:, 5] + bias[5])  # no density on that axis: the truth plus its bias
    again = synthetic.measure_imu(rates, period_ns, noise_density=density, random_walk=None, initial_bias=bias, seed=4)
    assert np.array_equal(m, again)
    with pytest.raises(InputError, match="densities"):
        synthetic.measure_imu(rates[:3], period_ns, noise_density=-density, random_walk=None, seed=4)
