"""The report layer: the one HTML page skeleton every command's report.html is built on
(:mod:`eurocalib.report.page`), and per-task pages and figures built on it. It reads report
dicts and writes files; it knows no solver."""

from eurocalib.report.page import (  # noqa: F401
    Table,
    command_line,
    format_cell,
    recording_summary,
    recording_table,
    render_html_report,
    tables_from_report,
    transform_table,
    unit_of,
    write_html_report,
    write_report_from_json,
)
