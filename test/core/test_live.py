"""The live octave Allan variance against the batch estimator."""

from __future__ import annotations

import numpy as np
import pytest

from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.live import LiveAllan
from gyro_allan.core.simulate import simulate
from gyro_allan.crm100 import crm100_truth


def feed(live: LiveAllan, y: np.ndarray, rng: np.random.Generator, most: int = 700) -> None:
    i = 0
    while i < y.size:
        n = int(rng.integers(1, most))
        live.update(y[i:i + n])
        i += n


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_exact_taus_equal_the_batch_curve_for_any_chunking_and_a_huge_bias(seed):
    rng = np.random.default_rng(seed)
    y = simulate(crm100_truth(), 1800.0, 100.0, rng) + 1e3      # a bias of ~1e7 times the noise
    live = LiveAllan(100.0, exact_m=2**10)
    feed(live, y, rng)
    r, b = live.result(), allan_deviation(y, 100.0, "octave")
    assert np.array_equal(r.m, b.m)
    exact = r.m <= 2**10
    np.testing.assert_allclose(r.adev[exact], b.adev[exact], rtol=1e-9)
    assert np.array_equal(r.n_terms[exact], b.n_terms[exact])
    # beyond exact_m: terms at a stride of m / exact_m, within 1 % of the batch curve here
    assert np.all(np.abs(r.adev[~exact] / b.adev[~exact] - 1) < 0.01)
    assert np.all(r.n_terms[~exact] == (b.n_terms[~exact] + r.m[~exact] // 2**10 - 1) // (r.m[~exact] // 2**10))


def test_float32_and_integer_samples_match_the_batch_promotion():
    rng = np.random.default_rng(7)
    y = np.round(rng.normal(0, 40, 50_000)).astype(np.int16)
    live = LiveAllan(200.0, exact_m=2**15)
    feed(live, y, rng)
    b = allan_deviation(y, 200.0, "octave")
    np.testing.assert_allclose(live.result().adev, b.adev, rtol=1e-9)


def live_and_batch(y: np.ndarray, segs: list[tuple[int, int]], rng: np.random.Generator):
    """The live curve of the segments fed in random chunks, and the batch curve of the same."""
    live = LiveAllan(100.0, exact_m=2**16)
    for a, b in segs:
        live.break_segment()
        feed(live, y[a:b], rng)
    return live.result(), allan_deviation(y, 100.0, "octave", segments=segs)


def test_segments_pool_as_the_batch_estimator_does():
    rng = np.random.default_rng(11)
    y = rng.normal(0, 1, 120_000)
    r, ref = live_and_batch(y, [(0, 30_000), (30_500, 100_000), (100_000, 120_000)], rng)
    np.testing.assert_allclose(r.adev, ref.adev, rtol=1e-9)
    assert r.segment_samples == ref.segment_samples and np.array_equal(r.n_terms, ref.n_terms)


def test_memory_is_bounded_by_levels_of_2_exact_m():
    live = LiveAllan(1000.0, exact_m=2**8)
    rng = np.random.default_rng(3)
    feed(live, rng.normal(0, 1, 400_000), rng, most=5000)
    levels = int(np.log2(400_000 / 2**9)) + 2
    assert live.memory_floats <= levels * (2 * 2**8 + 1)
    assert live.result().m[-1] == 2 ** int(np.log2(200_000))


def test_heavy_tails_and_their_intervals_match_the_batch_estimator():
    """The live curve's white-noise kurtosis (its lag-1 terms' d^4) and the intervals it widens
    are the batch curve's, over segments and any chunking; a spiky record has kurtosis ~70."""
    rng = np.random.default_rng(12)
    y = rng.normal(0, 1, 120_000)
    y[rng.random(y.size) < 0.01] *= 10.0
    r, ref = live_and_batch(y, [(0, 30_000), (30_500, 120_000)], rng)
    assert r.white_excess_kurtosis == pytest.approx(ref.white_excess_kurtosis, rel=1e-9)
    assert r.step_to_noise == pytest.approx(ref.step_to_noise, rel=1e-9)
    q = np.round(y / 2.0) * 2.0                     # a quantiser step of 2 sd: the same in both
    r_q, ref_q = live_and_batch(q, [(0, q.size)], rng)
    assert r_q.step_to_noise == pytest.approx(ref_q.step_to_noise, rel=1e-9) and r_q.step_to_noise > 1.0
    assert 40 < ref.white_excess_kurtosis < 110
    np.testing.assert_allclose(r.adev_lo, ref.adev_lo, rtol=1e-9)
    np.testing.assert_allclose(r.adev_hi, ref.adev_hi, rtol=1e-9)
    from gyro_allan.core.allan import chi2_interval
    _, hi_gauss = chi2_interval(ref.avar, ref.edf, 0.68)        # ref.edf stays the Gaussian EDF
    widened = (ref.adev_hi - ref.adev) / (np.sqrt(hi_gauss) - ref.adev)
    assert widened[0] > 3 and widened[-1] < 1.01    # at tau0, and not where the noise is averaged

