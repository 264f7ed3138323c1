"""Identify the IEEE Std 952 terms from an Allan variance curve.

Primary method: least squares on AVAR, linear in the squared coefficients with
non-negativity (scipy.optimize.nnls). The AVAR estimates on the octave grid (m = 2^k) are
correlated (0.5 to 0.9 between neighbours), so the weights are the full covariance
(generalised least squares): variances 2 model_i^2/edf_i (NIST SP 1065 sec. 5.3) and
correlations from the rate spectrum (edf.avar_correlation), iterated so both come from
the fitted model. Columns are scaled so coefficients spanning 1e-15..1e3 stay
conditioned. 68 % intervals come from the GLS covariance of the squared coefficients;
bench/bench_fit_accuracy.py measures their coverage (independent weights, the plain WLS,
cover only ~50 %).

Model selection: backward elimination; a term stays only when its squared coefficient
is at least Z_KEEP standard errors from zero and it carries at least DOMINANCE_SHARE of
the model AVAR somewhere in the measured tau range.

Second method: the classic slope read-off (IEEE Std 952 annex C, fig. C.8): N at tau = 1 s
on the -1/2 line, K at tau = 3 s on the +1/2 line, B = min / 0.6643, Q at tau = sqrt(3) s
on the -1 line, R at tau = sqrt(2) s on the +1 line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.optimize import nnls
from scipy.stats import chi2 as chi2_dist
from scipy.stats import norm

from gyro_allan.core.allan import AllanResult
from gyro_allan.core.edf import avar_correlation, edf_allan
from gyro_allan.core.model import (FLICKER_ADEV_FACTOR, TERM_BY_NAME, TERM_NAMES, NoiseModel,
                                   avar_basis)
from gyro_allan.errors import FitError

#: power-law alpha of the rate PSD per term (rate ramp has none; treated as -2)
TERM_ALPHA = {"quantization": 2, "angle_random_walk": 0, "bias_instability": -1,
              "rate_random_walk": -2, "rate_ramp": -2}
#: a kept term's squared coefficient is at least this many standard errors above zero
Z_KEEP = 2.0
#: and it carries at least this share of the model AVAR at some measured tau (a term
#: below it is never the largest one there, so the curve cannot separate it)
DOMINANCE_SHARE = 0.3
_ITERATIONS = 8


@dataclass(frozen=True)
class TermEstimate:
    """A kept coefficient with its 68 % interval, SI units."""

    value: float
    ci68: tuple[float, float]


@dataclass(frozen=True)
class FitResult:
    """The selected model, its intervals, what was left out and the read-off values."""

    model: NoiseModel
    estimates: dict[str, TermEstimate]
    omitted: dict[str, str]
    readoff: dict[str, float | None]
    readoff_points: dict[str, tuple[float, float]]
    allan: AllanResult
    chi2_per_dof: float
    #: relative AVAR model-error floor used (0 when the terms explain the scatter)
    model_error_floor: float = 0.0

    def inside_band_fraction(self, res: AllanResult | None = None, with_floor: bool = False) -> float:
        """Share of tau points whose CI band contains the fitted ADEV.

        with_floor widens each band by the fitted model-error floor, AVAR * (1 +- z floor)
        with z the normal quantile of the band's level.
        """
        r = res or self.allan
        model = self.model.adev(r.tau_s)
        lo, hi = r.adev_lo, r.adev_hi
        if with_floor and self.model_error_floor > 0:
            f = self.model_error_floor * float(norm.ppf(0.5 + r.ci / 2.0))
            lo = np.sqrt(np.maximum(lo**2 - f * r.avar, 0.0))
            hi = np.sqrt(hi**2 + f * r.avar)
        return float(np.mean((model >= lo) & (model <= hi)))


def _model_stats(c2: np.ndarray, names: tuple[str, ...], res: AllanResult) -> tuple[np.ndarray, np.ndarray]:
    """EDF per tau for the model's dominant term, and each term's share of the model AVAR."""
    parts = avar_basis(res.tau_s, names) * c2[None, :]
    total = parts.sum(axis=1)
    shares = parts / np.where(total > 0, total, 1.0)[:, None]
    dominant = np.argmax(parts, axis=1) if parts.size else np.zeros(res.tau_s.size, int)
    alphas = [TERM_ALPHA[names[d]] for d in dominant]
    n_phase = res.n_samples + 1
    edf = np.array([edf_allan(a, int(m), n_phase, res.overlapping) for a, m in zip(alphas, res.m)])
    return edf, shares


@lru_cache(maxsize=64)
def _rho_matrix(alpha: int, ms: tuple[int, ...]) -> np.ndarray:
    return np.array([[avar_correlation(alpha, a, b) for b in ms] for a in ms])


def avar_covariance(model_avar: np.ndarray, edf: np.ndarray, shares: np.ndarray,
                    names: tuple[str, ...], res: AllanResult, floor: float = 0.0) -> np.ndarray:
    """Covariance of the AVAR estimates on an octave grid, (rad/s)^4.

    Variances 2 model^2 / edf (NIST SP 1065 sec. 5.3); correlations between taus from
    edf.avar_correlation per term, mixed by the terms' AVAR shares,
    rho_ij = sum_t sqrt(p_it p_jt) rho_t(m_i, m_j); plus an independent relative model
    error (floor * model)^2 on the diagonal.
    """
    n = model_avar.size
    if not res.overlapping or not np.all(res.m & (res.m - 1) == 0):
        rho = np.eye(n)  # correlations are tabulated for overlapping octave estimates only
    else:
        rho = np.zeros((n, n))
        ms = tuple(int(m) for m in res.m)
        for t, name in enumerate(names):
            r_t = _rho_matrix(TERM_ALPHA[name], ms)
            w = np.sqrt(shares[:, t])
            rho += np.outer(w, w) * r_t
        np.fill_diagonal(rho, 1.0)
    sd = model_avar * np.sqrt(2.0 / edf)
    cov = rho * np.outer(sd, sd)
    cov[np.diag_indices(n)] += (floor * model_avar) ** 2
    return cov


def _whitener(cov: np.ndarray) -> np.ndarray:
    """Lower-triangular L with cov = L L^T, after lifting eigenvalues below 1e-9 of the largest
    (the mixed correlation matrix is only approximately positive definite)."""
    d = np.sqrt(np.diag(cov))
    corr = cov / np.outer(d, d)
    try:
        chol = np.linalg.cholesky(corr)
    except np.linalg.LinAlgError:
        w, v = np.linalg.eigh(corr)
        w = np.maximum(w, 1e-9 * w.max())
        chol = np.linalg.cholesky((v * w) @ v.T)
    return chol * d[:, None]


@dataclass(frozen=True)
class GlsFit:
    """Squared coefficients (SI^2), their covariance, chi2 per dof, and the final whitener."""

    c2: np.ndarray
    cov: np.ndarray
    chi2_per_dof: float
    #: lower-triangular L, L L^T = AVAR covariance at the solution
    whitener: np.ndarray


def gls_fit(res: AllanResult, names: tuple[str, ...], floor: float = 0.0, correlated: bool = True
            ) -> GlsFit:
    """Iterated generalised least squares of AVAR: squared coefficients, covariance, chi2/dof.

    Each step solves min ||L^-1 (G c2 - avar)|| with c2 >= 0 (scipy.optimize.nnls, columns
    scaled to unit norm so 1e-15..1e3 coefficients stay conditioned), L L^T the AVAR
    covariance of the current model (avar_covariance; diagonal when correlated is False,
    the plain WLS). Re-weighting from the model can run away (a model too high somewhere
    weights those points down), so each step is damped: taken only as far as it lowers
    the Gaussian negative log-likelihood r^T C^-1 r / 2 + sum ln sd at the current correlation.
    """
    avar = res.avar
    g = avar_basis(res.tau_s, names)

    def solve(sigma_avar: np.ndarray, c2_for_stats: np.ndarray | None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if c2_for_stats is None:
            edf, shares = res.edf, np.ones((avar.size, len(names))) / len(names)
        else:
            edf, shares = _model_stats(c2_for_stats, names, res)
        cov = avar_covariance(np.maximum(sigma_avar, np.finfo(float).tiny), edf, shares, names, res, floor)
        if not correlated:
            cov = np.diag(np.diag(cov))
        chol = _whitener(cov)
        a = np.linalg.solve(chol, g)
        b = np.linalg.solve(chol, avar)
        col = np.linalg.norm(a, axis=0)
        col[col == 0] = 1.0
        x, _ = nnls(a / col, b)
        return x / col, chol, a

    # first pass: variances from the data points themselves, no correlation
    c2, chol, _ = solve(avar, None)
    for _ in range(4 * _ITERATIONS):
        model = g @ c2
        if np.any(model <= 0):
            break
        proposal, chol, _ = solve(model, c2)
        scale = np.sqrt(np.sum(chol**2, axis=1)) / model  # sd / model: fixed while stepping

        def objective(c: np.ndarray) -> float:
            m = g @ c
            if np.any(m <= 0):
                return math.inf
            lc = chol * (m * scale / np.sqrt(np.sum(chol**2, axis=1)))[:, None]
            r = np.linalg.solve(lc, avar - m)
            return 0.5 * float(r @ r) + float(np.sum(np.log(m)))

        base = objective(c2)
        step = 1.0
        while step > 1e-3 and objective(c2 + step * (proposal - c2)) > base:
            step /= 2.0
        new = c2 + step * (proposal - c2)
        converged = np.allclose(new, c2, rtol=1e-10, atol=0)
        c2 = new
        if converged:
            break
    model = g @ c2
    sigma = np.where(model > 0, model, avar)
    _, chol, a = solve(sigma, c2)
    col = np.linalg.norm(a, axis=0)
    col[col == 0] = 1.0
    an = a / col
    cov = np.linalg.pinv(an.T @ an) / np.outer(col, col)
    resid = np.linalg.solve(chol, avar - g @ c2)
    dof = max(1, avar.size - len(names))
    return GlsFit(c2, cov, float(resid @ resid) / dof, chol)


def _omit_reason(name: str, c2: float, se: float, share: float, res: AllanResult) -> str:
    label = name.replace("_", " ")
    if share < DOMINANCE_SHARE:
        where = {"quantization": f"the shortest tau is {res.tau_s[0]:g} s",
                 "angle_random_walk": f"the measured taus {res.tau_s[0]:g}..{res.tau_s[-1]:g} s",
                 "bias_instability": f"the curve has no flat region in {res.tau_s[0]:g}..{res.tau_s[-1]:g} s",
                 "rate_random_walk": f"the longest tau is {res.tau_s[-1]:g} s",
                 "rate_ramp": f"the longest tau is {res.tau_s[-1]:g} s"}[name]
        if share >= 0.01:
            return f"{label}: not identifiable, {where}; it never carries more than {share:.0%} of the Allan variance there"
        return f"{label}: not identifiable, {where}; it carries under 1 % of the Allan variance at every measured tau"
    z = c2 / se if se > 0 else 0.0
    return f"{label}: not supported by the data, its squared coefficient is {z:.1f} standard errors from zero (< {Z_KEEP:g})"


def model_error_floor(res: AllanResult, names: tuple[str, ...]) -> float:
    """Relative AVAR error floor that brings chi2/dof of the full model to 1 (0 if it is <= 2).

    Real sensors have structure the five IEEE terms do not describe (internal filters,
    temperature); without a floor the short taus, with edf ~ 1e6, would force every other
    term to bend the fit there. Scatter beyond the statistics is treated as model error.
    """
    chi2 = gls_fit(res, names).chi2_per_dof
    if chi2 <= 2.0:
        return 0.0
    lo, hi = -6.0, 0.5
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if gls_fit(res, names, 10.0**mid).chi2_per_dof > 1.0:
            lo = mid
        else:
            hi = mid
    return 10.0**hi


def select_and_fit(res: AllanResult, candidates: tuple[str, ...] = TERM_NAMES
                   ) -> tuple[tuple[str, ...], np.ndarray, np.ndarray, float, dict[str, str], float]:
    """Backward elimination over the candidate terms, with the model-error floor of the full set."""
    names = tuple(candidates)
    omitted: dict[str, str] = {}
    floor = model_error_floor(res, names)
    while names:
        fit = gls_fit(res, names, floor)
        c2, cov, chi2 = fit.c2, fit.cov, fit.chi2_per_dof
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
        parts = avar_basis(res.tau_s, names) * c2[None, :]
        total = parts.sum(axis=1)
        share = np.max(parts / np.where(total > 0, total, 1.0)[:, None], axis=0)
        z = np.where(se > 0, c2 / np.where(se > 0, se, 1.0), np.where(c2 > 0, np.inf, 0.0))
        bad = (z < Z_KEEP) | (share < DOMINANCE_SHARE)
        if not bad.any():
            return names, c2, cov, chi2, omitted, floor
        # drop the weakest failing term first
        score = np.where(bad, np.minimum(z / Z_KEEP, share / DOMINANCE_SHARE), np.inf)
        i = int(np.argmin(score))
        omitted[names[i]] = _omit_reason(names[i], float(c2[i]), float(se[i]), float(share[i]), res)
        names = names[:i] + names[i + 1:]
    raise FitError("no noise term is supported by this Allan curve — is the signal constant "
                   "or the record too short?")


def _local_slopes(res: AllanResult) -> np.ndarray:
    lt = np.log10(res.tau_s)
    la = np.log10(np.maximum(res.adev, np.finfo(float).tiny))
    return np.gradient(la, lt) if lt.size > 1 else np.zeros(1)


def readoff(res: AllanResult, tolerance: float = 0.15) -> tuple[dict[str, float | None],
                                                               dict[str, tuple[float, float]]]:
    """Slope read-off: a term is read where the local ADEV slope is nearest its own.

    Returns None for a term whose slope the curve never comes within ``tolerance`` of.
    """
    slopes = _local_slopes(res)
    values: dict[str, float | None] = {}
    points: dict[str, tuple[float, float]] = {}
    for term in TERM_BY_NAME.values():
        if term.name == "bias_instability":
            # as the classic tools do: the global minimum, even at the end of the curve
            i = int(np.argmin(res.adev))
            values[term.name] = float(res.adev[i] / FLICKER_ADEV_FACTOR)
            points[term.name] = (float(res.tau_s[i]), float(res.adev[i]))
            continue
        i = int(np.argmin(np.abs(slopes - term.slope)))
        if abs(slopes[i] - term.slope) > tolerance:
            values[term.name] = None
            continue
        tau_i, adev_i = float(res.tau_s[i]), float(res.adev[i])
        # line of the term's slope through the point, read at the IEEE 952 tau
        value = adev_i / math.sqrt(float(term.basis(np.array([tau_i]))[0]))
        values[term.name] = value
        read_tau = {"quantization": math.sqrt(3.0), "angle_random_walk": 1.0,
                    "rate_random_walk": 3.0, "rate_ramp": math.sqrt(2.0)}[term.name]
        points[term.name] = (read_tau, adev_i * (read_tau / tau_i) ** term.slope)
    return values, points


def fit_noise_model(res: AllanResult, candidates: tuple[str, ...] = TERM_NAMES) -> FitResult:
    """Select and fit the IEEE 952 terms the Allan curve supports, with 68 % intervals.

    Args:
        res: an Allan result (the octave grid is recommended; see the module docstring).
        candidates: the terms that may be kept.
    """
    if res.tau_s.size < 3:
        raise FitError(f"only {res.tau_s.size} tau points — a fit needs at least 3; record longer")
    if not np.any(res.adev > 0):
        raise FitError("the Allan deviation is zero at every tau — the signal is constant; "
                       "check the sensor output")
    names, c2, cov, chi2, omitted, floor = select_and_fit(res, candidates)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    estimates = {}
    for n, v2, s in zip(names, c2, se):
        lo = math.sqrt(max(v2 - s, 0.0))
        hi = math.sqrt(v2 + s)
        estimates[n] = TermEstimate(math.sqrt(v2), (lo, hi))
    i_min = int(np.argmin(res.adev))
    model = NoiseModel({n: e.value for n, e in estimates.items()},
                       bias_instability_tau_s=float(res.tau_s[i_min]),
                       tau_range_s=(float(res.tau_s[0]), float(res.tau_s[-1])))
    ro, points = readoff(res)
    return FitResult(model, estimates, omitted, ro, points, res, chi2, floor)


def expected_band(model: NoiseModel, res: AllanResult, ci: float = 0.95,
                  simultaneous: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Where the ADEV of a recording drawn from ``model`` falls: (lo, hi) in rad/s.

    Chi-square interval around the model AVAR with the EDF of the model's dominant term at
    each tau of ``res`` (NIST SP 1065 eq. 43 read the other way). With simultaneous, the
    level per tau is 1 - (1 - ci) / n_taus (Bonferroni), so a whole curve from the model
    lies inside with probability >= ci although neighbouring taus are correlated.
    """
    if simultaneous:
        ci = 1.0 - (1.0 - ci) / max(1, res.tau_s.size)
    names = model.names
    c2 = np.array([model.coefficients[n] ** 2 for n in names])
    edf, _ = _model_stats(c2, names, res)
    avar = model.avar(res.tau_s)
    lo = avar * chi2_dist.ppf(0.5 - ci / 2.0, edf) / edf
    hi = avar * chi2_dist.ppf(0.5 + ci / 2.0, edf) / edf
    return np.sqrt(lo), np.sqrt(hi)


def closed_loop_fraction(model: NoiseModel, res: AllanResult, ci: float = 0.95) -> float:
    """Share of taus of ``res`` (e.g. a simulation's Allan curve) inside the simultaneous
    expected_band at level ci."""
    lo, hi = expected_band(model, res, ci)
    return float(np.mean((res.adev >= lo) & (res.adev <= hi)))
