"""One BLAS thread for a block of code: ``threadpool_limits(limits=1, user_api="blas")``.

The estimators multiply small matrices (3x3 to a few hundred rows) many times: OpenBLAS's own
threads only contend there (and spin, idle, against the package's worker threads), e.g. a 3x3
or 11 000-sample product became a 15 ms wait on a shared machine (``np.dot`` of 11 000 numbers:
15.8 ms against 4.5 us).
"""
from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

_BLAS_DEPTH = [0]   #: open :func:`one_blas_thread` contexts (this thread's code only)


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Context limiting BLAS to one thread (threadpoolctl, a dependency); re-entrant, and only
    the outermost one pays threadpoolctl's ~1 ms library scan (wrap a loop of many
    accelerometer-block compressions in one)."""
    if _BLAS_DEPTH[0]:
        yield
        return
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        _BLAS_DEPTH[0] += 1
        try:
            yield
        finally:
            _BLAS_DEPTH[0] -= 1


__all__ = ["one_blas_thread"]
