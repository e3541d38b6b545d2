"""The KF's first read on a producer thread, overlapped with the closed-loop pass::

    wall(read + integrate ; pass 1) ~ max(read + integrate, pass 1) + (GIL both hold)

The producer reads, validates and integrates the log (much of it without the GIL) and queues
each :class:`.stream.Chunk`; the main thread runs the closed-loop pass on them as they arrive.
The caller (:func:`.filter.run_kf`) waits for the producer's end (:meth:`Producer.finish`
raises its exception) before the checks that follow the first read, and discards the overlapped
pass whenever it might differ from the sequential one, running it again after the read.
The producer is a daemon thread that stops at the next chunk once :meth:`Producer.close` is
called (Ctrl-C / SIGTERM: no hang, no output).
"""
from __future__ import annotations

import queue
import sys
import threading
from collections.abc import Iterable, Iterator

from northfinder.graph.kf.stream import Chunk
from northfinder.graph.threads import SWITCH_INTERVAL_S

# While a producer runs, the switch interval is SWITCH_INTERVAL_S (restored by Producer.close),
# so the GIL it gives up around numpy, zstd and CRC calls comes back promptly.
#: end of the producer's chunks
_END = object()
#: the producer's chunks stopped being kept (the log is too long): the overlap is abandoned
OVER_BUDGET = None


class Abandoned(Exception):
    """The overlapped pass was given up: the log is too long to keep (it is read again)."""


class Producer:
    """Consume ``items`` (chunks, or :data:`OVER_BUDGET` once they are not kept) on a daemon
    thread; :meth:`chunks` hands them to the main thread.

    Parameters
    ----------
    items : iterable of Chunk or None
        The first read (e.g. ``filter._Keeper.take`` of an ``IntervalStream``'s chunks); it is
        consumed to its end on the producer thread.
    """

    def __init__(self, items: Iterable[Chunk | None]) -> None:
        self._items = items
        self._q: queue.SimpleQueue[object] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._forward = True            # False once the main thread stops taking chunks
        self.error: BaseException | None = None
        self._switch = sys.getswitchinterval()
        self._lowered = self._switch > SWITCH_INTERVAL_S    # never raised (graph.threads)
        if self._lowered:
            sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._thread = threading.Thread(target=self._run, name="northfinder-kf-read",
                                        daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            for item in self._items:
                if self._stop.is_set():
                    return
                if self._forward:
                    self._q.put(item)
        except BaseException as e:  # handed to the main thread as it is
            self.error = e
        finally:
            self._q.put(_END)

    def chunks(self) -> Iterator[Chunk]:
        """The chunks in order, as they arrive; the producer's exception is raised here (after
        the chunks before it); :class:`Abandoned` once the chunks are no longer kept."""
        while True:
            item = self._q.get()
            if item is _END:
                self._thread.join()
                if self.error is not None:
                    raise self.error
                return
            if item is OVER_BUDGET:
                self._forward = False
                raise Abandoned("the log is too long to keep its integrals")
            assert isinstance(item, Chunk)
            yield item

    def finish(self) -> None:
        """Wait for the producer's end (the chunks not taken are dropped); raise its exception
        if it had one."""
        self._forward = False
        self._thread.join()
        if self.error is not None:
            raise self.error

    def close(self) -> None:
        """Ask the producer to stop at its next chunk (it is a daemon: nothing waits for it)
        and restore the switch interval."""
        self._stop.set()
        self._forward = False
        if self._lowered:         # (set only when lowered: it is stored in whole microseconds)
            sys.setswitchinterval(self._switch)
            self._lowered = False


__all__ = ["Abandoned", "OVER_BUDGET", "Producer"]
