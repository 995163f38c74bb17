"""The IMU noise model fitted to an Allan-deviation curve (the maths behind `eurocalib imu-noise`).

SYNOPSIS

    >>> import numpy as np
    >>> from eurocalib.imu_noise import allan_fit
    >>> tau = np.logspace(-2, 3, 40)
    >>> avar = allan_fit.avar_white(tau, 2e-4) + allan_fit.avar_random_walk(tau, 1e-5)
    >>> fit = allan_fit.fit_curve(tau, np.sqrt(avar), num_clusters=np.floor(10800 / tau))
    >>> round(fit["noise_density"] / 2e-4, 3), round(fit["random_walk"] / 1e-5, 2)
    (1.0, 1.0)

The model (IEEE Std 952-1997 annex C), as Allan variance, each term a continuous-time density:

    AVAR(tau) = 3 Q^2 / tau^2        quantisation            Q [unit s]            (optional)
              + N^2 / tau            white noise             N [unit sqrt(s)] = [unit / sqrt(Hz)]
              + BI(tau)              bias instability, one of
                  flicker:  (2 ln 2 / pi) B^2                B [unit]
                  Gauss-Markov (sigma, T):
                            (2 sigma^2 T / tau) [1 - T/(2 tau) (3 - 4 e^{-tau/T} + e^{-2 tau/T})]
              + K^2 tau / 3          rate random walk        K [unit / sqrt(s)]
              + R^2 tau^2 / 2        rate ramp               R [unit / s]           (optional)

unit = rad/s (gyro) or m/s^2 (accel). B is reported in IEEE 952's sense for both bias models: the
flat floor of the curve is 0.664 B (flicker); a Gauss-Markov term is given the B whose floor
equals its peak (0.618 sigma at tau = 1.89 T), so that datasheet values compare.

The fit is weighted least squares in log space: residual_i = (ln AVAR_model(tau_i) + beta_i -
ln AVAR_i) / s_i. AVAR_i from K_i independent clusters is a chi-square variable with nu_i = K_i - 1
degrees of freedom (the confidence the curve states: std(ADEV)/ADEV = 1/sqrt(2 nu)), so ln AVAR_i
has the standard deviation s_i = sqrt(trigamma(nu_i / 2)) and the mean offset beta_i =
digamma(nu_i / 2) - ln(nu_i / 2) (negative: the log of a few clusters' variance is low on
average; without it K comes out low). Neighbouring taus share data: the curve has
`taus_per_decade` points per decade but nearly one independent point per octave, so s_i^2 is
multiplied by the number of taus per octave (CORRELATION_INFLATION; measured on synthetic curves in
data_specs/imu_noise_report.md). Parameters are fitted as logs (all positive); their covariance
is the inverse Gauss-Newton information, times max(1, chi^2 / dof) when the model fits worse than
the confidences say. The candidate models (bias instability as flicker or Gauss-Markov, with or
without Q and R) are fitted each and the one with the lowest AIC (chi^2 + 2 parameters) is kept.

Instead of reading N at tau = 1 s (imu_utils, many tutorials), which includes the bias-instability
and random-walk terms at 1 s and reads N high by a few percent, N is the white-noise term of the
fitted model, fixed mostly by the many-cluster short taus where it dominates.
"""

from __future__ import annotations

import math

import numpy as np

LN2 = math.log(2.0)
FLICKER_FLOOR = math.sqrt(2.0 * LN2 / math.pi)  # ADEV floor of flicker noise / B = 0.6643
TERMS = ("Q", "N", "B", "K", "R")  # B: flicker; Gauss-Markov uses "sigma", "T"


def avar_quantisation(tau, q):
    return 3.0 * q * q / np.square(tau)


def avar_white(tau, n):
    return n * n / np.asarray(tau, dtype=float)


def avar_flicker(tau, b):
    return np.full(np.shape(tau), 2.0 * LN2 / math.pi * b * b)


def avar_gauss_markov(tau, sigma, t_corr):
    """First-order Gauss-Markov process of stationary std sigma and correlation time T."""
    x = np.asarray(tau, dtype=float) / t_corr
    # 1 - (3 - 4 e^-x + e^-2x) / (2x); a series below x = 1e-3 avoids the cancellation (x^2/3 - x^3/4).
    small = x < 1e-3
    xs = np.where(small, 1.0, x)
    g = np.where(small, x * x / 3.0 - x ** 3 / 4.0, 1.0 - (3.0 - 4.0 * np.exp(-xs) + np.exp(-2.0 * xs)) / (2.0 * xs))
    return 2.0 * sigma * sigma / x * g


def avar_random_walk(tau, k):
    return k * k * np.asarray(tau, dtype=float) / 3.0


def avar_ramp(tau, r):
    return r * r * np.square(tau) / 2.0


def _gm_peak_factor() -> tuple[float, float]:
    """max over tau of ADEV_GM(tau) / sigma, and the tau / T where it is reached."""
    x = np.logspace(-1, 2, 30001)
    a = np.sqrt(avar_gauss_markov(x, 1.0, 1.0))
    i = int(np.argmax(a))
    return float(a[i]), float(x[i])


GM_PEAK, GM_PEAK_TAU = _gm_peak_factor()  # 0.618, 1.89
GM_TO_B = GM_PEAK / FLICKER_FLOOR  # B of a Gauss-Markov term = GM_TO_B * sigma


def model_avar(tau, params: dict) -> np.ndarray:
    """AVAR of a parameter dict {Q, N, B | sigma+T, K, R} (absent or None terms are zero)."""
    tau = np.asarray(tau, dtype=float)
    v = np.zeros_like(tau)
    if params.get("Q") is not None:
        v += avar_quantisation(tau, params["Q"])
    if params.get("N") is not None:
        v += avar_white(tau, params["N"])
    if params.get("B") is not None:
        v += avar_flicker(tau, params["B"])
    if params.get("sigma") is not None:
        v += avar_gauss_markov(tau, params["sigma"], params["T"])
    if params.get("K") is not None:
        v += avar_random_walk(tau, params["K"])
    if params.get("R") is not None:
        v += avar_ramp(tau, params["R"])
    return v


def term_avars(tau, params: dict) -> dict:
    """Each present term's AVAR alone (for plots): {"white": ..., "bias instability": ..., ...}."""
    out = {}
    names = [("Q", "quantisation"), ("N", "white noise"), ("B", "bias instability"), ("sigma", "bias instability"),
             ("K", "random walk"), ("R", "rate ramp")]
    for key, label in names:
        if params.get(key) is not None:
            sub = {key: params[key]}
            if key == "sigma":
                sub["T"] = params["T"]
            out[label] = model_avar(tau, sub)
    return out


def model_psd(f, params: dict, dt: float) -> np.ndarray:
    """Two-sided rate PSD of the model (IEEE 952: AVAR(tau) = 4 int_0^inf S(f) sin^4(pi f tau) /
    (pi f tau)^2 df), unit^2 / Hz."""
    f = np.asarray(f, dtype=float)
    w = 2.0 * math.pi * f
    s = np.zeros_like(f)
    if params.get("Q") is not None:
        s += w * w * params["Q"] ** 2 * dt
    if params.get("N") is not None:
        s += params["N"] ** 2
    if params.get("B") is not None:
        s += params["B"] ** 2 / w
    if params.get("sigma") is not None:
        s += 2.0 * params["sigma"] ** 2 * params["T"] / (1.0 + (w * params["T"]) ** 2)
    if params.get("K") is not None:
        s += params["K"] ** 2 / (w * w)
    if params.get("R") is not None:
        s += params["R"] ** 2 / w ** 3
    return s


def log_avar_correlation(tau, params: dict, dt: float) -> np.ndarray:
    """Correlation matrix of the overlapping AVAR estimates at the taus under the model.

    Each estimate is the mean of d_k^2, d the difference of adjacent tau-averages of the rate, a
    filter of transfer G_m(f) = sin^4(pi f m dt) / (m sin(pi f dt))^2 (power, sampled data). For a
    Gaussian process and many terms, Cov(AVAR_i, AVAR_j) is proportional to
    int G_i G_j S^2 df (Isserlis and Parseval), so
        rho_ij = int G_i G_j S^2 / sqrt(int G_i^2 S^2  int G_j^2 S^2).
    The same holds for the logs to first order. Where f tau > 20 the fast sin^4 is replaced by
    its mean 3/8. The record-length effects at the longest taus are left out (the diagonal
    carries them, from the cluster counts).
    """
    tau = np.asarray(tau, dtype=float)
    f_nyq = 0.5 / dt
    f = np.logspace(math.log10(0.01 / tau[-1]), math.log10(f_nyq), 2400)
    df = np.gradient(f)
    m = np.round(tau / dt)
    x = np.pi * np.outer(m, f) * dt  # pi f tau
    s4 = np.where(x < 20.0, np.sin(x) ** 4, 0.375)
    g = s4 / (m[:, None] * np.sin(np.pi * f * dt)[None, :]) ** 2
    sp = model_psd(f, params, dt)
    wgt = g * (sp * np.sqrt(df))[None, :]
    c = wgt @ wgt.T
    d = np.sqrt(np.diag(c))
    return c / np.outer(d, d)


def log_chi2_moments(dof):
    """Mean and std of ln(X / nu) for X ~ chi-square(nu): (digamma(nu/2) - ln(nu/2), sqrt(trigamma(nu/2)))."""
    from scipy.special import polygamma, psi

    h = np.asarray(dof, dtype=float) / 2.0
    return psi(h) - np.log(h), np.sqrt(polygamma(1, h))


# The correlation model is asymptotic (many clusters); a small ridge keeps the covariance well
# conditioned where neighbouring taus are nearly the same estimate.
CORRELATION_RIDGE = 0.02


def _design(tau, structure):
    """Columns of AVAR per unit squared coefficient for the linear terms of `structure`."""
    cols, names = [], []
    for name in structure:
        if name == "Q":
            cols.append(3.0 / tau ** 2)
        elif name == "N":
            cols.append(1.0 / tau)
        elif name == "B":
            cols.append(np.full_like(tau, 2.0 * LN2 / math.pi))
        elif name == "K":
            cols.append(tau / 3.0)
        elif name == "R":
            cols.append(tau ** 2 / 2.0)
        else:
            continue
        names.append(name)
    return np.array(cols).T, names


def _fit_structure(tau, avar, s, beta, structure, gm: bool, chol=None, x_start=None, t_min=None, fixed=None):
    """One candidate model. Returns dict(params, x, cov, names, chi2, dof, aic, at_bound) or None.

    The unknowns are the AVAR coefficients c (N^2, B^2, K^2, Q^2, R^2, and sigma^2 of a
    Gauss-Markov term), each >= 0 so that a term the data do not show sits at 0 with a finite
    standard deviation, and ln T. s: std of each ln AVAR; chol: lower Cholesky factor of the
    covariance of the ln AVAR (generalised least squares) or None (weighted by s). x_start: the
    unknowns to start from (else NNLS on a grid of correlation times). fixed: {name: coefficient}
    held at that value (for a profile)."""
    from scipy.linalg import solve_triangular
    from scipy.optimize import least_squares, nnls

    lin = [n for n in structure if n in TERMS]
    A, names = _design(tau, lin)
    w = 1.0 / (avar * s)  # relative errors: d ln AVAR ~ d AVAR / AVAR
    t_lo = float(t_min) if t_min else float(tau[0])
    # A correlation time beyond a third of the longest tau puts the hump outside the data, where a
    # Gauss-Markov term is a random walk by another name.
    t_hi = float(tau[-1]) / 3.0
    nc = len(names) + (1 if gm else 0)

    def design(t_corr):
        return np.column_stack([A, avar_gauss_markov(tau, 1.0, t_corr)]) if gm else A

    if x_start is not None:
        x0 = np.array(x_start, dtype=float)
    else:
        t_init = None
        if gm:
            grid = np.logspace(math.log10(t_lo), math.log10(t_hi), 25)
            t_init = min(grid, key=lambda t: nnls(design(t) * w[:, None], avar * w)[1])
        c, _ = nnls(design(t_init) * w[:, None], avar * w)
        x0 = np.concatenate([c, [math.log(t_init)] if gm else []])
    # Unknowns scaled by each coefficient's natural size (the whole curve explained by that term
    # alone at its best tau), so the solver's finite-difference steps are relative: the
    # coefficients themselves differ by ten orders of magnitude.
    typical = np.array([float(np.min(avar / col)) for col in design(math.sqrt(t_lo * t_hi)).T] + ([1.0] if gm else []))
    n_index = names.index("N")

    def coefficients(z):
        return z[:nc] * typical[:nc]

    def unpack(z):
        c = coefficients(z)
        p = {n: math.sqrt(max(v, 0.0)) for n, v in zip(names, c[:len(names)])}
        if gm:
            p["sigma"] = math.sqrt(max(c[len(names)], 0.0))
            p["T"] = math.exp(z[-1])
        return p

    all_names = names + (["sigma", "T"] if gm else [])
    free = np.array([n not in (fixed or {}) for n in all_names])

    def full(zf):
        if free.all():
            return zf
        z = z_fixed.copy()
        z[free] = zf
        return z

    def residual(zf):
        z = full(zf)
        c = coefficients(z)
        r = np.log(design(math.exp(z[-1])) @ c if gm else A @ c) + beta - np.log(avar)
        return r / s if chol is None else solve_triangular(chol, r, lower=True)

    z0 = np.asarray(x0, dtype=float) / typical
    lb = np.zeros(len(z0))
    ub = np.full(len(z0), np.inf)
    lb[n_index] = 1e-9  # white noise is always there: keeps the log finite
    if gm:
        lb[-1], ub[-1] = math.log(t_lo), math.log(t_hi)
    z0 = np.clip(z0, lb, ub)
    z0[n_index] = max(z0[n_index], 1e-3)
    z_fixed = z0.copy()
    for name, v in (fixed or {}).items():
        z_fixed[all_names.index(name)] = v / typical[all_names.index(name)]
    try:
        r = least_squares(residual, z0[free], bounds=(lb[free], ub[free]), method="trf", max_nfev=500)
    except (ValueError, FloatingPointError):
        return None
    if not np.all(np.isfinite(r.fun)):
        return None
    chi2 = float(r.fun @ r.fun)
    if not free.all():
        return {"chi2": chi2, "x": full(r.x) * typical}
    dof = max(1, len(tau) - len(z0))
    cov_z = np.linalg.pinv(r.jac.T @ r.jac) * max(1.0, chi2 / dof)
    cov = cov_z * np.outer(typical, typical)
    tol = 1e-7 * np.maximum(1.0, np.abs(np.where(np.isfinite(ub), ub, lb)))
    at_bound = [n for n, v, l, u, e in zip(all_names, r.x, lb, ub, tol) if v <= l + e or v >= u - e]
    return {"params": unpack(r.x), "x": r.x * typical, "cov": cov, "names": all_names, "chi2": chi2, "dof": dof,
            "num_params": len(z0), "aic": chi2 + 2.0 * len(z0), "at_bound": at_bound}


def _profile_half_width(fit: dict, name: str, refit) -> float | None:
    """Half the width of the interval where chi^2 (scaled by max(1, chi^2/dof), as the covariance
    is) stays within 1 of its minimum when coefficient `name` (c = value^2) is held fixed and the
    rest refitted, in units of the value (sqrt c). The linear covariance misses how far the random
    walk can trade with a Gauss-Markov term of long correlation time; the profile sees it."""
    i = fit["names"].index(name)
    c_hat = float(fit["x"][i])
    if not c_hat > 0:
        return None
    scale = max(1.0, fit["chi2"] / fit["dof"])
    v_hat = math.sqrt(c_hat)
    ends = []
    for direction in (-1.0, 1.0):
        prev_step, prev_d = 0.0, 0.0
        end = 0.0 if direction < 0 else None
        for step in (0.1, 0.2, 0.4, 0.8, 1.6, 3.2):
            f = refit({name: c_hat * math.exp(2.0 * direction * step)}, fit["x"])
            if f is None:
                break
            d = (f["chi2"] - fit["chi2"]) / scale
            if d >= 1.0:
                # Linear interpolation of the chi^2 rise between the last two steps, in ln(value).
                t = prev_step + (step - prev_step) * (1.0 - prev_d) / max(d - prev_d, 1e-12)
                end = v_hat * math.exp(direction * t)
                break
            prev_step, prev_d = step, max(d, 0.0)
        ends.append(end)
    lo, hi = ends
    if hi is None:  # no upper end in reach: the profile's width is at least the largest step
        hi = v_hat * math.exp(3.2)
    return 0.5 * (hi - lo)


def _sqrt_std(c: float, c_std: float) -> float:
    """Std of sqrt(c) from that of c: the delta rule c_std / (2 sqrt c) where c >> c_std, and half
    the width sqrt(c + c_std) - sqrt(c - c_std) (c - c_std clipped at 0) near zero, where the
    delta rule would diverge."""
    return 0.5 * (math.sqrt(c + c_std) - math.sqrt(max(c - c_std, 0.0)))


def first_white_tau_index(tau, adev, max_slope: float = -0.47) -> int:
    """Index of the first tau from which the curve falls like white noise.

    Real IMUs low-pass filter their samples (the ADIS16448 averages and decimates its 819.2 Hz
    samples), which correlates neighbouring samples and flattens the curve at the shortest taus
    (its ADEV falls as tau^-0.23 from 5 to 10 ms, not tau^-0.5). The model has no term for that,
    so the fit starts where three consecutive local slopes d ln ADEV / d ln tau are all at most
    max_slope (white noise: -0.5); failing that within the first two decades, at the steepest
    slope there. Pure white noise (synthetic data) starts at the first tau.
    """
    tau = np.asarray(tau, dtype=float)
    slope = np.diff(np.log(adev)) / np.diff(np.log(tau))
    in_range = np.nonzero(tau[:-1] <= 100.0 * tau[0])[0]
    for i in in_range:
        if i + 3 <= len(slope) and np.all(slope[i:i + 3] <= max_slope):
            return int(i)
    return int(in_range[np.argmin(slope[in_range])]) if len(in_range) else 0


def fit_curve(tau_s, adev, num_clusters, *, dt: float | None = None,
              tau_min: float | None = None, quantisation: bool | None = None, ramp: bool | None = False,
              bias_model: str | None = None) -> dict:
    """Fit the noise model to one Allan-deviation curve.

    tau_s, adev: the curve (same length, tau increasing); num_clusters: K_i, the independent
    clusters of each tau (>= 2); dt: sample period (default tau_s[0]); tau_min: shortest tau
    fitted (None: first_white_tau_index).
    quantisation / ramp / bias_model ("flicker" |
    "gauss_markov"): None = both choices fitted and averaged by AIC weight, otherwise forced (the
    ramp is off unless asked for: over hours it trades with K and rarely shows in MEMS IMUs).

    Returns dict: noise_density, noise_density_std, random_walk, random_walk_std,
    bias_instability (IEEE B), bias_instability_std, bias_model, and from the best model when
    it has them: bias_gauss_markov_sigma(_std), bias_correlation_time_s(_std), quantisation(_std),
    rate_ramp(_std); params (the best model, for model_avar), chi2, dof, candidates (AIC and
    weight per model). Raises ValueError for an unusable curve.
    """
    tau = np.asarray(tau_s, dtype=float)
    adev = np.asarray(adev, dtype=float)
    k = np.asarray(num_clusters, dtype=float)
    ok = np.isfinite(tau) & np.isfinite(adev) & (adev > 0) & (k >= 2)
    tau, adev, k = tau[ok], adev[ok], k[ok]
    if len(tau) < 6:
        raise ValueError(f"{len(tau)} usable points on the Allan curve (expected at least 6)")
    if np.any(np.diff(tau) <= 0):
        raise ValueError("tau must increase")
    dt = float(dt) if dt else float(tau[0])
    start = first_white_tau_index(tau, adev) if tau_min is None else int(np.searchsorted(tau, tau_min))
    tau, adev, k = tau[start:], adev[start:], k[start:]
    if len(tau) < 6:
        raise ValueError(f"{len(tau)} points on the Allan curve from tau = {tau_min} s (expected at least 6)")
    avar = adev ** 2
    beta, s = log_chi2_moments(k - 1.0)
    bias_models = [bias_model] if bias_model else ["flicker", "gauss_markov"]

    def structure(bm, q):
        return (["Q"] if q else []) + ["N"] + (["B"] if bm == "flicker" else []) + ["K"] + (["R"] if ramp else [])

    # Weighted fits of each bias model first; the best gives the correlation between the taus, then
    # each is refitted by generalised least squares with that covariance, and (unless told) once
    # more with a quantisation term started at zero from that solution.
    # A correlation time of a few samples is white noise by another name.
    t_min = max(float(tau[0]), 10.0 * dt)
    first = {bm: _fit_structure(tau, avar, s, beta, structure(bm, bool(quantisation)), gm=bm == "gauss_markov",
                                t_min=t_min) for bm in bias_models}
    ok_first = [f for f in first.values() if f is not None]
    if not ok_first:
        raise ValueError("no noise model could be fitted to the Allan curve")
    model0 = min(ok_first, key=lambda f: f["aic"])["params"]
    rho = log_avar_correlation(tau, model0, dt)
    cov = (1.0 - CORRELATION_RIDGE) * rho + CORRELATION_RIDGE * np.eye(len(tau))
    chol = np.linalg.cholesky(cov * np.outer(s, s))
    candidates = []

    def add(st, bm, x_start):
        f = _fit_structure(tau, avar, s, beta, st, gm=bm == "gauss_markov", chol=chol, x_start=x_start, t_min=t_min)
        if f is not None:
            f["bias_model"] = bm
            f["label"] = "+".join(st + (["GM"] if bm == "gauss_markov" else []))
            candidates.append(f)
        return f

    for bm, f0 in first.items():
        if f0 is None:
            continue
        f = add(structure(bm, bool(quantisation)), bm, f0["x"])
        if quantisation is None and f is not None:
            add(structure(bm, True), bm, np.concatenate([[0.0], f["x"]]))
    if not candidates:
        raise ValueError("no noise model could be fitted to the Allan curve")
    # A Gauss-Markov term whose correlation time sits at a bound is white noise or a random walk
    # by another name, and its B means nothing: such a candidate only stays if nothing else fits.
    resolved = [f for f in candidates if "T" not in f["at_bound"]]
    candidates = resolved or candidates
    best = min(candidates, key=lambda f: f["aic"])
    # Akaike weights over the candidates; N, K and B are their weighted means, with the spread
    # between models added to the variance (Burnham and Anderson 2002, eq. 4.9): when two bias
    # models fit equally well but disagree on K, the stated std says so.
    aic = np.array([f["aic"] for f in candidates])
    weights = np.exp(-0.5 * (aic - aic.min()))
    weights /= weights.sum()
    for f in candidates:
        f["values"] = _values(f)
        if weights[candidates.index(f)] > 0.01:
            st = [n for n in f["names"] if n in TERMS]
            hw = _profile_half_width(f, "K", lambda fixed, x, st=st, f=f: _fit_structure(
                tau, avar, s, beta, st, gm=f["bias_model"] == "gauss_markov", chol=chol, x_start=x, t_min=t_min,
                fixed=fixed))
            if hw is not None and hw > f["values"]["K"][1]:
                f["values"]["K"] = (f["values"]["K"][0], hw)

    def averaged(name):
        v = np.array([f["values"][name][0] for f in candidates])
        sd = np.array([f["values"][name][1] for f in candidates])
        mean = float(np.sum(weights * v))
        return mean, float(np.sum(weights * np.sqrt(sd ** 2 + (v - mean) ** 2)))

    out = {"bias_model": best["bias_model"], "params": {n: float(v) for n, v in best["params"].items()},
           "fit_tau_min_s": float(tau[0]), "fit_tau_max_s": float(tau[-1]),
           "chi2": best["chi2"], "dof": best["dof"], "model": best["label"], "at_bound": best["at_bound"],
           "candidates": {f["label"]: {"aic": round(f["aic"], 3), "weight": round(float(w), 4)}
                          for f, w in zip(candidates, weights)},
           }
    out["noise_density"], out["noise_density_std"] = averaged("N")
    out["random_walk"], out["random_walk_std"] = averaged("K")
    out["bias_instability"], out["bias_instability_std"] = averaged("B")
    for key in ("bias_gauss_markov_sigma", "bias_correlation_time_s", "quantisation", "rate_ramp"):
        if key in best["values"]:
            out[key], out[key + "_std"] = best["values"][key]
    return out


def _values(fit: dict) -> dict:
    """(value, std) of each parameter of one candidate; B in IEEE 952's sense for both bias models."""
    x, names = fit["x"], fit["names"]
    sd = np.sqrt(np.clip(np.diag(fit["cov"]), 0, None))
    idx = {n: i for i, n in enumerate(names)}

    def coef(name):
        i = idx[name]
        c = max(float(x[i]), 0.0)
        return math.sqrt(c), _sqrt_std(c, float(sd[i]))

    v = {"N": coef("N"), "K": coef("K")}
    if fit["bias_model"] == "flicker":
        v["B"] = coef("B")
    else:
        sg, sg_std = coef("sigma")
        v["B"] = (GM_TO_B * sg, GM_TO_B * sg_std)
        v["bias_gauss_markov_sigma"] = (sg, sg_std)
        t = math.exp(float(x[idx["T"]]))
        v["bias_correlation_time_s"] = (t, t * float(sd[idx["T"]]))
    if "Q" in idx:
        v["quantisation"] = coef("Q")
    if "R" in idx:
        v["rate_ramp"] = coef("R")
    return v
