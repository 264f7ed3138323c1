"""The package's numba kernels compiled once into numba's on-disk cache.

Both kernels are ``cache=True``: the first call in a fresh install compiles them (0.6 s)
and stores the machine code beside the module; later processes only load it (numba
checks the source's time stamp). ``scripts/env.sh`` runs ``python -m gyro_allan.core.jit``
right after installing, so no analysis, simulation or test pays the compile; the bag
analysis also loads the kernels on its import thread while the bag is read.
"""

from __future__ import annotations

import numpy as np


def warm() -> None:
    """Call each kernel once with the argument types real use passes (float64 arrays, int64)."""
    from gyro_allan.core.allan import _overlapping_sums
    from gyro_allan.core.simulate import _second_order_run

    _overlapping_sums(np.zeros(8), np.ones(1, dtype=np.int64), 0, 6)
    _second_order_run(np.eye(3), np.eye(3), np.zeros(2), np.zeros((4, 3)), 1)


if __name__ == "__main__":
    warm()
