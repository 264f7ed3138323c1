"""The record-length loops, compiled: typed wrappers of the C extension ``_kernels``.

``_kernels.c`` holds the Allan variance's loops (angle sums, overlapping sums, lag-1 power
sums, smallest step), the simulator's second-order rate-ramp filter and the motion check's
batch medians; setup.py compiles it when the package is installed (``pip install .``,
``colcon build``), and ``scripts/env.sh`` also builds it into the source tree, which the
tests import. Why C and not numba, and how fast: the file's head comment.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

try:
    from gyro_allan.core import _kernels
except ImportError as exc:                      # a source tree nobody built
    raise ImportError("gyro_allan.core._kernels (the compiled loops) is not built — pip install . "
                      "(or python setup.py build_ext --inplace in a source tree; both need a C "
                      "compiler and the Python headers)") from exc


def overlapping_sums(x: np.ndarray, ms: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Sum of squared second differences (x[k+2m] - 2 x[k+m] + x[k])^2 of the angle sums x at
    each lag m = ms[i], over the terms k in [lo, min(hi, x.size - 2m)) (IEEE Std 952-1997
    eq. C.14). A cache-sized block of k at a time for every tau; releases the GIL."""
    out = np.empty(len(ms))
    _kernels.overlapping_sums(np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(ms, dtype=np.int64),
                              int(lo), int(hi), out)
    return out


def angle_sums(y: np.ndarray, inv_k: float, chunk: int, x: np.ndarray) -> float:
    """Write the angle sums x[k] = sum_{i<k} (y[i] inv_k - mean), k = 0..len(y), of the rate
    samples y (any stride) into the float64 x of len(y) + 1, and return the mean of y inv_k
    they removed (a sum plus one refinement pass); the running sum restarts every chunk
    samples and adds the chunk's offset once per point. inv_k an exact power of two."""
    return _kernels.angle_sums(np.asarray(y, dtype=np.float64), float(inv_k), int(chunk), x)


def lag1_power_sums(y: np.ndarray, inv_k: float) -> np.ndarray:
    """(sum d^2, sum d^4) over the first differences d = y[k+1] inv_k - y[k] inv_k of the rate
    samples y; inv_k an exact power of two, so no difference overflows. One pass, any stride."""
    return np.array(_kernels.lag1_power_sums(np.asarray(y, dtype=np.float64), float(inv_k)))


def smallest_step(y: np.ndarray, inv_k: float) -> float:
    """The least nonzero |y[k+1] inv_k - y[k] inv_k|, inf when no two samples differ. On the
    samples, not the angle sums: equal samples give exactly 0, as a quantised output does."""
    return _kernels.smallest_step(np.asarray(y, dtype=np.float64), float(inv_k))


def second_order_run(phi: np.ndarray, chol: np.ndarray, state: np.ndarray, z: np.ndarray,
                     n_sub: int) -> np.ndarray:
    """The second-order rate-ramp filter's output for the (n, 3) standard normals z: with
    w = chol z_k, (x, v) <- phi[:2, :2] (x, v) + w[:2] and y_k = (phi[2, :2] (x, v) + w[2]) / n_sub
    (simulate.SecondOrderStep, its exact discretisation); the 2-element float64 state is updated."""
    y = np.empty(z.shape[0])
    _kernels.second_order_run(np.ascontiguousarray(phi, dtype=np.float64), np.ascontiguousarray(chol, dtype=np.float64),
                              state, np.ascontiguousarray(z, dtype=np.float64), int(n_sub), y)
    return y


def batch_medians(y: np.ndarray, step: int, count: int, workers: int = 1) -> np.ndarray:
    """The median of each of the first ``count`` batches y[j step:(j + 1) step] of the rate
    samples y (any stride), numpy.median's value (even batches: the mean of the two middle
    samples; nan where a batch holds a nan). On ``workers`` threads, each a contiguous
    range of the batches (the loop releases the GIL)."""
    if count * step > len(y):
        raise ValueError(f"{count} batches of {step} need {count * step} samples, y has {len(y)}")
    y = np.asarray(y[:count * step], dtype=np.float64)
    out = np.empty(count)
    parts = max(1, min(int(workers), count))
    bounds = [count * i // parts for i in range(parts + 1)]
    if parts == 1:
        _kernels.batch_medians(y, int(step), 0, out)
        return out
    with ThreadPoolExecutor(max_workers=parts) as pool:
        list(pool.map(lambda i: _kernels.batch_medians(y, int(step), bounds[i], out[bounds[i]:bounds[i + 1]]),
                      range(parts)))
    return out
