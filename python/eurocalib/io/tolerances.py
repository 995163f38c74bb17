"""Tolerances (data_specs/tolerances.md): the tolerances YAML a user gives compare, the default
limits a difference is judged against when no stated uncertainty applies, and the names of what
judged a check, shared by the verdict (eurocalib.compare) and its report pages."""

from __future__ import annotations

import math
from pathlib import Path

from eurocalib.errors import InputError
from eurocalib.io.yamlio import load_yaml_with_lines

# What a difference is judged against when no stated uncertainty applies (tolerances.md explains
# each value). A --tolerances file replaces the entries it names.
DEFAULT_TOLERANCES = {
    "projection_diff_px": {"intrinsics_only": {"p95": 1.0}, "fitted": {"p95": 0.5}},
    "rotation_deg": 0.2,
    "translation_mm": 5.0,
    "time_offset_ms": 1.0,
    "relative_rotation_deg": 0.1,
    "baseline_mm": 1.0,
    "reprojection_rms_increase_px": 0.1,
    # Not a limit: a camera whose intrinsics-only projection difference p95 is at most this agrees
    # whatever its significance (eurocalib.compare.stats): a tenth of a VIO front end's ~1 px noise.
    "projection_agree_px": 0.1,
}
N_SIGMA = 3.0  # a difference beyond 3 combined standard deviations differs


_BASIS_FILE, _BASIS_DEFAULT, _BASIS_SIGMA = "tolerances file", "default tolerance", "uncertainty"


def _fmt(v) -> str:
    a = abs(v)
    return f"{v:.3g}" if a == 0 or 1e-3 <= a < 1e4 else f"{v:.2e}"


def load_tolerances(path) -> dict:
    """Read a tolerances YAML (data_specs/tolerances.md) into a normalised dict.

    Keys (all optional; a number or a mapping):
      projection_diff_px: number -> p95 of both intrinsics_only and fitted; or
                          {intrinsics_only: {median|p95|max: px}, fitted: {...}}
      rotation_deg, translation_mm, time_offset_ms, baseline_mm, relative_rotation_deg: number
      reprojection_rms_increase_px: number (candidate RMS - reference RMS)
      parameter_sigma: number (|difference| in sigmas): per-parameter tests in place of the joint one
      projection_agree_px: number: the practical tolerance of the cameras (not a limit)
    """
    p = Path(path)
    data, line_of = load_yaml_with_lines(p)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise InputError(f"{p}: expected a mapping of tolerance names to numbers")
    scalar_keys = ("rotation_deg", "translation_mm", "time_offset_ms", "baseline_mm", "relative_rotation_deg",
                   "reprojection_rms_increase_px", "parameter_sigma", "projection_agree_px")
    out: dict = {}

    def where(*key) -> str:
        return f"{p}:{line_of(key)}"

    def num(v, key: tuple):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise InputError(f"{where(*key)}: {'.'.join(key)} is {v!r} (expected a number >= 0)")
        return float(v)

    for k, v in data.items():
        if k in scalar_keys:
            out[k] = num(v, (k,))
        elif k == "projection_diff_px":
            if isinstance(v, dict):
                pdt = {}
                for mode, stats in v.items():
                    if mode not in ("intrinsics_only", "fitted") or not isinstance(stats, dict):
                        raise InputError(f"{where(k, mode)}: projection_diff_px.{mode} "
                                         f"(expected intrinsics_only or fitted, each a mapping of median/p95/max)")
                    for stat, lim in stats.items():
                        if stat not in ("median", "p95", "max", "rms"):
                            raise InputError(f"{where(k, mode, stat)}: projection_diff_px.{mode}.{stat} "
                                             f"(expected median, p95, max or rms)")
                        pdt.setdefault(mode, {})[stat] = num(lim, (k, mode, stat))
                out[k] = pdt
            else:
                lim = num(v, (k,))
                out[k] = {"intrinsics_only": {"p95": lim}, "fitted": {"p95": lim}}
        else:
            raise InputError(f"{where(k)}: unknown tolerance {k!r} (expected one of "
                             f"projection_diff_px, {', '.join(scalar_keys)})")
    return out
