"""align-groundtruth's figures: the offset search, the offset over time, the tracker residuals,
the trajectory (against the shipped ground truth when there is one) and the biases."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def _plot_search(plt, r):
    s = r.search
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.5))
    ax[0].plot(s["coarse_lag_s"], s["coarse_score"], lw=1)
    ax[0].axvline(s["best_lag_s"], color="r", ls="--", lw=0.8)
    ax[0].set(xlabel="offset t_imu - t_sensor [s]", ylabel="score", title="offset search (coarse)")
    ax[1].plot(np.asarray(s["fine_lag_s"]) * 1e3, s["fine_score"], ".-", lw=1)
    ax[1].axvline(s["best_lag_s"] * 1e3, color="r", ls="--", lw=0.8)
    ax[1].set(xlabel="offset [ms]", title="offset search (fine)")
    return fig


def _plot_offset(plt, r):
    trk_t = np.asarray(r.inputs.tracker_table["t_ns"])
    tt = np.linspace(trk_t[0], trk_t[-1], 400).astype(np.int64)
    o, so = r.offset.at(tt), r.offset.std_at(tt)
    x = (tt - tt[0]) * 1e-9
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(x, o * 1e3, lw=1.2, label=f"offset ({r.offset.model})")
    ax.fill_between(x, (o - 3 * so) * 1e3, (o + 3 * so) * 1e3, alpha=0.3, label="+-3 sigma")
    ax.set(xlabel="tracker time [s]", ylabel="offset [ms]", title="tracker-to-IMU offset over time")
    ax.legend()
    return fig


def _plot_residuals(plt, r):
    rt = (r.residual_t_ns - r.inputs.tracker_table["t_ns"][0]) * 1e-9
    fig, ax = plt.subplots(2 if r.pose else 1, 1, figsize=(9, 5 if r.pose else 3), squeeze=False)
    ax[0, 0].plot(rt, r.residual_position_m * 1e3, ".", ms=1)
    ax[0, 0].axhline(3 * np.sqrt(3) * r.tracker_position_sigma_m * 1e3, color="r", lw=0.8, label="3 sigma (3-D)")
    ax[0, 0].set(ylabel="position residual [mm]", title="tracker residuals")
    ax[0, 0].legend()
    if r.pose:
        ax[1, 0].plot(rt, np.degrees(r.residual_rotation_rad), ".", ms=1)
        ax[1, 0].axhline(3 * np.sqrt(3) * np.degrees(r.tracker_rotation_sigma_rad), color="r", lw=0.8)
        ax[1, 0].set(ylabel="rotation residual [deg]")
    ax[-1, 0].set(xlabel="tracker time [s]")
    return fig


def _plot_trajectory(plt, r, comparison: dict | None):
    gt = r.groundtruth
    t0 = r.state_t_ns[0]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    ax[0].plot(gt[:, 0], gt[:, 1], lw=0.8, label="ours")
    ax[0].set(xlabel="x [m]", ylabel="y [m]", title="trajectory (tracker frame)", aspect="equal")
    if comparison is not None:
        tc = (comparison["t_ns"] - t0) * 1e-9
        ax[1].plot(tc, comparison["position_error_m"] * 1e3, lw=0.8, label="position [mm]")
        ax[1].plot(tc, comparison["rotation_error_deg"] * 10, lw=0.8, label="rotation [0.1 deg]")
        ax[1].set(xlabel="time [s]", title="ours vs shipped ground truth (position+yaw aligned)")
        ax[1].legend()
    else:
        ax[1].plot((r.state_t_ns - t0) * 1e-9, gt[:, 2], lw=0.8)
        ax[1].set(xlabel="time [s]", ylabel="z [m]", title="height")
    return fig


def _plot_biases(plt, r):
    st = (r.state_t_ns - r.state_t_ns[0]) * 1e-9
    fig, ax = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    ax[0].plot(st, r.groundtruth[:, 10:13], lw=0.8)
    ax[0].set(ylabel="gyro bias [rad/s]", title="biases")
    ax[1].plot(st, r.groundtruth[:, 13:16], lw=0.8)
    ax[1].set(ylabel="accel bias [m/s^2]", xlabel="time [s]")
    return fig


def write_plots(out: str | os.PathLike, r, comparison: dict | None = None) -> list:
    """The PNG plots of data_specs/align_groundtruth_report.md of r (an
    eurocalib.groundtruth.AlignmentResult); returns their names under OUT."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from eurocalib.util import save_figure

    figures = {"offset_search.png": _plot_search(plt, r), "offset_over_time.png": _plot_offset(plt, r),
               "residuals.png": _plot_residuals(plt, r), "trajectory.png": _plot_trajectory(plt, r, comparison),
               "biases.png": _plot_biases(plt, r)}
    for name, fig in figures.items():
        save_figure(fig, Path(out) / name)
    return list(figures)
