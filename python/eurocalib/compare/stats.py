"""How `eurocalib compare` judges one camera's intrinsics: one joint test of the parameter vector,
and "statistically distinguishable" kept apart from "different in practice".

Testing each of 8 parameters at 3 sigma is both too strict and too loose: 8 (16 for a stereo pair)
tests at 0.27 % each flag about 2 % (4 %) of sound calibrations, and the parameters of a lens fit
are strongly correlated (fu with fv, k1 with k2, the principal point with the tangential terms),
so a difference along a well-determined combination can hide inside every per-parameter band.
The joint test uses the full covariance:

    d = p_candidate - p_reference,   Sigma = Sigma_candidate + Sigma_reference
    chi2 = d^T Sigma^+ d  ~  chi^2(r),   r = rank(Sigma)

(a side without a stated covariance contributes diag(std^2) when it states stds, nothing when it
states none; Sigma^+ the pseudo-inverse over the eigenvalues above 1e-12 of the largest, so a
parameter held fixed on both sides does not count). The difference is distinguishable when chi2
is beyond the 99.73 % quantile of chi^2(r), the probability +-3 sigma holds in one dimension
(verdict.sigma_radius). It is reported as the Mahalanobis distance m = sqrt(chi2), its limit and
the one-dimensional sigma of the same tail probability.

Distinguishable is not different in practice: a long recording states such small stds that two
calibrations 0.02 px apart are many sigma apart. A camera pair whose intrinsics-only projection
difference p95 (what a user sees on swapping one camera's intrinsics for the other's) is at most
the practical tolerance (DEFAULT_TOLERANCES["projection_agree_px"], 0.1 px) agrees whatever its
significance; the significance is reported beside it.
"""

from __future__ import annotations

import math

import numpy as np

_RCOND = 1e-12


def intrinsics_covariance(unc: dict, n: int) -> tuple[np.ndarray | None, str | None]:
    """(n x n covariance, "full" | "diagonal") a side states for a camera's intrinsics, from
    compare's uncertainty dict (intrinsics_covariance [n][n] or intrinsics_std [n]); (None, None)
    when it states neither."""
    cov = unc.get("intrinsics_covariance")
    if cov is not None:
        c = np.asarray(cov, float)
        if c.shape == (n, n) and np.all(np.isfinite(c)):
            return 0.5 * (c + c.T), "full"
    std = unc.get("intrinsics_std")
    if std is not None and len(std) == n and all(s is not None and math.isfinite(s) for s in std):
        return np.diag(np.square(np.asarray(std, float))), "diagonal"
    return None, None


def joint_intrinsics_test(difference, unc_c: dict, unc_r: dict, radius) -> dict | None:
    """The joint chi^2 test of an intrinsics difference (candidate - reference) against the sum of
    the two sides' covariances (module docstring). None when neither side states an uncertainty.
    radius(dof): the limit of the Mahalanobis distance (verdict.sigma_radius).

    Returns dict(chi2, dof, mahalanobis, limit (in Mahalanobis units), p_value, sigma_equivalent
    (the 1-D sigma of the same two-sided tail probability), distinguishable, covariance
    {candidate, reference: "full" | "diagonal" | None}, from [sides])."""

    d = np.asarray(difference, float)
    n = len(d)
    cc, kc = intrinsics_covariance(unc_c, n)
    cr, kr = intrinsics_covariance(unc_r, n)
    if cc is None and cr is None:
        return None
    S = (cc if cc is not None else 0.0) + (cr if cr is not None else 0.0)
    w, V = np.linalg.eigh(np.asarray(S, float))
    keep = w > _RCOND * max(float(w.max()), 0.0)
    dof = int(keep.sum())
    if dof == 0:
        return None
    y = V[:, keep].T @ d
    chi2 = float(np.sum(y ** 2 / w[keep]))
    # In logs: a far-out difference has a p-value below the smallest double.
    log_p = _chi2_logsf(chi2, dof)
    limit = float(radius(dof))
    return {"chi2": chi2, "dof": dof, "mahalanobis": math.sqrt(chi2), "limit": limit, "p_value": math.exp(log_p),
            "sigma_equivalent": _sigma_equivalent(log_p),
            "distinguishable": bool(math.sqrt(chi2) > limit),
            "covariance": {"candidate": kc, "reference": kr},
            "from": [s for s, k in (("candidate", kc), ("reference", kr)) if k]}


def _chi2_logsf(x: float, k: int) -> float:
    """log P(chi^2_k > x). scipy's logsf underflows to -inf for x of thousands; there the upper
    incomplete gamma's asymptotic series, Gamma(s, y) ~ y^(s-1) e^-y (1 + (s-1)/y), s = k/2,
    y = x/2, is used (its relative error is O(s^2 / y^2))."""
    from scipy.stats import chi2

    v = float(chi2.logsf(x, k))
    if math.isfinite(v):
        return v
    s, y = k / 2.0, x / 2.0
    return (s - 1.0) * math.log(y) - y - math.lgamma(s) + math.log1p((s - 1.0) / y)


def _sigma_equivalent(log_p: float) -> float:
    """z with a two-sided normal tail 2 Q(z) = p, from log p (root of log 2 + log Q(z) = log p;
    norm.logsf stays accurate where p underflows)."""
    from scipy.optimize import brentq
    from scipy.stats import norm

    if log_p >= 0.0:
        return 0.0
    f = lambda z: math.log(2.0) + float(norm.logsf(z)) - log_p  # noqa: E731 (decreasing in z)
    hi = 1.0
    while f(hi) > 0:
        hi *= 2.0
    return float(brentq(f, 0.0, hi, xtol=1e-10))


def practical_agreement(projection_diff_px: dict | None, limit_px: float) -> dict | None:
    """{projection_diff_p95_px, limit_px, agree}: the intrinsics-only projection difference's p95
    against the practical tolerance; None without a projection difference."""
    if not projection_diff_px or not projection_diff_px.get("intrinsics_only"):
        return None
    p95 = float(projection_diff_px["intrinsics_only"]["p95"])
    return {"projection_diff_p95_px": p95, "limit_px": float(limit_px), "agree": bool(p95 <= limit_px)}
