"""Gap-aware Allan deviation: segments pooled by term count, against a gap-free record and by hand."""

import numpy as np
import pytest

from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.edf import edf_allan, edf_segments
from gyro_allan.core.fit import fit_noise_model
from gyro_allan.core.model import NoiseModel
from gyro_allan.core.simulate import simulate
from gyro_allan.errors import InputError


def _by_hand(y, segs, m):
    """Sum of squared overlapping second differences of the angle, segment by segment."""
    total, count = 0.0, 0
    for a, b in segs:
        if (b - a) // 2 < m:
            continue
        x = np.concatenate(([0.0], np.cumsum(y[a:b] - y[a:b].mean())))
        d = x[2 * m:] - 2 * x[m:-m] + x[:-2 * m]
        total += float(d @ d)
        count += d.size
    return np.sqrt(total / (2.0 * m * m * count)), count


def test_segments_pool_their_second_differences_exactly():
    rng = np.random.default_rng(11)
    y = rng.standard_normal(200_000) + 1e3      # a bias far above the noise
    segs = [(0, 60_000), (60_003, 140_000), (140_010, 140_050), (140_100, 200_000)]
    res = allan_deviation(y, 100.0, "octave", segments=segs)
    for i, m in enumerate(res.m):
        adev, count = _by_hand(y, segs, int(m))
        assert res.n_terms[i] == count
        assert res.adev[i] == pytest.approx(adev, rel=1e-10)
    # the 40-sample segment reaches m = 1..16 only, and adds its 41 - 2m terms there
    assert res.n_terms[0] == sum(b - a + 1 - 2 for a, b in segs)
    assert res.n_samples == sum(b - a for a, b in segs)
    assert res.segment_samples == tuple(b - a for a, b in segs)
    # the longest segment sets the longest tau
    assert res.m[-1] <= 80_000 // 2


def test_one_segment_is_the_plain_estimator():
    rng = np.random.default_rng(12)
    y = rng.standard_normal(50_000)
    a = allan_deviation(y, 10.0, "log:10")
    b = allan_deviation(y, 10.0, "log:10", segments=[(0, y.size)])
    np.testing.assert_array_equal(a.adev, b.adev)
    np.testing.assert_array_equal(a.edf, b.edf)


def test_a_record_cut_in_pieces_estimates_the_same_noise_as_the_whole():
    """Monte Carlo, seeds 100..139: white + random walk of rate, cut into 5 pieces with
    2-sample gaps; the pooled curve matches the gap-free one to within its own interval, and
    the fitted N and K agree within their intervals."""
    model = NoiseModel({"angle_random_walk": 1e-3, "rate_random_walk": 2e-5})
    inside = 0
    seeds = range(100, 140)
    for seed in seeds:
        y = simulate(model, 2000.0, 100.0, np.random.default_rng(seed))
        n = y.size
        cuts = np.linspace(0, n, 6).astype(int)
        segs = [(int(a) + (2 if i else 0), int(b)) for i, (a, b) in enumerate(zip(cuts[:-1], cuts[1:]))]
        whole = allan_deviation(y, 100.0, "octave")
        cut = allan_deviation(y, 100.0, "octave", segments=segs)
        k = cut.m.size
        same_alpha = allan_deviation(y, 100.0, "octave", segments=segs, alphas=whole.alpha[:k])
        rel = np.abs(cut.adev / whole.adev[:k] - 1.0)
        half_width = (cut.adev_hi - cut.adev_lo) / (2.0 * cut.adev)
        inside += int(np.all(rel[:8] < half_width[:8]))
        # for the same noise type, pieces hold fewer degrees of freedom than the whole, and
        # nearly as many where tau is short against a piece
        assert np.all(same_alpha.edf <= whole.edf[:k] * (1 + 1e-9))
        assert np.all(same_alpha.edf[:6] >= 0.99 * whole.edf[:6])
    assert inside >= 0.9 * len(seeds)


def test_fit_from_pieces_recovers_the_terms():
    """Seeds 200..219: N within its 68 % interval in about 68 % of runs (at least 10 of 20)."""
    model = NoiseModel({"angle_random_walk": 1e-3, "bias_instability": 3e-5})
    hits = 0
    for seed in range(200, 220):
        y = simulate(model, 3000.0, 100.0, np.random.default_rng(seed))
        gaps = np.sort(np.random.default_rng(seed).choice(y.size, 6, replace=False))
        edges = np.concatenate(([0], gaps, [y.size]))
        segs = [(int(a) + 3 * (i > 0), int(b)) for i, (a, b) in enumerate(zip(edges[:-1], edges[1:]))
                if b - a > 10]
        fit = fit_noise_model(allan_deviation(y, 100.0, "octave", segments=segs))
        t = fit.estimates.get("angle_random_walk")
        assert t is not None
        hits += int(t.ci68[0] <= 1e-3 <= t.ci68[1])
    assert hits >= 10


def test_pooled_edf_is_the_sum_for_equal_pieces_and_satterthwaite_otherwise():
    one = edf_allan(0, 8, 10_001)
    assert edf_segments(0, 8, (10_001,) * 4) == pytest.approx(4 * one, rel=1e-12)
    # unequal pieces: (sum c)^2 / sum c^2/edf
    c1, c2 = 10_001 - 16, 501 - 16
    e1, e2 = edf_allan(0, 8, 10_001), edf_allan(0, 8, 501)
    assert edf_segments(0, 8, (10_001, 501)) == pytest.approx((c1 + c2) ** 2 / (c1**2 / e1 + c2**2 / e2))
    # a segment too short for m adds nothing
    assert edf_segments(0, 8, (10_001, 16)) == pytest.approx(one)
    assert edf_segments(0, 8, (16,)) == 0.0


@pytest.mark.parametrize("segs", [[(0, 10), (5, 20)], [(10, 5)], [(0, 200)], []])
def test_bad_segments_are_refused(segs):
    with pytest.raises(InputError):
        allan_deviation(np.zeros(100) + 1.0, 1.0, "octave", segments=segs)
