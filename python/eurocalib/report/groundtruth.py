"""align-groundtruth's figures: the offset search, the offset over time, the tracker residuals,
the trajectory (against the shipped ground truth when there is one) and the biases."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

# A line plot is at most a few thousand pixels wide: per bucket of consecutive samples its lowest
# and highest sample draw everything a pixel column shows of the line (min-max decimation), so a
# 20-minute flight at 200 Hz is drawn from 2 x _BUCKETS points per line instead of 240,000.
_BUCKETS = 2000


def _envelope(x, y):
    """(x, y) of a line reduced to its first, last and each bucket's lowest and highest sample, in order."""
    x, y = np.asarray(x), np.asarray(y)
    n = len(y)
    if n <= 4 * _BUCKETS:
        return x, y
    w = int(np.ceil(n / _BUCKETS))
    m = n // w * w
    yb = y[:m].reshape(-1, w)
    base = np.arange(yb.shape[0]) * w
    keep = np.concatenate([[0, n - 1], base + np.argmin(yb, axis=1), base + np.argmax(yb, axis=1), np.arange(m, n)])
    keep = np.unique(keep)
    return x[keep], y[keep]


def _lines(ax, x, Y, **kw):
    """ax.plot of each column of Y against x, each through _envelope."""
    Y = np.asarray(Y)
    for c in range(Y.shape[1] if Y.ndim > 1 else 1):
        ax.plot(*_envelope(x, Y[:, c] if Y.ndim > 1 else Y), **kw)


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
    step = max(1, len(gt) // (4 * _BUCKETS))  # a path in the plane: every step-th state (200 Hz is dense)
    ax[0].plot(gt[::step, 0], gt[::step, 1], lw=0.8, label="ours")
    ax[0].set(xlabel="x [m]", ylabel="y [m]", title="trajectory (tracker frame)", aspect="equal")
    if comparison is not None:
        tc = (comparison["t_ns"] - t0) * 1e-9
        _lines(ax[1], tc, comparison["position_error_m"] * 1e3, lw=0.8, label="position [mm]")
        _lines(ax[1], tc, comparison["rotation_error_deg"] * 10, lw=0.8, label="rotation [0.1 deg]")
        ax[1].set(xlabel="time [s]", title="ours vs shipped ground truth (position+yaw aligned)")
        ax[1].legend()
    else:
        _lines(ax[1], (r.state_t_ns - t0) * 1e-9, gt[:, 2], lw=0.8)
        ax[1].set(xlabel="time [s]", ylabel="z [m]", title="height")
    return fig


def _plot_biases(plt, r):
    st = (r.state_t_ns - r.state_t_ns[0]) * 1e-9
    fig, ax = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    for c, color in enumerate(("C0", "C1", "C2")):  # one color per axis, as plot() of the three columns
        _lines(ax[0], st, r.groundtruth[:, 10 + c], lw=0.8, color=color)
    ax[0].set(ylabel="gyro bias [rad/s]", title="biases")
    for c, color in enumerate(("C0", "C1", "C2")):
        _lines(ax[1], st, r.groundtruth[:, 13 + c], lw=0.8, color=color)
    ax[1].set(ylabel="accel bias [m/s^2]", xlabel="time [s]")
    return fig


def write_plots(out: str | os.PathLike, r, comparison: dict | None = None) -> list:
    """The PNG plots of data_specs/align_groundtruth_report.md of r (an
    eurocalib.groundtruth.AlignmentResult); returns their names under OUT. The figures are drawn
    on every core (util.forked_map: matplotlib holds the GIL, so threads would not overlap them)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from eurocalib.util import forked_map, save_figure

    figures = {"offset_search.png": lambda: _plot_search(plt, r), "offset_over_time.png": lambda: _plot_offset(plt, r),
               "residuals.png": lambda: _plot_residuals(plt, r),
               "trajectory.png": lambda: _plot_trajectory(plt, r, comparison), "biases.png": lambda: _plot_biases(plt, r)}

    def draw(name):
        save_figure(figures[name](), Path(out) / name)
        return name

    return forked_map(draw, list(figures))


# ---------------------------------------------------------------------------------------------
# report.json sections (data_specs/align_groundtruth_report.md), from an AlignmentResult

def stats_section(d, scale=1.0):
    return {k: (int(v) if k == "count" else float(v) * scale) for k, v in d.items()}


def time_offset_section(r) -> dict:
    o = r.offset
    ref_ns = o.reference_ns
    trk_t = r.inputs.tracker_table["t_ns"]
    first, last = float(o.at(int(trk_t[0]))), float(o.at(int(trk_t[-1])))
    params_std = [float(np.sqrt(max(0.0, c))) for c in np.diag(o.cov)] if o.cov.size else []
    off = {
        "model": o.model,
        "convention": "t_imu = t_sensor + offset(t_sensor)",
        "reference_ns": ref_ns,
        "offset_s": float(o.at(ref_ns)),
        "offset_std_s": float(o.std_at(ref_ns)[0]),
        "offset_std_white_s": float(o.std_at(ref_ns, white=True)[0]),
        "offset_first_s": first,
        "offset_last_s": last,
        "change_over_sequence_s": last - first,
        "params": [float(x) for x in o.params],
        "params_std": params_std,
        "search": {"range_s": r.inputs.search_range_s, "smoothing_s": r.inputs.smoothing_s,
                   "best_lag_s": r.search["best_lag_s"], "best_score": r.search["best_score"],
                   "second_peak_score": r.search["second_peak_score"],
                   "signal": "|gyro| vs |tracker angular rate|" if r.pose else "|accel|^2 vs tracker second derivative"},
    }
    if o.model == "linear":
        off["drift_ppm"] = float(o.params[1] * 1e6)
        off["drift_std_ppm"] = params_std[1] * 1e6 if params_std else 0.0
    if o.model == "piecewise-linear":
        off["knot_spacing_s"] = float(o.knot_spacing_s)
    return off


def residual_section(r) -> dict:
    res = r.residuals
    sp, sr = r.tracker_position_sigma_m, r.tracker_rotation_sigma_rad
    return {
        "imu_whitened": {"rotation": stats_section(res["imu_rotation_whitened"]),
                         "position_velocity": stats_section(res["imu_position_velocity_whitened"]),
                         "bias_random_walk": stats_section(res["imu_bias_whitened"])},
        "tracker": {
            "position_sigma_mm": sp * 1e3,
            "rotation_sigma_deg": float(np.degrees(sr)),
            "position_mm": stats_section(res["tracker_position_m"], 1e3),
            "rotation_deg": stats_section(res["tracker_rotation_rad"], np.degrees(1.0)),
            "position_whitened_rms": float(res["tracker_position_m"]["rms"] / (np.sqrt(3) * sp)),
            "rotation_whitened_rms": float(res["tracker_rotation_rad"]["rms"] / (np.sqrt(3) * sr)) if r.pose else None,
        },
    }


def trust_section(r) -> dict:
    """The final residuals against the noise model and the limits they were checked against."""
    f, lim = r.fit, r.fit_limits
    return {
        "tracker_position_rms_per_axis_mm": f["tracker_position_rms_per_axis_m"] * 1e3,
        "tracker_rotation_rms_per_axis_deg": float(np.degrees(f["tracker_rotation_rms_per_axis_rad"])),
        "tracker_position_whitened_rms": f["tracker_position_whitened_rms"],
        "tracker_rotation_whitened_rms": f["tracker_rotation_whitened_rms"],
        "outlier_fraction": f["outlier_fraction"],
        "imu_chi2_per_n": {"gyroscope": f["gyro_chi2_per_n"], "accelerometer": f["accel_chi2_per_n"],
                           "bias_random_walk": f["bias_chi2_per_n"]},
        "limits": {"tracker_position_sigma_mm": lim["tracker_position_sigma_m"] * 1e3,
                   "tracker_rotation_sigma_deg": float(np.degrees(lim["tracker_rotation_sigma_rad"])),
                   "max_tracker_noise_ratio": lim["max_tracker_noise_ratio"],
                   "max_tracker_whitened_rms": lim["max_tracker_whitened_rms"],
                   "max_outlier_fraction": lim["max_outlier_fraction"],
                   "max_imu_chi2_per_n": lim["max_imu_chi2_per_n"], "min_segment_s": lim["min_segment_s"]},
    }


def imu_model_section(r) -> dict:
    """The IMU matrices of the final fit (identity, std zero, for the calibrated model)."""
    m = r.imu_model
    return {"convention": "w_raw = M_g w + b_g, a_raw = M_a a + b_a (the gyroscope defines the body frame: M_g lower triangular, M_a full)",
            "gyro_matrix": m["gyro_matrix"].tolist(), "gyro_matrix_std": m["gyro_matrix_std"].tolist(),
            "accel_matrix": m["accel_matrix"].tolist(), "accel_matrix_std": m["accel_matrix_std"].tolist()}


def shipped_T_BS_sentence(section: dict) -> str:
    """reference.shipped_T_BS in one sentence: the input rotation against ours, and which one the
    gyroscope supports."""
    s = section
    return (f"input T_BS is {s['rotation_difference_deg']:.2f} deg ({s['translation_difference_mm']:.1f} mm) from ours; "
            f"gyro residual RMS {s['angular_rate_rms_shipped_rad_s']:.4f} rad/s with the input rotation, "
            f"{s['angular_rate_rms_ours_rad_s']:.4f} with ours: the gyroscope supports "
            f"{'ours' if s['supported_by_gyro'] == 'ours' else 'the input'}")
