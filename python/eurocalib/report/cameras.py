"""calibrate-cameras' figures and the tables of its report.html, from the solver's result and
report.json's keys."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _noise_check(widening) -> str:
    """pass when the halves differ by what noise gives in 99 % of runs (nothing widened), FAIL
    when beyond it; empty when the widening could not be judged."""
    if not widening or widening.get("widened") is None:
        return ""
    return "FAIL" if widening["widened"] else "pass"


def _imager_map(plt, grid_u, grid_v, values, width, height, title, path):
    """A px map over the imager (image axes, v down) with a colour bar and contour lines."""
    from eurocalib.util import save_figure

    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    v = np.asarray(values, float)
    finite = v[np.isfinite(v)]
    top = float(np.percentile(finite, 99)) if finite.size else 1.0
    im = ax.imshow(v, extent=(grid_u[0], grid_u[-1], grid_v[-1], grid_v[0]), cmap="viridis", vmin=0.0,
                   vmax=top if top > 0 else 1.0, aspect="equal", interpolation="bilinear")
    if finite.size and finite.max() > finite.min():
        cs = ax.contour(np.asarray(grid_u), np.asarray(grid_v), v, levels=6, colors="w", linewidths=0.6)
        ax.clabel(cs, fmt="%.3g", fontsize=7)
    ax.set(xlim=(0, width - 1), ylim=(height - 1, 0), xlabel="u [px]", ylabel="v [px]", title=title)
    fig.colorbar(im, ax=ax, label="[px]", shrink=0.8)
    save_figure(fig, path)


def _density(ax, x, y, extent, bins, colorbar_label="corners per bin"):
    """Points as a 2-D histogram on a log colour scale: hundreds of thousands of corners drawn as
    markers take seconds and saturate into one blot, a histogram takes milliseconds and keeps the
    density readable. extent: (x0, x1, y0, y1); empty bins stay blank."""
    from matplotlib.colors import LogNorm

    h, xe, ye = np.histogram2d(x, y, bins=bins, range=[extent[:2], sorted(extent[2:])])
    h = np.where(h > 0, h, np.nan).T
    if extent[2] > extent[3]:  # image axes: v grows downwards
        h = h[::-1]
    top = np.nanmax(h) if np.isfinite(h).any() else 1.0
    im = ax.imshow(h, extent=(xe[0], xe[-1], ye[0], ye[-1]) if extent[2] < extent[3] else (xe[0], xe[-1], ye[-1], ye[0]),
                   origin="lower" if extent[2] < extent[3] else "upper", aspect="auto", cmap="viridis",
                   norm=LogNorm(vmin=1, vmax=max(top, 2)), interpolation="nearest")
    cb = ax.figure.colorbar(im, ax=ax, label=colorbar_label, shrink=0.85)
    if top >= 20:  # past 10: the decades alone label the bar
        from matplotlib.ticker import FuncFormatter

        # The minor ticks of a log bar and mathtext "10^2" labels take a third of the figure's time.
        cb.ax.minorticks_off()
        cb.ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))


def _residual_panels(plt, path: Path, c: dict, result, i: int) -> None:
    """One camera's residual density, residual vs radius, per-frame RMS and corner coverage."""
    from eurocalib.util import save_figure

    name = c["name"]
    uv, res, inl, t = result.residuals(i)
    ok = inl & np.isfinite(res).all(axis=1)
    cam = result.camera_model(i)
    fig, ax = plt.subplots(2, 2, figsize=(12, 9.6), constrained_layout=True)
    ax = ax.ravel()
    r = res[ok]
    lim = max(1.0, float(np.percentile(np.abs(r), 99.9))) if len(r) else 1.0
    _density(ax[0], r[:, 0], r[:, 1], (-lim, lim, -lim, lim), 160)
    bad = (~inl) & np.isfinite(res).all(axis=1)
    if bad.any():
        ax[0].scatter(res[bad, 0], res[bad, 1], s=4, c="r", label=f"outliers ({bad.sum()})")
        ax[0].legend(loc="upper right")
    ax[0].set(xlim=(-lim, lim), ylim=(-lim, lim), aspect="equal", xlabel="du [px]", ylabel="dv [px]",
              title=f"{name}: residuals (RMS {c['reprojection_rms_px']:.3f} px)")
    rad = np.hypot(uv[ok, 0] - cam.params[2], uv[ok, 1] - cam.params[3])
    norm = np.linalg.norm(r, axis=1)
    if len(rad):
        _density(ax[1], rad, norm, (0.0, float(rad.max()) or 1.0, 0.0, float(np.percentile(norm, 99.9)) or 1.0),
                 (160, 120))
    ax[1].set(xlabel="distance from the principal point [px]", ylabel="|residual| [px]",
              title="residual vs radius")
    t0 = int(t.min()) if len(t) else 0
    frames, inv = np.unique(t[ok], return_inverse=True)
    sq = np.bincount(inv, weights=(r ** 2).sum(axis=1))
    n = np.bincount(inv)
    ax[2].plot((frames - t0) * 1e-9, np.sqrt(sq / np.maximum(n, 1)), ".", ms=2)
    ax[2].set(xlabel="time [s]", ylabel="frame RMS [px]", title="per-frame RMS")
    _density(ax[3], uv[ok, 0], uv[ok, 1], (0.0, float(cam.width), float(cam.height), 0.0),
             (max(1, cam.width // 8), max(1, cam.height // 8)))
    ax[3].set(xlim=(0, cam.width), ylim=(cam.height, 0), aspect="equal",
              title=f"corner coverage ({100 * c['coverage']:.0f}% of cells)", xlabel="u [px]", ylabel="v [px]")
    save_figure(fig, path)


def write_plots(out: Path, result, cross_validation: dict | None = None) -> list:
    """Residual scatter, residual norm vs radius, per-frame RMS over time, coverage; the projection
    uncertainty map and, with cross-validation, the map of the halves' difference; per camera of
    result (an eurocalib.cameras.CalibrationResult). The figures are drawn on every core
    (util.forked_map): each takes about a second of matplotlib, as long as the solve."""
    import functools

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from eurocalib.util import forked_map

    paths, tasks, maps = [], [], []  # the four-panel figures first: they take the most (one per worker)
    for i, c in enumerate(result.cameras):
        name = c["name"]
        cam = result.camera_model(i)
        tasks.append(functools.partial(_residual_figure, plt, out / "plots" / f"{name}_residuals.png", c, result, i))
        paths.append((out / "plots" / f"{name}_residuals.png",
                      f"{name}: residual scatter, residual vs radius, per-frame RMS, coverage"))
        u = result.projection_uncertainty(i)
        if len(u["grid_u"]) and np.isfinite(u["median"]):
            p = out / "plots" / f"{name}_projection_uncertainty.png"
            maps.append(functools.partial(
                _imager_map, plt, u["grid_u"], u["grid_v"], u["std_px"], cam.width, cam.height,
                f"{name}: projection uncertainty at {u['distance_m']:.2f} m (median {u['median']:.3f} px)", p))
            paths.append((p, f"{name}: 1-sigma projection uncertainty [px] of points at {u['distance_m']:.2f} m "
                             "(the median target distance), from the full covariance"))
        cv = (cross_validation or {}).get("cameras", {}).get(name)
        if cv and cv.get("projection_diff_px"):
            p = out / "plots" / f"{name}_cross_validation.png"
            maps.append(functools.partial(
                _imager_map, plt, cv["grid_u"], cv["grid_v"], cv["diff_px"], cam.width, cam.height,
                f"{name}: cross-validation difference (median {cv['projection_diff_px']['median']:.3f} px)", p))
            exp = cv.get("expected_px") or {}
            paths.append((p, f"{name}: projection difference [px] between the calibrations of two disjoint halves "
                             f"of the frames (rotation fitted); noise alone predicts a median of "
                             f"{exp.get('median') or float('nan'):.3f} px"))
    forked_map(lambda draw: draw(), tasks + maps)
    return paths


def _residual_figure(plt, path: Path, c: dict, result, i: int) -> None:
    # Two by two, 12 in wide (1320 px at save_figure's 110 dpi) with 12 pt text: the page's
    # 1100 px column shows it at 0.8 of its size, text 14 px high, where four panels in a row
    # 20 in wide were shrunk to 0.47 and their 10 pt text to 7 px.
    with plt.rc_context({"font.size": 12}):
        _residual_panels(plt, path, c, result, i)


def _pm(v, s, scale=1.0):
    """'v ± s' (times scale), v to the decimal of the second significant digit of s."""
    import math

    from eurocalib.report import format_cell

    v = float(v) * scale
    if s is None or not math.isfinite(float(s)) or float(s) <= 0:
        return format_cell(v)
    s = float(s) * scale
    decimals = max(0, 1 - math.floor(math.log10(s)))
    return f"{v:.{decimals}f} \u00b1 {s:.{decimals}f}"


def html_tables(report: dict):
    """(summary, tables) of report.html: per camera the RMS and the projection uncertainty (and the
    cross-validation difference); the stereo transform (matrix, baseline, rotation, each with its
    standard deviation); the intrinsics."""
    from eurocalib.report import Table

    cams = report["cameras"]
    rows = [[n, e["reprojection_rms_px"], e["frames_used"], e["frames_rejected"], e["corners_used"],
             e["corners_rejected"], e["coverage"]] for n, e in cams.items()]
    summary = [Table("Cameras", ["camera", "RMS [px]", "frames", "rejected", "corners", "rejected",
                                 "coverage [fraction]"], rows)]
    pu = [[n, e["projection_uncertainty_px"]["distance_m"], e["projection_uncertainty_px"]["median"],
           e["projection_uncertainty_px"]["p95"], e["projection_uncertainty_px"]["max"],
           (e.get("projection_uncertainty_at_infinity_px") or {}).get("median"),
           (e.get("projection_uncertainty_at_infinity_px") or {}).get("p95"),
           (e.get("projection_uncertainty_intrinsics_only_px") or {}).get("median"),
           (e.get("projection_uncertainty_intrinsics_only_px") or {}).get("p95"),
           ((e.get("cross_validation") or {}).get("widening") or {}).get("factor", 1.0)]
          for n, e in cams.items() if e.get("projection_uncertainty_px")]
    if pu:
        summary.append(Table("Projection uncertainty", ["camera", "distance [m]", "median [px]", "p95 [px]", "max [px]",
                                                        "at infinity median [px]", "at infinity p95 [px]",
                                                        "intrinsics only median [px]", "intrinsics only p95 [px]",
                                                        "widened by [-]"],
                             pu, note="1-sigma radius sqrt(trace Var(q)) over a grid of the imager. Tied to the target "
                                      "frames (points at the median target distance, and at infinity), propagated from "
                                      "the covariance of every parameter (intrinsics, extrinsics, target poses) as mrcal "
                                      "does: the uncertainty of a comparison with another calibration with the best "
                                      "rotation fitted (compare's fitted difference). Intrinsics only: the intrinsics' "
                                      "marginal covariance with the rays held in the camera: the uncertainty of swapping "
                                      "in other intrinsics as a user does (compare's intrinsics-only difference); larger, "
                                      "as a principal-point shift counts in full. With --cross-validate, every figure is "
                                      "widened by the factor shown when the halves differ beyond the noise."))
    cv = [[n, e["cross_validation"]["projection_diff_px"]["median"], e["cross_validation"]["projection_diff_px"]["p95"],
           e["cross_validation"]["projection_diff_px"]["max"], (e["cross_validation"].get("expected_px") or {}).get("median"),
           (e["cross_validation"].get("expected_px") or {}).get("p95"),
           (e["cross_validation"].get("widening") or {}).get("factor"),
           _noise_check(e["cross_validation"].get("widening"))]
          for n, e in cams.items() if (e.get("cross_validation") or {}).get("projection_diff_px")]
    if "cross_validation" in report:
        h = report["cross_validation"]["halves"]
        summary.append(Table("Cross-validation", ["camera", "difference median [px]", "difference p95 [px]",
                                                  "difference max [px]", "noise-only median [px]", "noise-only p95 [px]",
                                                  "uncertainty widened by [-]", "within noise (99 %)"], cv,
                             exceeded={(i, 7) for i, r in enumerate(cv) if r[7] == "FAIL"},
                             passed={(i, 7) for i, r in enumerate(cv) if r[7] == "pass"},
                             note=f"Two calibrations from disjoint halves of the frames ({report['cross_validation']['block_s']:g} s "
                                  f"time blocks, {h[0]['frames']} and {h[1]['frames']} frames, status {h[0]['status']} / "
                                  f"{h[1]['status']}), projection difference with the implied rotation fitted. Noise alone "
                                  "predicts sqrt(u_a^2 + u_b^2) of the halves' uncertainties u at infinity; a much larger "
                                  "difference is model error. Beyond what noise gives in 99 % of runs, every stated "
                                  "uncertainty is widened by the larger of the whole-imager (RMS) and worst-5 % (p95) "
                                  "ratios of the difference to that prediction."))
    e = report.get("T_cam1_cam0")
    tables = []
    if e:
        T = np.asarray(e["T"])
        ts = e["translation_std_m"]
        summary.append(Table("T_cam1_cam0", ["quantity", "value"], [
            ["baseline [mm]", _pm(e["baseline_m"], e.get("baseline_std_m"), 1e3)],
            ["rotation angle [deg]", _pm(e["rotation_deg"], e.get("rotation_angle_std_deg"))],
            ["rotation std per axis [deg]", " ".join(f"{v:.3g}" for v in e["rotation_std_deg"])],
            ["translation x [mm]", _pm(T[0, 3], ts[0], 1e3)],
            ["translation y [mm]", _pm(T[1, 3], ts[1], 1e3)],
            ["translation z [mm]", _pm(T[2, 3], ts[2], 1e3)]],
            note="cam1_from_cam0 (x_cam1 = T x_cam0, Kalibr's T_cn_cnm1), with 1-sigma standard deviations; "
                 "rotation std of the rotation vector of R = Exp(delta) R_est, axes of cam1."))
        tables.append(Table("T_cam1_cam0 matrix", ["row", "R col 1 [-]", "R col 2 [-]", "R col 3 [-]", "t [m]"],
                            [[f"row {k + 1}", *map(float, T[k, :3]), float(T[k, 3])] for k in range(4)], digits=6))
    for n, c in cams.items():
        units = ["px"] * 4 + ["-"] * 4
        tables.append(Table(f"{n} intrinsics", ["parameter", "value", "std", "unit"],
                            [[k, v, s, u] for k, v, s, u in zip(c["parameter_names"], c["intrinsics"], c["intrinsics_std"], units)]))
    return summary, tables
