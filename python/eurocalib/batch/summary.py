"""The summary of a batch: a row per run with the key figures of each step's report.json, as
OUT/summary.csv and OUT/summary.html (data_specs/batch_summary.md)."""

from __future__ import annotations

import csv
import html
import io
from pathlib import Path

from eurocalib.batch.plan import Plan, _read_json

# ---------------------------------------------------------------------------------------------
# The summary: a row per run, key figures from each step's report.json

def _get(d, *keys):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def _scaled(v, s):
    return None if v is None else v * s


def _figures(command: str, r: dict) -> list:
    """(name, value) pairs for the summary from one report.json (data_specs/batch_summary.md)."""
    f = []
    if command == "calibrate-imu-camera":
        f.append(("status", r.get("status")))
        for c in r.get("cameras") or []:
            n = c.get("name")
            f += [(f"{n}.reprojection_rms_px", c.get("reprojection_rms_px")),
                  (f"{n}.time_offset_ms", _scaled(c.get("time_offset_s"), 1e3)),
                  (f"{n}.time_offset_std_ms", _scaled(c.get("time_offset_std_s"), 1e3)),
                  (f"{n}.T_BS_change_deg", _get(c, "difference_to_input_T_BS", "rotation_deg")),
                  (f"{n}.T_BS_change_mm", _get(c, "difference_to_input_T_BS", "translation_mm"))]
        f += [("gyro_residual_rms_sigma", _get(r, "imu", "gyro_residual_rms_sigma")),
              ("accel_residual_rms_sigma", _get(r, "imu", "accel_residual_rms_sigma"))]
    elif command == "calibrate-cameras":
        f.append(("status", r.get("status")))
        for n, c in sorted((r.get("cameras") or {}).items()):
            f += [(f"{n}.reprojection_rms_px", c.get("reprojection_rms_px")), (f"{n}.coverage", c.get("coverage"))]
    elif command == "align-groundtruth":
        off = r.get("time_offset") or {}
        f += [("status", r.get("status")), ("sensor", r.get("sensor")),
              ("time_offset_ms", _scaled(off.get("offset_s"), 1e3)),
              ("time_offset_std_ms", _scaled(off.get("offset_std_s"), 1e3)),
              ("drift_ppm", off.get("drift_ppm")),
              ("tracker_position_sigma_mm", _get(r, "residuals", "tracker", "position_sigma_mm")),
              ("T_BS_change_deg", _get(r, "reference", "shipped_T_BS", "rotation_difference_deg")),
              ("T_BS_change_mm", _get(r, "reference", "shipped_T_BS", "translation_difference_mm")),
              ("groundtruth_position_rmse_mm", _get(r, "reference", "shipped_groundtruth", "position_rmse_mm")),
              ("groundtruth_rotation_rmse_deg", _get(r, "reference", "shipped_groundtruth", "rotation_rmse_deg"))]
    elif command == "compare":
        # the verdict (agree / differ / inconclusive), and with a --tolerances file its ok / exceeded
        f += [("verdict", _get(r, "verdict", "status")),
              ("tolerances", r.get("status") if r.get("status") in ("ok", "exceeded") else None)]
        for n, c in sorted((r.get("cameras") or {}).items()):
            f.append((f"{n}.projection_diff_p95_px", _get(c, "projection_diff_px", "intrinsics_only", "p95")))
        for n, s in sorted((r.get("sensors") or {}).items()):
            f += [(f"{n}.rotation_deg", s.get("rotation_deg")),
                  (f"{n}.translation_mm", _get(s, "translation_mm", "total")),
                  (f"{n}.time_offset_diff_ms", _get(s, "time_offset_ms", "difference"))]
    elif command == "detect":
        for n, c in sorted((r.get("cameras") or {}).items()):
            f += [(f"{n}.frames_with_target", c.get("frames_with_target")), (f"{n}.corners", c.get("corners_total"))]
    elif command == "validate":
        f += [("valid", r.get("valid")), ("num_errors", r.get("num_errors")), ("num_warnings", r.get("num_warnings"))]
    elif "status" in r:
        f.append(("status", r.get("status")))
    return f


FIXED_COLUMNS = ["name", "status", "dataset", "steps_finished", "steps_total", "failed_step", "message",
                 "seconds", "log"]


def summary_table(p: Plan, out: Path, outcomes: dict):
    """(rows, columns): rows are dicts; columns the fixed ones then every figure column in the
    order first met (plan order)."""
    columns = list(FIXED_COLUMNS)
    rows = []
    for r in p.runs:
        o = outcomes[r.name]
        row = {"name": r.name, "status": o.status, "dataset": r.dataset or "",
               "steps_finished": sum(s.status == "finished" for s in o.steps), "steps_total": len(r.steps),
               "failed_step": o.failed_step, "message": o.message,
               "seconds": round(sum(s.seconds for s in o.steps if s.status == "finished"), 1),
               "log": ""}
        if o.failed_step and (out / r.name / f"{o.failed_step}.log").is_file():
            row["log"] = f"{r.name}/{o.failed_step}.log"
        seen = {}
        warned = False
        for s in o.steps:
            if s.status not in ("finished", "failed") or not s.ran:  # no figures of an older output
                continue
            seen[s.command] = seen.get(s.command, 0) + 1
            prefix = s.command if seen[s.command] == 1 else f"{s.command}#{seen[s.command]}"
            folder = out / r.name / s.folder
            report = _read_json(folder / "report.json", None)
            link = next((f"{r.name}/{s.folder}/{n}" for n in ("report.html", "report.json") if (folder / n).is_file()), "")
            items = [("report", link)] + (_figures(s.command, report) if isinstance(report, dict) else [])
            for k, v in items:
                col = f"{prefix}.{k}"
                if col not in columns:
                    columns.append(col)
                row[col] = v
            warned |= isinstance(report, dict) and report.get("status") == "warning"
        if o.status == "ok" and warned:
            row["status"] = o.status = "warning"
        rows.append(row)
    return rows, columns


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _csv_text(rows, columns) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([_cell(row.get(c)) for c in columns])
    return buf.getvalue()


def _html_text(p: Plan, rows, columns) -> str:
    """The summary page: the runs (status, failure, links to every report), then one table per
    step command with its figures, a row per run that has the step. No scripts, no date: the same
    results give the same bytes."""
    from eurocalib._version import __version__
    from eurocalib.report.page import page_html, status_class

    e = html.escape

    def td(v, cls=""):
        text = _cell(v)
        if not cls and isinstance(v, str):
            cls = "txt"
        return f'<td class="{cls}">{e(text)}</td>' if cls else f"<td>{e(text)}</td>"

    def status_td(v):
        return td(v, "txt " + status_class(_cell(v)) if v else "txt")

    def link(href, label):
        return f'<a href="{e(href)}">{e(label)}</a>'

    def table(head, body_rows):
        return ('<div style="overflow-x:auto"><table><thead><tr>' + "".join(f"<th>{e(h)}</th>" for h in head)
                + "</tr></thead><tbody>" + "".join("<tr>" + "".join(r) + "</tr>" for r in body_rows)
                + "</tbody></table></div>")

    report_cols = [c for c in columns if c.endswith(".report")]
    runs = []
    for row in rows:
        failed = row["failed_step"]
        failed_cell = (f'<td class="txt">{link(row["log"], failed)}</td>' if row["log"] else td(failed))
        links = " &middot; ".join(link(row[c], c[:-len(".report")]) for c in report_cols if row.get(c))
        runs.append([td(row["name"]), status_td(row["status"]), td(row["dataset"]),
                     td(f'{row["steps_finished"]}/{row["steps_total"]}'), failed_cell, td(row["message"]),
                     td(row["seconds"]), f'<td class="txt">{links}</td>'])
    parts = [table(["run", "status", "dataset", "steps", "failed step", "message", "seconds", "reports"], runs)]
    groups = {}
    for c in columns[len(FIXED_COLUMNS):]:
        prefix, figure = c.split(".", 1)
        if figure != "report":
            groups.setdefault(prefix, []).append(c)
    for prefix, cols in groups.items():
        body = [[td(row["name"])] + [status_td(row.get(c)) if c.rsplit(".", 1)[-1] in ("status", "verdict")
                                     else td(row.get(c)) for c in cols]
                for row in rows if any(row.get(c) is not None for c in cols)]
        parts.append(f"<h2>{e(prefix)}</h2>" + table(["run"] + [c.split(".", 1)[1] for c in cols], body))
    n_bad = sum(r["status"] in ("failed", "interrupted") for r in rows)
    banner_cls, banner = ("bad", f"{n_bad} of {len(rows)} runs failed or were interrupted") if n_bad else \
        ("ok", f"all {len(rows)} runs ok")
    sub = (f"eurocalib {e(__version__)} &middot; a row per run; the figures are defined in "
           "data_specs/batch_summary.md; the same table as summary.csv")
    return page_html(f"batch: {p.source}", sub, [f'<div class="banner {banner_cls}">{e(banner)}</div>', *parts])
