"""The statistics of a verify check and its verdict (data_specs/verify.md).

A check tests H0: the parameter equals the given value. Its statistic is a quadratic form
X = d^T P^+ d of a difference d (the Gauss-Newton step from the given value to what the data
support, or the free fit's estimate minus the given value) in the covariance P of that difference;
under H0 X is chi^2 with rank(P) degrees of freedom. The verdict is `rejected` when
P(chi^2 > X) < ALPHA, `consistent` otherwise, and `untestable` (no statistic) when the data
leave the parameter undetermined: a std beyond the limit that says "not excited".
"""

from __future__ import annotations

import math

import numpy as np

ALPHA = 0.01  # a 1 % test: about one in a hundred true values is rejected
VERDICTS = ("consistent", "rejected", "untestable")
PARAMETERS = ("intrinsics", "T_BS", "time_offset", "groundtruth")


def chi2_sf(x: float, dof: int) -> float:
    """P(chi^2_dof > x)."""
    from scipy.stats import chi2

    return float(chi2.sf(x, dof))


def quadratic_form(d, P, rcond: float = 1e-12) -> tuple[float, int]:
    """d^T P^+ d and rank(P): the pseudo-inverse drops directions P leaves undetermined (a
    direction of zero variance says nothing, it is not infinitely certain)."""
    d = np.asarray(d, float)
    P = 0.5 * (np.asarray(P, float) + np.asarray(P, float).T)
    w, V = np.linalg.eigh(P)
    keep = w > rcond * max(float(w.max()), 0.0)
    z = V[:, keep].T @ d
    return float(np.sum(z * z / w[keep])), int(keep.sum())


def check(sensor: str, parameter: str, *, test: str, statistic: float | None = None, dof: int | None = None,
          difference: dict | None = None, effect: dict | None = None, given=None, supported=None,
          reason: str | None = None) -> dict:
    """One report.json check. statistic None: untestable, and `reason` says why."""
    if parameter not in PARAMETERS:
        raise ValueError(f"parameter {parameter!r} (expected one of {PARAMETERS})")
    if statistic is None or dof is None or dof == 0:
        verdict, p = "untestable", None
    else:
        p = chi2_sf(statistic, dof)
        verdict = "rejected" if p < ALPHA else "consistent"
        if reason is None:
            reason = (f"{test}: chi^2 = {statistic:.3g} on {dof} dof, p = {p:.2g} "
                      f"{'<' if verdict == 'rejected' else '>='} {ALPHA}")
    return {"sensor": sensor, "parameter": parameter, "verdict": verdict, "test": test,
            "statistic": None if statistic is None else float(statistic), "dof": dof, "p_value": p,
            "alpha": ALPHA, "difference": difference or {}, "effect": effect or {}, "given": given,
            "supported": supported, "reason": reason}


def sigmas(d, std) -> list:
    """Each component of d in units of its std (None where the std is not finite or zero)."""
    return [float(a / s) if s > 0 and math.isfinite(s) else None for a, s in zip(np.ravel(d), np.ravel(std))]
