"""Worker threads of a run: ``n = NORTHFINDER_THREADS`` if set (at least 1), else
``min(CPUs this process may use, cap)``.

One rule for every estimator that overlaps work on threads (the batch's preintegration chunks,
:func:`graph.model.chunk_workers`; the KF's producer thread, :mod:`graph.kf.pipeline`), so a user
turns all of them off with ``NORTHFINDER_THREADS=1``. Light on purpose (no GTSAM import): the
KF's command never imports GTSAM.
"""
from __future__ import annotations

import os

from northfinder.graph.errors import NorthfinderError

#: the environment variable that sets the thread count
THREADS_ENV = "NORTHFINDER_THREADS"


def worker_threads(cap: int) -> int:
    """Threads to use: ``NORTHFINDER_THREADS`` if set (values below 1 mean 1), else the CPUs
    this process may use, at most ``cap``.

    Raises
    ------
    NorthfinderError
        When ``NORTHFINDER_THREADS`` is set but not a whole number (one line).
    """
    env = os.environ.get(THREADS_ENV, "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            raise NorthfinderError(f"{THREADS_ENV}={env!r} is not a whole number") from None
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:   # not on Linux
        n = os.cpu_count() or 1
    return max(1, min(n, cap))


__all__ = ["THREADS_ENV", "worker_threads"]
