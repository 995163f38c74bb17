"""A self-contained HTML report: one page per run, tables and plots embedded, readable offline.

Every command that writes OUT/report.json also writes OUT/report.html with this module, so all
reports share one style. The page has no scripts and no external assets (CSS inline, images as
base64 data URIs), so it opens from a mail attachment or an air-gapped machine.

SYNOPSIS

    >>> import tempfile
    >>> from eurocalib.report import write_html_report, Table
    >>> out = tempfile.mkdtemp()
    >>> t = Table("Projection difference [px]", ["camera", "median", "p95", "max"],
    ...           [["cam0", 0.012, 0.031, 0.09]])
    >>> p = write_html_report(out, "compare: mine vs shipped", {"status": "ok"}, tables=[t])
    >>> p.name
    'report.html'

Arguments of :func:`write_html_report`:

    out_dir      folder; the page is written (atomically) to out_dir/report.html
    title        page title and heading
    report_dict  the run's report.json content (dict). Its top-level scalars are shown as a
                 table ("Summary", or "Run details" under Details when a summary is given);
                 the whole dict is shown, pretty-printed, in a collapsed section.
                 A top-level "verdict" {status, reasons} (e.g. "agree" / "differ") or, without
                 one, "status" (e.g. "ok", "failed", "exceeded", "untrusted") becomes a coloured
                 banner, with the reasons ("status_reason": str or list of str) under it.
    images       PNG/JPEG/SVG paths, or (path, caption) pairs, embedded in order
    tables       Table objects, dicts {"title", "columns", "rows", "note"}, or
                 (title, columns, rows) tuples. Cells: str, int, float (4 significant digits),
                 None (shown as an en dash), bool. Put the unit in the column header
                 ("rotation [deg]") or in the cells.
    notes        paragraphs of plain text shown after the summary (e.g. data attribution)
    command      the command line, shown in the footer
    summary      tables shown first, under the banner: what a reader wants at a glance (the
                 result, with pass/fail marks: Table.passed / Table.exceeded cells)
    details      tables shown last, under "Details" (formats, versions, inputs)

Page order: title, banner, summary, notes, tables, plots, details, full report.json. Each table
carries its title as a data-title attribute and the banner has id "verdict" or "status", so
tests can find them in the rendered DOM (tests/report_browser.py).

For a command that already wrote OUT/report.json and its PNG plots, one call makes the page:

    >>> from eurocalib.report import write_report_from_json
    >>> write_report_from_json(out, "calibrate-cameras")             # doctest: +SKIP

It turns the report's nested objects into tables (:func:`tables_from_report`) and embeds every
PNG under OUT, sorted by path.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from eurocalib.util import write_atomic

_MIME = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".svg": "image/svg+xml"}
_STATUS_CLASS = {"ok": "ok", "passed": "ok", "pass": "ok", "success": "ok", "agree": "ok",
                 "warning": "warn", "warn": "warn", "inconclusive": "warn",
                 "failed": "bad", "fail": "bad", "exceeded": "bad", "untrusted": "bad", "error": "bad",
                 "differ": "bad", "consistent": "ok", "rejected": "bad", "untestable": "warn"}

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,"DejaVu Sans",sans-serif;margin:0;
 color:#1d232a;background:#f6f7f9;line-height:1.45}
main{max-width:1100px;margin:0 auto;padding:24px 28px 48px}
h1{font-size:1.55em;margin:0 0 4px}h2{font-size:1.15em;margin:28px 0 8px;border-bottom:1px solid #d6dbe1;
 padding-bottom:4px}
.sub{color:#5b6672;font-size:.9em;margin-bottom:16px}
.banner{padding:10px 14px;border-radius:6px;margin:14px 0;font-weight:600}
.banner ul{margin:6px 0 0 18px;padding:0;font-weight:400}
.ok{background:#e3f4e8;border:1px solid #8fcfa1}.warn{background:#fff4d6;border:1px solid #e5c76b}
.bad{background:#fde4e4;border:1px solid #e49a9a}.neutral{background:#e8eef6;border:1px solid #a9bcd6}
table{border-collapse:collapse;background:#fff;margin:6px 0 4px;font-size:.9em;
 box-shadow:0 1px 2px rgba(0,0,0,.06)}
th,td{border:1px solid #d6dbe1;padding:4px 9px;text-align:right;white-space:nowrap}
th{background:#eef1f5;font-weight:600;white-space:normal}td:first-child,th:first-child,th.txt{text-align:left}
td.txt{text-align:left;white-space:normal;max-width:36em}tr:nth-child(even) td{background:#fafbfc}
td.exceeded{background:#fde4e4 !important;font-weight:600}td.passed{background:#e3f4e8 !important}
table.summary{font-size:.95em}.verdict-sub{font-weight:400;font-size:.9em}
.note{color:#5b6672;font-size:.85em;margin:2px 0 10px}
figure{margin:14px 0;background:#fff;padding:10px;border:1px solid #d6dbe1;border-radius:4px;
 display:inline-block;max-width:100%;box-sizing:border-box}
figure img{max-width:100%;height:auto;display:block}
figcaption{color:#5b6672;font-size:.85em;margin-top:6px}
details{margin-top:24px}summary{cursor:pointer;font-weight:600}
pre{background:#fff;border:1px solid #d6dbe1;padding:10px;overflow:auto;font-size:.8em;max-height:600px}
footer{color:#8a949e;font-size:.8em;margin-top:32px}
"""


@dataclass
class Table:
    """A table for the report. exceeded / passed: sets of (row, column) indices to mark red (a
    failed check) / green (a passed one); digits: significant digits of float cells."""

    title: str
    columns: Sequence[str]
    rows: Sequence[Sequence]
    note: str = ""
    exceeded: set = field(default_factory=set)
    digits: int = 4
    passed: set = field(default_factory=set)


def format_cell(v, digits: int = 4) -> str:
    """Plain-text rendering of one table cell (floats with `digits` significant digits)."""
    if v is None:
        return "\u2013"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "n/a"
        if math.isinf(v):
            return "\u221e" if v > 0 else "-\u221e"
        if v == 0.0:
            return "0"
        a = abs(v)
        if 1e-4 <= a < 1e6:
            return f"{v:.{digits}g}" if a < 10 ** digits else f"{v:.1f}"
        return f"{v:.{digits - 1}e}"
    if isinstance(v, np.generic):
        return format_cell(v.item(), digits)
    return str(v)


def _as_table(t) -> Table:
    if isinstance(t, Table):
        return t
    if isinstance(t, dict):
        return Table(t.get("title", ""), t["columns"], t["rows"], t.get("note", ""), set(map(tuple, t.get("exceeded", ()))),
                     passed=set(map(tuple, t.get("passed", ()))))
    title, columns, rows = t[:3]
    return Table(title, columns, rows, t[3] if len(t) > 3 else "")


def _table_html(t: Table, cls: str = "", level: int = 2) -> str:
    e = html.escape
    out = []
    if t.title:
        out.append(f"<h{level}>{e(t.title)}</h{level}>")
    # a column of text (every cell a string) is left-aligned, header included
    text_cols = {j for j in range(len(t.columns))
                 if j > 0 and all(isinstance(r[j], str) for r in t.rows if j < len(r) and r[j] is not None)
                 and any(j < len(r) and isinstance(r[j], str) for r in t.rows)}
    c = f' class="{cls}"' if cls else ""
    out.append(f'<table{c} data-title="{e(t.title)}"><thead><tr>'
               + "".join(("<th class=\"txt\">" if j in text_cols else "<th>") + f"{e(str(h))}</th>"
                         for j, h in enumerate(t.columns))
               + "</tr></thead><tbody>")
    for i, row in enumerate(t.rows):
        cells = []
        for j, v in enumerate(row):
            cls = []
            if isinstance(v, str) and j > 0:
                cls.append("txt")
            if (i, j) in t.exceeded:
                cls.append("exceeded")
            elif (i, j) in t.passed:
                cls.append("passed")
            c = f' class="{" ".join(cls)}"' if cls else ""
            cells.append(f"<td{c}>{e(format_cell(v, t.digits))}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    if t.note:
        out.append(f'<p class="note">{e(t.note)}</p>')
    return "\n".join(out)


def _image_html(item) -> str:
    if isinstance(item, (tuple, list)):
        path, caption = Path(item[0]), str(item[1])
    else:
        path, caption = Path(item), ""
    mime = _MIME.get(path.suffix.lower())
    if mime is None:
        raise ValueError(f"{path}: cannot embed {path.suffix} images (expected .png, .jpg or .svg)")
    data = path.read_bytes()
    if mime == "image/png" and not data.startswith(b"\x89PNG\r\n\x1a\n"):
        raise ValueError(f"{path}: not a PNG file")
    b64 = base64.b64encode(data).decode("ascii")
    alt = html.escape(caption or path.stem)
    cap = f"<figcaption>{html.escape(caption)}</figcaption>" if caption else ""
    return f'<figure><img alt="{alt}" src="data:{mime};base64,{b64}">{cap}</figure>'


def _summary_rows(report: dict):
    rows = []
    for k, v in report.items():
        if k in ("status_reason",) or (k == "status" and not isinstance(report.get("verdict"), dict)):
            continue
        if v is None or isinstance(v, (str, int, float, bool)):
            rows.append([k, v])
    return rows


def _banner_html(report: dict) -> str:
    """The verdict (or, without one, the status) as a coloured banner with its reasons."""
    e = html.escape
    verdict = report.get("verdict")
    if isinstance(verdict, dict) and verdict.get("status") is not None:
        what, key, status, reasons = "Verdict", "verdict", verdict["status"], verdict.get("reasons") or []
    elif report.get("status") is not None:
        what, key, status, reasons = "Status", "status", report["status"], report.get("status_reason") or []
    else:
        return ""
    if isinstance(reasons, str):
        reasons = [reasons]
    cls = _STATUS_CLASS.get(str(status).lower(), "neutral")
    items = "".join(f"<li>{e(str(r))}</li>" for r in reasons)
    return (f'<div class="banner {cls}" id="{key}">{what}: {e(str(status))}'
            + (f"<ul>{items}</ul>" if items else "") + "</div>")


def render_html_report(title: str, report_dict: dict | None = None, images: Iterable = (),
                       tables: Iterable = (), notes: Iterable[str] = (), command: str | None = None,
                       summary: Iterable = (), details: Iterable = ()) -> str:
    """The report page as an HTML string (see the module docstring for the arguments)."""
    from eurocalib._version import __version__

    e = html.escape
    report = dict(report_dict or {})
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    parts = [_banner_html(report)]
    summary = [summary] if isinstance(summary, (Table, dict)) else list(summary)
    details = [details] if isinstance(details, (Table, dict)) else list(details)
    scalars = _summary_rows(report)
    if summary:
        parts.extend(_table_html(_as_table(t), "summary") for t in summary)
        if scalars:
            details.append(Table("Run details", ["item", "value"], scalars))
    elif scalars:
        parts.append(_table_html(Table("Summary", ["item", "value"], scalars), "summary"))
    for n in notes:
        parts.append(f'<p class="note">{e(str(n))}</p>')
    for t in tables:
        parts.append(_table_html(_as_table(t)))
    imgs = list(images)
    if imgs:
        parts.append("<h2>Plots</h2>")
        parts.extend(_image_html(i) for i in imgs)
    if details:
        parts.append("<h2>Details</h2>")
        parts.extend(_table_html(_as_table(t), level=3) for t in details)
    if report:
        from eurocalib.util import _json_default

        parts.append("<details><summary>Full report.json</summary><pre>"
                     + e(json.dumps(report, indent=2, default=_json_default)) + "</pre></details>")
    foot = f"Generated by eurocalib {e(__version__)}"
    if command:
        foot += f" &middot; <code>{e(command)}</code>"
    return page_html(title, f"eurocalib {e(__version__)} &middot; {now}", parts, foot)


def page_html(title: str, sub_html: str, body: Iterable[str], foot_html: str | None = None) -> str:
    """The one page skeleton of every eurocalib HTML page (the reports, batch's summary): head
    with the shared style, title, a subtitle line, the body parts in order, an optional footer.
    sub_html, body and foot_html are HTML (escape their text); title is text."""
    e = html.escape
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             # no scripts, no remote loads: a strict CSP makes that a property the browser enforces
             "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; "
             "img-src data:; style-src 'unsafe-inline'\">",
             f"<title>{e(title)}</title><style>{_CSS}</style></head><body><main>",
             f"<h1>{e(title)}</h1>", f'<div class="sub">{sub_html}</div>', *body]
    if foot_html is not None:
        parts.append(f"<footer>{foot_html}</footer>")
    parts.append("</main></body></html>")
    return "\n".join(parts) + "\n"


def status_class(status) -> str:
    """The banner/cell colour class of a status or verdict word ("ok", "differ", ...)."""
    return _STATUS_CLASS.get(str(status).lower(), "neutral")


def write_html_report(out_dir, title: str, report_dict: dict | None = None, images: Iterable = (),
                      tables: Iterable = (), notes: Iterable[str] = (), command: str | None = None,
                      filename: str = "report.html", summary: Iterable = (), details: Iterable = ()) -> Path:
    """Write out_dir/report.html (atomically) and return its path. See the module docstring."""
    out = Path(out_dir) / filename
    write_atomic(out, render_html_report(title, report_dict, images, tables, notes, command, summary, details))
    return out


def command_line() -> str:
    """The current command line, for the footer ("eurocalib compare a b -o out")."""
    import shlex
    import sys

    argv = list(sys.argv)
    if argv and (argv[0].endswith("cli.py") or argv[0].endswith("__main__.py") or os.path.basename(argv[0]) == "eurocalib"):
        argv[0] = "eurocalib"
    return " ".join(shlex.quote(a) for a in argv)


def _short(v):
    """A scalar or a short list of scalars as a cell value; None when it does not fit in a cell."""
    if v is None or isinstance(v, (str, int, float, bool)):
        return v
    if isinstance(v, (list, tuple)) and len(v) <= 16 and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        return "[" + ", ".join(format_cell(float(x)) if isinstance(x, float) else str(x) for x in v) + "]"
    return _NO_CELL


_NO_CELL = object()


# conventions.md puts the unit in a key's name ("offset_s", "rotation_std_deg"); longest first
_UNIT_SUFFIXES = (("_m_s2", "m/s^2"), ("_rad_s", "rad/s"), ("_m_s", "m/s"), ("_mm", "mm"), ("_deg", "deg"),
                  ("_px", "px"), ("_ppm", "ppm"), ("_ms", "ms"), ("_ns", "ns"), ("_hz", "Hz"), ("_rad", "rad"),
                  ("_s", "s"), ("_m", "m"))


def unit_of(key: str) -> str | None:
    """The unit a report key's suffix names ("offset_std_s" -> "s"), None when it names none."""
    k = str(key).lower()
    for suffix, unit in _UNIT_SUFFIXES:
        if k.endswith(suffix) and len(k) > len(suffix):
            return unit
    return None


def _header(field: str) -> str:
    unit = unit_of(field)
    return f"{field} [{unit}]" if unit else field


def recording_table(streams: Iterable[dict]) -> Table:
    """The recording's length, for a summary: one row per stream the command read, each a dict
    {stream, kind ("frames" | "samples"), count, first_ns, last_ns} (the length is last - first
    stamp; a single stamp has length 0), and the whole recording's span from the first stamp of
    any stream to the last of any."""
    streams = [s for s in streams if s.get("count")]
    rows = [[s["stream"], (s["last_ns"] - s["first_ns"]) * 1e-9, f"{s['count']} {s['kind']}"] for s in streams]
    if len(streams) > 1:
        span = max(s["last_ns"] for s in streams) - min(s["first_ns"] for s in streams)
        rows.append(["recording", span * 1e-9, ""])
    return Table("Recording", ["stream", "length [s]", "frames / samples"], rows)


def recording_summary(streams) -> list:
    """[recording_table(STREAMS)] for a summary, or [] when no stream was given."""
    streams = list(streams)
    return [recording_table(streams)] if streams else []


def _is_transform(key, v) -> bool:
    return (str(key).startswith("T_") and isinstance(v, (list, tuple)) and len(v) == 4
            and all(isinstance(r, (list, tuple)) and len(r) == 4 for r in v))


def transform_table(title: str, T, note: str = "") -> Table:
    """A 4x4 rigid transform as a table: the rotation's columns (dimensionless) and the
    translation in m."""
    T = np.asarray(T, float)
    rows = [[f"row {i + 1}", *[float(x) for x in T[i, :3]], float(T[i, 3])] for i in range(4)]
    return Table(title, ["", "R col 1 [-]", "R col 2 [-]", "R col 3 [-]", "t [m]"], rows, note=note, digits=6)


def tables_from_report(report: dict) -> list:
    """Tables for the top-level objects of a report.json, one per key:

    - {name: {field: value}}  (e.g. cameras: {cam0: {...}, cam1: {...}}): one row per name, one
      column per scalar field (or short list of numbers);
    - [{field: value}, ...]: one row per item;
    - {field: value}: a table of field, value and unit;
    - a 4x4 `T_*` matrix: transform_table;
    - top-level short lists of numbers: one table "vectors" (field, value, unit).
    A unit named by a key's suffix (unit_of) goes into the column header or the unit column.
    Deeper structures are left to the "Full report.json" section of the page.
    """
    tables, vectors = [], []
    for key, v in report.items():
        title = str(key).replace("_", " ")
        if _is_transform(key, v):
            tables.append(transform_table(str(key), v))
        elif isinstance(v, dict) and v and all(isinstance(x, dict) for x in v.values()):
            cols: list = []
            for sub in v.values():
                for f, x in sub.items():
                    if _short(x) is not _NO_CELL and f not in cols:
                        cols.append(f)
            if cols:
                rows = [[name] + [(_short(sub.get(f)) if _short(sub.get(f)) is not _NO_CELL else None) for f in cols]
                        for name, sub in v.items()]
                tables.append(Table(title, [""] + [_header(f) for f in cols], rows))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            cols = []
            for sub in v:
                for f, x in sub.items():
                    if _short(x) is not _NO_CELL and f not in cols:
                        cols.append(f)
            if cols:
                tables.append(Table(title, [_header(f) for f in cols],
                                    [[(_short(sub.get(f)) if _short(sub.get(f)) is not _NO_CELL else None)
                                      for f in cols] for sub in v]))
        elif isinstance(v, dict) and v:
            rows = [[f, _short(x), unit_of(f) or ""] for f, x in v.items() if _short(x) is not _NO_CELL]
            if rows:
                tables.append(Table(title, ["", "value", "unit"], rows))
        elif isinstance(v, (list, tuple)) and v and isinstance(_short(v), str):  # a short list of numbers
            vectors.append([str(key), _short(v), unit_of(key) or ""])
    if vectors:
        tables.append(Table("vectors", ["", "value", "unit"], vectors))
    return tables


def write_report_from_json(out_dir, title: str, command: str | None = None, notes: Iterable[str] = (),
                           extra_tables: Iterable = (), summary: Iterable = (), details: Iterable = ()) -> Path:
    """OUT/report.html from OUT/report.json and every PNG under OUT (sorted by path).

    For the calibration commands: call it last, after report.json and the plots are written.
    Raises FileNotFoundError when OUT/report.json is missing.
    """
    out = Path(out_dir)
    report = json.loads((out / "report.json").read_text())
    images = [(p, str(p.relative_to(out).with_suffix("")).replace("_", " ")) for p in sorted(out.rglob("*.png"))]
    tables = list(extra_tables) + tables_from_report(report)
    return write_html_report(out, title, report, images=images, tables=tables, notes=notes,
                             command=command if command is not None else command_line(), summary=summary,
                             details=details)
