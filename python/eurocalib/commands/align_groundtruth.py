"""Ground-truth alignment in space and time (EuRoC paper, section 5.2): the marker (Vicon pose) or
prism (Leica position) extrinsics T_BS, the tracker-to-IMU clock offset (t_imu = t_sensor +
time_offset_s, optionally drifting), gravity in the tracker frame, and the body trajectory at the
IMU rate, by one batch nonlinear least-squares smoother (Ceres) over every IMU sample (residuals
weighted by the noise model of the IMU's sensor.yaml, bias random-walk prior) and every tracker
sample. Initialisation is unattended: a coarse-to-fine offset search on smoothed signals (pose:
gyro vs tracker angular rate; position: accelerometer vs the tracker's second derivative), the
rotation from matched angular rates. Tracker dropouts, outliers (e.g. a Vicon frame flipping) and
irregular stamps are handled and counted.

Writes OUT/mav0/<sensor>/sensor.yaml (T_BS, time_offset_s and the drift terms),
OUT/mav0/state_groundtruth_estimate0/{data.csv,sensor.yaml} (the shipped format), OUT/report.json
(data_specs/align_groundtruth_report.md), plots and OUT/report.html. When DATASET has a
state_groundtruth_estimate0, the report compares with it after a position + yaw alignment, and
checks the input T_BS against the gyroscope. Exit 1 with the reason when the result cannot be
trusted (the outputs are still written, marked "untrusted").

The IMU noise densities come from the IMU's sensor.yaml or from --imu-noise-from (an `eurocalib
imu-noise` output, a Kalibr imu.yaml, or any dataset with mav0/<imu>/sensor.yaml). DATASET may
be a ROS bag with an IMU and a tracker topic (--topic, --stamps as for import-bag); a bag has no
noise densities, so it needs --imu-noise-from. The result is that of import-bag followed by this
command on the folder.

example:
  eurocalib align-groundtruth ../shared/data/euroc/V2_03_difficult -o out/gt
"""

from __future__ import annotations

NAME = "align-groundtruth"
HELP = "marker/prism T_BS, tracker clock offset and ground truth at the IMU rate"
ORDER = 60


def add_arguments(p):
    from eurocalib.commands import add_imu_noise_argument
    from eurocalib.sources import add_dataset_argument

    add_dataset_argument(p)
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="output folder")
    p.add_argument("--sensor", default=None, metavar="NAME",
                   help="tracker: vicon0 (pose) or leica0 (position); default: the one DATASET has")
    p.add_argument("--imu", default="imu0", metavar="NAME", help="IMU sensor (default imu0)")
    add_imu_noise_argument(p)
    p.add_argument("--offset-model", choices=["constant", "linear", "piecewise-linear"], default="linear",
                   help="tracker clock offset: constant, linear (offset + drift, default) or piecewise-linear")
    p.add_argument("--knot-spacing", type=float, default=10.0, metavar="S",
                   help="piecewise-linear offset: knot spacing in s (default 10)")
    p.add_argument("--search-range", type=float, default=2.0, metavar="S",
                   help="initial offset search over +-S seconds (default 2, at least 1)")
    p.add_argument("--smoothing", type=float, default=0.02, metavar="S",
                   help="Gaussian sigma in s applied to both signals of the offset search (default 0.02)")
    p.add_argument("--gravity", type=float, default=9.80655, metavar="G",
                   help="gravity magnitude in m/s^2, held fixed (default 9.80655)")
    p.add_argument("--outlier-threshold", type=float, default=5.0, metavar="K",
                   help="drop tracker samples whose residual exceeds K sigma after the first pass (default 5)")
    p.add_argument("--threads", type=int, default=1, metavar="N", help="solver threads (default 1)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    from eurocalib._util import add_force_argument

    add_force_argument(p)


def _pick_sensor(src, name):
    trackers = src.require(("pose", "position"), [name] if name else None, "align-groundtruth")
    for preferred in ("vicon0", "leica0"):
        if preferred in trackers:
            return preferred
    return trackers[0]


def run(args) -> int:
    from eurocalib._util import staged_output
    from eurocalib.sources import open_from_args

    with staged_output(args.output, force=args.force, inputs=[args.dataset, args.imu_noise_from]) as out, \
            open_from_args(args) as src:
        return _run(args, out, src)


def _run(args, out, src) -> int:
    import time

    import numpy as np

    from eurocalib import groundtruth, sources
    from eurocalib._util import write_json
    from eurocalib.errors import InputError, UntrustedResult

    if args.threads < 1:
        raise InputError(f"--threads {args.threads} (expected >= 1)")
    if not args.search_range >= 1.0:
        raise InputError(f"--search-range {args.search_range} (expected at least 1 s)")
    if not args.knot_spacing > 0:
        raise InputError(f"--knot-spacing {args.knot_spacing} (expected > 0 s)")
    ds = src.dataset()
    sensor = _pick_sensor(src, args.sensor)
    src.require("imu", [args.imu], "align-groundtruth")
    noise, noise_path = sources.imu_noise(src, args.imu, args.imu_noise_from)
    ds.sensor(args.imu).imu_noise = noise  # the cached sensor.yaml that groundtruth.align reads
    t = time.perf_counter()
    r = groundtruth.align(ds, sensor=sensor, imu=args.imu, offset_model=args.offset_model,
                          knot_spacing_s=args.knot_spacing, search_range_s=args.search_range,
                          smoothing_s=args.smoothing, gravity=args.gravity,
                          outlier_threshold=args.outlier_threshold, threads=args.threads)
    solve_s = time.perf_counter() - t
    written = groundtruth.write_outputs(out, r)
    report = build_report(r, args, ds, sensor, solve_s)
    report["imu_noise_from"] = str(noise_path)
    report["outputs"] = [str(p.relative_to(out)) for p in written] + ["report.json"]
    if not args.no_plots:
        report["outputs"] += write_plots(out, r, report)
    write_json(out / "report.json", report)
    try:
        from eurocalib.report import write_report_from_json
    except ImportError:  # pragma: no cover - the compare engineer's module
        write_report_from_json = None
    if write_report_from_json is not None:
        write_report_from_json(out, f"align-groundtruth: {sensor} of {ds.root}", command="align-groundtruth",
                               notes=["EuRoC data: ETH Zurich ASL, Burri et al., IJRR 2016."])
    print(f"{sensor}: offset {report['time_offset']['offset_s']:+.6f} s "
          f"(+-{report['time_offset']['offset_std_s'] * 1e3:.3f} ms), "
          f"T_BS rotation std {max(report['T_BS_rotation_std_deg']):.4f} deg, "
          f"translation std {max(report['T_BS_translation_std_mm']):.3f} mm; "
          f"{r['cleaning']['num_used']} tracker samples, {len(r['state_t_ns'])} states, {solve_s:.1f} s")
    ref = report.get("reference", {})
    if "shipped_groundtruth" in ref:
        c = ref["shipped_groundtruth"]
        print(f"vs shipped ground truth (position+yaw aligned): {c['rotation_rmse_deg']:.3f} deg, "
              f"{c['position_rmse_mm']:.2f} mm RMSE")
    if "shipped_T_BS" in ref:
        c = ref["shipped_T_BS"]
        print(f"vs input T_BS: {c['rotation_difference_deg']:.3f} deg, {c['translation_difference_mm']:.2f} mm; "
              f"gyro supports {c['supported_by_gyro']}")
    print(f"wrote {args.output}")
    if report["status"] != "ok":
        raise UntrustedResult("; ".join(report["status_reason"]))
    return 0


def _stats(d, scale=1.0):
    return {k: float(v) * scale for k, v in d.items()}


def build_report(r, args, ds, sensor, solve_s) -> dict:
    import numpy as np

    from eurocalib import _core, groundtruth

    cov = np.asarray(r["T_BS_cov"])
    pose = r["sensor_type"] == "pose"
    ref_ns = int(r["offset_reference_ns"])
    trk_t = r["tracker_table"]["t_ns"]
    t_first, t_last = int(trk_t[0]), int(trk_t[-1])
    off = {
        "model": r["offset_model"],
        "convention": "t_imu = t_sensor + offset(t_sensor)",
        "reference_ns": ref_ns,
        "offset_s": float(groundtruth.offset_at(r, ref_ns)),
        "offset_std_s": float(groundtruth.offset_std_at(r, ref_ns)[0]),
        "offset_first_s": float(groundtruth.offset_at(r, t_first)),
        "offset_last_s": float(groundtruth.offset_at(r, t_last)),
        "change_over_sequence_s": float(groundtruth.offset_at(r, t_last) - groundtruth.offset_at(r, t_first)),
        "params": [float(x) for x in r["offset_params"]],
        "params_std": [float(np.sqrt(max(0.0, c))) for c in np.diag(np.asarray(r["offset_cov"]))] if np.size(r["offset_cov"]) else [],
        "search": {"range_s": args.search_range, "smoothing_s": args.smoothing,
                   "best_lag_s": r["search"]["best_lag_s"], "best_score": r["search"]["best_score"],
                   "second_peak_score": r["search"]["second_peak_score"],
                   "signal": "|gyro| vs |tracker angular rate|" if pose else "|accel|^2 vs tracker second derivative"},
    }
    if r["offset_model"] == "linear":
        off["drift_ppm"] = float(r["offset_params"][1] * 1e6)
        off["drift_std_ppm"] = off["params_std"][1] * 1e6
    if r["offset_model"] == "piecewise-linear":
        off["knot_spacing_s"] = float(r["knot_spacing_s"])
    g = np.asarray(r["gravity_in_tracker"])
    gt = np.asarray(r["groundtruth"])
    cl = dict(r["cleaning"])
    report = {
        "format": "eurocalib-align-groundtruth-report",
        "version": 1,
        "command": "align-groundtruth",
        "status": "ok" if r["usable"] else "untrusted",
        "status_reason": [s for s in r["unusable_reason"].split("; ") if s],
        "dataset": str(ds.root),
        "sensor": sensor,
        "sensor_type": r["sensor_type"],
        "imu": r["imu"],
        "T_BS": np.asarray(r["T_BS"]).tolist(),
        "T_BS_rotation_std_deg": (np.degrees(np.sqrt(np.maximum(0, np.diag(cov)[:3])))).tolist() if pose else [0.0, 0.0, 0.0],
        "T_BS_translation_std_mm": (np.sqrt(np.maximum(0, np.diag(cov)[3:])) * 1e3).tolist(),
        "T_BS_rotation_estimated": pose,
        "time_offset": off,
        "gravity": {"in_tracker_m_s2": g.tolist(), "magnitude_m_s2": float(np.linalg.norm(g)),
                    "tilt_from_minus_z_deg": float(np.degrees(np.arccos(np.clip(-g[2] / np.linalg.norm(g), -1, 1)))),
                    "direction_std_deg": r["gravity_direction_std_deg"]},
        "biases": groundtruth.bias_statistics(gt),
        "residuals": {
            "imu_whitened": {"rotation": _stats(r["imu_rotation_whitened"]),
                             "position_velocity": _stats(r["imu_position_velocity_whitened"]),
                             "bias_random_walk": _stats(r["imu_bias_whitened"])},
            "tracker": {
                "position_sigma_mm": r["tracker_position_sigma_m"] * 1e3,
                "rotation_sigma_deg": float(np.degrees(r["tracker_rotation_sigma_rad"])),
                "position_mm": _stats(r["tracker_position_m"], 1e3),
                "rotation_deg": _stats(r["tracker_rotation_rad"], np.degrees(1.0)),
                "position_whitened_rms": float(r["tracker_position_m"]["rms"] / (np.sqrt(3) * r["tracker_position_sigma_m"])),
                "rotation_whitened_rms": float(r["tracker_rotation_rad"]["rms"] / (np.sqrt(3) * r["tracker_rotation_sigma_rad"])) if pose else None,
            },
        },
        "tracker_stream": cl,
        "groundtruth": {"num_states": int(len(r["state_t_ns"])), "first_ns": int(r["state_t_ns"][0]),
                        "last_ns": int(r["state_t_ns"][-1])},
        "solver": {"iterations": r["num_iterations"], "converged": bool(r["converged"]),
                   "final_cost": r["final_cost"], "core_time_s": r["solve_time_s"], "wall_time_s": solve_s},
        "reference": {},
    }
    # Compare with what DATASET ships: its tracker T_BS and its ground truth.
    shipped = r["sensor_yaml"]
    T_in = np.asarray(shipped.T_BS)
    T_ours = np.asarray(r["T_BS"])
    R_in = groundtruth.project_so3(T_in[:3, :3])
    if pose and not np.allclose(T_in, np.eye(4)):
        imu_t = r["imu_table"]
        trk = r["tracker_table"]
        rms_ours = _core.groundtruth_angular_rate_rms(imu_t["t_ns"], imu_t["values"], trk["t_ns"], trk["values"],
                                                      off["offset_s"], T_ours[:3, :3], args.smoothing)
        rms_in = _core.groundtruth_angular_rate_rms(imu_t["t_ns"], imu_t["values"], trk["t_ns"], trk["values"],
                                                    off["offset_s"], R_in, args.smoothing)
        report["reference"]["shipped_T_BS"] = {
            "T_BS": T_in.tolist(),
            "rotation_difference_deg": float(groundtruth.rotation_angle_deg(R_in.T @ T_ours[:3, :3])),
            "translation_difference_mm": float(np.linalg.norm(T_in[:3, 3] - T_ours[:3, 3]) * 1e3),
            "angular_rate_rms_ours_rad_s": float(rms_ours),
            "angular_rate_rms_shipped_rad_s": float(rms_in),
            "supported_by_gyro": "ours" if rms_ours < rms_in else "shipped",
            "note": "RMS of |gyro - bias - R_BS w_tracker| on the smoothed, offset-matched signals",
        }
    gt_dir = ds.mav0 / "state_groundtruth_estimate0"
    if (gt_dir / "data.csv").is_file():
        ref = _core.read_timed_table(str(gt_dir / "data.csv"), "groundtruth")
        c = groundtruth.compare_groundtruth(r["state_t_ns"], gt, ref["t_ns"], ref["values"])
        r["_comparison"] = c
        entry = {k: v for k, v in c.items() if not isinstance(v, np.ndarray)}
        trk = r["tracker_table"]
        offs = groundtruth.offset_at(r, trk["t_ns"])
        tv = trk["values"] if pose else trk["values"][:, :3]
        imp = groundtruth.implied_T_BS(ref["t_ns"], ref["values"], trk["t_ns"], tv, offs)
        own = groundtruth.implied_T_BS(r["state_t_ns"], gt, trk["t_ns"], tv, offs)
        entry["implied_t_BS_m"] = imp["t_BS"].tolist()
        entry["implied_t_BS_vs_ours_mm"] = float(np.linalg.norm(imp["t_BS"] - T_ours[:3, 3]) * 1e3)
        entry["implied_t_BS_scatter_mm"] = (imp["t_BS_scatter_m"] * 1e3).tolist()
        entry["ours_t_BS_scatter_mm"] = (own["t_BS_scatter_m"] * 1e3).tolist()
        if pose:
            R_impl = imp["R_BS"]
            entry["implied_R_BS"] = R_impl.tolist()
            entry["implied_R_BS_vs_ours_deg"] = float(groundtruth.rotation_angle_deg(R_impl.T @ T_ours[:3, :3]))
            entry["implied_R_BS_vs_input_deg"] = float(groundtruth.rotation_angle_deg(R_impl.T @ R_in))
            imu_t = r["imu_table"]
            entry["angular_rate_rms_implied_rad_s"] = float(_core.groundtruth_angular_rate_rms(
                imu_t["t_ns"], imu_t["values"], trk["t_ns"], trk["values"], off["offset_s"], R_impl, args.smoothing))
        entry["implied_note"] = ("implied_*: the extrinsics the shipped ground truth implies with the raw tracker "
                                 "samples (mean of R_RB^T R_RS and of R_RB^T (p_RS - p_RB) at t + offset); "
                                 "*_scatter_mm: per-axis std of the per-sample lever arms (how closely a ground "
                                 "truth follows the tracker)")
        report["reference"]["shipped_groundtruth"] = entry
    return report


def write_plots(out, r, report) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from eurocalib import groundtruth
    from eurocalib._util import save_figure

    files = []
    s = r["search"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.5))
    ax[0].plot(s["coarse_lag_s"], s["coarse_score"], lw=1)
    ax[0].axvline(s["best_lag_s"], color="r", ls="--", lw=0.8)
    ax[0].set(xlabel="offset t_imu - t_sensor [s]", ylabel="score", title="offset search (coarse)")
    ax[1].plot(np.asarray(s["fine_lag_s"]) * 1e3, s["fine_score"], ".-", lw=1)
    ax[1].axvline(s["best_lag_s"] * 1e3, color="r", ls="--", lw=0.8)
    ax[1].set(xlabel="offset [ms]", title="offset search (fine)")
    save_figure(fig, out / "offset_search.png")
    files.append("offset_search.png")

    trk_t = np.asarray(r["tracker_table"]["t_ns"])
    tt = np.linspace(trk_t[0], trk_t[-1], 400).astype(np.int64)
    o = groundtruth.offset_at(r, tt)
    so = groundtruth.offset_std_at(r, tt)
    x = (tt - tt[0]) * 1e-9
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(x, o * 1e3, lw=1.2, label=f"offset ({r['offset_model']})")
    ax.fill_between(x, (o - 3 * so) * 1e3, (o + 3 * so) * 1e3, alpha=0.3, label="+-3 sigma")
    ax.set(xlabel="tracker time [s]", ylabel="offset [ms]", title="tracker-to-IMU offset over time")
    ax.legend()
    save_figure(fig, out / "offset_over_time.png")
    files.append("offset_over_time.png")

    rt = (np.asarray(r["residual_t_ns"]) - trk_t[0]) * 1e-9
    pose = r["sensor_type"] == "pose"
    fig, ax = plt.subplots(2 if pose else 1, 1, figsize=(9, 5 if pose else 3), squeeze=False)
    sp = r["tracker_position_sigma_m"]
    ax[0, 0].plot(rt, np.asarray(r["residual_position_m"]) * 1e3, ".", ms=1)
    ax[0, 0].axhline(3 * np.sqrt(3) * sp * 1e3, color="r", lw=0.8, label="3 sigma (3-D)")
    ax[0, 0].set(ylabel="position residual [mm]", title="tracker residuals")
    ax[0, 0].legend()
    if pose:
        ax[1, 0].plot(rt, np.degrees(r["residual_rotation_rad"]), ".", ms=1)
        ax[1, 0].axhline(3 * np.sqrt(3) * np.degrees(r["tracker_rotation_sigma_rad"]), color="r", lw=0.8)
        ax[1, 0].set(ylabel="rotation residual [deg]")
    ax[-1, 0].set(xlabel="tracker time [s]")
    save_figure(fig, out / "residuals.png")
    files.append("residuals.png")

    gt = np.asarray(r["groundtruth"])
    st = (np.asarray(r["state_t_ns"]) - r["state_t_ns"][0]) * 1e-9
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    ax[0].plot(gt[:, 0], gt[:, 1], lw=0.8, label="ours")
    ax[0].set(xlabel="x [m]", ylabel="y [m]", title="trajectory (tracker frame)", aspect="equal")
    c = r.get("_comparison")
    if c is not None:
        ax[1].plot((c["t_ns"] - r["state_t_ns"][0]) * 1e-9, c["position_error_m"] * 1e3, lw=0.8, label="position [mm]")
        ax[1].plot((c["t_ns"] - r["state_t_ns"][0]) * 1e-9, c["rotation_error_deg"] * 10, lw=0.8, label="rotation [0.1 deg]")
        ax[1].set(xlabel="time [s]", title="ours vs shipped ground truth (position+yaw aligned)")
        ax[1].legend()
    else:
        ax[1].plot(st, gt[:, 2], lw=0.8)
        ax[1].set(xlabel="time [s]", ylabel="z [m]", title="height")
    save_figure(fig, out / "trajectory.png")
    files.append("trajectory.png")

    fig, ax = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    ax[0].plot(st, gt[:, 10:13], lw=0.8)
    ax[0].set(ylabel="gyro bias [rad/s]", title="biases")
    ax[1].plot(st, gt[:, 13:16], lw=0.8)
    ax[1].set(ylabel="accel bias [m/s^2]", xlabel="time [s]")
    save_figure(fig, out / "biases.png")
    files.append("biases.png")
    return files
