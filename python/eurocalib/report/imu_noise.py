"""imu-noise's figures (the Allan deviation with the fitted model and its terms, the recording
over time) and the tables of its report.html."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from eurocalib.report.page import Table
from eurocalib.util import save_figure

# Where each term's coefficient is read off its own line (IEEE Std 952): N at tau = 1 s on the
# -1/2 line, K at tau = 3 s on the +1/2 line; B where the bias-instability term matters most (its
# flat part, 0.664 B for flicker).
_COLOURS = ["tab:red", "tab:green", "tab:blue"]  # x, y, z
_READ_AT = {"white noise": ("N", 1.0), "random walk": ("K", 3.0), "bias instability": ("B", None)}


def _mark_term(ax, tau, term, total, label, colour, named: bool):
    """The term's reading point on its dashed line; the first axis of a panel also names the term
    there, so that the plot says which line is which."""
    if label not in _READ_AT:
        return
    symbol, t = _READ_AT[label]
    if t is None:
        t = float(tau[int(np.argmax(term / total))])
    if not tau[0] <= t <= tau[-1]:
        return
    y = float(np.exp(np.interp(np.log(t), np.log(tau), np.log(term))))
    ax.plot([t], [y], "o", mfc="none", mec=colour, ms=6)
    if named:
        ax.annotate(f"{symbol}: {label}", (t, y), textcoords="offset points", xytext=(5, 5), fontsize=8)


def write_plots(out: Path, result: dict, curves: dict, units: dict, axis_names) -> list:
    """OUT/allan.png (per axis: measured with +-1 std, the fit and its terms) and OUT/overview.png
    (the block means over time); returns (path, caption) pairs. result: imu_noise.analyse()'s;
    curves: axis -> (fit adev, {term: adev}) at the measured taus; units: sensor -> unit names;
    axis_names: the six axes in the order of the block-mean columns. The two figures are drawn
    on two processes (util.forked_map)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from eurocalib.util import forked_map

    images = [(out / "allan.png", "Allan deviation per axis (+-1 std band) with the fitted model and its terms "
                                  "(white noise -1/2, bias instability, random walk +1/2); the circles mark where N "
                                  "(tau = 1 s), K (tau = 3 s) and B are read off their terms"),
              (out / "overview.png", "the recording: block means over time")]
    draw = [lambda: _allan_figure(plt, images[0][0], result, curves, units),
            lambda: _overview_figure(plt, images[1][0], result, units, axis_names)]
    forked_map(lambda f: f(), draw)
    return images


def _allan_figure(plt, p: Path, result: dict, curves: dict, units: dict) -> None:
    from matplotlib.ticker import FuncFormatter

    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2))
    colours = _COLOURS
    for ax, sensor in zip(axes, ("gyro", "accel")):
        rows = [a for a in result["per_axis"] if a["axis"].startswith(sensor)]
        for a, col in zip(rows, colours):
            tau, adev, sd = (np.asarray(a["allan"][k]) for k in ("tau_s", "adev", "adev_std"))
            ax.fill_between(tau, np.maximum(adev - sd, adev * 1e-3), adev + sd, color=col, alpha=0.15, lw=0)
            ax.loglog(tau, adev, ".", color=col, ms=3.5, label=f"{a['axis']} measured")
            total, terms = curves[a["axis"]]
            ax.loglog(tau, total, "-", color=col, lw=1.2, label=f"{a['axis']} fit ({a['model']['model']})")
            for label, term in terms.items():
                if np.max(term / total) > 0.05:  # terms that never matter would only stretch the axis
                    ax.loglog(tau, term, "--", color=col, lw=0.7, alpha=0.8)
                    _mark_term(ax, tau, term, total, label, col, named=a is rows[0])
        lo = min(float(np.min(a["allan"]["adev"])) for a in rows)
        hi = max(float(np.max(a["allan"]["adev"])) for a in rows)
        ax.set_ylim(lo / 4, hi * 2)
        ax.set_xlabel("tau [s]")
        ax.set_ylabel(f"Allan deviation [{units[sensor]['adev']}]")
        ax.set_title(f"{sensor}: measured, fit (solid), terms (dashed), o: N K B", fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.minorticks_off()  # minor ticks of log axes cost more than all the rest of the plot
        for a in (ax.xaxis, ax.yaxis):  # plain "1e-05" labels: mathtext "10^-5" is slow to lay out
            a.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.legend(fontsize=7)
    save_figure(fig, p)


def _overview_figure(plt, p: Path, result: dict, units: dict, axis_names) -> None:
    colours = _COLOURS
    log = result["log"]
    means = np.asarray(log["block_means"])
    t = (np.arange(len(means)) + 0.5) * float(log["block_s"]) / 3600.0
    fig, axes = plt.subplots(2, 1, figsize=(12, 6.5), sharex=True)
    # Hours of 1 s means: drawn as the min-max band of at most 1500 groups, which keeps every step.
    group = max(1, math.ceil(len(means) / 1500))
    n_groups = len(means) // group
    tg = t[:n_groups * group].reshape(n_groups, group).mean(axis=1)
    for ax, sensor, cols in zip(axes, ("gyro", "accel"), (range(0, 3), range(3, 6))):
        for c, col in zip(cols, colours):
            v = (means[:n_groups * group, c] - np.median(means[:, c])).reshape(n_groups, group)
            label = f"{axis_names[c]} (median {np.median(means[:, c]):+.4g})"
            if group == 1:
                ax.plot(tg, v[:, 0], lw=0.5, color=col, label=label)
            else:
                ax.fill_between(tg, v.min(axis=1), v.max(axis=1), color=col, alpha=0.5, lw=0, label=label)
        ax.set_ylabel(f"{sensor} - median [{units[sensor]['adev']}]")
        ax.legend(fontsize=7, loc="upper right")
        ax.grid(True, alpha=0.3)
        for e in result["checks"]["static"]["events"]:
            ax.axvline(e["t_s"] / 3600.0, color="k", lw=0.8, ls=":")
    axes[-1].set_xlabel("time since the first sample [h]")
    fig.suptitle(f"{float(log['block_s']):g} s means of every axis (dotted: steps the static check flagged)")
    save_figure(fig, p)


def html_tables(result: dict, values: dict, for_calibration: bool, sensor_keys: dict) -> list:
    """The noise per axis, and the sensor.yaml values (sensor_keys: the sensor.yaml key names)."""
    rows = []
    for a in result["per_axis"]:
        m = a["model"]
        rows.append([a["axis"], a["noise_density"], a["noise_density_std"], a["random_walk"], a["random_walk_std"],
                     a["bias_instability"], a["bias_instability_std"], m.get("bias_correlation_time_s"), m["model"],
                     m["adev_at_1s"]])
    return [
        Table("Noise per axis (continuous time)", [
            "axis", "noise density", "std", "random walk", "std", "bias instability B", "std", "correlation time [s]",
            "model", "ADEV at 1 s"], rows,
            note="units: gyro rad/s/sqrt(Hz), rad/s^2/sqrt(Hz), rad/s; accel m/s^2/sqrt(Hz), m/s^3/sqrt(Hz), m/s^2"),
        Table("sensor.yaml (" + ("inflated for calibration" if for_calibration else "measured") + ")",
              ["key", "value", "std", "axis"],
              [[k, values[k], values[k + "_std"], values[k + "_axis"]] for k in sensor_keys.values()]),
    ]
