"""The cross-validation sections of the IMU solvers' reports: two blocks' estimates compared
against the stds they state, the plain-words warnings, the widened stds, the report.html table.

The maths (why the halves' difference has std sqrt(s_a^2 + s_b^2), how a rejected std is widened)
is in eurocalib.cross_validation's docstring, which solves the blocks.
"""

from __future__ import annotations

import math

import numpy as np

from eurocalib import geometry
from eurocalib.report.page import Table

# A block difference beyond this many stated sigmas rejects the stated std (a 3-sigma limit: 0.27 %
# of axes beyond it by chance under the stated model).
N_SIGMA_LIMIT = 3.0


AXES = "xyz"


def group_difference(diff, std_a, std_b, unit: str) -> dict:
    """One quantity group (3 axes or 1): the difference, its stated std, the n-sigma per axis."""
    d = np.atleast_1d(np.asarray(diff, float))
    s = np.hypot(np.atleast_1d(np.asarray(std_a, float)), np.atleast_1d(np.asarray(std_b, float)))
    with np.errstate(divide="ignore", invalid="ignore"):
        n = np.where(s > 0, np.abs(d) / s, np.inf)
    worst = int(np.argmax(n))
    return {f"difference_{unit}": d.tolist(), f"difference_std_{unit}": s.tolist(), "n_sigma": n.tolist(),
            "n_sigma_max": float(n[worst]), "n_sigma_rms": float(math.sqrt(np.mean(n ** 2))),
            "worst_axis": worst, f"difference_norm_{unit}": float(np.linalg.norm(d)),
            "passed": bool(n[worst] <= N_SIGMA_LIMIT)}


def widen(std, group: dict) -> list:
    """The widened std of a group (module docstring): s * max(1, n_k, n_rms) when it failed."""
    s = np.atleast_1d(np.asarray(std, float))
    if group["passed"]:
        return s.tolist()
    n = np.asarray(group["n_sigma"], float)
    return (s * np.maximum(np.maximum(1.0, n), group["n_sigma_rms"])).tolist()


def rotation_difference_rad(R_a, R_b) -> np.ndarray:
    """d with R_a = Exp(d) R_b: the body-frame (left) perturbation of the conventions, rad."""
    return np.asarray(geometry.rot_to_rotvec(np.asarray(R_a) @ np.asarray(R_b).T), float)


def compare_camera_blocks(ca: dict, cb: dict, with_offset: bool = True) -> dict:
    """Block a's camera against block b's (result camera dicts, SI units)."""
    Ta, Tb = np.asarray(ca["T_BS"]), np.asarray(cb["T_BS"])
    out = {"name": ca["name"],
           "rotation": group_difference(np.degrees(rotation_difference_rad(Ta[:3, :3], Tb[:3, :3])),
                              np.degrees(ca["rotation_std_rad"]), np.degrees(cb["rotation_std_rad"]), "deg"),
           "translation": group_difference(1e3 * (Ta[:3, 3] - Tb[:3, 3]), 1e3 * np.asarray(ca["translation_std_m"]),
                                 1e3 * np.asarray(cb["translation_std_m"]), "mm")}
    if with_offset:
        out["time_offset"] = group_difference(1e3 * (ca["time_offset_s"] - cb["time_offset_s"]), 1e3 * ca["time_offset_std_s"],
                                    1e3 * cb["time_offset_std_s"], "ms")
    return out


_WORDS = {"rotation": ("rotations", "deg", "{:.3f}"), "translation": ("lever arms", "mm", "{:.2f}"),
          "time_offset": ("time offsets", "ms", "{:.3f}")}


def disagreement_warnings(name: str, comparison: dict, what: str = "halves'") -> list[str]:
    """Plain-words warnings for every group of a camera (or marker) whose blocks disagree."""
    out = []
    for key, (noun, unit, fmt) in _WORDS.items():
        g = comparison.get(key)
        if g is None or g["passed"]:
            continue
        size = g[f"difference_norm_{unit}"]
        axis = f" (worst along body {AXES[g['worst_axis']]})" if len(g["n_sigma"]) == 3 else ""
        out.append(f"{name}: the {what} {noun} differ by {fmt.format(size)} {unit}, {g['n_sigma_max']:.1f} stated "
                   f"sigmas{axis}: unmodelled effects remain; the stated std is widened to the cross-validated one")
    return out


def apply_to_camera_imu_report(report: dict, cv: dict) -> list[str]:
    """Put a camera_imu_cross_validate() result into a calibrate-imu-camera report: the spread
    table's figures in report["cross_validation"], each camera's stds widened where its halves
    disagree (the stated ones kept in `std_stated`), and the warnings (returned, and added to
    status_reason). The IMU model selection by prediction, when run, goes into
    report["imu_model_selection"]["prediction"]."""
    warnings = []
    cams_cv = cv.get("cameras")
    section = {"method": "halves", "cut_ns": cv["cut_ns"], "imu_model": cv["imu_model"], "blocks": cv["blocks"],
               "n_sigma_limit": N_SIGMA_LIMIT, "cameras": cams_cv, "widened": False}
    if cams_cv is None:
        warnings.append("cross-validation: a half did not solve (" +
                        "; ".join(p for b in cv["blocks"] for p in b["problems"]) + "): the stated stds are unchecked")
    else:
        for c, cmp in zip(report["cameras"], cams_cv):
            c["std_stated"] = {"rotation_axis_std_deg": c["rotation_axis_std_deg"],
                               "translation_axis_std_mm": c["translation_axis_std_mm"],
                               "time_offset_std_s": c["time_offset_std_s"]}
            c["rotation_axis_std_deg"] = widen(c["rotation_axis_std_deg"], cmp["rotation"])
            c["translation_axis_std_mm"] = widen(c["translation_axis_std_mm"], cmp["translation"])
            c["rotation_std_deg"] = float(np.linalg.norm(c["rotation_axis_std_deg"]))
            c["translation_std_mm"] = float(np.linalg.norm(c["translation_axis_std_mm"]))
            if "time_offset" in cmp:
                c["time_offset_std_s"] = widen([1e3 * c["time_offset_std_s"]], cmp["time_offset"])[0] * 1e-3
            c["std_source"] = "stated" if all(cmp[g]["passed"] for g in ("rotation", "translation", "time_offset")
                                              if g in cmp) else "cross-validated"
            section["widened"] |= c["std_source"] == "cross-validated"
            warnings += disagreement_warnings(c["name"], cmp)
    report["cross_validation"] = section
    if "selection" in cv:
        report.setdefault("imu_model_selection", {})["prediction"] = cv["selection"]
        report["imu_model_selection"]["reason"] = "by held-out prediction: " + cv["selection"]["reason"]
    if warnings:
        report["status_reason"] = list(report["status_reason"]) + warnings
        if report["status"] == "ok":
            report["status"] = "warning"
    return warnings


def spread_rows(section: dict) -> list:
    """Rows of the report's spread table: (camera, quantity, axis, difference, its std, n-sigma, pass)."""
    rows = []
    for c in section.get("cameras") or section.get("sensors") or []:
        for key, (_noun, unit, _) in _WORDS.items():
            g = c.get(key)
            if g is None:
                continue
            for k, (d, s, n) in enumerate(zip(g[f"difference_{unit}"], g[f"difference_std_{unit}"], g["n_sigma"])):
                axis = AXES[k] if len(g["n_sigma"]) == 3 else ""
                rows.append([c["name"], f"{key.replace('_', ' ')} [{unit}]", axis, d, s, n,
                             "pass" if n <= section["n_sigma_limit"] else "FAIL"])
    return rows


def axis_stds(cov: np.ndarray):
    d = np.sqrt(np.maximum(0.0, np.diag(np.asarray(cov, float))))
    return d[:3], d[3:]


def apply_to_groundtruth_report(report: dict, cv: dict) -> list[str]:
    """An align-groundtruth report with the halves' spread (report["cross_validation"]), the
    T_BS and offset stds widened where they disagree (the stated ones in `std_stated`) and the
    warnings in status_reason (returned too)."""
    m = cv.get("marker")
    section = {"method": "halves", "cut_ns": cv["cut_ns"], "blocks": cv["blocks"], "n_sigma_limit": N_SIGMA_LIMIT,
               "sensors": None if m is None else [m], "widened": False}
    warnings = []
    if m is None:
        warnings.append("cross-validation: a half did not solve (" +
                        "; ".join(p for b in cv["blocks"] for p in b["problems"]) + "): the stated stds are unchecked")
    else:
        off = report["time_offset"]
        report["std_stated"] = {"T_BS_rotation_std_deg": report["T_BS_rotation_std_deg"],
                                "T_BS_translation_std_mm": report["T_BS_translation_std_mm"],
                                "offset_std_s": off["offset_std_s"]}
        if "rotation" in m:
            report["T_BS_rotation_std_deg"] = widen(report["T_BS_rotation_std_deg"], m["rotation"])
        report["T_BS_translation_std_mm"] = widen(report["T_BS_translation_std_mm"], m["translation"])
        off["offset_std_s"] = widen([1e3 * off["offset_std_s"]], m["time_offset"])[0] * 1e-3
        section["widened"] = not all(m[g]["passed"] for g in ("rotation", "translation", "time_offset") if g in m)
        report["std_source"] = "cross-validated" if section["widened"] else "stated"
        warnings += disagreement_warnings(m["name"], m)
    report["cross_validation"] = section
    if warnings:
        report["status_reason"] = list(report["status_reason"]) + warnings
        if report["status"] == "ok":
            report["status"] = "warning"
    return warnings


def groundtruth_std_note(report: dict) -> str | None:
    """The marker's stds in a line for its sensor.yaml, when cross-validation checked them."""
    if "std_source" not in report:
        return None
    how = "widened to the halves' spread" if report["std_source"] == "cross-validated" else "the halves agree"
    return (f"std cross-validated over halves, {how}: translation "
            f"{' '.join(f'{v:.3f}' for v in report['T_BS_translation_std_mm'])} mm, rotation "
            f"{' '.join(f'{v:.4f}' for v in report['T_BS_rotation_std_deg'])} deg (body x y z), time offset "
            f"{1e3 * report['time_offset']['offset_std_s']:.4f} ms")


def spread_table(section: dict, what: str = "the two halves"):
    """The report.html table of a cross_validation section: per quantity and axis the blocks'
    difference, its stated std, the n-sigma and pass/fail at the 3-sigma limit."""
    rows = spread_rows(section)
    b = section["blocks"]
    return Table(f"Cross-validation: {what} against their stated stds",
                 ["sensor", "quantity", "axis", "difference (first - second)", "stated std of the difference",
                  "n sigma", "3-sigma check"], rows or [["none", "a half did not solve", "", None, None, None, ""]],
                 exceeded={(i, 6) for i, r in enumerate(rows) if r[6] == "FAIL"},
                 passed={(i, 6) for i, r in enumerate(rows) if r[6] == "pass"},
                 note=(f"IMU model {section['imu_model']}; " if "imu_model" in section else "") +
                      f"halves cut at {section['cut_ns']} ns (the median frame or tracker stamp), "
                      f"{b[0]['imu_samples']} and {b[1]['imu_samples']} IMU samples, status {b[0]['status']} / "
                      f"{b[1]['status']}. Two independent estimates differ by noise alone with std "
                      "sqrt(s_a^2 + s_b^2) of their stated stds; a sensor whose halves differ by more than "
                      f"{section['n_sigma_limit']:g} of those sigmas has its stated stds widened by the ratio the "
                      f"halves show (report.json std_stated keeps the solver's). Widened: "
                      f"{'yes' if section.get('widened') else 'no'}.")
