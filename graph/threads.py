"""Threads for numpy work: ``T = min(CPUs, MAX_CHUNK_WORKERS)`` workers (``NORTHFINDER_THREADS``).

numpy releases the GIL in its array loops, FFTs and LAPACK calls, so independent passes over
large arrays (the preintegration / compression chunks, the angular-acceleration filter beside
the coarse start, a log's next pieces being read and checked while the last ones are
estimated) run side by side on a multi-core machine. The answers never depend on the thread
count: work is split into the same pieces and put back in order.
"""
from __future__ import annotations

import os
import queue
import sys
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from northfinder.graph.errors import NorthfinderError

MAX_CHUNK_WORKERS = 4  #: most threads :func:`chunk_workers` gives


def requested_threads() -> int | None:
    """The thread count ``NORTHFINDER_THREADS`` asks for (at least 1), or None when it is not
    set: for work on threads that pays only with a CPU to spare, so it runs on request (the
    KF's producer thread, :mod:`graph.kf.pipeline`)."""
    env = os.environ.get("NORTHFINDER_THREADS", "").strip()
    if not env:
        return None
    try:
        return max(1, int(env))
    except ValueError:
        raise NorthfinderError(f"NORTHFINDER_THREADS={env!r} is not a whole number") from None


def chunk_workers() -> int:
    """Threads for the numpy chunks: ``NORTHFINDER_THREADS`` if set (1: none besides the
    caller), else the CPUs this process may use, at most :data:`MAX_CHUNK_WORKERS`."""
    asked = requested_threads()
    if asked is not None:
        return asked
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:   # not on Linux
        n = os.cpu_count() or 1
    return max(1, min(n, MAX_CHUNK_WORKERS))


#: the interpreter's thread switch interval [s] once threads are used (default 5e-3): a thread
#: waiting for the GIL, which the others give up around every large numpy call, gets it within
#: this time. A lone thread is never interrupted, so single-threaded code pays nothing.
SWITCH_INTERVAL_S = 1e-4


def _fast_switching() -> None:
    """Lower the switch interval to :data:`SWITCH_INTERVAL_S` (never raise it)."""
    if sys.getswitchinterval() > SWITCH_INTERVAL_S:
        sys.setswitchinterval(SWITCH_INTERVAL_S)


#: the persistent worker pool and its size (created on first use)
_POOL: list[tuple[ThreadPoolExecutor, int]] = []
_POOL_LOCK = threading.Lock()


def _pool(n: int) -> ThreadPoolExecutor:
    """A pool of at least ``n`` worker threads, kept for the process's life (no thread start
    per call; idle workers cost nothing)."""
    _fast_switching()
    with _POOL_LOCK:
        if not _POOL or _POOL[0][1] < n:
            if _POOL:
                _POOL.pop()[0].shutdown(wait=False)
            _POOL.append((ThreadPoolExecutor(n, thread_name_prefix="northfinder"), n))
        return _POOL[0][0]


def map_ordered(fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
    """``[fn(x) for x in items]`` on :func:`chunk_workers` threads, the caller being one of
    them (it takes items too instead of waiting); the results in order, the first exception
    raised (the other threads finish the items they took)."""
    n = min(chunk_workers(), len(items))
    if n <= 1:
        return [fn(x) for x in items]
    results: list[Any] = [None] * len(items)
    nxt = iter(range(len(items)))
    lock = threading.Lock()

    def work() -> None:
        while True:
            with lock:
                i = next(nxt, None)
            if i is None:
                return
            results[i] = fn(items[i])

    helpers = [_pool(n - 1).submit(work) for _ in range(n - 1)]
    try:
        work()
    finally:
        for f in helpers:
            f.result()
    return results


class Background:
    """``fn(*args)`` on a daemon thread when :func:`chunk_workers` allows more than one (else at
    once); :meth:`result` returns its value or raises its exception."""

    def __init__(self, fn: Callable[..., Any], *args: Any) -> None:
        self._value: Any = None
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None
        if chunk_workers() > 1:
            _fast_switching()
            self._thread = threading.Thread(target=self._run, args=(fn, args), daemon=True,
                                            name=BACKGROUND_NAME)
            self._thread.start()
        else:
            self._run(fn, args)

    def _run(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> None:
        try:
            self._value = fn(*args)
        except BaseException as e:  # noqa: BLE001 (re-raised in the caller's thread)
            self._error = e

    def result(self) -> Any:
        """The value (waits for the thread)."""
        if self._thread is not None:
            self._thread.join()
        if self._error is not None:
            raise self._error
        return self._value


_DONE = object()
#: name of :class:`Background`'s threads
BACKGROUND_NAME = "northfinder-background"


def prefetched(items: Iterable[Any], depth: int = 2) -> Iterator[Any]:
    """``items`` in order, produced up to ``depth`` ahead on a daemon thread (the source itself
    when :func:`chunk_workers` is 1). An exception of the source is raised where the consumer
    would have met it; a consumer that stops early (or is interrupted) leaves the thread
    blocked at most ``depth`` items ahead, and it ends with the process."""
    if chunk_workers() <= 1:
        yield from items
        return
    _fast_switching()
    q: queue.Queue[tuple[Any, BaseException | None]] = queue.Queue(maxsize=max(1, depth))

    def produce() -> None:
        try:
            for it in items:
                q.put((it, None))
        except BaseException as e:  # noqa: BLE001 (handed to the consumer)
            q.put((_DONE, e))
            return
        q.put((_DONE, None))

    threading.Thread(target=produce, daemon=True).start()
    while True:
        it, err = q.get()
        if it is _DONE:
            if err is not None:
                raise err
            return
        yield it


__all__ = ["Background", "MAX_CHUNK_WORKERS", "chunk_workers", "map_ordered", "prefetched",
           "requested_threads"]
