"""One BLAS thread while a fit runs.

A fit solves thousands of 20x20 systems (fit.gls_fit); OpenBLAS threads on them only add
hand-overs, and on a loaded machine (a robot's other nodes, a second fit) they spin against
each other: a Markov-term fit took 31 CPU-s with two threads beside two busy processes,
3.3 CPU-s with one (both measured by hand under cProfile). threadpoolctl sets the limit at run
time for every BLAS numpy and scipy loaded, so it holds for library users and nodes as
well as the CLI, which also sets OPENBLAS_NUM_THREADS before numpy loads.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import wraps
from typing import Any, TypeVar

_F = TypeVar("_F", bound=Callable[..., Any])
_lock = threading.Lock()
_depth = 0
_limiter: Any = None


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """BLAS limited to one thread inside; nested and concurrent uses share one limit, which is
    lifted when the last of them leaves (threadpool_limits alone would restore out of order)."""
    global _depth, _limiter
    with _lock:
        if _depth == 0:
            from threadpoolctl import threadpool_limits
            _limiter = threadpool_limits(1, "blas")
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                _limiter.restore_original_limits()
                _limiter = None


def single_blas_thread(func: _F) -> _F:
    """Decorator: func runs inside one_blas_thread."""
    @wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with one_blas_thread():
            return func(*args, **kwargs)
    return wrapper  # type: ignore[return-value]
