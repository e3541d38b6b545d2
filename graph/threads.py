"""Worker threads of a run: ``n = NORTHFINDER_THREADS`` if set (at least 1), else
``min(CPUs this process may use, cap)``.

One variable for every estimator that runs work on threads, so a user turns all of them off
with ``NORTHFINDER_THREADS=1``: the batch's preintegration chunks use :func:`worker_threads`
(by default the CPUs), the KF's producer thread (:mod:`graph.kf.pipeline`) only runs when the
variable asks for 2 or more (:func:`requested_threads`). Light on purpose (no GTSAM import): the
KF's command never imports GTSAM.
"""
from __future__ import annotations

import os

from northfinder.graph.errors import NorthfinderError

#: the environment variable that sets the thread count
THREADS_ENV = "NORTHFINDER_THREADS"


def requested_threads() -> int | None:
    """The thread count ``NORTHFINDER_THREADS`` asks for (at least 1), or None when it is not
    set: for work on threads that is worth it only on a machine with a CPU to spare (the
    KF's producer thread: :mod:`graph.kf.pipeline`).

    Raises
    ------
    NorthfinderError
        When ``NORTHFINDER_THREADS`` is set but not a whole number (one line).
    """
    env = os.environ.get(THREADS_ENV, "").strip()
    if not env:
        return None
    try:
        return max(1, int(env))
    except ValueError:
        raise NorthfinderError(f"{THREADS_ENV}={env!r} is not a whole number") from None


def worker_threads(cap: int) -> int:
    """Threads to use: ``NORTHFINDER_THREADS`` if set (values below 1 mean 1), else the CPUs
    this process may use, at most ``cap``.

    Raises
    ------
    NorthfinderError
        When ``NORTHFINDER_THREADS`` is set but not a whole number (one line).
    """
    asked = requested_threads()
    if asked is not None:
        return asked
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:   # not on Linux
        n = os.cpu_count() or 1
    return max(1, min(n, cap))


__all__ = ["THREADS_ENV", "requested_threads", "worker_threads"]
