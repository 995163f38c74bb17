"""Compare two calibrations: intrinsics by projection difference, extrinsics, time offsets.

A calibration is a dataset-shaped folder of sensor.yaml files (a shipped EuRoC sequence, our
outputs, synth's truth folder), a Kalibr camchain.yaml / camchain-imucam.yaml, one mrcal
.cameramodel or a folder of them, or a single sensor.yaml. Sensors are matched by name.
The report layout is data_specs/compare_report.md (schema data_specs/schemas/compare_report.schema.json).

SYNOPSIS

    >>> from eurocalib.compare import compare
    >>> res = compare("out/calib", "../shared/data/euroc/V1_01_easy_excerpt",
    ...               out_dir="out/cmp", tolerances={"rotation_deg": 0.5})          # doctest: +SKIP
    >>> res.report["verdict"]["status"], res.report["verdict"]["reasons"]            # doctest: +SKIP
    ('differ', ['cam0 T_BS rotation 0.61 deg > 0.2 deg (tolerances file)'])
    >>> res.report["cameras"]["cam0"]["projection_diff_px"]["fitted"]["p95"]       # doctest: +SKIP
    0.083
    >>> res.heatmaps["cam0"][1]["diff_px"].shape     # fitted map, numpy (rows, cols)  # doctest: +SKIP
    (38, 60)

or step by step: load_calibration -> compare_calibrations (which judges: report["verdict"]) ->
apply_tolerances (a --tolerances file) -> write_outputs, format_table for the terminal.

The verdict: every difference is judged against the combined standard deviation that the two
inputs' report.json files state (beyond 3 sigma: "differ"), else against DEFAULT_TOLERANCES
(data_specs/tolerances.md says why each value). A camera's intrinsics are tested jointly (one
chi^2 of the vector against the summed covariances, eurocalib.compare.stats), and a camera whose
intrinsics-only projection difference p95 is at most the practical tolerance (0.1 px by default,
agree_below_px) agrees whatever its sigma count, the significance reported beside it. A placeholder T_BS (import-bag's
`T_BS_placeholder: true`, a comment saying placeholder, an identity T_BS of a sensor other than
the IMU) and a cameras-only calibration (cameras tied to cam0) are recognised: their T_BS is not
compared with the body-frame one of the other side, with a note; camera pairs still are.

Conventions (data_specs/conventions.md): T_BS = body_from_sensor; a rotation difference is the
angle of R_BS,candidate * R_BS,reference^T; translation differences are candidate - reference in
the body frame; time offsets satisfy t_body = t_sensor + time_offset_s, and a sensor without one
is taken as 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from eurocalib.compare import stats
from eurocalib.compare.load import (  # noqa: F401
    PARAM_NAMES,
    PARAM_UNITS,
    REPORT_FORMAT,
    REPORT_VERSION,
    Calibration,
    Sensor,
    load_calibration,
)
from eurocalib.compare.projection import (  # noqa: F401
    projection_difference,
    projection_options,
    reprojection_comparison,
    solve_target_pose,
)
from eurocalib.compare.verdict import (  # noqa: F401
    DEFAULT_TOLERANCES,
    N_SIGMA,
    _combined,
    apply_tolerances,
    check_tolerances,
    describe_check,
    judge,
    load_tolerances,
    sigma_radius,
)
from eurocalib.detection import locate_detections
from eurocalib.errors import InputError
from eurocalib.geometry import invert_T, transform_difference
from eurocalib.io.formats import Camera
from eurocalib.report.compare import (  # noqa: F401
    _projection_limits,
    format_table,
    heatmap_scale,
    html_tables,
    save_heatmap,
    summary_table,
)

# ----------------------------------------------------------------------------------------------
# Comparison


@dataclass
class CompareResult:
    """report: the report.json dict; heatmaps: camera -> (intrinsics_only, fitted) result dicts."""

    report: dict
    heatmaps: dict = field(default_factory=dict)


def _camera_entry(cand: Camera, ref: Camera, unc_c: dict, unc_r: dict, grid_width: int | None,
                  heat: dict) -> dict:
    entry: dict[str, Any] = {"model": {"candidate": cand.model, "reference": ref.model},
                             "resolution": {"candidate": cand.resolution, "reference": ref.resolution}}
    notes = []
    std_c, std_r = unc_c.get("intrinsics_std"), unc_r.get("intrinsics_std")
    if cand.model == ref.model:
        names = PARAM_NAMES[cand.model]
        rows = []
        for i, n in enumerate(names):
            c, r = float(cand.params[i]), float(ref.params[i])
            row = {"name": n, "unit": PARAM_UNITS.get(n, ""), "candidate": c, "reference": r, "difference": c - r,
                   "relative": (c - r) / abs(r) if r != 0 else None}
            sc = std_c[i] if std_c is not None and i < len(std_c) else None
            sr = std_r[i] if std_r is not None and i < len(std_r) else None
            if sc is not None:
                row["candidate_std"] = sc
            if sr is not None:
                row["reference_std"] = sr
            if sc is not None or sr is not None:
                s = math.hypot(sc or 0.0, sr or 0.0)
                row["difference_sigma"] = (c - r) / s if s > 0 else None
            rows.append(row)
        entry["parameters"] = rows
        joint = stats.joint_intrinsics_test([r["difference"] for r in rows], unc_c, unc_r, sigma_radius)
        if joint is not None:
            entry["parameters_joint"] = joint
    else:
        entry["parameters"] = None
        notes.append("different lens models: parameters not comparable, projection difference only")
    if cand.resolution != ref.resolution:
        entry["projection_diff_px"] = None
        notes.append(f"resolutions differ ({cand.resolution} vs {ref.resolution}): no projection difference")
    else:
        pd = {}
        raw = projection_difference(ref, cand, False, grid_width)
        fit = projection_difference(ref, cand, True, grid_width)
        for key, r in (("intrinsics_only", raw), ("fitted", fit)):
            pd[key] = {k: float(r[k]) for k in ("median", "p95", "max", "rms")}
            pd[key].update(num_valid=int(r["num_valid"]), num_points=int(r["num_points"]))
        pd["fitted"]["rotation_deg"] = float(fit["fitted_rotation_deg"])
        pd["grid"] = {"width": int(len(raw["grid_u"])), "height": int(len(raw["grid_v"]))}
        entry["projection_diff_px"] = pd
        heat[cand.name] = (raw, fit)
        pu_c, pu_r = unc_c.get("projection_px"), unc_r.get("projection_px")
        if pu_c or pu_r:
            entry["projection_uncertainty_px"] = {"candidate": pu_c, "reference": pu_r}
    if notes:
        entry["notes"] = notes
    return entry


def _not_comparable(sc: Sensor, sr: Sensor) -> str | None:
    """Why the T_BS of one sensor cannot be compared (candidate sc, reference sr), or None."""
    why = []
    for side, s in (("candidate", sc), ("reference", sr)):
        if s.placeholder:
            why.append(f"the {side}'s T_BS is a placeholder ({s.placeholder})")
        elif s.reference != "body":
            why.append(f"the {side}'s T_BS is relative to {s.reference}, not to the IMU"
                       + (f" ({s.frame_note})" if s.frame_note else ""))
    if not why:
        return None
    tail = "; the camera pairs are compared instead" if sc.sensor_type == "camera" else ""
    return "T_BS and time offset not compared: " + "; ".join(why) + tail


def _sensor_entry(sc: Sensor, sr: Sensor, relative_only: bool, unc_c: dict, unc_r: dict) -> dict:
    """T_BS and time-offset differences of one sensor (candidate sc, reference sr), with the
    combined standard deviations when either side states them."""
    entry: dict[str, Any] = {"sensor_type": sr.sensor_type or sc.sensor_type}
    if relative_only:
        return entry
    why = _not_comparable(sc, sr)
    if why:
        entry["extrinsics_note"] = why
        return entry
    entry.update(transform_difference(sc.T_BS, sr.T_BS))
    tc, tr = sc.time_offset_s, sr.time_offset_s
    if tc is not None or tr is not None:
        entry["time_offset_ms"] = {"candidate": None if tc is None else tc * 1e3,
                                   "reference": None if tr is None else tr * 1e3,
                                   "difference": ((tc or 0.0) - (tr or 0.0)) * 1e3}
    std, sides = {}, set()
    keys = [("rotation_axis_std_deg", "rotation_axis_deg"), ("translation_axis_std_mm", "translation_axis_mm")]
    if "time_offset_ms" in entry:
        keys.append(("time_offset_std_ms", "time_offset_ms"))
    for k, out in keys:
        v, s = _combined(unc_c.get(k), unc_r.get(k))
        if v is not None:
            std[out] = v
            sides.update(s)
    if std:
        entry["std"] = {**std, "from": sorted(sides)}
    return entry


def _camera_pairs(candidate: Calibration, reference: Calibration, common: list) -> tuple[list, list]:
    """Relative rotation and baseline of every pair of cameras, each side from its own T_BS (so the
    pair compares even when the two sides tie their cameras to different frames); a pair with a
    placeholder T_BS is left out. Returns (pairs, notes)."""
    cams = [n for n in common if candidate.sensors[n].sensor_type == "camera"]
    pairs, notes = [], []
    for i, a in enumerate(cams):
        for b in cams[i + 1:]:
            held = [f"{side} {n}" for side, cal in (("candidate", candidate), ("reference", reference))
                    for n in (a, b) if cal.sensors[n].placeholder]
            if held:
                notes.append(f"camera pair {a}-{b} not compared: placeholder T_BS ({', '.join(held)})")
                continue
            Tc = invert_T(candidate.sensors[a].T_BS) @ candidate.sensors[b].T_BS  # a_from_b
            Tr = invert_T(reference.sensors[a].T_BS) @ reference.sensors[b].T_BS
            d = transform_difference(Tc, Tr)
            # the same rotation difference in the axes of b (of b_from_a, perturbed on the left):
            # where calibrate-cameras states the std of T_<b>_<a>
            d_b = transform_difference(invert_T(Tc), invert_T(Tr))
            bc, br = np.linalg.norm(Tc[:3, 3]) * 1e3, np.linalg.norm(Tr[:3, 3]) * 1e3
            p = {"pair": [a, b], "relative_rotation_deg": d["rotation_deg"],
                 "relative_rotation_vector_deg": d_b["rotation_vector_deg"],
                 "baseline_mm": {"candidate": float(bc), "reference": float(br), "difference": float(bc - br)},
                 "relative_translation_mm": d["translation_mm"]["total"]}
            uc, ur = candidate.pair_uncertainty.get((a, b)), reference.pair_uncertainty.get((a, b))
            if uc or ur:
                rot, sides = _combined((uc or {}).get("rotation_axis_std_deg"), (ur or {}).get("rotation_axis_std_deg"))
                # sigma of |t| along t (b_from_a translation, axes of b): sqrt(sum (u_i s_i)^2)
                t_ba = invert_T(Tc)[:3, 3]
                u = t_ba / max(np.linalg.norm(t_ba), 1e-12)
                sb = [float(np.linalg.norm(u * np.asarray(x["translation_axis_std_mm"]))) if x else None for x in (uc, ur)]
                base, _ = _combined(*sb)
                p["std"] = {"rotation_axis_deg": rot, "baseline_mm": base, "from": sides}
            pairs.append(p)
    return pairs, notes


def _reprojection(candidate: Calibration, reference: Calibration, cameras, detections, target,
                  max_frames: int | None) -> tuple[dict, list]:
    """reprojection_comparison of every camera with detections in the folder detections; returns
    (camera -> result, notes on the cameras without detections)."""
    det = Path(detections)
    if not det.is_dir():
        raise InputError(f"{det}: detections folder not found (expected <camera>/detections.csv inside)")
    rep, missing = {}, []
    for n in cameras:
        try:
            path = locate_detections(det, n)
        except InputError as e:  # a camera without detections is compared without reprojection
            missing.append(str(e))
            continue
        rep[n] = reprojection_comparison(candidate.sensors[n].camera, reference.sensors[n].camera, path,
                                         Path(target), max_frames=max_frames)
    if not rep:
        raise InputError(f"no detections for any compared camera ({', '.join(cameras)}): " + "; ".join(missing))
    return rep, [f"no reprojection comparison: {m}" for m in missing]


def _input_entry(cal: Calibration) -> dict:
    cams = {s.reference for s in cal.sensors.values() if s.sensor_type == "camera"} - {"body"}
    return {"path": str(cal.path), "kind": cal.kind, "std_source": cal.std_source,
            "placeholder_T_BS": {n: s.placeholder for n, s in cal.sensors.items() if s.placeholder},
            "cameras_relative_to": min(cams) if cams else None}


def compare_calibrations(candidate: Calibration, reference: Calibration, *, detections=None,
                         target=None, grid_width: int | None = None, max_frames: int | None = None,
                         relative_only: bool = False, agree_below_px: float | None = None) -> CompareResult:
    """Compare candidate with reference and judge the differences (judge: report["verdict"]);
    returns a CompareResult (report dict + heatmap arrays).

    detections/target: a folder of <camera>/detections.csv and a Kalibr target yaml; with both,
    each calibration's reprojection RMS on those corners is computed (target poses re-solved).
    relative_only: do not compare T_BS or time offsets (which tie sensors to the body/IMU), only
    cameras relative to each other. Placeholder T_BS and cameras-only calibrations are detected
    without it (load_calibration). agree_below_px: the practical tolerance of the cameras
    (compare.stats; default DEFAULT_TOLERANCES["projection_agree_px"]).
    """
    if agree_below_px is not None and not (math.isfinite(agree_below_px) and agree_below_px >= 0):
        raise InputError(f"agree below {agree_below_px} px (expected a number >= 0)")
    if (detections is None) != (target is None):
        raise InputError("--detections and --target go together (corners need the target geometry)")
    names_c, names_r = set(candidate.sensors), set(reference.sensors)
    common = sorted(names_c & names_r)
    if not common:
        raise InputError(f"no sensor names in common between {candidate.path} ({', '.join(sorted(names_c)) or 'none'}) "
                         f"and {reference.path} ({', '.join(sorted(names_r)) or 'none'})")
    report: dict[str, Any] = {
        "format": REPORT_FORMAT, "version": REPORT_VERSION, "status": "compared",
        "candidate": _input_entry(candidate), "reference": _input_entry(reference),
        "grid_width": projection_options(grid_width=grid_width).grid_width,
        "relative_only": bool(relative_only),
        # nested, so that the page's run details (the report's top-level scalars) stay unit-free names
        "practical_tolerance": {"projection_agree_px": float(DEFAULT_TOLERANCES["projection_agree_px"]
                                                             if agree_below_px is None else agree_below_px)},
        "matched": common,
        "unmatched": {"candidate_only": sorted(names_c - names_r), "reference_only": sorted(names_r - names_c)},
        "cameras": {}, "sensors": {}, "camera_pairs": [], "notes": [],
    }
    heat: dict = {}
    for n in common:
        sc, sr = candidate.sensors[n], reference.sensors[n]
        uc, ur = candidate.uncertainty.get(n, {}), reference.uncertainty.get(n, {})
        if sc.camera is not None and sr.camera is not None:
            report["cameras"][n] = _camera_entry(sc.camera, sr.camera, uc, ur, grid_width, heat)
        report["sensors"][n] = _sensor_entry(sc, sr, relative_only, uc, ur)
    report["camera_pairs"], pair_notes = _camera_pairs(candidate, reference, common)
    report["notes"] += pair_notes
    if detections is not None:
        report["reprojection"], notes = _reprojection(candidate, reference, list(report["cameras"]), detections,
                                                      target, max_frames)
        report["notes"] += notes
    if relative_only:
        report["notes"].append("relative only: T_BS and time offsets not compared (cameras compared with each other)")
    for side, cal in (("candidate", candidate), ("reference", reference)):
        report["notes"] += [f"{side}: {m}" for m in cal.notes]
        if cal.std_source:
            report["notes"].append(f"{side} standard deviations from {cal.std_source}")
    if any(candidate.sensors[n].time_offset_s is None or reference.sensors[n].time_offset_s is None
           for n in common if "time_offset_ms" in report["sensors"][n]):
        report["notes"].append("a missing time_offset_s is taken as 0 in time_offset_ms.difference")
    judge(report)
    return CompareResult(report, heat)


def compare(candidate, reference, *, out_dir=None, tolerances=None, detections=None, target=None,
            grid_width: int | None = None, max_frames: int | None = None, relative_only: bool = False,
            agree_below_px: float | None = None) -> CompareResult:
    """Load, compare, check tolerances and (with out_dir) write report.json/report.html/heatmaps.

    candidate, reference: paths of any supported kind (module docstring). result.report["verdict"]
    is always set (judge). tolerances: a dict as returned by load_tolerances, or a path of a
    tolerances YAML; then result.report["status"] is "ok" or "exceeded" and the verdict uses its
    limits. Returns the CompareResult (report dict; heatmaps as numpy arrays).
    """
    tol = load_tolerances(tolerances) if isinstance(tolerances, (str, Path)) else tolerances
    result = compare_calibrations(load_calibration(candidate), load_calibration(reference), detections=detections,
                                  target=target, grid_width=grid_width, max_frames=max_frames,
                                  relative_only=relative_only, agree_below_px=agree_below_px)
    if tol is not None:
        apply_tolerances(result.report, tol)
    if out_dir is not None:
        write_outputs(out_dir, result)
    return result


def write_outputs(out_dir, result: CompareResult, title: str | None = None, command: str | None = None,
                  plots: bool = True) -> dict:
    """Write OUT/report.json, OUT/projection_diff_<cam>.png (with plots) and OUT/report.html; returns paths."""
    from eurocalib.report import write_html_report
    from eurocalib.util import write_json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report = result.report
    if "verdict" not in report:
        judge(report)
    images = []
    for n, (raw, fit) in result.heatmaps.items() if plots else ():
        png = out / f"projection_diff_{n}.png"
        limits = _projection_limits(report, n)
        vmax = save_heatmap(png, n, raw, fit, limits or None)
        report["cameras"][n]["heatmap_png"] = png.name
        report["cameras"][n]["heatmap_scale_px"] = vmax
        lim_text = "; ".join(f"{m.replace('_', ' ')}: {t}" for m, (_, t) in limits.items())
        images.append((png, f"{n}: projection difference over the imager (candidate vs reference); colour scale "
                            f"fixed at 0 to {vmax:.3g} px; red contour and colour-bar mark: the limit ({lim_text})"))
    write_json(out / "report.json", report)
    v = report["verdict"]
    notes = [f"Not compared: {s}" for s in v["skipped"]] + list(report.get("notes", []))
    html = write_html_report(out, title or "eurocalib compare", report, images=images, summary=summary_table(report),
                             notes=notes, details=html_tables(report), command=command)
    return {"json": out / "report.json", "html": html, "heatmaps": [i[0] for i in images]}
