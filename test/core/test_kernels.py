"""The compiled loops (core/_kernels.c) against plain numpy and Python, on every layout they take."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from gyro_allan.core import kernels
from gyro_allan.core.simulate import SecondOrderStep


def _second_differences_squared(x: np.ndarray, m: int, lo: int, hi: int) -> float:
    """sum_k (x[k+2m] - 2 x[k+m] + x[k])^2 over k in [lo, min(hi, N - 2m)) in extended precision."""
    stop = min(hi, x.size - 2 * m)
    if stop <= lo:
        return 0.0
    xl = x.astype(np.longdouble)
    d = xl[lo + 2 * m:stop + 2 * m] - 2 * xl[lo + m:stop + m] + xl[lo:stop]
    return float(np.sum(d * d))


@pytest.mark.parametrize("n", [5, 17, 40_000, 200_003])
def test_overlapping_sums_equal_the_extended_precision_sum_over_any_piece(n):
    rng = np.random.default_rng(n)
    x = np.cumsum(rng.standard_normal(n))
    ms = np.unique(np.concatenate([[1, 2, 3], np.geomspace(1, max(1, (n - 1) // 2), 12).astype(np.int64)]))
    ms = ms[ms <= (n - 1) // 2]
    # the whole record, a piece across block edges (32768 terms), and a piece past some taus' end
    for lo, hi in ((0, n), (7, min(n, 70_001)), (n // 3, n)):
        got = kernels.overlapping_sums(x, ms, lo, hi)
        want = np.array([_second_differences_squared(x, int(m), lo, hi) for m in ms])
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=0.0)
    # pieces add up to the whole, as second_difference_sums adds them
    cuts = np.linspace(0, n, 6).astype(np.int64)
    parts = sum(kernels.overlapping_sums(x, ms, int(a), int(b)) for a, b in zip(cuts[:-1], cuts[1:]))
    np.testing.assert_allclose(parts, kernels.overlapping_sums(x, ms, 0, n), rtol=1e-13)


def test_the_sample_kernels_read_any_stride_and_scale_before_differencing():
    rng = np.random.default_rng(3)
    rows = rng.standard_normal((100_001, 6)) * 1e300          # the unscaled differences overflow
    rows[:50, 4] = 1e300                                      # equal samples: no zero step
    for col in (rows[:, 1], rows[:, 4], np.asfortranarray(rows)[:, 4], rows[::-3, 2]):
        y = np.ascontiguousarray(col) * 2.0**-1000            # the reference's scaled samples, exact
        d = np.diff(y.astype(np.longdouble))
        s2, s4 = kernels.lag1_power_sums(col, 2.0**-1000)
        assert s2 == pytest.approx(float(np.sum(d**2)), rel=1e-13)
        assert s4 == pytest.approx(float(np.sum(d**4)), rel=1e-13)
        nonzero = np.abs(np.diff(y))
        assert kernels.smallest_step(col, 2.0**-1000) == float(nonzero[nonzero > 0].min())
    assert kernels.smallest_step(np.full(10, 3.0), 1.0) == np.inf
    assert tuple(kernels.lag1_power_sums(np.ones(1), 1.0)) == (0.0, 0.0)


@pytest.mark.parametrize("step", [1, 2, 3, 10, 11, 1000, 1001])
def test_batch_medians_are_numpys_on_every_layout_and_order(step):
    """Exact, not close: a median is one sample (or the mean of two), whatever the selection
    does on the way; quantised levels (many equal samples), sorted and reversed batches
    (a selection's bad cases), a nan, and a strided or column-major column."""
    rng = np.random.default_rng(step)
    count = 13
    n = count * step + 5                                  # a partial batch at the end is not one
    data = {"normal": rng.standard_normal(n), "levels": rng.integers(-3, 4, n).astype(float),
            "constant": np.full(n, -2.5), "sorted": np.sort(rng.standard_normal(n)),
            "reversed": np.sort(rng.standard_normal(n))[::-1], "big": rng.standard_normal(n) * 1e300}
    data["nan"] = data["normal"].copy()
    data["nan"][2 * step] = np.nan
    six = rng.standard_normal((n, 6))
    data["row-major column"], data["column-major column"] = six[:, 4], np.asfortranarray(six)[:, 4]
    for name, y in data.items():
        want = np.median(np.asarray(y[:count * step]).reshape(count, step), axis=1)
        for workers in (1, 2, 5):
            got = kernels.batch_medians(y, step, count, workers)
            np.testing.assert_array_equal(got, want, err_msg=f"{name}, {workers} workers")


def test_angle_sums_remove_the_mean_exactly_and_read_any_stride():
    """Against an extended-precision reference with a bias 1e6 x the noise; a strided or
    reversed column gives its contiguous copy's sums bit for bit; inv_k (a power of two)
    gives the pre-divided samples' sums bit for bit."""
    from gyro_allan.core.allan import _CHUNK

    rng = np.random.default_rng(3)
    n = 3 * _CHUNK + 77                              # chunk edges and a partial last chunk
    y = 1e6 + rng.standard_normal(n)
    x = np.empty(n + 1)
    mu = kernels.angle_sums(y, 1.0, _CHUNK, x)
    yl = y.astype(np.longdouble)
    want = np.concatenate([[0.0], np.cumsum(yl - np.mean(yl))])
    assert abs(mu - float(np.mean(yl))) <= 1e-16 * 1e6
    np.testing.assert_allclose(x, want.astype(float), rtol=0, atol=1e-12 * 1e6 * np.sqrt(n))
    # the mean is gone to its last digit: what is left is n times mu's rounding (a ramp in x,
    # which cancels in every second difference)
    assert abs(x[-1]) <= n * np.spacing(mu)
    six = rng.standard_normal((n, 6)) * 1e-3
    for col in (six[:, 2], np.asfortranarray(six)[:, 2], six[::-1, 2]):
        a, b = np.empty(n + 1), np.empty(n + 1)
        kernels.angle_sums(col, 1.0, _CHUNK, a)
        kernels.angle_sums(np.ascontiguousarray(col), 1.0, _CHUNK, b)
        np.testing.assert_array_equal(a, b)
    big, a, b = six[:, 0] * 2.0**200, np.empty(n + 1), np.empty(n + 1)
    kernels.angle_sums(big, 2.0**-200, _CHUNK, a)
    kernels.angle_sums(big / 2.0**200, 1.0, _CHUNK, b)
    np.testing.assert_array_equal(a, b)


def test_second_order_run_is_the_python_recursion():
    step = SecondOrderStep.build(1e-3, 0.01, 2e-6)
    rng = np.random.default_rng(5)
    z = rng.standard_normal((5000, 3))
    state0 = rng.standard_normal(2)
    state = state0.copy()
    got = kernels.second_order_run(step.phi, step.chol, state, z, step.n_sub)
    x, v = state0
    want = np.empty(z.shape[0])
    for k in range(z.shape[0]):
        w = step.chol @ z[k]
        want[k] = (step.phi[2, 0] * x + step.phi[2, 1] * v + w[2]) / step.n_sub
        x, v = step.phi[0, 0] * x + step.phi[0, 1] * v + w[0], step.phi[1, 0] * x + step.phi[1, 1] * v + w[1]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    np.testing.assert_allclose(state, [x, v], rtol=1e-12)


def test_the_kernels_refuse_what_they_cannot_read_instead_of_reading_past_it():
    from gyro_allan.core import _kernels

    x = np.zeros(10)
    with pytest.raises(TypeError, match="float64"):
        _kernels.overlapping_sums(x.astype(np.float32), np.ones(1, np.int64), 0, 8, np.zeros(1))
    with pytest.raises(TypeError, match="contiguous"):
        _kernels.overlapping_sums(np.zeros(20)[::2], np.ones(1, np.int64), 0, 8, np.zeros(1))
    with pytest.raises(ValueError, match="ms must be int64"):
        _kernels.overlapping_sums(x, np.zeros(1, np.int64), 0, 8, np.zeros(1))
    with pytest.raises(ValueError, match="same length"):
        _kernels.overlapping_sums(x, np.ones(2, np.int64), 0, 8, np.zeros(1))
    with pytest.raises(TypeError, match="1-D float64"):
        _kernels.lag1_power_sums(np.zeros((3, 3)), 1.0)
    with pytest.raises(TypeError, match="z must be"):
        _kernels.second_order_run(np.eye(3), np.eye(3), np.zeros(2), np.zeros((4, 2)), 1, np.zeros(4))
    with pytest.raises(TypeError, match="state must be"):
        _kernels.second_order_run(np.eye(3), np.eye(3), np.zeros(2)[::1].copy()[:1], np.zeros((4, 3)), 1, np.zeros(4))
    with pytest.raises(ValueError, match="batches inside y"):
        _kernels.batch_medians(x, 4, 2, np.zeros(1))           # batch 2 would end at 12 > 10
    with pytest.raises(ValueError, match="need 12 samples"):
        kernels.batch_medians(x, 4, 3)
    with pytest.raises(TypeError, match="x must be C-contiguous float64 with 11"):
        _kernels.angle_sums(x, 1.0, 4, np.zeros(10))          # one short of len(y) + 1


def test_no_analysis_or_simulation_imports_numba():
    """The loops are compiled with the package: an analysis, a simulation with the second-order
    ramp and the ROS-free library pay no JIT and no numba import (0.5 s a process before)."""
    code = """
import sys
import numpy as np
import gyro_allan.cli, gyro_allan.analysis, gyro_allan.report
from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.fit import fit_noise_model
from gyro_allan.core.model import NoiseModel
from gyro_allan.core.simulate import Simulator
y = Simulator(NoiseModel({"angle_random_walk": 1e-3, "rate_ramp": 1e-6}), 100.0, np.random.default_rng(0),
              rate_ramp="second-order").generate(200_000)
fit_noise_model(allan_deviation(y, 100.0))
print(sorted(m for m in sys.modules if m.split(".")[0] in ("numba", "llvmlite")))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout
