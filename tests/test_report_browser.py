"""Reports open in a real headless browser (Debian's chromium) with no console errors and render
a non-blank page; they are self-contained (no scripts, no external assets). The checks are
tests/report_browser.py's check_report, which any report's test can call."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from report_browser import check_report, parse_page, render_in_chromium


def assert_renders_cleanly(html_path: Path, tmp: Path, name="shot"):
    """Self-contained, no console message, not blank, every embedded image on the screen."""
    return check_report(html_path, tmp, name=name, units=False).screenshot


def _plot(path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from eurocalib.util import save_figure

    fig, ax = plt.subplots(figsize=(5, 3))
    x = np.linspace(0, 6, 100)
    ax.plot(x, np.sin(x), color="tab:red")
    ax.set_title("a plot")
    save_figure(fig, path)


def test_generic_report_renders(tmp_path):
    from eurocalib.report import Table, write_html_report

    _plot(tmp_path / "p.png")
    t = Table("Projection difference [px]", ["camera", "median", "p95", "max"],
              [["cam0", 0.0123, 0.0456, 0.0789], ["cam1", None, float("nan"), 12.5]],
              note="fitted over the whole imager", exceeded={(1, 3)})
    out = write_html_report(tmp_path / "out", "Report <&> test", {"status": "exceeded", "status_reason": ["cam1 max > 1 px"],
                            "n": 3, "nested": {"a": [1, 2]}}, images=[(tmp_path / "p.png", "sine")], tables=[t],
                            notes=["EuRoC data: Burri et al. 2016"], command="eurocalib compare a b -o out")
    text = out.read_text()
    assert "Report &lt;&amp;&gt; test" in text and "data:image/png;base64," in text
    img = assert_renders_cleanly(out, tmp_path)
    # the red sine of the embedded PNG is on the page (image decoded and drawn)
    b, g, r = img[..., 0].astype(int), img[..., 1].astype(int), img[..., 2].astype(int)
    assert ((r > 180) & (g < 90) & (b < 90)).sum() > 50, "embedded plot not visible in the screenshot"


def test_console_error_detection_works(tmp_path):
    """Negative control: a page with a script error must be caught by the same check."""
    bad = tmp_path / "bad.html"
    bad.write_text("<!DOCTYPE html><html><body><p>x</p><script>undefinedFunction();</script></body></html>")
    console, _ = render_in_chromium(bad, tmp_path, "bad")
    assert any("undefinedFunction" in ln for ln in console), console


def test_compare_report_shows_verdict_summary_and_scaled_heatmaps(shared_data, tmp_path):
    """A compare report read as a person would: the verdict banner first, a summary table whose
    cells carry their units with pass/FAIL marks, the heatmaps with their fixed scale and limit,
    the format details at the end."""
    import re
    import shutil

    from eurocalib import compare as C
    from eurocalib.io.formats import camera_from_sensor_yaml, format_sensor_yaml_camera

    shipped = shared_data / "euroc" / "V1_01_easy_excerpt"
    cand = tmp_path / "cand"
    shutil.copytree(shipped, cand)
    p = cand / "mav0" / "cam0" / "sensor.yaml"
    cam = camera_from_sensor_yaml(p)
    cam.intrinsics[2] += 0.7
    cam.time_offset_s = 0.002
    p.write_text(format_sensor_yaml_camera(cam))
    result = C.compare_calibrations(C.load_calibration(cand), C.load_calibration(shipped))
    C.apply_tolerances(result.report, {"projection_diff_px": {"intrinsics_only": {"p95": 0.5}}, "time_offset_ms": 1.0})
    paths = C.write_outputs(tmp_path / "out", result, command="eurocalib compare cand shipped -o out")
    assert result.report["status"] == "exceeded"
    page = check_report(paths["html"], tmp_path, banner="Verdict: differ", min_images=2,
                        tables={"Summary: differ": ["sensor", "quantity", "difference", "limit", "judged by", "result"],
                                "Run details": ["item", "value"]})
    assert "cam0 time offset 2 ms > 1 ms (tolerances file)" in page.banner, page.banner
    summary = page.tables["Summary: differ"]
    for col in ("difference", "limit"):
        assert all(re.search(r"\d (px|deg|mm|ms)\b", c) for c in summary.column(col)), summary.column(col)
    marks = dict(zip((f"{r[0]} {r[1]}" for r in summary.rows), summary.column("result")))
    assert marks["cam0 time offset [ms]"] == "FAIL" and marks["cam0 projection difference, intrinsics only, p95 [px]"] == "FAIL"
    assert sum(m == "FAIL" for m in marks.values()) == 2 and marks["cam0-cam1 baseline [mm]"] == "pass"
    j = summary.header.index("result")
    assert all(("exceeded" if m == "FAIL" else "passed") in cls[j] for m, cls in zip(summary.column("result"), summary.classes))
    # the summary comes first: format details only under Details
    assert page.text.index("Summary: differ") < page.text.index("Plots") < page.text.index("Run details")
    assert "eurocalib-compare-report" in page.tables["Run details"].column("value")
    caps = [c for c in page.captions if "projection difference over the imager" in c]
    assert len(caps) == 2 and all("colour scale fixed at 0 to" in c and "the limit" in c for c in caps), caps


def test_unit_and_banner_checks_catch_a_bad_page(tmp_path):
    """Negative control of check_report's DOM checks: a float column with no unit is named, a
    missing banner is caught."""
    import pytest

    from eurocalib.report import Table, write_html_report

    out = write_html_report(tmp_path / "o", "bad", {"status": "ok"},
                            tables=[Table("Errors", ["camera", "rms", "frames"], [["cam0", 0.21, 12]])])
    with pytest.raises(AssertionError, match="Errors / rms"):
        check_report(out, tmp_path)
    with pytest.raises(AssertionError, match="banner"):
        check_report(out, tmp_path, banner="Verdict:", units=False, name="again")
    assert parse_page("<div id='verdict' class='banner ok'>Verdict: agree<ul><li>a</li></ul></div>").banner == "Verdict: agree a"


def test_demo_runs_and_its_reports_render(tmp_path):
    """`make demo`'s script end to end (a shorter sequence), then every report it wrote in chromium."""
    import subprocess
    import sys

    root = Path(__file__).resolve().parent.parent
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, str(root / "tests" / "demo.py"), "--out", str(out), "--duration", "8"],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    summary = proc.stdout[proc.stdout.index("=== demo summary"):]
    assert "SKIPPED" not in summary and "FAILED" not in summary, summary
    assert "compare camera-IMU calibration with truth  ok" in summary, summary
    reports = sorted(out.glob("*/report.html"))
    assert len(reports) >= 4, reports  # calibrate-cameras, calibrate-imu-camera, two compares
    for i, r in enumerate(reports):
        assert_renders_cleanly(r, tmp_path, f"demo{i}")


def test_report_from_json_builds_tables_and_embeds_plots(tmp_path):
    """What calibrate-cameras / calibrate-imu-camera call: report.json + PNGs -> report.html."""
    import json

    from eurocalib.report import tables_from_report, write_report_from_json

    out = tmp_path / "calib"
    (out / "cam0").mkdir(parents=True)
    _plot(out / "residuals_cam0.png")
    _plot(out / "cam0" / "coverage.png")
    report = {"status": "ok", "num_cameras": 2,
              "cameras": {"cam0": {"reprojection_rms_px": 0.21, "intrinsics": [458.6, 457.3, 367.2, 248.4],
                                   "frames_used": 120, "covariance": [[1, 0], [0, 1]]},
                          "cam1": {"reprojection_rms_px": 0.23, "frames_used": 118}},
              "solver": {"iterations": 12, "converged": True},
              "frames": [{"t_ns": 1, "rms_px": 0.2}, {"t_ns": 2, "rms_px": 0.3}]}
    (out / "report.json").write_text(json.dumps(report))
    tabs = {t.title: t for t in tables_from_report(report)}
    assert tabs["cameras"].columns == ["", "reprojection_rms_px [px]", "intrinsics", "frames_used"]
    assert tabs["cameras"].rows[1] == ["cam1", 0.23, None, 118]
    assert tabs["solver"].rows == [["iterations", 12, ""], ["converged", True, ""]]
    assert len(tabs["frames"].rows) == 2
    html = write_report_from_json(out, "calibrate-cameras", command="eurocalib calibrate-cameras ...")
    text = html.read_text()
    assert text.count("data:image/png;base64,") == 2 and "458.6" in text
    assert_renders_cleanly(html, tmp_path, "fromjson")
