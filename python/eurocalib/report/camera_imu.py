"""What a person reads of a calibrate-imu-camera run: report.html, the printed summary and the
motion advice, all from report.json's keys alone (data_specs/calibrate_imu_camera_report.md), so
a report.json written by any version of the solver renders the same way.

    >>> from eurocalib.report import camera_imu as camera_imu_report                         # doctest: +SKIP
    >>> report["motion_advice"] = camera_imu_report.motion_advice(report)   # doctest: +SKIP
    >>> camera_imu_report.write_html(out, report, images)                  # doctest: +SKIP
    >>> print("\\n".join(camera_imu_report.summary_lines(report)))          # doctest: +SKIP

The page shows first what says whether the calibration is good: each camera's T_BS (matrix,
translation in mm, rotation as angle-axis and roll/pitch/yaw) with the standard deviations the
information matrix predicts, the time offsets, gravity in the target frame, the IMU residuals in
units of their noise sigma, the excitation per body axis, the IMU model check and, when the
sequence lacks a motion, which motion to add and for how long.
"""

from __future__ import annotations

import math

import numpy as np

# The advised motion: a swing of +-ADVICE_AMPLITUDE_DEG about the axis, ADVICE_FREQUENCY_HZ
# swings per second, whose rms rate is A * 2 pi f / sqrt(2) (1.16 rad/s for 30 deg at 0.5 Hz).
ADVICE_AMPLITUDE_DEG = 30.0
ADVICE_FREQUENCY_HZ = 0.5
# An axis is brought up to this fraction of the best-excited axis' rms rate (and at least twice
# the solver's minimum): the rotation then constrains every component of T_BS comparably.
ADVICE_BALANCE = 0.5
ADVICE_MIN_SECONDS = 10.0
AXES = "xyz"


def _camera_axis(T_BS, k: int) -> str:
    """The camera axis closest to body axis k, signed ("-y"): body e_k in camera coordinates is
    row k of R_BS (T_BS = body_from_camera)."""
    row = np.asarray(T_BS, float)[k, :3]
    j = int(np.argmax(np.abs(row)))
    return ("+" if row[j] >= 0 else "-") + AXES[j]


def _round_up(seconds: float, step: float = 5.0) -> float:
    return max(ADVICE_MIN_SECONDS, step * math.ceil(seconds / step))


def motion_advice(report: dict) -> dict:
    """report.json's `motion_advice`: what motion to add to the sequence, from its excitation and
    standard deviations (data_specs/calibrate_imu_camera_report.md).

    An axis whose rms rotation rate r is below the target t = max(ADVICE_BALANCE * best axis,
    2 * min_rotation_excitation_rad_s) gets a swing about it of rms rate w; appended for d seconds
    to a sequence of T seconds, the axis' rms rate becomes sqrt((r^2 T + w^2 d) / (T + d)), which
    reaches t for d = T (t^2 - r^2) / (w^2 - t^2) (rounded up to 5 s, at least 10 s). A translation
    component beyond its limit is observed through rotation about the two other body axes; a time
    offset beyond its limit through changes of the rotation rate."""
    opts = report["solver"]["options"]
    rates = [float(v) for v in report["excitation"]["rotation_rms_rad_s"]]
    duration = float(report["solver"]["spline_end_s"] - report["solver"]["spline_start_s"])
    ref = report["cameras"][0] if report["cameras"] else None
    w = math.radians(ADVICE_AMPLITUDE_DEG) * 2 * math.pi * ADVICE_FREQUENCY_HZ / math.sqrt(2)
    target = max(ADVICE_BALANCE * max(rates), 2 * opts["min_rotation_excitation_rad_s"])
    swing = f"by +-{ADVICE_AMPLITUDE_DEG:g} deg, about one swing every {1 / ADVICE_FREQUENCY_HZ:g} s"
    items = []
    for k, r in enumerate(rates):
        if r >= target:
            continue
        d = _round_up(duration * (target ** 2 - r ** 2) / (w ** 2 - target ** 2))
        about = f"the body {AXES[k]} axis" + (f" ({ref['name']}'s {_camera_axis(ref['T_BS'], k)} axis)" if ref else "")
        excited = "not excited" if r < opts["min_rotation_excitation_rad_s"] else "weakly excited"
        items.append({"quantity": f"rotation about body {AXES[k]}", "axis": AXES[k],
                      "reason": f"rotation about the body {AXES[k]} axis is {excited} (rms rate {r:.3g} rad/s, "
                                f"target {target:.3g} rad/s)",
                      "motion": f"rotate about {about} {swing}, for {d:g} s more, keeping the target in view",
                      "add_seconds": d})
    weak = {it["axis"] for it in items}
    for c in report["cameras"]:
        if c["translation_std_mm"] > opts["max_translation_std_mm"]:
            k = int(np.argmax(c["translation_axis_std_mm"]))
            others = [AXES[i] for i in range(3) if i != k and AXES[i] not in weak]
            if others:
                items.append({"quantity": f"{c['name']} translation {AXES[k]}", "axis": None,
                              "reason": f"{c['name']}: translation std {c['translation_std_mm']:.3g} mm > "
                                        f"{opts['max_translation_std_mm']:g} mm, largest along body {AXES[k]}",
                              "motion": f"rotate more about the body {' and '.join(others)} axes {swing}: a "
                                        f"lever arm along {AXES[k]} shows only in rotation about the other axes",
                              "add_seconds": ADVICE_MIN_SECONDS})
        if opts["estimate_time_offset"] and c["time_offset_std_s"] > opts["max_time_offset_std_s"]:
            items.append({"quantity": f"{c['name']} time offset", "axis": None,
                          "reason": f"{c['name']}: time offset std {c['time_offset_std_s'] * 1e3:.3g} ms > "
                                    f"{opts['max_time_offset_std_s'] * 1e3:g} ms",
                          "motion": "move with quick reversals of the rotation (angular acceleration), "
                                    f"{swing} or faster, for {ADVICE_MIN_SECONDS:g} s more",
                          "add_seconds": ADVICE_MIN_SECONDS})
    return {"needed": bool(items), "target_rotation_rms_rad_s": target, "sequence_seconds": duration,
            "items": items}


def rotation_summary(T_BS) -> dict:
    """A rotation in words people read: angle (deg) and unit axis of the rotation vector, and
    roll/pitch/yaw (deg, R = Rz(yaw) Ry(pitch) Rx(roll))."""
    from scipy.spatial.transform import Rotation

    from eurocalib import geometry

    R = np.asarray(T_BS, float)[:3, :3]
    w = geometry.rot_to_rotvec(R)
    angle = float(np.linalg.norm(w))
    yaw, pitch, roll = Rotation.from_matrix(R).as_euler("ZYX", degrees=True)
    return {"angle_deg": math.degrees(angle), "axis": (w / angle if angle > 0 else np.array([1.0, 0, 0])).tolist(),
            "roll_deg": float(roll), "pitch_deg": float(pitch), "yaw_deg": float(yaw)}


def _std_rows(report: dict) -> list:
    """(camera, quantity, std, limit, unit, exceeded) of every T_BS component and time offset."""
    opts = report["solver"]["options"]
    rows = []
    for c in report["cameras"]:
        for k in range(3):
            rows.append([c["name"], f"rotation about body {AXES[k]}", c["rotation_axis_std_deg"][k], None, "deg", False])
        rows.append([c["name"], "rotation, total (sqrt trace)", c["rotation_std_deg"], opts["max_rotation_std_deg"],
                     "deg", c["rotation_std_deg"] > opts["max_rotation_std_deg"]])
        for k in range(3):
            rows.append([c["name"], f"translation {AXES[k]}", c["translation_axis_std_mm"][k], None, "mm", False])
        rows.append([c["name"], "translation, total (sqrt trace)", c["translation_std_mm"],
                     opts["max_translation_std_mm"], "mm", c["translation_std_mm"] > opts["max_translation_std_mm"]])
        if opts["estimate_time_offset"]:
            lim = opts["max_time_offset_std_s"] * 1e3
            rows.append([c["name"], "time offset", c["time_offset_std_s"] * 1e3, lim, "ms",
                         c["time_offset_std_s"] * 1e3 > lim])
    return rows


def summary_lines(report: dict) -> list[str]:
    """The printed summary: per camera T_BS and the time offset with their standard deviations,
    the IMU fit, the motion advice, the IMU model choice and the target-scale check."""
    lines = []
    for c in report["cameras"]:
        T = np.asarray(c["T_BS"], float)
        rot = rotation_summary(T)
        t_mm, ts = 1e3 * T[:3, 3], c["translation_axis_std_mm"]
        rs = c["rotation_axis_std_deg"]
        lines.append(f"{c['name']}: t_BS [{t_mm[0]:+.2f} {t_mm[1]:+.2f} {t_mm[2]:+.2f}] mm "
                     f"(std {ts[0]:.2f} {ts[1]:.2f} {ts[2]:.2f} mm), rotation {rot['angle_deg']:.3f} deg "
                     f"(rpy {rot['roll_deg']:+.3f} {rot['pitch_deg']:+.3f} {rot['yaw_deg']:+.3f} deg; std about "
                     f"body x y z {rs[0]:.4f} {rs[1]:.4f} {rs[2]:.4f} deg)")
        lines.append(f"{c['name']}: time offset {c['time_offset_s'] * 1e3:+.3f} +- {c['time_offset_std_s'] * 1e3:.3f} ms, "
                     f"reprojection rms {c['reprojection_rms_px']:.3f} px ({c['num_frames']} frames)")
    imu = report["imu"]
    g = imu["gravity_in_target_m_s2"]
    g_mag = (f"|g| {np.linalg.norm(g):.5f} +- {imu['gravity_magnitude_std_m_s2']:.2g} m/s^2"
             if imu.get("gravity_magnitude_estimated") else f"|g| {np.linalg.norm(g):.5f} m/s^2 held")
    lines.append(f"imu: gyro residual rms {imu['gyro_residual_rms_sigma']:.2f} sigma, accel "
                 f"{imu['accel_residual_rms_sigma']:.2f} sigma; gravity in target [{g[0]:+.3f} {g[1]:+.3f} {g[2]:+.3f}] "
                 f"m/s^2, {g_mag} (direction std {' '.join(f'{v:.3f}' for v in imu['gravity_direction_std_deg'])} deg)")
    advice = report.get("motion_advice") or motion_advice(report)
    for it in advice["items"]:
        lines.append(f"advice: {it['reason']}: {it['motion']}")
    return lines + _model_lines(report)


def _model_lines(report: dict) -> list[str]:
    """The IMU model chosen and why (with the rejected calibrated fit), and the target-scale check."""
    lines = []
    sel = report.get("imu_model_selection")
    if sel:
        test = (f"score test chi^2 = {sel['statistic']:.1f} on {sel['dof']} dof" if sel["statistic"] is not None
                and not sel["skipped"] else "score test skipped")
        lines.append(f"imu model: {report['imu_model']} ({test}; {sel['reason']})")
        for m, f in ((sel.get("prediction") or {}).get("candidates") or {}).items():
            tot = f["held_out_cost_total"]
            d = f["halves_translation_difference_mm"]
            lines.append(f"  {m}: held-out cost {'failed' if tot is None else f'{tot:.1f}'}, halves' lever arms "
                         f"{'n/a' if d is None else f'{d:.2f} mm'} apart")
        fit = sel.get("calibrated_fit")
        for c in (fit or {}).get("cameras", []):
            d = c["difference_to_chosen_T_BS"]
            lines.append(f"  calibrated fit {c['name']}: T_BS {d['rotation_deg']:.3f} deg / {d['translation_mm']:.2f} mm "
                         f"from the chosen one; gyro residual rms {fit['gyro_residual_rms_sigma']:.2f} sigma")
    if "target_scale_check" in report:
        lines.append(f"target scale: {report['target_scale_check']['message']}")
    cv = report.get("cross_validation")
    for c in (cv or {}).get("cameras") or []:
        t, r = c["translation"], c["rotation"]
        groups = [c[g] for g in ("rotation", "translation", "time_offset") if g in c]
        offset = f", time offsets {c['time_offset']['n_sigma_max']:.1f}" if "time_offset" in c else ""
        verdict = "within 3 sigma" if all(g["passed"] for g in groups) else "stds widened"
        lines.append(f"cross-validation {c['name']}: halves' T_BS {t['difference_norm_mm']:.2f} mm / "
                     f"{r['difference_norm_deg']:.3f} deg apart, worst {max(t['n_sigma_max'], r['n_sigma_max']):.1f} "
                     f"stated sigmas{offset} ({verdict})")
    return lines


def _matrix_table(c: dict):
    from eurocalib.report import transform_table

    return transform_table(f"{c['name']} T_BS (body from camera)", c["T_BS"], note="x_body = T_BS x_camera; body = IMU")


def _extrinsics_table(report: dict):
    from eurocalib.report import Table

    rows = []
    for c in report["cameras"]:
        T = np.asarray(c["T_BS"], float)
        rot = rotation_summary(T)
        n = c["name"]
        for k in range(3):
            rows.append([n, f"translation {AXES[k]}", 1e3 * T[k, 3], c["translation_axis_std_mm"][k],
                         c["translation_axis_std_white_mm"][k], "mm"])
        rows.append([n, "rotation angle", rot["angle_deg"], c["rotation_std_deg"], c["rotation_std_white_deg"], "deg"])
        rows.append([n, "rotation axis", "[" + ", ".join(f"{v:+.4f}" for v in rot["axis"]) + "]", None, None,
                     "unit vector"])
        for name in ("roll", "pitch", "yaw"):
            rows.append([n, name, rot[f"{name}_deg"], None, None, "deg"])
        rows.append([n, "time offset", 1e3 * c["time_offset_s"], 1e3 * c["time_offset_std_s"],
                     1e3 * c["time_offset_std_white_s"], "ms"])
        rows.append([n, "reprojection rms", c["reprojection_rms_px"], None, None, "px"])
        d = c["difference_to_input_T_BS"]
        rows.append([n, "rotation difference to the input T_BS", d["rotation_deg"], None, None, "deg"])
        rows.append([n, "translation difference to the input T_BS", d["translation_mm"], None, None, "mm"])
    return Table("Camera-IMU extrinsics and time offsets", ["camera", "quantity", "value", "std", "std if white", "unit"],
                 rows,
                 note="std: the sandwich covariance, robust to residuals correlated in time (Newey-West over "
                      "the residuals' time bins); std if white: the inverse information, what independent "
                      "residuals would allow (rotation: sqrt trace of its 3x3 covariance; the per-axis values "
                      "are under Predicted standard deviations). Roll/pitch/yaw: R = Rz(yaw) Ry(pitch) Rx(roll). "
                      "t_body = t_cam + time offset.")


def _imu_tables(report: dict) -> list:
    from eurocalib.report import Table

    imu = report["imu"]
    g = imu["gravity_in_target_m_s2"]
    gs = imu["gravity_direction_std_deg"]
    estimated = imu.get("gravity_magnitude_estimated", False)
    g_std = (f"{imu['gravity_magnitude_std_m_s2']:.2g} (white {imu['gravity_magnitude_std_white_m_s2']:.2g})"
             if estimated else "held")
    gravity = Table("Gravity in the target frame",
                    ["", "x [m/s^2]", "y [m/s^2]", "z [m/s^2]", "|g| [m/s^2]", "|g| std [m/s^2]",
                     "direction std [deg]"],
                    [["gravity", *map(float, g), float(np.linalg.norm(g)), g_std,
                      ", ".join(f"{v:.3g}" for v in gs) + " deg"]],
                    note=("|g| estimated (correlation-robust std, the white one beside it)" if estimated else
                          "|g| held at solver.options.gravity_magnitude (--hold-gravity)")
                    + "; the direction's std in its two tangent directions")
    rows = [["gyroscope", imu["gyro_residual_rms_sigma"], f"{imu['gyro_sigma_rad_s']:.4g} rad/s",
             "[" + ", ".join(f"{v:.3g}" for v in imu["gyro_bias_mean_rad_s"]) + "] rad/s"],
            ["accelerometer", imu["accel_residual_rms_sigma"], f"{imu['accel_sigma_m_s2']:.4g} m/s^2",
             "[" + ", ".join(f"{v:.3g}" for v in imu["accel_bias_mean_m_s2"]) + "] m/s^2"]]
    residuals = Table("IMU residuals", ["sensor", "residual rms [sigma]", "sigma per sample", "mean bias"], rows,
                      note="1 sigma = the noise model of the IMU's sensor.yaml fits the residuals")
    ex = report["excitation"]
    lim = report["solver"]["options"]["min_rotation_excitation_rad_s"]
    erows, bad = [], set()
    for k in range(3):
        r = ex["rotation_rms_rad_s"][k]
        erows.append([f"body {AXES[k]}", r, lim, ex["acceleration_rms_m_s2"][k], "yes" if r >= lim else "NO"])
        if r < lim:
            bad |= {(k, 1), (k, 4)}
    excitation = Table("Excitation per body axis", ["axis", "rotation rms [rad/s]", "minimum [rad/s]",
                                                    "acceleration rms [m/s^2]", "excited"], erows, exceeded=bad,
                       passed={(k, 4) for k in range(3)} - bad)
    tables = [gravity, residuals, excitation]
    mc = imu.get("model_check")
    mrows = [["model", imu["model"], ""]]
    if mc:
        mrows += [["test", mc["test"], ""], ["statistic", f"{mc['statistic']:.4g}", "chi^2"],
                  ["degrees of freedom", str(mc["dof"]), ""], ["p value", f"{mc['p_value']:.3g}", ""],
                  ["misspecified", "yes" if mc["misspecified"] else "no", ""], ["finding", mc["message"], ""]]
    else:
        mrows.append(["test", "none (the scale-misalignment model estimates the terms the test checks)", ""])
    tables.append(Table("IMU model check", ["item", "value", "unit"], mrows,
                        exceeded={(5, 1)} if mc and mc["misspecified"] else set()))
    return tables


def _advice_tables(report: dict) -> list:
    from eurocalib.report import Table

    advice = report.get("motion_advice") or motion_advice(report)
    rows = [[it["quantity"], it["reason"], it["motion"]] for it in advice["items"]]
    note = ("" if rows else "every body axis is excited to within the target rate and every standard deviation is "
            "within its limit: no motion to add. ") + \
        f"Target rotation rms rate per axis {advice['target_rotation_rms_rad_s']:.3g} rad/s over a " \
        f"{advice['sequence_seconds']:.1f} s sequence."
    std_rows = _std_rows(report)
    exceeded = {(i, 2) for i, r in enumerate(std_rows) if r[5]}
    passed = {(i, 2) for i, r in enumerate(std_rows) if r[3] is not None and not r[5]}
    return [Table("Motion advice", ["quantity", "why", "what to add"], rows or [["none", "", "nothing"]], note=note),
            Table("Predicted standard deviations", ["camera", "component", "std", "limit", "unit"],
                  [r[:5] for r in std_rows], exceeded=exceeded, passed=passed,
                  note="from the information matrix at the solution (trajectory and biases marginalised); "
                       "rotation about body axes, translation along them")]


def cross_validation_tables(report: dict) -> list:
    """The halves' spread against the stated stds (pass/fail at the 3-sigma limit) and, when the
    IMU model was chosen by prediction, both candidates' figures."""
    from eurocalib.report import Table, cross_validation

    cv = report.get("cross_validation")
    if not cv:
        return []
    tables = [cross_validation.spread_table(cv)]
    pred = (report.get("imu_model_selection") or {}).get("prediction")
    if pred:
        prow = []
        for m, f in pred["candidates"].items():
            c = f["held_out_cost"]
            prow.append([m, c[0], c[1], f["held_out_cost_total"], f["halves_translation_difference_mm"],
                         f["halves_n_sigma_max"], "chosen" if m == pred["chosen"] else ""])
        tables.append(Table("IMU model by held-out prediction",
                            ["candidate", "held-out cost, first -> second", "held-out cost, second -> first",
                             "total", "halves' lever-arm difference [mm]", "halves' worst n sigma", ""], prow,
                            note="each candidate fitted on one half; the other half solved with that calibration held "
                                 "(T_BS, offsets, IMU matrices) and only its trajectory, biases and gravity free; cost "
                                 "= 0.5 sum of squared residuals at the stated noise. " + pred["reason"]))
    return tables


def _optional_tables(report: dict) -> list:
    """Keys other parts of the solver add when they have them (imu_model_selection, gaps)."""
    from eurocalib.report import tables_from_report

    keys = [k for k in ("imu_model_selection", "gaps") if report.get(k) is not None]
    sel = report.get("imu_model_selection")
    shown = {k: report[k] for k in keys}
    if sel and "prediction" in sel:  # the prediction has its own table
        shown["imu_model_selection"] = {k: v for k, v in sel.items() if k != "prediction"}
    return cross_validation_tables(report) + tables_from_report(shown)


def write_html(out, report: dict, images=(), command: str | None = None, recording=()):
    """OUT/report.html of a calibrate-imu-camera run from its report.json content and the plots
    ((path, caption) pairs) and the recording's streams (page's recording_table). Returns the
    page's path."""
    from eurocalib import report as html_report

    summary = html_report.recording_summary(recording)
    for c in report["cameras"]:
        summary.append(_matrix_table(c))
    summary.append(_extrinsics_table(report))
    tables = _imu_tables(report) + _advice_tables(report) + _optional_tables(report)
    cams = [[c["name"], c["num_frames"], c["num_frames_rejected"], c["num_corners"], c["num_outlier_corners"],
             c["pixel_sigma_px"], c["variance_scale"]] for c in report["cameras"]]
    details = [html_report.Table("Frames and corners", ["camera", "frames", "frames rejected", "corners",
                                                        "outlier corners", "pixel sigma [px]", "variance scale [-]"],
                                 cams)]
    return html_report.write_html_report(out, "calibrate-imu-camera", report, images=images, tables=tables,
                                         summary=summary, details=details,
                                         command=command if command is not None else html_report.command_line())


def reprojection_figure(plt, c: dict, title: str, path) -> None:
    """One camera's reprojection residuals of a camera-IMU solve (report.json's camera entry with
    residual_px and residual_t_s): du/dv scatter and |residual| over time."""
    from eurocalib.util import save_figure

    r = np.asarray(c["residual_px"])
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    ax[0].plot(r[:, 0], r[:, 1], ".", ms=1, alpha=0.4)
    lim = max(1.0, float(np.percentile(np.abs(r), 99.9))) if len(r) else 1.0
    ax[0].set(aspect="equal", xlim=(-lim, lim), ylim=(-lim, lim), xlabel="du [px]", ylabel="dv [px]",
              title=f"{title} (rms {c['reprojection_rms_px']:.3f} px)")
    ax[1].plot(np.asarray(c["residual_t_s"]), np.linalg.norm(r, axis=1), ".", ms=1, alpha=0.4)
    ax[1].set(xlabel="frame time since first IMU sample [s]", ylabel="|residual| [px]")
    save_figure(fig, path)

