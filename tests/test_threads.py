"""Threads (graph.threads): the preintegration / compression chunks give the same stacked factors
bit for bit on one thread or several, NORTHFINDER_THREADS is checked, background jobs and
prefetched sources give their values in order and their errors in place."""
from __future__ import annotations

import numpy as np
import pytest

from northfinder.factors.imu_noise import NAVGRADE
from northfinder.factors.preintegration import keyframe_indices
from northfinder.graph import model, threads
from northfinder.graph.batch import initial_values
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.model import Linearization, ModelOptions, build_graph
from northfinder.graph.threads import chunk_workers
from northfinder.sim import ImuErrors
from tests.sim_cases import simulate_case


def _stack_arrays(opts: ModelOptions, threads: str, monkeypatch: pytest.MonkeyPatch,
                  block_range: tuple[int, int] | None = None) -> dict[str, np.ndarray]:
    """The rotation and accelerometer rows of a 90-s log built with ``threads`` workers."""
    _, log = simulate_case("reciprocate", 90.0, ImuErrors.preset("navgrade", seed=3), seed=3,
                           encoder=True)
    monkeypatch.setenv("NORTHFINDER_THREADS", threads)
    monkeypatch.setattr(model, "CHUNK_BLOCKS", 16)     # several chunks on a short log
    kf = keyframe_indices(log.t, 1.0)
    values, R_kf = initial_values(log, kf, np.eye(3), True, 0.7, 1, opts.extended)
    lin = Linearization(np.full(3, 1e-7), 2e-5, R_kf, np.array([1e-4, -2e-4, 3e-5])
                        if opts.extended else None)
    built = build_graph(log, NAVGRADE, opts, kf, lin, lat_rad=0.7, block_range=block_range)
    st = built.stack
    out = {"rest": np.array([built.rest_chi2, built.rest_dof])}
    for name in ("k", "dR", "J_g", "J_s", "sigma", "E_ie") + (("J_x",) if opts.extended else ()):
        out["rot_" + name] = np.asarray(getattr(st.rot, name))
    out["R_u"], out["c"] = st.acc.R_u, st.acc.c
    return out


@pytest.mark.parametrize("extended", [False, True])
@pytest.mark.parametrize("block_range", [None, (3, 70)])
def test_threads_give_identical_factors(extended: bool, block_range, monkeypatch) -> None:
    """Two and three worker threads stack exactly the factors one thread does (order included)."""
    opts = ModelOptions(instrument_model="extended" if extended else "basic")
    one = _stack_arrays(opts, "1", monkeypatch, block_range)
    for n in ("2", "3"):
        many = _stack_arrays(opts, n, monkeypatch, block_range)
        assert one.keys() == many.keys()
        for name in one:
            np.testing.assert_array_equal(one[name], many[name], err_msg=name)


def test_thread_count_setting(monkeypatch) -> None:
    """NORTHFINDER_THREADS sets the worker count; a non-number is a clear error."""
    monkeypatch.setenv("NORTHFINDER_THREADS", "3")
    assert chunk_workers() == 3
    monkeypatch.setenv("NORTHFINDER_THREADS", "0")
    assert chunk_workers() == 1
    monkeypatch.delenv("NORTHFINDER_THREADS")
    assert 1 <= chunk_workers() <= threads.MAX_CHUNK_WORKERS
    monkeypatch.setenv("NORTHFINDER_THREADS", "two")
    with pytest.raises(NorthfinderError, match="NORTHFINDER_THREADS"):
        chunk_workers()


@pytest.mark.parametrize("n_threads", ["1", "2"])
def test_background_returns_and_raises(n_threads: str, monkeypatch) -> None:
    """A Background job gives its function's value, and its exception in the caller's thread."""
    monkeypatch.setenv("NORTHFINDER_THREADS", n_threads)
    assert threads.Background(np.add, 2, 3).result() == 5

    def fail() -> None:
        raise ValueError("bad piece")

    job = threads.Background(fail)
    with pytest.raises(ValueError, match="bad piece"):
        job.result()


@pytest.mark.parametrize("n_threads", ["1", "2"])
def test_prefetched_keeps_order_and_raises_in_place(n_threads: str, monkeypatch) -> None:
    """A prefetched source yields its items in order and raises its error after the items
    before it, where the consumer would have met it; a consumer may stop early."""
    monkeypatch.setenv("NORTHFINDER_THREADS", n_threads)
    assert list(threads.prefetched(range(50), depth=3)) == list(range(50))

    def source():
        yield from range(5)
        raise NorthfinderError("piece 5 is bad")

    seen = []
    with pytest.raises(NorthfinderError, match="piece 5"):
        for x in threads.prefetched(source()):
            seen.append(x)
    assert seen == list(range(5))
    it = threads.prefetched(iter(range(10**6)), depth=2)
    assert [next(it) for _ in range(3)] == [0, 1, 2]    # the producer waits, two ahead


@pytest.mark.parametrize("n_threads", ["1", "2", "4"])
def test_map_ordered(n_threads: str, monkeypatch) -> None:
    """map_ordered gives fn's results in order on any thread count and raises fn's error."""
    monkeypatch.setenv("NORTHFINDER_THREADS", n_threads)
    assert threads.map_ordered(lambda v: v * v, range(37)) == [v * v for v in range(37)]

    def fn(v: int) -> int:
        if v == 11:
            raise ValueError("item 11")
        return v

    with pytest.raises(ValueError, match="item 11"):
        threads.map_ordered(fn, list(range(20)))
