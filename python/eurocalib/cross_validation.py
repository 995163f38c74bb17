"""Cross-validation of the IMU solvers: the recording cut into contiguous blocks (halves), each
solved on its own, and the blocks' estimates compared against the standard deviations they state.

Why: a stated std is the spread the estimate would have if the residuals were the white noise the
model says. Unmodelled effects (time-correlated IMU errors, a lens model that misses the corners,
a tracker whose marker wobbles) make a real recording's estimates disagree with themselves by more
than that. Two halves of one recording share the rig, so their T_BS should agree within noise:
the difference d of two independent estimates with stated stds s_a, s_b has std sqrt(s_a^2 + s_b^2).
A difference beyond 3 of those sigmas says the stated std is too small, and by how much.

Widening (per quantity group of a camera or marker: rotation, translation, time offset). For axis k
let n_k = |d_k| / sqrt(s_a,k^2 + s_b,k^2) (the difference in stated sigmas) and n_rms the RMS of
n_k over the group's axes (E[n_rms^2] = 1 under the stated model). When some n_k exceeds 3, the
stated model is rejected and the full recording's std s_k is scaled by the ratio the halves show:
    s_k' = s_k * max(1, n_k, n_rms).
Scaling the full-data std by the halves' ratio is what their data say: a half holds half the
information, s_half^2 ~ 2 s_full^2, so the difference of the halves has variance ~ 4 s_full^2
under the stated model, and an observed d_k puts the honest full-data std near |d_k| / 2 =
s_k * n_k (the ratio form keeps unequal halves right). One difference is one chi-1 draw, so an
axis whose difference happens to be small is not left below the group's RMS ratio.
Below 3 sigma nothing is widened (one draw cannot shrink a std either).

SYNOPSIS

    >>> from eurocalib import camera_imu, cross_validation                 # doctest: +SKIP
    >>> p = camera_imu.load_problem(...)                                   # doctest: +SKIP
    >>> cv = cross_validation.camera_imu_cross_validate(p, imu_model="calibrated")  # doctest: +SKIP
    >>> cv["cameras"][0]["translation"]["n_sigma"]                          # doctest: +SKIP
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from eurocalib.errors import InputError
from eurocalib.report.cross_validation import (  # noqa: F401  (the API of both halves in one place)
    N_SIGMA_LIMIT,
    apply_to_camera_imu_report,
    apply_to_groundtruth_report,
    axis_stds,
    compare_camera_blocks,
    disagreement_warnings,
    groundtruth_std_note,
    group_difference,
    rotation_difference_rad,
    spread_rows,
    spread_table,
    widen,
)


def run_parallel(fns, jobs: int = 1) -> list:
    """Results of the callables in order. The solves are independent and each runs with its own
    thread count, so running them side by side (jobs > 1) gives the same numbers as one by one."""
    if jobs <= 1 or len(fns) <= 1:
        return [f() for f in fns]
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(f) for f in fns]
        return [f.result() for f in futures]


# ------------------------------------------------------------------------------------------------
# Cutting a recording


def cut_instant_ns(stamps_ns) -> int:
    """The instant that splits the frames in two equal counts (the median unique stamp): halves of
    equal information as far as the camera goes."""
    t = np.unique(np.asarray(stamps_ns, np.int64))
    if len(t) < 2:
        raise InputError(f"cross-validation needs frames to cut: {len(t)} frame(s)")
    return int(t[len(t) // 2])


def split_camera_imu_problem(problem: dict, t_cut_ns: int | None = None) -> tuple[dict, dict]:
    """A camera_imu.load_problem() dict cut at one instant (IMU samples and detections both; the
    cameras' clocks differ from the IMU's by the time offset, milliseconds, and a frame that the
    offset moves outside its block's IMU span is rejected by the solver). The cut defaults to the
    median frame of the first camera."""
    if t_cut_ns is None:
        t_cut_ns = cut_instant_ns(problem["cameras"][0]["t_ns"])
    blocks = []
    for first in (True, False):
        t = problem["imu_t_ns"]
        sel = t < t_cut_ns if first else t >= t_cut_ns
        b = dict(problem, imu_t_ns=t[sel], imu_line=problem["imu_line"][sel], gyro=problem["gyro"][sel],
                 accel=problem["accel"][sel])
        cams = []
        for c in problem["cameras"]:
            s = c["t_ns"] < t_cut_ns if first else c["t_ns"] >= t_cut_ns
            cams.append(dict(c, t_ns=c["t_ns"][s], corner_id=c["corner_id"][s], uv=c["uv"][s]))
        b["cameras"] = cams
        blocks.append(b)
    return blocks[0], blocks[1]


# ------------------------------------------------------------------------------------------------
# Comparing two blocks' estimates


# ------------------------------------------------------------------------------------------------
# Camera-IMU


def _block_info(problem: dict, result) -> dict:
    t = problem["imu_t_ns"]
    return {"start_ns": int(t[0]), "end_ns": int(t[-1]), "imu_samples": int(len(t)),
            "frames": [int(len(np.unique(c["t_ns"]))) for c in problem["cameras"]],
            "status": None if result is None else result.status,
            "problems": [] if result is None else result.problems}


def _solve(problem, options, held=None):
    from eurocalib import camera_imu

    try:
        return camera_imu.calibrate(problem, held=held, **options)
    except InputError as e:
        return e


def _held_of(result, estimate_time_offset: bool) -> dict:
    """The calibration of a block's fit, to hold on the other block: T_BS, offsets, IMU matrices."""
    r = result.raw
    held = {"T_BS": [np.asarray(c["T_BS"]) for c in r["cameras"]]}
    if estimate_time_offset:
        held["time_offset_s"] = [c["time_offset_s"] for c in r["cameras"]]
    if result.imu_model == "scale-misalignment":
        held["gyro_matrix"], held["accel_matrix"] = np.asarray(r["gyro_matrix"]), np.asarray(r["accel_matrix"])
    return held


CANDIDATES = ("calibrated", "scale-misalignment")


def camera_imu_cross_validate(problem: dict, jobs: int = 1, predict_model: bool = False, **options) -> dict:
    """Solve the two halves of a camera-IMU problem (split_camera_imu_problem) and compare them.

    options: camera_imu.calibrate options; imu_model "calibrated" or "scale-misalignment" (the
    model of the comparison). predict_model: also choose the IMU model by held-out prediction
    (imu_model is then ignored): each candidate is fitted on each half, and each half is solved
    again with the calibration (T_BS, offsets, IMU matrices) held at the other half's fit and only
    its own trajectory, biases and gravity free; its cost (0.5 sum of squared whitened residuals
    at the stated noise) is the candidate's held-out cost for that direction. The candidate with
    the lower total held-out cost over both directions predicts better; scale-misalignment is
    chosen only when it does and its halves' lever arms agree no worse than the calibrated
    model's (within the calibrated halves' stated std of their difference): a model that makes
    the data disagree with themselves more is not chosen.

    Returns dict(blocks [{start_ns, end_ns, imu_samples, frames, status, problems}], cut_ns,
    imu_model, cameras [compare_camera_blocks per camera], selection (predict_model only), and
    block_results: the two halves' results of imu_model, for callers).
    """
    a, b = split_camera_imu_problem(problem)
    eto = options.get("estimate_time_offset", True) is not False
    models = CANDIDATES if predict_model else (options.get("imu_model") or "calibrated",)
    if not predict_model and models[0] == "auto":
        raise InputError("cross-validation of imu_model auto: choose the model by prediction (predict_model)")
    fits = run_parallel([lambda m=m, blk=blk: _solve(blk, dict(options, imu_model=m)) for m in models for blk in (a, b)],
                        jobs)
    fit = {m: fits[2 * i: 2 * i + 2] for i, m in enumerate(models)}
    out = {"cut_ns": int(cut_instant_ns(problem["cameras"][0]["t_ns"])), "candidates": {}}
    for m in models:
        fa, fb = fit[m]
        entry = {"blocks": [_block_info(blk, None if isinstance(f, Exception) else f) for blk, f in ((a, fa), (b, fb))]}
        for blk_info, f in zip(entry["blocks"], (fa, fb)):
            if isinstance(f, Exception):
                blk_info["status"], blk_info["problems"] = "failed", [str(f)]
        if isinstance(fa, Exception) or isinstance(fb, Exception):
            entry["cameras"] = None
        else:
            entry["cameras"] = [compare_camera_blocks(ca, cb, with_offset=eto)
                                for ca, cb in zip(fa.raw["cameras"], fb.raw["cameras"])]
        out["candidates"][m] = entry
    if predict_model:
        held_jobs, keys = [], []
        for m in models:
            fa, fb = fit[m]
            if isinstance(fa, Exception) or isinstance(fb, Exception):
                continue
            for src, dst, tag in ((fa, b, "first_to_second"), (fb, a, "second_to_first")):
                held_jobs.append(lambda m=m, src=src, dst=dst: _solve(dst, dict(options, imu_model=m),
                                                                       held=_held_of(src, eto)))
                keys.append((m, tag))
        held = run_parallel(held_jobs, jobs)
        for (m, tag), r in zip(keys, held):
            e = out["candidates"][m].setdefault("held_out", {})
            e[tag] = None if isinstance(r, Exception) else _held_out_figures(r)
        out["selection"] = choose_model(out["candidates"])
        chosen = out["selection"]["chosen"]
    else:
        chosen = models[0]
    out["imu_model"] = chosen
    c = out["candidates"][chosen]
    out["blocks"], out["cameras"] = c["blocks"], c["cameras"]
    out["block_results"] = [None if isinstance(f, Exception) else f for f in fit[chosen]]
    return out


def _held_out_figures(r) -> dict:
    raw = r.raw
    return {"cost": float(raw["final_cost"]), "gyro_residual_rms_sigma": float(raw["gyro_rms_sigma"]),
            "accel_residual_rms_sigma": float(raw["accel_rms_sigma"]),
            "reprojection_rms_px": [float(c["reprojection_rms_px"]) for c in raw["cameras"]]}


def _lever_arm_disagreement(entry: dict):
    """The worst camera's halves' translation difference (mm) and its stated std (mm, total)."""
    if not entry.get("cameras"):
        return None, None
    worst = max(entry["cameras"], key=lambda c: c["translation"]["difference_norm_mm"])
    g = worst["translation"]
    return g["difference_norm_mm"], float(np.linalg.norm(g["difference_std_mm"]))


def choose_model(candidates: dict) -> dict:
    """The IMU model by held-out prediction (camera_imu_cross_validate's rule), with each
    candidate's figures and the reason in a sentence."""
    figures = {}
    for m, e in candidates.items():
        ho = e.get("held_out") or {}
        costs = [ho.get(k, {}) and ho[k]["cost"] for k in ("first_to_second", "second_to_first")]
        total = float(sum(costs)) if all(isinstance(c, float) for c in costs) else None
        d, d_std = _lever_arm_disagreement(e)
        figures[m] = {"held_out_cost": costs, "held_out_cost_total": total, "halves_translation_difference_mm": d,
                      "halves_translation_difference_std_mm": d_std,
                      "halves_n_sigma_max": None if not e.get("cameras") else
                      max(max(c[g]["n_sigma_max"] for g in ("rotation", "translation")) for c in e["cameras"])}
    cal, sm = figures["calibrated"], figures["scale-misalignment"]
    if cal["held_out_cost_total"] is None:
        chosen, reason = "scale-misalignment", "the calibrated model's held-out solves failed"
        if sm["held_out_cost_total"] is None:
            chosen, reason = "calibrated", "neither candidate's held-out solves ran: the calibrated model by default"
    elif sm["held_out_cost_total"] is None:
        chosen, reason = "calibrated", "the scale-misalignment model's held-out solves failed"
    else:
        gain = cal["held_out_cost_total"] - sm["held_out_cost_total"]
        worse_agreement = (sm["halves_translation_difference_mm"] >
                           cal["halves_translation_difference_mm"] + cal["halves_translation_difference_std_mm"])
        if gain <= 0:
            chosen = "calibrated"
            reason = (f"the calibrated model predicts the held-out halves better (held-out cost "
                      f"{cal['held_out_cost_total']:.1f} vs {sm['held_out_cost_total']:.1f} with scale-misalignment)")
        elif worse_agreement:
            chosen = "calibrated"
            reason = (f"scale-misalignment predicts the held-out halves better (held-out cost "
                      f"{sm['held_out_cost_total']:.1f} vs {cal['held_out_cost_total']:.1f}) but its halves' lever arms "
                      f"differ by {sm['halves_translation_difference_mm']:.2f} mm against "
                      f"{cal['halves_translation_difference_mm']:.2f} mm calibrated (std of that difference "
                      f"{cal['halves_translation_difference_std_mm']:.2f} mm): it makes the data disagree with themselves "
                      f"more")
        else:
            chosen = "scale-misalignment"
            reason = (f"scale-misalignment predicts the held-out halves better (held-out cost "
                      f"{sm['held_out_cost_total']:.1f} vs {cal['held_out_cost_total']:.1f} calibrated) and its halves' "
                      f"lever arms agree as well ({sm['halves_translation_difference_mm']:.2f} vs "
                      f"{cal['halves_translation_difference_mm']:.2f} mm)")
    return {"method": "held-out prediction", "chosen": chosen, "reason": reason, "candidates": figures}


# ------------------------------------------------------------------------------------------------
# Ground truth (align-groundtruth)


def groundtruth_cross_validate(dataset, jobs: int = 1, **align_options) -> dict:
    """Align the two halves of a recording (IMU and tracker cut at the median tracker stamp) and
    compare their marker (or prism) T_BS and clock offsets. The offsets are compared at the cut
    instant, each half's own fitted drift applied (offset(t) = o + drift (t - t_ref): two halves'
    offsets at their own reference stamps differ by the drift over the time between them, which
    is not a disagreement); their stds are each half's std of offset(t_cut).

    Returns dict(cut_ns, blocks [{start_ns, end_ns, imu_samples, tracker_samples, status,
    problems}], marker {rotation (pose trackers), translation, time_offset} as
    compare_camera_blocks' groups (null when a half did not solve), and block_results."""
    from eurocalib import groundtruth
    from eurocalib.io.dataset import Dataset, open_dataset

    ds = dataset if isinstance(dataset, Dataset) else open_dataset(dataset)
    sensor = groundtruth.pick_tracker(ds, align_options.pop("sensor", None))
    t_cut = cut_instant_ns(ds.read_table(sensor)["t_ns"])

    def solve(window):
        try:
            return groundtruth.align(ds, sensor=sensor, time_window_ns=window, **align_options)
        except InputError as e:
            return e

    results = run_parallel([lambda: solve((None, t_cut)), lambda: solve((t_cut, None))], jobs)
    blocks = []
    for r in results:
        if isinstance(r, Exception):
            blocks.append({"start_ns": None, "end_ns": None, "imu_samples": 0, "tracker_samples": 0,
                           "status": "failed", "problems": [str(r)]})
            continue
        blocks.append({"start_ns": int(r.inputs.imu_table["t_ns"][0]), "end_ns": int(r.inputs.imu_table["t_ns"][-1]),
                       "imu_samples": int(len(r.inputs.imu_table["t_ns"])),
                       "tracker_samples": int(len(r.inputs.tracker_table["t_ns"])),
                       "status": "untrusted" if r.problems else ("warning" if r.warnings else "ok"),
                       "problems": list(r.problems)})
    out = {"cut_ns": t_cut, "blocks": blocks, "marker": None,
           "block_results": [None if isinstance(r, Exception) else r for r in results]}
    ra, rb = results
    if isinstance(ra, Exception) or isinstance(rb, Exception):
        return out
    (rsa, tsa), (rsb, tsb) = axis_stds(ra.T_BS_covariance), axis_stds(rb.T_BS_covariance)
    m = {"name": sensor,
         "translation": group_difference(1e3 * (ra.T_BS[:3, 3] - rb.T_BS[:3, 3]), 1e3 * tsa, 1e3 * tsb, "mm"),
         "time_offset": group_difference(1e3 * (float(ra.offset.at(t_cut)) - float(rb.offset.at(t_cut))),
                               1e3 * float(ra.offset.std_at(t_cut)[0]), 1e3 * float(rb.offset.std_at(t_cut)[0]), "ms")}
    if ra.pose:
        m["rotation"] = group_difference(np.degrees(rotation_difference_rad(ra.T_BS[:3, :3], rb.T_BS[:3, :3])),
                               np.degrees(rsa), np.degrees(rsb), "deg")
    out["marker"] = m
    return out


