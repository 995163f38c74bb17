"""The report.html of `eurocalib verify`: one table of verdicts at the top (green consistent, red
rejected), then the evidence: each check's difference in physical units and in sigmas, its effect,
the estimate the data support, and the plots (differences in sigmas per axis against the 1 %
bound; the held solve's reprojection residuals)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from eurocalib.report.camera_imu import reprojection_figure
from eurocalib.util import save_figure

# The figures a check states, in order: (key, unit in the printed line, unit in the table).
DIFFERENCE_UNITS = (("rotation_deg", "deg", "deg"), ("translation_mm", "mm", "mm"), ("time_offset_ms", "ms", "ms"),
                    ("focal_percent", "% focal", "% focal"))
EFFECT_UNITS = (("reprojection_px_p95", "px (p95 of the observed corners)", "px p95"),
                ("motion_px_p95", "px of motion (p95)", "px motion p95"),
                ("position_mm_at_1m", "mm at 1 m", "mm at 1 m"), ("position_mm_at_5m", "mm at 5 m", "mm at 5 m"),
                ("position_rmse_mm", "mm position RMSE (posyaw)", "mm position RMSE"),
                ("rotation_rmse_deg", "deg rotation RMSE", "deg rotation RMSE"))


def _figures(values: dict, units, short: bool) -> list[str]:
    return [f"{values[k]:.3g} {table if short else line}" for k, line, table in units if values.get(k) is not None]


def summary_line(c: dict) -> str:
    """One printed line per check: sensor, parameter, verdict, p, difference and effect."""
    head = f"{c['sensor']} {c['parameter']}: {c['verdict']}"
    if c["verdict"] == "untestable":
        return f"{head} ({c['reason']})"
    parts = [f"p = {c['p_value']:.2g}" if c["p_value"] > 0 else "p < 1e-300"]  # a chi^2 far out underflows
    d = c["difference"]
    parts += _figures(d, DIFFERENCE_UNITS, short=False)
    if d.get("n_sigma_max") is not None:
        parts.append(f"{d['n_sigma_max']:.2g} sigma")
    parts += _figures(c["effect"], EFFECT_UNITS, short=False)
    return f"{head} ({', '.join(parts)})"


def overall(report: dict) -> dict:
    """The banner: rejected when any check rejects, else consistent when any check ran, else
    untestable; the reasons are the rejected checks' lines."""
    checks = report["checks"]
    rejected = [c for c in checks if c["verdict"] == "rejected"]
    if rejected:
        status = "rejected"
    elif any(c["verdict"] == "consistent" for c in checks):
        status = "consistent"
    else:
        status = "untestable"
    n = report["counts"]
    reasons = [f"{n['consistent']} consistent, {n['rejected']} rejected, {n['untestable']} untestable "
               f"(a {100 * report['alpha']:g} % test per check)"] + [summary_line(c) for c in rejected]
    return {"status": status, "reasons": reasons}


def _fmt_p(p):
    return None if p is None else (f"{p:.2g}" if p >= 1e-300 else "< 1e-300")


def verdict_table(report: dict):
    from eurocalib import report as html_report

    rows, passed, exceeded = [], set(), set()
    for i, c in enumerate(report["checks"]):
        d, e = c["difference"], c["effect"]
        size = ", ".join(_figures(d, DIFFERENCE_UNITS, short=True)) or None
        eff = ", ".join(_figures(e, EFFECT_UNITS, short=True))
        rows.append([c["sensor"], c["parameter"], c["verdict"], _fmt_p(c["p_value"]), size,
                     d.get("n_sigma_max"), eff or None, c["reason"] if c["verdict"] == "untestable" else None])
        (passed if c["verdict"] == "consistent" else exceeded if c["verdict"] == "rejected" else set()).add((i, 2))
    return html_report.Table("Verdicts", ["sensor", "parameter", "verdict", "p-value", "difference",
                                          "max |difference| [sigma]", "effect", "reason"], rows,
                             note=f"rejected: p < {report['alpha']} (the given value is not what the data support)",
                             passed=passed, exceeded=exceeded)


def evidence_tables(report: dict) -> list:
    from eurocalib import report as html_report

    tables = []
    for c in report["checks"]:
        if c["verdict"] == "untestable":
            continue
        rows = [["test", c["test"]], ["statistic", f"{c['statistic']:.4g} on {c['dof']} dof"],
                ["p-value", _fmt_p(c["p_value"])]]
        for k, v in c["difference"].items():
            rows.append([f"difference: {k}", _cell(v)])
        for k, v in c["effect"].items():
            rows.append([f"effect: {k}", _cell(v)])
        for k, v in (c["supported"] or {}).items():
            rows.append([f"supported: {k}", _cell(v)])
        for k, v in (c["given"] if isinstance(c["given"], dict) else {}).items():
            rows.append([f"given: {k}", _cell(v)])
        tables.append(html_report.Table(f"{c['sensor']} {c['parameter']}: {c['verdict']}", ["quantity", "value"],
                                        rows))
    return tables


def _cell(v):
    if isinstance(v, (list, tuple)):
        flat = np.ravel(np.asarray(v, dtype=object))
        return " ".join("-" if x is None else f"{x:.4g}" if isinstance(x, float) else str(x) for x in flat)
    return v


def plots(out: Path, report: dict, camera_imu_result=None, groundtruth_comparison=None) -> list:
    """The differences in sigmas per axis of every tested check (the bound is the 1 % two-sided
    normal point per axis, a guide: the verdict is the joint test), the held solve's
    reprojection residuals per camera, and the shipped ground truth's posyaw-aligned position and
    rotation difference from ours over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.stats import norm

    files = []
    tested = [c for c in report["checks"] if c["verdict"] != "untestable" and c["difference"].get("n_sigma")]
    if tested:
        fig, ax = plt.subplots(figsize=(10, 0.5 + 0.45 * len(tested)))
        bound = float(norm.isf(report["alpha"] / 2))
        for i, c in enumerate(tested):
            n = [abs(v) for v in c["difference"]["n_sigma"] if v is not None]
            color = "tab:red" if c["verdict"] == "rejected" else "tab:green"
            ax.plot(n, [i] * len(n), "o", color=color)
        ax.axvline(bound, color="k", lw=0.8, ls="--", label=f"{bound:.2f} sigma (1 % per axis)")
        ax.set_yticks(range(len(tested)), [f"{c['sensor']} {c['parameter']}" for c in tested])
        ax.set_xscale("symlog", linthresh=1.0)
        ax.set_xlabel("|supported - given| per axis [sigma]")
        ax.legend(loc="lower right")
        ax.set_title("differences in sigmas (red: rejected, green: consistent)")
        p = out / "differences_sigma.png"
        save_figure(fig, p)
        files.append((p, "each check's per-axis difference in its stds"))
    if camera_imu_result is not None:
        for c in camera_imu_result.cameras:
            r = np.asarray(c["residual_px"])
            if not len(r):
                continue
            p = out / f"reprojection_{c['name']}.png"
            reprojection_figure(plt, c, f"{c['name']} residuals at the given calibration", p)
            files.append((p, f"{c['name']}: reprojection residuals with T_BS and offset held at the given values"))
    if groundtruth_comparison is not None:
        p = out / "groundtruth_difference.png"
        groundtruth_figure(plt, groundtruth_comparison, p)
        files.append((p, "the shipped ground truth against the one the IMU and the tracker support (align-groundtruth's "
                         "fit), after a position + yaw alignment"))
    return files


def groundtruth_figure(plt, comparison: dict, path: Path) -> None:
    """Position [mm] and rotation [deg] difference over time, one panel each."""
    t = (np.asarray(comparison["t_ns"], np.int64) - int(comparison["t_ns"][0])) * 1e-9
    fig, (a, b) = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    a.plot(t, 1e3 * np.asarray(comparison["position_error_m"]), lw=0.8)
    a.set_ylabel("position difference [mm]")
    b.plot(t, np.asarray(comparison["rotation_error_deg"]), lw=0.8, color="tab:orange")
    b.set_ylabel("rotation difference [deg]")
    b.set_xlabel("time since the first matched row [s]")
    a.set_title("shipped ground truth vs the IMU + tracker fit (posyaw-aligned)")
    save_figure(fig, path)


def write_html(out, report: dict, images=(), command: str | None = None, recording=()) -> Path:
    from eurocalib import report as html_report

    page = dict(report, verdict=report.get("verdict") or overall(report))
    notes = [f"calibration under test: {report['calibration']} ({report['calibration_kind']}); data: "
             f"{report['dataset']}", "Each check's statistic is stated in data_specs/verify.md."]
    if not math.isfinite(report["seconds"].get("total", 0.0)):
        notes.append("run time unknown")
    return html_report.write_html_report(out, "verify", page, images=images, tables=evidence_tables(report),
                                         summary=[verdict_table(report)] + html_report.recording_summary(recording), notes=notes,
                                         command=command if command is not None else html_report.command_line())
