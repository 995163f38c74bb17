"""compare's outputs from its report dict: the terminal table, the heatmaps of the projection
difference and the tables of report.html."""

from __future__ import annotations

import numpy as np

from eurocalib.io.tolerances import _BASIS_SIGMA, DEFAULT_TOLERANCES, N_SIGMA, _fmt


def _f(v, fmt="{:.3f}"):
    return "-" if v is None else fmt.format(v)


def format_table(report: dict) -> str:
    """A compact plain-text table of the comparison, for the terminal."""
    lines = []
    if report["cameras"]:
        lines.append(f"{'camera':<10} {'proj. diff intrinsics-only [px]':>33} {'proj. diff fitted [px]':>27}")
        lines.append(f"{'':<10} {'median':>11}{'p95':>11}{'max':>11} {'median':>9}{'p95':>9}{'max':>9}")
        for n, c in report["cameras"].items():
            pd = c.get("projection_diff_px")
            if pd is None:
                lines.append(f"{n:<10} {'(not comparable)':>33}")
                continue
            a, b = pd["intrinsics_only"], pd["fitted"]
            lines.append(f"{n:<10} {a['median']:>11.4f}{a['p95']:>11.4f}{a['max']:>11.4f} "
                         f"{b['median']:>9.4f}{b['p95']:>9.4f}{b['max']:>9.4f}")
        lines.append("")
    rows = [(n, s) for n, s in report["sensors"].items() if "rotation_deg" in s or "time_offset_ms" in s]
    if rows:
        lines.append(f"{'sensor':<28} {'rot [deg]':>10} {'trans [mm]':>11} {'x':>8} {'y':>8} {'z':>8} {'dt [ms]':>9}")
        for n, s in rows:
            t = s.get("translation_mm") or {}
            dt = (s.get("time_offset_ms") or {}).get("difference")
            lines.append(f"{n:<28} {_f(s.get('rotation_deg'), '{:.4f}'):>10} {_f(t.get('total'), '{:.3f}'):>11} "
                         f"{_f(t.get('x'), '{:.2f}'):>8} {_f(t.get('y'), '{:.2f}'):>8} {_f(t.get('z'), '{:.2f}'):>8} "
                         f"{_f(dt, '{:.3f}'):>9}")
        lines.append("")
    for p in report["camera_pairs"]:
        lines.append(f"pair {p['pair'][0]}-{p['pair'][1]}: relative rotation {p['relative_rotation_deg']:.4f} deg, "
                     f"baseline {p['baseline_mm']['candidate']:.2f} vs {p['baseline_mm']['reference']:.2f} mm "
                     f"(diff {p['baseline_mm']['difference']:+.3f} mm)")
    for n, r in (report.get("reprojection") or {}).items():
        if r.get("candidate"):
            lines.append(f"reprojection {n}: RMS candidate {r['candidate']['rms_px']:.4f} px, reference "
                         f"{r['reference']['rms_px']:.4f} px over {r['corners']} corners in {r['frames']} frames")
    if report["unmatched"]["candidate_only"] or report["unmatched"]["reference_only"]:
        lines.append(f"unmatched: candidate only {report['unmatched']['candidate_only']}, "
                     f"reference only {report['unmatched']['reference_only']}")
    for c in report.get("tolerance_checks", []):
        if c["exceeded"]:
            lines.append(f"EXCEEDED {c['quantity']}: {c['value']:.4g} > {c['limit']:.4g}")
    if "tolerance_checks" in report:
        lines.append(f"tolerances: {report['status']} ({len(report['tolerance_checks'])} checks)")
    v = report.get("verdict")
    if v:
        by = {}
        for c in v["checks"]:
            by[c["basis"]] = by.get(c["basis"], 0) + 1
        lines.append("")
        lines.append(f"verdict: {v['status']} ({len(v['checks'])} checks: "
                     + ", ".join(f"{k} against {'the stated uncertainty' if b == _BASIS_SIGMA else 'the ' + b}"
                                 for b, k in by.items()) + ")")
        lines += [f"  differs: {r}" for r in v["reasons"]]
        lines += [f"  not compared: {s}" for s in v["skipped"]]
    return "\n".join(lines).rstrip() + "\n"


def _projection_limits(report: dict, camera: str) -> dict:
    """mode -> (limit px, "stat <= limit px (basis)") of the check that judged that map."""
    out = {}
    for c in (report.get("verdict") or {}).get("checks", []):
        if c["subject"] != camera or not c["key"].startswith("projection_diff_px."):
            continue
        _, mode, stat = c["key"].split(".")
        if mode not in out or stat == "p95":
            basis = "3σ of the stated uncertainty" if c["basis"] == _BASIS_SIGMA else c["basis"]
            out[mode] = (c["limit"], f"limit: {stat} ≤ {c['limit']:.3g} px ({basis})")
    return out


def heatmap_scale(raw: dict, fit: dict, limits: dict) -> float:
    """Upper end of the heatmaps' fixed colour scale, px: twice the larger limit, or the observed
    99th percentile of the two maps when that is larger, so a map far inside its limit stays dark
    and one beyond it does not saturate."""
    lim = max([v[0] for v in limits.values()] or [DEFAULT_TOLERANCES["projection_diff_px"]["fitted"]["p95"]])
    vals = np.concatenate([np.ravel(raw["diff_px"]), np.ravel(fit["diff_px"])])
    vals = vals[np.isfinite(vals)]
    p99 = float(np.percentile(vals, 99)) if vals.size else 0.0
    return max(2.0 * lim, p99)


def save_heatmap(path, name: str, raw: dict, fit: dict, limits: dict | None = None) -> float:
    """PNG with the intrinsics-only and fitted projection-difference maps side by side, on one
    fixed colour scale (heatmap_scale) with each map's limit drawn as a contour and marked on the
    colour bar. limits: mode -> (limit px, label), as _projection_limits; default tolerances when
    None. Returns the top of the colour scale (px)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from eurocalib.util import save_figure

    if limits is None:
        limits = {m: (v["p95"], f"limit: p95 ≤ {v['p95']:.3g} px (default tolerance)")
                  for m, v in DEFAULT_TOLERANCES["projection_diff_px"].items()}
    vmax = heatmap_scale(raw, fit, limits)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.3), constrained_layout=True)
    u, v = raw["grid_u"], raw["grid_v"]
    extent = [u[0], u[-1], v[-1], v[0]]
    for ax, mode, r, title in ((axes[0], "intrinsics_only", raw, "intrinsics only"),
                               (axes[1], "fitted", fit, f"rotation fitted ({fit['fitted_rotation_deg']:.3f} deg)")):
        im = ax.imshow(r["diff_px"], extent=extent, origin="upper", cmap="viridis", vmin=0, vmax=vmax,
                       interpolation="nearest", aspect="equal")
        lim = limits.get(mode)
        d = np.asarray(r["diff_px"], float)
        if lim and np.isfinite(d).any() and np.nanmax(d) > lim[0] > np.nanmin(d):
            ax.contour(u, v, d, levels=[lim[0]], colors="red", linewidths=1.5)
        ax.set_title(f"{name}: {title}\nmedian {r['median']:.3g}, p95 {r['p95']:.3g}, max {r['max']:.3g} px"
                     + (f"\n{lim[1]}" if lim else ""), fontsize=9)
        ax.set_xlabel("u [px]")
        ax.set_ylabel("v [px]")
    cb = fig.colorbar(im, ax=axes, shrink=0.9, label="projection difference [px]")
    marks: dict = {}  # limit -> the maps it belongs to
    for mode, (lim, _) in limits.items():
        if lim <= vmax:
            marks.setdefault(lim, []).append("intr. only" if mode == "intrinsics_only" else "fitted")
            cb.ax.axhline(lim, color="red", linewidth=2)
    ticks = [t for t in cb.get_ticks() if 0 <= t <= vmax and all(abs(t - m) > 0.06 * vmax for m in marks)]
    every = sorted(ticks + list(marks))
    cb.set_ticks(every)
    cb.set_ticklabels([f"{t:.3g}: limit" + ("" if len(marks) == 1 else f", {' + '.join(marks[t])}") if t in marks
                       else f"{t:.3g}" for t in every])
    fig.suptitle(f"colour scale fixed at 0 to {vmax:.3g} px (twice the limit, or the 99th percentile when larger); "
                 f"red: the limit", fontsize=9)
    save_figure(fig, path)
    return vmax


def summary_table(report: dict):
    """The verdict's checks as the page's summary: one row per check (a camera's parameters as
    one row, the one furthest out in sigmas), each with its unit, limit, basis and pass/fail."""
    from eurocalib.report import Table

    rows, passed, failed = [], set(), set()
    v = report["verdict"]  # judged by eurocalib.compare
    params: dict = {}
    for c in v["checks"]:
        if c["key"] == "parameter_sigma":
            w = params.get(c["subject"])
            if w is None or c["n_sigma"] > w[0]["n_sigma"]:
                params[c["subject"]] = (c, (w[1] if w else 0) + 1)
            else:
                params[c["subject"]] = (w[0], w[1] + 1)
    seen = set()
    order = {}  # rows grouped by sensor, in the order the sensors first appear
    for c in v["checks"]:
        order.setdefault(c["subject"], len(order))
    for c in sorted(v["checks"], key=lambda c: order[c["subject"]]):
        if c["key"] == "parameter_sigma":
            if c["subject"] in seen:
                continue
            seen.add(c["subject"])
            c, n = params[c["subject"]]
        u = f" {c['unit']}" if c["unit"] else ""
        if c["key"] == "parameter_sigma":
            fails = sum(1 for x in v["checks"] if x["subject"] == c["subject"] and x["key"] == "parameter_sigma"
                        and not x["passed"])
            quantity = f"intrinsics: {n} parameters, furthest out: {c['quantity'].split()[-1]}"
            diff = f"{_fmt(c['value'])}{u} ({c['n_sigma']:.2g}σ)"
            limit = f"{_fmt(c['limit'])}{u} ({c['limit'] / c['sigma']:.2g}σ)"
            ok = fails == 0
        else:
            quantity = c["quantity"][len(c["subject"]) + 1:] + f" [{c['unit']}]"
            diff, limit, ok = f"{_fmt(c['value'])}{u}", f"{_fmt(c['limit'])}{u}", c["passed"]
        if c["basis"] == _BASIS_SIGMA:
            k = "3σ" if c["dof"] == 1 else f"3σ-equivalent ({c['dof']}-D)"
            basis = f"{k} of the stated uncertainty, σ = {_fmt(c['sigma'])}{u} ({' + '.join(c['sigma_from'])})"
        else:
            basis = c["basis"]
        (passed if ok else failed).add((len(rows), 5))
        result = "pass" if ok else "FAIL"
        if ok and c.get("significant") and c.get("below_practical_tolerance"):
            b = c["below_practical_tolerance"]
            result = (f"pass: distinguishable, but p95 {_fmt(b['projection_diff_p95_px'])} px <= "
                      f"{_fmt(b['limit_px'])} px")
        rows.append([c["subject"], quantity, diff, limit, basis, result])
    agree_px = (report.get("practical_tolerance") or {}).get("projection_agree_px",
                                                             DEFAULT_TOLERANCES["projection_agree_px"])
    note = ("Differences are candidate minus reference. Each is judged against the standard deviations the inputs' "
            "report.json files state (beyond 3 combined σ: differ; a camera's intrinsics jointly, as one χ² of the "
            "vector), else against the default tolerances of data_specs/tolerances.md; a --tolerances file overrides "
            "both for the quantities it names. A camera whose intrinsics-only projection difference p95 is at most "
            f"{_fmt(agree_px)} px agrees whatever "
            "its σ count (statistically distinguishable is not different in practice).")
    return Table(f"Summary: {v['status']}", ["sensor", "quantity", "difference", "limit", "judged by", "result"],
                 rows, note=note, exceeded=failed, passed=passed)


def html_tables(report: dict) -> list:
    """The detail tables of OUT/report.html (eurocalib.report.Table), from the report dict."""
    from eurocalib.report import Table

    tables = []
    crow = []
    for n, c in report["cameras"].items():
        pd = c.get("projection_diff_px")
        if pd:
            for mode, label in (("intrinsics_only", "intrinsics only"), ("fitted", "rotation fitted")):
                s = pd[mode]
                crow.append([n, label, s["median"], s["p95"], s["max"], s["rms"], f"{s['num_valid']} / {s['num_points']}",
                             s.get("rotation_deg")])
    if crow:
        tables.append(Table("Projection difference over the imager",
                            ["camera", "mode", "median [px]", "p95 [px]", "max [px]", "rms [px]", "valid grid points",
                             "fitted rotation [deg]"], crow,
                            note="Over a grid on the reference imager; 'rotation fitted' first fits the rotation implied "
                                 "by the two intrinsics (points at infinity), which can hide a principal-point shift."))
    for n, c in report["cameras"].items():
        if c.get("parameters"):
            ps = c["parameters"]
            has_c = any("candidate_std" in r for r in ps)
            has_r = any("reference_std" in r for r in ps)
            cols = (["parameter", "unit", "candidate", "reference", "difference"] + (["σ candidate"] if has_c else [])
                    + (["σ reference"] if has_r else []) + (["difference [σ]"] if has_c or has_r else []))
            rows, bad = [], set()
            k = len(cols) - 1
            for i, r in enumerate(ps):
                row = [r["name"], r.get("unit") or "1", r["candidate"], r["reference"],
                       r["difference"]]
                row += ([r.get("candidate_std")] if has_c else []) + ([r.get("reference_std")] if has_r else [])
                if has_c or has_r:
                    ds = r.get("difference_sigma")
                    row.append(ds)
                    if ds is not None and abs(ds) > N_SIGMA:
                        bad.add((i, k))
                rows.append(row)
            tables.append(Table(f"{n} intrinsics parameters", cols, rows, digits=9, exceeded=bad,
                                note="unit '1': dimensionless distortion coefficient. difference [σ] per parameter is "
                                     "for reading: the verdict tests the vector jointly against the full covariance "
                                     "(parameters_joint), as the parameters are correlated."))
    srows = []
    for n, s in report["sensors"].items():
        if "rotation_deg" not in s:
            continue
        t = s.get("translation_mm") or {}
        to = s.get("time_offset_ms") or {}
        srows.append([n, s.get("sensor_type"), s.get("rotation_deg"), t.get("total"), t.get("x"), t.get("y"), t.get("z"),
                      to.get("candidate"), to.get("reference"), to.get("difference")])
    if srows:
        tables.append(Table("Extrinsics T_BS and time offsets (candidate - reference)",
                            ["sensor", "type", "rotation [deg]", "translation [mm]", "x [mm]", "y [mm]", "z [mm]",
                             "offset cand. [ms]", "offset ref. [ms]", "offset diff. [ms]"], srows))
    if report["camera_pairs"]:
        tables.append(Table("Camera pairs", ["pair", "relative rotation [deg]", "baseline cand. [mm]",
                                             "baseline ref. [mm]", "baseline diff. [mm]", "rel. translation [mm]"],
                            [["-".join(p["pair"]), p["relative_rotation_deg"], p["baseline_mm"]["candidate"],
                              p["baseline_mm"]["reference"], p["baseline_mm"]["difference"],
                              p["relative_translation_mm"]] for p in report["camera_pairs"]]))
    if report.get("reprojection"):
        tables.append(Table("Reprojection on shared detections (target poses re-solved)",
                            ["camera", "frames", "corners", "RMS cand. [px]", "RMS ref. [px]", "median cand. [px]",
                             "median ref. [px]"],
                            [[n, r["frames"], r["corners"], (r["candidate"] or {}).get("rms_px"),
                              (r["reference"] or {}).get("rms_px"), (r["candidate"] or {}).get("median_px"),
                              (r["reference"] or {}).get("median_px")] for n, r in report["reprojection"].items()]))

    def frames(side):
        e = report[side]
        ph = e.get("placeholder_T_BS") or {}
        parts = [f"{n}: {why}" for n, why in ph.items()]
        if e.get("cameras_relative_to"):
            parts.append(f"cameras relative to {e['cameras_relative_to']}")
        return "; ".join(parts) or "every T_BS relative to the body"

    inputs = Table("Inputs", ["", "path", "kind", "uncertainties from", "frames"],
                   [["candidate", report["candidate"]["path"], report["candidate"]["kind"],
                     report["candidate"].get("std_source") or "none", frames("candidate")],
                    ["reference", report["reference"]["path"], report["reference"]["kind"],
                     report["reference"].get("std_source") or "none", frames("reference")]])
    matched = Table("Sensors", ["", "names"],
                    [["matched", ", ".join(report["matched"])],
                     ["candidate only", ", ".join(report["unmatched"]["candidate_only"])],
                     ["reference only", ", ".join(report["unmatched"]["reference_only"])]])
    return tables + [inputs, matched]
