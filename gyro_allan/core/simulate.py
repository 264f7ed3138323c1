"""Simulate gyro rate samples from a noise model, with exact discretisation.

Every sample is the average of the continuous rate over its interval dt, which is what
a gyro delivers and what the Allan variance of rate samples assumes; then each term's
Allan variance is exactly its IEEE Std 952 form (annex C):

- quantization: y_k = (e_k - e_{k-1}) / dt, e ~ N(0, Q^2) -> 3 Q^2 / tau^2;
- angle random walk: white, per-sample std N / sqrt(dt) -> N^2 / tau;
- bias instability: a sum of interval-averaged first-order Gauss-Markov processes with
  candidate time constants log-spaced three decades beyond the tau range on both sides,
  weights by non-negative least squares on their exact AVAR (which drops those not needed), flat at (2 ln2/pi) B^2 (Kasdin 1995,
  Proc. IEEE 83(5), sec. IV-C); or the seed paper's single first-order filter;
- rate random walk: interval average of Brownian motion with intensity K^2 -> K^2 tau / 3;
- Markov (exponentially correlated) terms: an interval-averaged first-order Gauss-Markov
  process with the fitted sd and correlation time (the same exact step as above);
- sinusoid: W0 sin(2 pi f0 t + phase), phase uniform, interval-averaged exactly;
- rate ramp: deterministic R t -> R^2 tau^2 / 2; or, as the seed, white noise through a
  second-order low-pass filter (corner w0, damping 1/sqrt(2)) whose rate derivative has
  variance R^2, so AVAR -> R^2 tau^2 / 2 for tau << 1/w0 (SecondOrderStep).

Gauss-Markov steps use the covariance-matched discrete form (Van Loan 1978, closed form
for this 2-state system), never Euler, with series expansions where dt/T is tiny and
expm1 elsewhere, so dt/T from 1e-9 to 1e6 neither cancels nor overflows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import nnls

from gyro_allan.core.kernels import second_order_run
from gyro_allan.core.model import FLICKER_AVAR_FACTOR, NoiseModel, markov_basis, markov_g
from gyro_allan.errors import FitError

BIAS_INSTABILITY_MODES = ("gm-sum", "first-order")
#: GM processes per decade of time constant in the flicker approximation
_GM_PER_DECADE = 2
#: decades beyond the tau range, each side, over which the GM sum is flat (so the kept
#: time constants reach that far); candidates extend one decade further
_GM_MARGIN_DECADES = 3.0
#: damping ratio of the seed's second-order rate-ramp filter (Butterworth)
RAMP_ZETA = 1.0 / math.sqrt(2.0)
RATE_RAMP_MODES = ("deterministic", "second-order")


#: g(a) = a - 2(1 - e^-a) + (1 - e^-2a)/2 without cancellation (the model's one definition)
gm_g = markov_g


def gm_avar(tau_s: np.ndarray, variance: float | np.ndarray, time_constant_s: float | np.ndarray) -> np.ndarray:
    """Exact AVAR of a first-order Gauss-Markov rate, R(t) = s^2 exp(-|t|/T):
    s^2 markov_basis(tau, T) (IEEE Std 952 annex C.6, eq. C.28)."""
    return np.asarray(variance) * markov_basis(tau_s, time_constant_s)


@dataclass(frozen=True)
class GaussMarkovStep:
    """Exact one-step law of an interval-averaged GM process with variance s^2 = 1.

    x_k = phi x_{k-1} + l11 z1;  y_k = c x_{k-1} + l21 z1 + l22 z2  (z1, z2 ~ N(0, 1)),
    where y_k is the average of x over the k-th interval.
    """

    phi: float
    c: float
    l11: float
    l21: float
    l22: float

    @classmethod
    def from_ratio(cls, a: float) -> GaussMarkovStep:
        """Build the step for a = dt / T > 0."""
        if not (a > 0 and math.isfinite(a)):
            raise FitError(f"dt/T = {a!r} must be positive and finite")
        phi = math.exp(-a)
        one_m_phi = -math.expm1(-a)
        v1 = -math.expm1(-2.0 * a)                      # Var(w1) = 1 - phi^2
        g = float(gm_g(np.array(a)))
        c = one_m_phi / a                                # mean weight of x_{k-1} in y_k
        cov = one_m_phi**2 / a                           # Cov(w1, e)
        v2 = 2.0 * g / a**2                              # Var(e)
        l11 = math.sqrt(v1)
        l21 = cov / l11
        # Var(e) - cov^2 / v1 in a cancellation-free form for small a (~a/6)
        if a < 1e-3:
            rest = a / 6.0 - a * a / 8.0
        else:
            rest = v2 - l21 * l21
        l22 = math.sqrt(max(rest, 0.0))
        return cls(phi, c, l11, l21, l22)

    def stationary_variance(self, a: float) -> float:
        """Var(y) of the interval average, 2 (a - 1 + e^-a) / a^2 (for s^2 = 1)."""
        return 2.0 * (a + math.expm1(-a)) / a**2

    def lag1_covariance(self, a: float) -> float:
        """Cov(y_k, y_{k+1}) = (1 - e^-a)^2 / a^2 (for s^2 = 1)."""
        return (math.expm1(-a) / a) ** 2


@dataclass(frozen=True)
class SecondOrderStep:
    """Exact one-step law of the interval average of a second-order Gauss-Markov rate.

    x'' + 2 zeta w0 x' + w0^2 x = q w(t), white w of unit intensity; state scaled as
    s = (x, x' dt_sub, I / dt_sub) with I the integral of x since the interval start and
    dt_sub = dt / n_sub. Then s_k = phi @ (x, v, 0)_{k-1} + chol @ z (z ~ N(0, I_3)) and
    the sample is y_k = s_k[2] / n_sub. phi and the noise covariance come from Van Loan's
    matrix exponential (Van Loan 1978, IEEE TAC 23(3)) on substeps with w0 dt_sub <= 0.5,
    composed by doubling (Phi <- Phi^2, Q <- Phi Q Phi^T + Q), so neither a tiny nor a
    huge w0 dt overflows, cancels or goes through an unstable exp(+A dt).
    """

    phi: np.ndarray
    chol: np.ndarray
    n_sub: int
    dt_sub: float

    @classmethod
    def build(cls, omega0_rad_s: float, dt_s: float, q: float, zeta: float = RAMP_ZETA) -> SecondOrderStep:
        h = omega0_rad_s * dt_s
        if not (h > 0 and math.isfinite(h)):
            raise FitError(f"w0 dt = {h!r} must be positive and finite")
        doublings = max(0, math.ceil(math.log2(h / 0.5))) if h > 0.5 else 0
        n_sub = 2**doublings
        hs = h / n_sub
        dt_sub = dt_s / n_sub
        a = np.array([[0.0, 1.0, 0.0], [-hs * hs, -2.0 * zeta * hs, 0.0], [1.0, 0.0, 0.0]])
        bb = np.zeros((3, 3))
        bb[1, 1] = 1.0                                  # times q^2 dt_sub^3, applied below
        m = np.zeros((6, 6))
        m[:3, :3], m[:3, 3:], m[3:, 3:] = -a, bb, a.T
        from scipy.linalg import expm      # imported where used: analyses never need it

        e = expm(m)
        phi = np.ascontiguousarray(e[3:, 3:].T)       # C layout, as _kernels.second_order_run reads it
        cov = phi @ e[:3, 3:]
        for _ in range(doublings):
            cov = phi @ cov @ phi.T + cov
            phi = phi @ phi
        cov = 0.5 * (cov + cov.T) * (q * q * dt_sub**3)
        d = np.sqrt(np.maximum(np.diag(cov), 0.0))
        d[d == 0] = 1.0
        corr = cov / np.outer(d, d)
        w, v = np.linalg.eigh(corr)
        chol = (v * np.sqrt(np.maximum(w, 0.0))) * d[:, None]
        return cls(phi, chol, n_sub, dt_sub)

    def stationary_state(self, omega0_rad_s: float, q: float, zeta: float = RAMP_ZETA) -> np.ndarray:
        """Standard deviations of (x, x' dt_sub) in the stationary law (they are uncorrelated)."""
        var_x = q * q / (4.0 * zeta * omega0_rad_s**3)
        var_v = q * q / (4.0 * zeta * omega0_rad_s)
        return np.array([math.sqrt(var_x), math.sqrt(var_v) * self.dt_sub])


def ramp_omega0_auto(tau_max_s: float) -> float:
    """Default corner of the second-order ramp filter: a decade below 1 / tau_max, rad/s, so
    the filtered ramp's AVAR is R^2 tau^2 / 2 over the whole tau range (the seed's fixed
    0.05 rad/s only holds that up to tau of a few seconds)."""
    return 0.1 / tau_max_s


def flicker_gm_sum(b_rad_s: float, tau_min_s: float, tau_max_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Time constants (s) and variances ((rad/s)^2) of GM processes whose AVAR sum is flat.

    The sum matches (2 ln2/pi) B^2 on [tau_min, tau_max] widened by three decades each
    side, by non-negative least squares in relative error (scipy.optimize.nnls), so the
    kept time constants span at least three decades beyond the tau range on both sides.
    """
    if not (0 < tau_min_s < tau_max_s):
        raise FitError(f"tau range {tau_min_s}..{tau_max_s} s must be increasing and positive — fix tau_range_s")
    t_lo = math.log10(tau_min_s) - _GM_MARGIN_DECADES
    t_hi = math.log10(tau_max_s) + _GM_MARGIN_DECADES
    lo, hi = t_lo - 1.0, t_hi + 1.0
    n = int(math.ceil((hi - lo) * _GM_PER_DECADE)) + 1
    time_constants = np.logspace(lo, hi, n)
    tau = np.logspace(t_lo, t_hi, int(40 * (t_hi - t_lo)) + 1)
    design = gm_avar(tau[:, None], 1.0, time_constants[None, :])
    weights, _ = nnls(design, np.ones(tau.size))
    keep = weights > 0
    return time_constants[keep], weights[keep] * FLICKER_AVAR_FACTOR * b_rad_s**2


def gm_peak() -> tuple[float, float]:
    """argmax and max of AVAR of a unit GM process with T = 1: (tau*/T, AVAR*/s^2)."""
    a = np.logspace(-1, 1.5, 4001)
    v = gm_avar(a, 1.0, 1.0)
    i = int(np.argmax(v))
    return float(a[i]), float(v[i])


class Simulator:
    """Streams rate samples (rad/s) from the kept terms of a model, chunk by chunk.

    The same generator state gives the same samples whatever the chunk sizes: every term
    draws from its own child generator, a fixed number of normals per sample.
    """

    def __init__(self, model: NoiseModel, sample_rate_hz: float, rng: np.random.Generator,
                 bias_instability: str = "gm-sum",
                 tau_range_s: tuple[float, float] | None = None,
                 rate_ramp: str = "deterministic", ramp_omega0_rad_s: float | None = None) -> None:
        if not (sample_rate_hz > 0 and math.isfinite(sample_rate_hz)):
            raise FitError(f"sample rate {sample_rate_hz!r} Hz must be positive — give a rate in Hz")
        if bias_instability not in BIAS_INSTABILITY_MODES:
            raise FitError(f"bias instability mode {bias_instability!r} — use gm-sum or first-order")
        if rate_ramp not in RATE_RAMP_MODES:
            raise FitError(f"rate ramp mode {rate_ramp!r} — use deterministic or second-order")
        self.model = model
        self.dt = 1.0 / sample_rate_hz
        self.k = 0
        c = model.coefficients
        self._rng = dict(zip(("quantization", "angle_random_walk", "bias_instability",
                              "rate_random_walk", "rate_ramp"), rng.spawn(5)))
        self._q = c.get("quantization", 0.0)
        self._n = c.get("angle_random_walk", 0.0)
        self._k = c.get("rate_random_walk", 0.0)
        self._r = c.get("rate_ramp", 0.0)
        self._e_prev: float | None = None
        self._b = 0.0
        b = c.get("bias_instability", 0.0)
        self._ramp: SecondOrderStep | None = None
        self._ramp_state: np.ndarray | None = None
        lo, hi = tau_range_s or model.tau_range_s or (self.dt, 1e4)
        if self._r > 0 and rate_ramp == "second-order":
            w0 = ramp_omega0_rad_s if ramp_omega0_rad_s is not None else ramp_omega0_auto(hi)
            if not (w0 > 0 and math.isfinite(w0)):
                raise FitError(f"rate-ramp corner {w0!r} rad/s must be positive — give --ramp-omega0 > 0")
            q = self._r * math.sqrt(4.0 * RAMP_ZETA * w0)
            self._ramp = SecondOrderStep.build(w0, self.dt, q)
            sd = self._ramp.stationary_state(w0, q)
            self._ramp_state = self._rng["rate_ramp"].standard_normal(2) * sd
        self._gm: list[tuple[GaussMarkovStep, float]] = []
        self._gm_x: np.ndarray | None = None
        if b > 0:
            if bias_instability == "gm-sum":
                tcs, variances = flicker_gm_sum(b, lo, hi)
            else:
                a_star, v_star = gm_peak()
                tau_b = model.bias_instability_tau_s or math.sqrt(lo * hi)
                tcs = np.array([tau_b / a_star])
                variances = np.array([FLICKER_AVAR_FACTOR * b * b / v_star])
            self._gm = [(GaussMarkovStep.from_ratio(self.dt / t), math.sqrt(v))
                        for t, v in zip(tcs, variances)]
        # the annex-C terms draw from further children, so the five above keep their samples
        extra = dict(zip(("markov_1", "markov_2", "sinusoid"), rng.spawn(3)))
        self._markov = [(GaussMarkovStep.from_ratio(self.dt / model.parameters[name]), c[name], extra[name])
                        for name in ("markov_1", "markov_2") if c.get(name, 0.0) > 0]
        self._markov_x: list[float | None] = [None] * len(self._markov)
        if self._gm or self._markov:
            # scipy.signal (0.3 s to import) only for a simulator that filters, and here, not in
            # the first generate(): a real-time stream (the emulator) must not stall on it
            from scipy.signal import lfilter
            self._lfilter = lfilter
        self._sin: tuple[float, float, float] | None = None
        if c.get("sinusoid", 0.0) > 0:
            f0 = model.parameters["sinusoid"]
            x = math.pi * f0 * self.dt
            # the interval average of W0 sin(2 pi f0 t + phase) is W0 sinc(f0 dt) sin(2 pi f0 t_mid + phase)
            self._sin = (c["sinusoid"] * (math.sin(x) / x), f0, float(extra["sinusoid"].uniform(0, 2 * math.pi)))

    @property
    def n_gauss_markov(self) -> int:
        """How many GM processes model the bias instability."""
        return len(self._gm)

    def generate(self, n: int) -> np.ndarray:
        """Next n rate samples, rad/s."""
        y = np.zeros(n)
        if n <= 0:
            return y
        if self._q > 0:
            rng = self._rng["quantization"]
            if self._e_prev is None:
                self._e_prev = float(rng.standard_normal()) * self._q
            e = rng.standard_normal(n) * self._q
            y += np.diff(e, prepend=self._e_prev) / self.dt
            self._e_prev = float(e[-1])
        if self._n > 0:
            y += self._rng["angle_random_walk"].standard_normal(n) * (self._n / math.sqrt(self.dt))
        if self._gm:
            rng = self._rng["bias_instability"]
            if self._gm_x is None:
                self._gm_x = rng.standard_normal(len(self._gm))
            z = rng.standard_normal((n, len(self._gm), 2))
            for j, (step, s) in enumerate(self._gm):
                z1 = z[:, j, 0]
                x_prev0 = self._gm_x[j]
                x, _ = self._lfilter([step.l11], [1.0, -step.phi], z1, zi=[step.phi * x_prev0])
                x_prev = np.concatenate(([x_prev0], x[:-1]))
                y += s * (step.c * x_prev + step.l21 * z1 + step.l22 * z[:, j, 1])
                self._gm_x[j] = x[-1]
        for j, (step, sd, rng) in enumerate(self._markov):
            if self._markov_x[j] is None:
                self._markov_x[j] = float(rng.standard_normal())
            z = rng.standard_normal((n, 2))
            x, _ = self._lfilter([step.l11], [1.0, -step.phi], z[:, 0], zi=[step.phi * self._markov_x[j]])
            x_prev = np.concatenate(([self._markov_x[j]], x[:-1]))
            y += sd * (step.c * x_prev + step.l21 * z[:, 0] + step.l22 * z[:, 1])
            self._markov_x[j] = float(x[-1])
        if self._sin is not None:
            amp, f0, phase = self._sin
            cycles = np.mod(f0 * self.dt * (self.k + np.arange(n) + 0.5), 1.0)
            y += amp * np.sin(2.0 * np.pi * cycles + phase)
        if self._k > 0:
            w = self._rng["rate_random_walk"].standard_normal((n, 2))
            scale = self._k * math.sqrt(self.dt)
            inc = scale * w[:, 0]
            b = self._b + np.cumsum(inc)
            b_prev = b - inc
            y += b_prev + scale * (0.5 * w[:, 0] + w[:, 1] / (2.0 * math.sqrt(3.0)))
            self._b = float(b[-1])
        if self._ramp is not None:
            z = self._rng["rate_ramp"].standard_normal((n, 3))
            y += second_order_run(self._ramp.phi, self._ramp.chol, self._ramp_state, z, self._ramp.n_sub)
        elif self._r > 0:
            t_mid = (self.k + np.arange(n) + 0.5) * self.dt
            y += self._r * t_mid
        self.k += n
        return y


def simulate(model: NoiseModel, duration_s: float, sample_rate_hz: float,
             rng: np.random.Generator, bias_instability: str = "gm-sum",
             chunk: int = 1 << 18, tau_range_s: tuple[float, float] | None = None,
             rate_ramp: str = "deterministic", ramp_omega0_rad_s: float | None = None) -> np.ndarray:
    """Rate samples in rad/s for duration_s at sample_rate_hz from the kept terms."""
    n = int(round(duration_s * sample_rate_hz))
    if n < 1:
        raise FitError(f"duration {duration_s} s at {sample_rate_hz} Hz gives no sample — simulate longer")
    if tau_range_s is None and model.tau_range_s is None:
        tau_range_s = (1.0 / sample_rate_hz, max(duration_s / 2.0, 2.0 / sample_rate_hz))
    sim = Simulator(model, sample_rate_hz, rng, bias_instability, tau_range_s, rate_ramp, ramp_omega0_rad_s)
    out = np.empty(n)
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        out[a:b] = sim.generate(b - a)
    return out
