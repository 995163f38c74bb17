"""Tolerances and the verdict: every difference judged against the combined stated uncertainty,
else against DEFAULT_TOLERANCES (data_specs/tolerances.md)."""

from __future__ import annotations

import math

import numpy as np

from eurocalib.compare import stats as compare_stats
from eurocalib.io.tolerances import (  # noqa: F401
    _BASIS_DEFAULT,
    _BASIS_FILE,
    _BASIS_SIGMA,
    DEFAULT_TOLERANCES,
    N_SIGMA,
    _fmt,
    load_tolerances,
)


def _combined(c, r):
    """Per-component sqrt(c^2 + r^2) of two independent standard deviations (either may be None),
    and which sides stated one: (values or None, ["candidate", "reference"])."""
    sides = [s for s, v in (("candidate", c), ("reference", r)) if v is not None]
    if not sides:
        return None, []
    c = np.zeros_like(np.asarray(r, float)) if c is None else np.asarray(c, float)
    r = np.zeros_like(c) if r is None else np.asarray(r, float)
    v = np.sqrt(c ** 2 + r ** 2)
    return (float(v) if v.ndim == 0 else [float(x) for x in v]), sides


# ----------------------------------------------------------------------------------------------
# Tolerances


def check_tolerances(report: dict, tol: dict) -> list[dict]:
    """Every check of report against tol: [{quantity, value, limit, exceeded}], in report order."""
    checks = []

    def add(q, v, lim):
        if v is None or lim is None:
            return
        checks.append({"quantity": q, "value": float(v), "limit": float(lim), "exceeded": bool(abs(v) > lim)})

    for n, c in report.get("cameras", {}).items():
        pd = c.get("projection_diff_px")
        if pd:
            for mode, stats in tol.get("projection_diff_px", {}).items():
                for stat, lim in stats.items():
                    add(f"{n} projection_diff_px.{mode}.{stat}", pd[mode][stat], lim)
        if "parameter_sigma" in tol and c.get("parameters"):
            for row in c["parameters"]:
                add(f"{n} {row['name']} difference_sigma", row.get("difference_sigma"), tol["parameter_sigma"])
    for n, s in report.get("sensors", {}).items():
        add(f"{n} rotation_deg", s.get("rotation_deg"), tol.get("rotation_deg"))
        if "translation_mm" in s:
            add(f"{n} translation_mm", s["translation_mm"]["total"], tol.get("translation_mm"))
        if "time_offset_ms" in s:
            add(f"{n} time_offset_ms", s["time_offset_ms"]["difference"], tol.get("time_offset_ms"))
    for p in report.get("camera_pairs", []):
        nm = "-".join(p["pair"])
        add(f"{nm} relative_rotation_deg", p["relative_rotation_deg"], tol.get("relative_rotation_deg"))
        add(f"{nm} baseline_mm", p["baseline_mm"]["difference"], tol.get("baseline_mm"))
    for n, r in (report.get("reprojection") or {}).items():
        if r.get("candidate") and r.get("reference"):
            add(f"{n} reprojection_rms_increase_px", r["candidate"]["rms_px"] - r["reference"]["rms_px"],
                tol.get("reprojection_rms_increase_px"))
    return checks


def apply_tolerances(report: dict, tol: dict) -> bool:
    """Add tolerance_checks and status ok/exceeded to report, and judge the verdict again with the
    file's limits in place of the defaults and uncertainties for the quantities it names. Returns
    True when every limit of the file holds (the exit status rule: the verdict may still say
    differ on a quantity the file does not name)."""
    checks = check_tolerances(report, tol)
    report["tolerance_checks"] = checks
    bad = [c for c in checks if c["exceeded"]]
    report["status"] = "exceeded" if bad else "ok"
    report["status_reason"] = [f"{c['quantity']} = {c['value']:.4g} > {c['limit']:.4g}" for c in bad]
    judge(report, tol)
    return not bad


# ----------------------------------------------------------------------------------------------
# Verdict (data_specs/compare_report.md "verdict", data_specs/tolerances.md)

def sigma_radius(dof: int) -> float:
    """N_SIGMA generalised to a dof-dimensional difference: the radius, in Mahalanobis units, of
    the ellipsoid holding the same probability as +-3 sigma in one dimension (99.73 %):
    sqrt(chi2.ppf(erf(3 / sqrt 2), dof)); 3 for dof 1, 3.76 for dof 3."""
    if dof == 1:
        return N_SIGMA
    from scipy.stats import chi2

    return float(math.sqrt(chi2.ppf(math.erf(N_SIGMA / math.sqrt(2.0)), dof)))


def _sigma_along(d, std) -> float | None:
    """Standard deviation along the difference vector d of a Gaussian with independent per-axis
    std: |d| / sqrt(sum (d_i / std_i)^2), so |d| <= k * that <=> Mahalanobis distance <= k. For
    d = 0, the rms std. None when an axis has no positive std."""
    d, s = np.asarray(d, float), np.asarray(std, float)
    if s.shape != d.shape or not np.all(s > 0):
        return None
    m = float(np.sqrt(np.sum((d / s) ** 2)))
    n = float(np.linalg.norm(d))
    return n / m if m > 0 else float(np.sqrt(np.mean(s ** 2)))


def describe_check(c: dict) -> str:
    """One line for a check: "cam0 T_BS rotation 0.5 deg > 0.2 deg (default tolerance)"."""
    u = f" {c['unit']}" if c["unit"] else ""
    op = "<=" if c["passed"] else ">"
    if c["basis"] == _BASIS_SIGMA:
        who = " and ".join(c["sigma_from"])
        k = "3σ" if c["dof"] == 1 else f"the 3σ-equivalent {c['dof']}-D ellipsoid"
        basis = f"{k} of the uncertainty stated by the {who}: {c['n_sigma']:.2g}σ"
    else:
        basis = c["basis"]
    if c.get("below_practical_tolerance") and c.get("significant"):
        b = c["below_practical_tolerance"]
        return (f"{c['quantity']} {_fmt(c['value'])}{u} > {_fmt(c['limit'])}{u} ({basis}): statistically "
                f"distinguishable, but the intrinsics-only projection difference p95 "
                f"{_fmt(b['projection_diff_p95_px'])} px <= {_fmt(b['limit_px'])} px: agrees in practice")
    return f"{c['quantity']} {_fmt(c['value'])}{u} {op} {_fmt(c['limit'])}{u} ({basis})"


def _judge_intrinsics(n: str, c: dict, pd, tol: dict, report: dict, checks: list, add) -> None:
    """Camera n's intrinsics checks (judge's `add`): the joint test, or per parameter when the
    tolerances file names parameter_sigma; then the practical tolerance (compare.stats)."""
    if "parameter_sigma" in tol:  # the file asks for per-parameter tests
        for row in c.get("parameters") or []:
            ds = row.get("difference_sigma")
            if ds is None:  # no positive std on either side
                continue
            s = math.hypot(row.get("candidate_std") or 0.0, row.get("reference_std") or 0.0)
            sides = [side for side in ("candidate", "reference") if f"{side}_std" in row]
            add(n, row["name"], "parameter_sigma", row["difference"], row.get("unit", ""),
                tol["parameter_sigma"] * s, _BASIS_FILE, s, sides)
    elif c.get("parameters_joint"):
        j = c["parameters_joint"]
        add(n, f"intrinsics ({j['dof']} parameters jointly, Mahalanobis distance)", "intrinsics_joint",
            j["mahalanobis"], "σ", j["limit"], _BASIS_SIGMA, 1.0, j["from"], j["dof"])
    # Statistically distinguishable is not different in practice: below the practical
    # tolerance the camera's uncertainty-based checks pass, their significance kept.
    agree = compare_stats.practical_agreement(
        pd, tol.get("projection_agree_px", (report.get("practical_tolerance") or {}).get(
            "projection_agree_px", DEFAULT_TOLERANCES["projection_agree_px"])))
    if agree is not None:
        c["practical_agreement"] = agree
        for chk in checks:
            if chk["subject"] == n and chk["basis"] == _BASIS_SIGMA:
                chk["significant"] = not chk["passed"]
                if agree["agree"] and not chk["passed"]:
                    chk["passed"] = True
                    chk["below_practical_tolerance"] = {k: agree[k] for k in ("projection_diff_p95_px", "limit_px")}


def judge(report: dict, tolerances: dict | None = None) -> dict:
    """Set report["verdict"] = {status, reasons, checks, skipped} and return it.

    Each difference is judged against the combined standard deviation the inputs' report.json
    files state (beyond 3 sigma: differ), else against DEFAULT_TOLERANCES; a quantity named in
    tolerances (load_tolerances) is judged against that limit instead. status: "agree" (every
    check passed), "differ" (any failed; reasons lists them) or "inconclusive" (nothing could be
    judged; skipped says why).
    """
    tol = tolerances or {}
    checks: list[dict] = []
    skipped: list[str] = []

    def add(subject, quantity, key, value, unit, limit, basis, sigma=None, sides=(), dof=1):
        c = {"subject": subject, "quantity": f"{subject} {quantity}", "key": key, "value": float(value),
             "unit": unit, "limit": float(limit), "basis": basis, "passed": bool(abs(value) <= limit)}
        if sigma is not None:
            c.update(sigma=float(sigma), n_sigma=float(abs(value) / sigma) if sigma > 0 else math.inf,
                     sigma_from=list(sides), dof=dof)
        checks.append(c)

    def scalar(subject, quantity, key, value, unit, std=None, sides=()):
        if key in tol:
            add(subject, quantity, key, value, unit, tol[key], _BASIS_FILE)
        elif std is not None and std > 0:
            add(subject, quantity, key, value, unit, N_SIGMA * std, _BASIS_SIGMA, std, sides)
        else:
            add(subject, quantity, key, value, unit, DEFAULT_TOLERANCES[key], _BASIS_DEFAULT)

    def vector(subject, quantity, key, norm, vec, unit, std, sides):
        s = _sigma_along(vec, std) if key not in tol and std is not None else None
        if s is not None:
            add(subject, quantity, key, norm, unit, sigma_radius(len(vec)) * s, _BASIS_SIGMA, s, sides, len(vec))
        else:
            scalar(subject, quantity, key, norm, unit)

    for n, c in report.get("cameras", {}).items():
        pd = c.get("projection_diff_px")
        if not pd:
            skipped.append(f"{n} projection difference: " + "; ".join(c.get("notes", ["not comparable"])))
        else:
            file_pd = tol.get("projection_diff_px", {})
            for mode, label in (("intrinsics_only", "projection difference, intrinsics only"),
                                ("fitted", "projection difference, rotation fitted")):
                if mode in file_pd:
                    for stat, lim in file_pd[mode].items():
                        add(n, f"{label}, {stat}", f"projection_diff_px.{mode}.{stat}", pd[mode][stat], "px", lim,
                            _BASIS_FILE)
                    continue
                pu = c.get("projection_uncertainty_px") or {}
                s, sides = _combined(*[(pu.get(k) or {}).get("p95") for k in ("candidate", "reference")])
                if mode == "fitted" and s:
                    add(n, f"{label}, p95", f"projection_diff_px.{mode}.p95", pd[mode]["p95"], "px", N_SIGMA * s,
                        _BASIS_SIGMA, s, sides)
                else:
                    for stat, lim in DEFAULT_TOLERANCES["projection_diff_px"][mode].items():
                        add(n, f"{label}, {stat}", f"projection_diff_px.{mode}.{stat}", pd[mode][stat], "px", lim,
                            _BASIS_DEFAULT)
        _judge_intrinsics(n, c, pd, tol, report, checks, add)
    held: dict = {}  # note -> sensors, so one reason shared by several sensors is said once
    for n, s in report.get("sensors", {}).items():
        if "extrinsics_note" in s:
            held.setdefault(s["extrinsics_note"], []).append(n)
            continue
        if "rotation_deg" not in s:
            continue  # relative_only
        std, sides = s.get("std", {}), s.get("std", {}).get("from", [])
        if s.get("sensor_type") != "position":  # a position tracker's T_BS has no rotation
            vector(n, "T_BS rotation", "rotation_deg", s["rotation_deg"], s["rotation_vector_deg"], "deg",
                   std.get("rotation_axis_deg"), sides)
        t = s["translation_mm"]
        vector(n, "T_BS translation", "translation_mm", t["total"], [t["x"], t["y"], t["z"]], "mm",
               std.get("translation_axis_mm"), sides)
        if "time_offset_ms" in s:
            scalar(n, "time offset", "time_offset_ms", s["time_offset_ms"]["difference"], "ms",
                   std.get("time_offset_ms"), sides)
    skipped += [f"{', '.join(names)}: {note}" for note, names in held.items()]
    if report.get("relative_only"):
        skipped.append("T_BS and time offsets: not compared (--relative-only)")
    for p in report.get("camera_pairs", []):
        nm = "-".join(p["pair"])
        std = p.get("std") or {}
        vector(nm, "relative rotation", "relative_rotation_deg", p["relative_rotation_deg"],
               p.get("relative_rotation_vector_deg", [p["relative_rotation_deg"]]), "deg",
               std.get("rotation_axis_deg"), std.get("from", []))
        scalar(nm, "baseline", "baseline_mm", p["baseline_mm"]["difference"], "mm", std.get("baseline_mm"),
               std.get("from", []))
    for note in report.get("notes", []):
        if note.startswith("camera pair ") and "not compared" in note:
            skipped.append(note)
    for n, r in (report.get("reprojection") or {}).items():
        if r.get("candidate") and r.get("reference"):
            scalar(n, "reprojection RMS increase", "reprojection_rms_increase_px",
                   r["candidate"]["rms_px"] - r["reference"]["rms_px"], "px")
    um = report.get("unmatched", {})
    for side in ("candidate_only", "reference_only"):
        if um.get(side):
            skipped.append(f"{', '.join(um[side])}: only in the {side.split('_')[0]}")
    bad = [c for c in checks if not c["passed"]]
    status = "differ" if bad else ("agree" if checks else "inconclusive")
    report["verdict"] = {"status": status, "reasons": [describe_check(c) for c in bad], "checks": checks,
                         "skipped": skipped}
    return report["verdict"]
