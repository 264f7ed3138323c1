"""Run one Allan-deviation job in this process and print its time and peak memory (JSON).

Used by bench_allan.py in a fresh subprocess per job, so the peak is the job's own.
"""

from __future__ import annotations

import json
import resource
import sys
import time

import numpy as np


def main() -> None:
    impl, n, grid = sys.argv[1], int(float(sys.argv[2])), sys.argv[3]
    from gyro_allan.core.allan import allan_deviation, tau_grid
    y = np.random.default_rng(1).standard_normal(n)
    taus = tau_grid(grid, n, 100.0) / 100.0
    if impl == "allantools":
        import allantools
    else:
        allan_deviation(y[:1000], 100.0, "octave")  # compile the kernel outside the timing
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    if impl == "allantools":
        _, dev, _, _ = allantools.oadev(y, rate=100.0, data_type="freq", taus=taus)
    else:
        dev = allan_deviation(y, 100.0, list(taus)).adev
    elapsed = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"time_s": elapsed, "peak_mb": (peak - base) / 1024.0, "n_taus": len(dev),
                      "adev0": float(dev[0])}))


if __name__ == "__main__":
    main()
