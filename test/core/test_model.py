"""The term table: every PSD is the one its Allan variance comes from."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from gyro_allan.core.model import TERM_BY_NAME, term_basis


@pytest.mark.parametrize("name, param", [("quantization", None), ("angle_random_walk", None),
                                         ("bias_instability", None), ("rate_random_walk", None),
                                         ("markov_1", 3.0)])
@pytest.mark.parametrize("tau_s", [0.08, 0.7, 5.0])
def test_each_psd_gives_its_avar_basis_through_ieee_952_annex_c(name, param, tau_s):
    """sigma^2(tau) = 4 int_0^f_max S(f) sin^4(pi f tau) / (pi f tau)^2 df, with quantization's
    PSD up to the Nyquist frequency of dt (its AVAR 3 Q^2 / tau^2 holds for tau >> dt)."""
    dt = 1e-3
    psd = TERM_BY_NAME[name].psd
    f_max = 1.0 / (2.0 * dt) if name == "quantization" else math.inf

    def envelope(x: float) -> float:   # x = pi f tau
        return 4.0 * psd(x / (math.pi * tau_s), dt, param) / x**2 / (math.pi * tau_s)

    def integrand(x: float) -> float:
        return envelope(x) * math.sin(x) ** 4

    # period by period up to the Nyquist frequency (quantization) or x = 4000 pi, then the
    # smooth tail with sin^4 at its mean 3/8
    top = min(math.pi * tau_s * f_max, 4000.0 * math.pi)
    edges = np.arange(0.0, top + math.pi, math.pi)
    edges[0], edges[-1] = 1e-12, top
    value = sum(quad(integrand, a, b)[0] for a, b in zip(edges[:-1], edges[1:]))
    if not math.isfinite(f_max):
        value += 0.375 * quad(envelope, top, math.inf)[0]
    expected = float(term_basis(name, np.array([tau_s]), {name: param} if param else None)[0])
    assert value == pytest.approx(expected, rel=2e-4)


def test_the_sinusoid_has_a_line_spectrum_not_a_psd():
    assert TERM_BY_NAME["sinusoid"].psd is None
