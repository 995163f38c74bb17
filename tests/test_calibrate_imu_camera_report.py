"""What a person reads of calibrate-imu-camera: report.html in Chromium shows the result itself
(T_BS, time offsets, gravity, IMU residuals, excitation, model check, with their standard
deviations), the printed summary states the standard deviation of every T_BS component and of
the offset, and the motion advice names the motion a sequence lacks. The run: 6 s of
`synth --scenario imu_april` corners (no images) plus 0.3 px noise, two cameras.
"""

from __future__ import annotations

import copy
import json
import math
import re

import numpy as np
import pytest
from conftest import run_cli
from report_browser import check_report, parse_page


@pytest.fixture(scope="module")
def imucam_run(tmp_path_factory):
    from eurocalib import synthetic

    tmp = tmp_path_factory.mktemp("imucam_report")
    seq = tmp / "seq"
    synthetic.generate(seq, "imu_april", seed=7, duration=6.0, images=False)
    synthetic.noisy_detections(seq, tmp / "det", sigma_px=0.3, seed=7)
    out = tmp / "out"
    proc = run_cli("calibrate-imu-camera", seq, "--target", seq / "target.yaml", "--detections", tmp / "det",
                   "--intrinsics-from", seq / "truth", "--cameras", "cam0,cam1", "-o", out)
    return out, proc, json.loads((out / "report.json").read_text())


def test_report_html_shows_the_result_with_its_uncertainty(imucam_run, tmp_path):
    out, proc, report = imucam_run
    assert proc.returncode == 0, proc.stderr
    page = check_report(out / "report.html", tmp_path, banner="Status: ok", min_images=6,
                        tables={"cam0 T_BS (body from camera)": ["R col 1 [-]", "t [m]"],
                                "Camera-IMU extrinsics and time offsets": ["camera", "quantity", "value", "std", "std if white",
                                                                           "unit"],
                                "Gravity in the target frame": ["x [m/s^2]", "direction std [deg]"],
                                "IMU residuals": ["residual rms [sigma]"],
                                "Excitation per body axis": ["rotation rms [rad/s]", "excited"],
                                "IMU model check": ["item", "value"],
                                "Motion advice": ["why", "what to add"],
                                "Predicted standard deviations": ["component", "std", "limit", "unit"]})
    ex = page.tables["Camera-IMU extrinsics and time offsets"]
    cells = {(r[0], r[1]): r for r in ex.rows}
    for c in report["cameras"]:
        T = np.asarray(c["T_BS"])
        for k, axis in enumerate("xyz"):  # the T_BS translation, in mm, with its std
            row = cells[(c["name"], f"translation {axis}")]
            assert math.isclose(float(row[2]), 1e3 * T[k, 3], rel_tol=1e-3, abs_tol=0.01), row
            assert math.isclose(float(row[3]), c["translation_axis_std_mm"][k], rel_tol=1e-3), row
        row = cells[(c["name"], "time offset")]  # the time offset, in ms, with its std
        assert math.isclose(float(row[2]), 1e3 * c["time_offset_s"], rel_tol=1e-3, abs_tol=1e-4), row
        assert math.isclose(float(row[3]), 1e3 * c["time_offset_std_s"], rel_tol=1e-3) and row[5] == "ms", row
        # Beside the stated (correlation-robust) std, the white-noise one, never larger.
        assert math.isclose(float(row[4]), 1e3 * c["time_offset_std_white_s"], rel_tol=1e-3), row
        assert float(row[4]) <= float(row[3]) * (1 + 1e-3), row
        from eurocalib.geometry import rotation_angle_deg

        angle = float(cells[(c["name"], "rotation angle")][2])
        assert math.isclose(angle, float(rotation_angle_deg(T[:3, :3])), rel_tol=1e-3)
        m = page.tables[f"{c['name']} T_BS (body from camera)"]
        np.testing.assert_allclose([float(v) for v in m.column("t [m]")], T[:, 3], atol=1e-6)
    g = page.tables["Gravity in the target frame"]
    np.testing.assert_allclose([float(g.rows[0][j]) for j in (1, 2, 3)], report["imu"]["gravity_in_target_m_s2"],
                               rtol=1e-3, atol=1e-4)
    assert math.isclose(float(g.rows[0][4]), 9.80655, rel_tol=1e-3)
    assert page.tables["Excitation per body axis"].column("excited") == ["yes", "yes", "yes"]
    assert page.tables["Motion advice"].rows == [["none", "", "nothing"]]
    mc = dict((r[0], r[1]) for r in page.tables["IMU model check"].rows)
    assert mc["degrees of freedom"] == "15" and math.isclose(float(mc["p value"]), report["imu"]["model_check"]["p_value"],
                                                             rel_tol=1e-2)
    # the screenshot has the page's key numbers: the whole result above the plots
    assert page.text.index("Camera-IMU extrinsics") < page.text.index("Gravity in the target frame") < page.text.index("Plots")
    # the printed summary: every T_BS component's std and the offset's std
    for c in report["cameras"]:
        ts = " ".join(f"{v:.2f}" for v in c["translation_axis_std_mm"])
        assert f"{c['name']}: t_BS [" in proc.stdout and f"(std {ts} mm)" in proc.stdout, proc.stdout
        assert f"+- {c['time_offset_std_s'] * 1e3:.3f} ms" in proc.stdout
    assert report["motion_advice"] == {"needed": False, "items": [],
                                       "target_rotation_rms_rad_s": report["motion_advice"]["target_rotation_rms_rad_s"],
                                       "sequence_seconds": report["motion_advice"]["sequence_seconds"]}


def test_report_follows_its_schema(imucam_run):
    import jsonschema

    from eurocalib.util import SPECS_DIR

    schema = json.loads((SPECS_DIR / "schemas" / "calibrate_imu_camera_report.schema.json").read_text())
    jsonschema.validate(imucam_run[2], schema)


def test_motion_advice_names_the_missing_rotations(imucam_run, tmp_path):
    """A sequence rotated about the body z axis only (the excitation of a one-axis sequence put
    into a real report): the advice names x and y, each with the camera axis to rotate about, and
    the added time brings the axis to the target rate: sqrt((r^2 T + w^2 d) / (T + d)) >= target."""
    from eurocalib.report import camera_imu as A

    report = copy.deepcopy(imucam_run[2])
    report["excitation"]["rotation_rms_rad_s"] = [0.004, 0.01, 1.2]
    advice = A.motion_advice(report)
    assert advice["needed"] and [it["axis"] for it in advice["items"]] == ["x", "y"], advice
    T_BS = np.asarray(report["cameras"][0]["T_BS"])
    w = math.radians(A.ADVICE_AMPLITUDE_DEG) * 2 * math.pi * A.ADVICE_FREQUENCY_HZ / math.sqrt(2)
    T = advice["sequence_seconds"]
    for it, r in zip(advice["items"], (0.004, 0.01)):
        k = "xyz".index(it["axis"])
        j = int(np.argmax(np.abs(T_BS[k, :3])))  # the camera axis most nearly along body axis k
        sign = "+" if T_BS[k, j] > 0 else "-"
        assert f"cam0's {sign}{'xyz'[j]} axis" in it["motion"] and "not excited" in it["reason"], it
        assert re.search(rf"for {it['add_seconds']:g} s more", it["motion"]), it
        d = it["add_seconds"]
        assert math.sqrt((r * r * T + w * w * d) / (T + d)) >= advice["target_rotation_rms_rad_s"]
        assert d >= A.ADVICE_MIN_SECONDS and d % 5 == 0
    lines = A.summary_lines({**report, "motion_advice": advice})
    assert sum(ln.startswith("advice: rotation about the body") for ln in lines) == 2, lines
    # the page: the advice rows and the unexcited axes marked
    page = parse_page(A.write_html(tmp_path, {**report, "motion_advice": advice}, command="test").read_text())
    assert [r[0] for r in page.tables["Motion advice"].rows] == ["rotation about body x", "rotation about body y"]
    ex = page.tables["Excitation per body axis"]
    assert ex.column("excited") == ["NO", "NO", "yes"] and "exceeded" in ex.classes[0][4]
