"""Cross-validation of calibrate-imu-camera on synthetic imu_april sequences (no images: the
generator's corner projections plus 0.3 px noise, as tests/test_calibrate_imu_camera_synth.py):
with white noise the halves agree within their stated sigmas and nothing is widened; a rig that
moves between the halves (an unmodelled effect) fires the warning and widens the std; the IMU
model chosen by held-out prediction stays calibrated on an IMU without scale errors and turns to
scale-misalignment with injected EuRoC-like scale and misalignment errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_calibrate_imu_camera_synth import ACCEL_MATRIX, GYRO_MATRIX, _gravity, _make


def _run(cli, seq, det, out, *extra):
    return cli("calibrate-imu-camera", seq, "--target", seq / "target.yaml", "--detections", det,
               "--intrinsics-from", seq / "truth", "--cameras", "cam0,cam1", "--gravity", _gravity(seq), "--no-plots",
               "--cross-validate", *extra, "-o", out, check=0)


def _inject_imu_matrices(seq):
    """Raw samples w_raw = M_g w, a_raw = M_a a of the simulated (error-free) ones."""
    data = seq / "mav0" / "imu0" / "data.csv"
    lines = data.read_text().splitlines()
    rows = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    raw = rows.copy()
    raw[:, 1:4] = rows[:, 1:4] @ GYRO_MATRIX.T
    raw[:, 4:7] = rows[:, 4:7] @ ACCEL_MATRIX.T
    data.write_text("\n".join([lines[0]] + [f"{int(r[0])}," + ",".join(repr(v) for v in r[1:]) for r in raw]) + "\n")


def test_white_noise_halves_agree_and_nothing_is_widened(tmp_path, cli):
    import jsonschema
    from conftest import ROOT

    # Seed 1: a sequence whose calibrated fit passes the score test (test_calibrate_imu_camera_synth);
    # some seeds' motion is one the cubic spline follows less well, and the halves show it too.
    seq, det = _make(tmp_path, 0.0, 1, duration=12.0)
    out = tmp_path / "out"
    proc = _run(cli, seq, det, out, "--imu-model", "calibrated")
    report = json.loads((out / "report.json").read_text())
    jsonschema.validate(report, json.loads((ROOT / "data_specs" / "schemas" /
                                            "calibrate_imu_camera_report.schema.json").read_text()))
    cv = report["cross_validation"]
    assert cv["imu_model"] == "calibrated" and len(cv["blocks"]) == 2 and not cv["widened"], cv
    assert all(b["status"] != "failed" for b in cv["blocks"]), cv["blocks"]
    for c, rc in zip(cv["cameras"], report["cameras"]):
        for g in ("rotation", "translation", "time_offset"):
            assert c[g]["passed"] and c[g]["n_sigma_max"] <= 3.0, (c["name"], g, c[g])
        # Nothing widened: the stds are the stated ones.
        assert rc["std_source"] == "stated"
        assert rc["translation_axis_std_mm"] == rc["std_stated"]["translation_axis_std_mm"]
        # Two halves' difference has std sqrt(s_a^2 + s_b^2) ~ 2 s_full (half the data each).
        ratio = np.asarray(c["translation"]["difference_std_mm"]) / np.asarray(rc["translation_axis_std_mm"])
        assert np.all((ratio > 1.4) & (ratio < 3.5)), ratio
    assert not any("stated sigmas" in w for w in report["status_reason"]), report["status_reason"]
    assert "stated sigmas" not in proc.stderr
    assert "cross-validation cam0: halves' T_BS" in proc.stdout, proc.stdout
    assert "cross-validated over halves" in (out / "mav0" / "cam0" / "sensor.yaml").read_text()
    assert "cross-validated over halves" in (out / "camchain-imucam.yaml").read_text()


def test_a_rig_that_moves_between_the_halves_fires_the_warning_and_widens_the_std(tmp_path):
    """The cameras' pixels of the second half shifted by 1.5 px in u: to the solver a camera
    rotated by 1.5 px / f (~0.2 deg) halfway through, which no stated std contains."""
    from eurocalib import camera_imu, cross_validation

    seq, det = _make(tmp_path, 0.0, 12, duration=10.0)
    problem = camera_imu.load_problem(seq, seq / "target.yaml", detections=det, intrinsics_from=seq / "truth",
                                      cameras=["cam0", "cam1"])
    t_cut = cross_validation.cut_instant_ns(problem["cameras"][0]["t_ns"])
    for c in problem["cameras"]:
        c["uv"] = c["uv"].copy()
        c["uv"][c["t_ns"] >= t_cut, 0] += 1.5
    opts = dict(imu_model="calibrated", gravity_magnitude=float(_gravity(seq)), num_threads=1)
    cv = cross_validation.camera_imu_cross_validate(problem, jobs=2, **opts)
    result = camera_imu.calibrate(problem, **opts)
    report = camera_imu.build_report(problem, result)
    stated = [c["rotation_axis_std_deg"] for c in report["cameras"]]
    warnings = cross_validation.apply_to_camera_imu_report(report, cv)
    assert any("the halves' rotations differ by" in w and "the stated std is widened to the cross-validated one" in w
               for w in warnings), warnings
    assert report["status"] in ("warning", "untrusted") and set(warnings) <= set(report["status_reason"])
    for c, s, cmp in zip(report["cameras"], stated, report["cross_validation"]["cameras"]):
        assert not cmp["rotation"]["passed"] and cmp["rotation"]["n_sigma_max"] > 5, cmp["rotation"]
        assert c["std_source"] == "cross-validated"
        # Widened by the ratio the halves show: the worst axis by its own n-sigma.
        k = cmp["rotation"]["worst_axis"]
        np.testing.assert_allclose(c["rotation_axis_std_deg"][k], s[k] * cmp["rotation"]["n_sigma_max"], rtol=1e-12)
        assert all(w >= v for w, v in zip(c["rotation_axis_std_deg"], s))


@pytest.mark.parametrize("scale_errors", [False, True])
def test_imu_model_by_held_out_prediction(tmp_path, cli, scale_errors):
    seq, det = _make(tmp_path, 0.0, 1 if not scale_errors else 6, duration=12.0)
    if scale_errors:
        _inject_imu_matrices(seq)
    out = tmp_path / "out"
    proc = _run(cli, seq, det, out, "--imu-model", "auto")
    report = json.loads((out / "report.json").read_text())
    sel = report["imu_model_selection"]
    pred = sel["prediction"]
    expected = "scale-misalignment" if scale_errors else "calibrated"
    assert pred["chosen"] == expected and report["imu_model"] == expected, pred
    assert sel["requested"] == "auto" and sel["reason"].startswith("by held-out prediction"), sel
    cal, sm = pred["candidates"]["calibrated"], pred["candidates"]["scale-misalignment"]
    for f in (cal, sm):
        assert len(f["held_out_cost"]) == 2 and f["held_out_cost_total"] > 0, f
    if scale_errors:
        # Identity matrices cannot predict an IMU with 0.4 % scale errors: worse held out by far
        # more than the 15 terms' overfitting costs a model without them (about 0.5 * 15 a way).
        assert cal["held_out_cost_total"] - sm["held_out_cost_total"] > 10 * 15, pred
        # ... and the calibrated model's halves are the ones that disagree (each bent differently).
        assert sm["halves_translation_difference_mm"] < cal["halves_translation_difference_mm"], pred
    else:
        # 15 extra terms fitted to noise predict the other half no better.
        assert sm["held_out_cost_total"] >= cal["held_out_cost_total"], pred
    assert f"imu model: {expected}" in proc.stdout and "held-out cost" in proc.stdout, proc.stdout
    assert report["cross_validation"]["imu_model"] == expected


def _vicon(tmp_path, seed=5, duration=20.0):
    from eurocalib import synthetic

    seq = tmp_path / "seq"
    synthetic.generate(seq, "vicon_room", seed=seed, duration=duration, images=False, time_offset=0.1)
    return seq


def test_groundtruth_halves_agree_on_white_noise(tmp_path, cli):
    """align-groundtruth --cross-validate on a synthetic Vicon room (white noise, a drifting
    clock): the halves' marker T_BS and their offsets at the cut (each half's drift applied)
    agree within 3 stated sigmas, nothing is widened, and the report follows its schema."""
    import jsonschema
    from conftest import ROOT
    from test_align_groundtruth import _gravity as gt_gravity

    seq = _vicon(tmp_path)
    out = tmp_path / "out"
    proc = cli("align-groundtruth", seq, "--gravity", repr(gt_gravity(seq)), "--cross-validate", "--no-plots",
               "-o", out, check=0)
    report = json.loads((out / "report.json").read_text())
    jsonschema.validate(report, json.loads((ROOT / "data_specs" / "schemas" /
                                            "align_groundtruth_report.schema.json").read_text()))
    cv = report["cross_validation"]
    m = cv["sensors"][0]
    for g in ("rotation", "translation", "time_offset"):
        assert m[g]["passed"], (g, m[g])
    assert not cv["widened"] and report["std_source"] == "stated"
    assert report["T_BS_translation_std_mm"] == report["std_stated"]["T_BS_translation_std_mm"]
    assert "cross-validation vicon0" in proc.stdout and "the stated std is widened" not in proc.stdout, proc.stdout
    assert "cross-validated over halves" in (out / "mav0" / "vicon0" / "sensor.yaml").read_text()


def test_groundtruth_marker_bumped_halfway_fires_the_warning(tmp_path):
    """The marker moved on the body by 5 mm along its own x halfway through (the second half's
    p_RS_R shifted by R_RS (5 mm, 0, 0)): the halves' marker T_BS differ by about 5 mm, many
    stated sigmas, the warning names it and the stds are widened."""
    from eurocalib import cross_validation, groundtruth
    from eurocalib.io import dataset

    seq = _vicon(tmp_path, seed=6)
    data = seq / "mav0" / "vicon0" / "data.csv"
    lines = data.read_text().splitlines()
    t = np.array([int(line.split(",")[0]) for line in lines[1:]], np.int64)
    t_cut = cross_validation.cut_instant_ns(t)
    out_lines = [lines[0]]
    for line, ti in zip(lines[1:], t):
        v = line.split(",")
        if ti >= t_cut:  # p_RS_R + R_RS (5 mm, 0, 0): the marker moved on the body
            from eurocalib.geometry import quat_wxyz_to_rot

            p = np.array([float(x) for x in v[1:4]]) + quat_wxyz_to_rot([float(x) for x in v[4:8]]) @ [0.005, 0, 0]
            v[1:4] = [repr(float(x)) for x in p]
        out_lines.append(",".join(v))
    data.write_text("\n".join(out_lines) + "\n")
    ds = dataset.open_dataset(seq)
    from test_align_groundtruth import _gravity as gt_gravity

    cv = cross_validation.groundtruth_cross_validate(ds, jobs=2, sensor="vicon0", gravity=gt_gravity(seq))
    r = groundtruth.align(ds, sensor="vicon0", gravity=gt_gravity(seq))
    report = groundtruth.build_report(r)
    stated = list(report["T_BS_translation_std_mm"])
    warnings = cross_validation.apply_to_groundtruth_report(report, cv)
    g = report["cross_validation"]["sensors"][0]["translation"]
    assert not g["passed"] and g["n_sigma_max"] > 5 and abs(g["difference_norm_mm"] - 5.0) < 1.5, g
    assert any("vicon0: the halves' lever arms differ by" in w for w in warnings), warnings
    assert report["std_source"] == "cross-validated"
    k = g["worst_axis"]
    np.testing.assert_allclose(report["T_BS_translation_std_mm"][k], stated[k] * g["n_sigma_max"], rtol=1e-12)


def test_halves_side_by_side_give_the_same_numbers(tmp_path):
    """The halves' solves are independent: run side by side (jobs 2) they give what they give one
    after the other."""
    from eurocalib import camera_imu, cross_validation

    seq, det = _make(tmp_path, 0.0, 14, duration=8.0)
    problem = camera_imu.load_problem(seq, seq / "target.yaml", detections=det, intrinsics_from=seq / "truth",
                                      cameras=["cam0", "cam1"])
    opts = {"imu_model": "calibrated", "gravity_magnitude": float(_gravity(seq)), "num_threads": 1}
    one, two = (cross_validation.camera_imu_cross_validate(problem, jobs=j, **opts) for j in (1, 2))
    assert one["cameras"] is not None
    for a, b in zip(one["cameras"], two["cameras"]):
        for g in ("rotation", "translation", "time_offset"):
            assert a[g] == b[g], (g, a[g], b[g])
