"""The KF's read policy: a log whose interval integrals fit the budget is read once; beyond it
(here: a budget of 0) a re-readable log is read three times (summary, pass 1, pass 2), keeps
nothing that grows with its length and gives the in-memory answer to round-off."""
from __future__ import annotations

import tracemalloc
from dataclasses import replace

import numpy as np
import pytest

from northfinder.factors.imu_log import ImuLog
from northfinder.factors.imu_noise import NAVGRADE
from northfinder.graph.kf import KfConfig, run_kf
from northfinder.graph.kf import filter as F
from northfinder.graph.kf.stream import _DistinctCounts
from northfinder.graph.window import iter_chunks
from northfinder.sim import ImuErrors, simulate_chunks
from tests.kf_view import assert_same_estimate
from tests.sim_cases import scenario, simulate_case


@pytest.fixture(scope="module")
def ten_minutes():
    """A 10-min navigation-grade reciprocating log with an encoder."""
    return simulate_case("reciprocate", 600.0, ImuErrors.preset("navgrade", seed=73), seed=73)[1]


@pytest.fixture
def no_budget(monkeypatch):
    """Nothing may be kept: every re-readable log is read again for each pass."""
    monkeypatch.setattr(F, "KEEP_BUDGET_MB", 0.0)


@pytest.mark.parametrize("kw", [dict(augment=True), dict(arms=(0.03, 0.03)), dict()],
                         ids=["augment", "compensate", "ignore"])
def test_reread_gives_the_one_read_answer(ten_minutes, kw, no_budget):
    """Streaming the log three times (60 s pieces, nothing kept) gives the one-read answer on
    the same pieces (the integrals kept, as before) to 1e-12, and the in-memory log's to 1e-9
    (values) / 1e-8 (sigmas: the heading sigma moves by ~2e-9 relative between chunkings, in
    the one-read filter too, e.g. 60 s pieces vs one piece on this log)."""
    arms = kw.pop("arms", "none")
    reads = []

    def again():
        reads.append(1)
        return iter_chunks(ten_minutes, 60.0)

    e = run_kf(iter_chunks(ten_minutes, 60.0), NAVGRADE, arms, reread=again, **kw)
    assert len(reads) == 2
    assert_same_estimate(e, run_kf(iter_chunks(ten_minutes, 60.0), NAVGRADE, arms, **kw))
    assert_same_estimate(e, run_kf(ten_minutes, NAVGRADE, arms, **kw), rtol=1e-9, sigma_rtol=1e-8)


def test_reread_without_encoder(ten_minutes, no_budget):
    """Without an encoder the re-read log gives the one-read IMU-t0 heading to 1e-12."""
    log = replace(ten_minutes, t_encoder=None, theta_encoder=None)
    ref = run_kf(iter_chunks(log, 45.0), NAVGRADE, augment=True)
    e = run_kf(iter_chunks(log, 45.0), NAVGRADE, augment=True,
               reread=lambda: iter_chunks(log, 45.0))
    assert e.heading_of == "imu_t0"
    assert_same_estimate(e, ref)


def test_a_log_that_changes_between_reads_is_refused(ten_minutes, no_budget):
    """A second read shorter than the first is a clear error, not a silent answer."""
    short = ten_minutes.slice_time(-1.0, float(ten_minutes.t[-400]))
    with pytest.raises(ValueError, match="changed between its reads"):
        run_kf(iter_chunks(ten_minutes, 60.0), NAVGRADE, reread=lambda: iter_chunks(short, 60.0))


def test_a_log_within_the_budget_is_read_once(ten_minutes, monkeypatch):
    """Under the default budget a 10-min log is read once (reread never called) with the
    three-read answer to 1e-12, and the stage timings add up to at most the total."""
    calls = []

    def again():
        calls.append(1)
        return iter_chunks(ten_minutes, 60.0)

    e = run_kf(iter_chunks(ten_minutes, 60.0), NAVGRADE, augment=True, reread=again)
    assert calls == [] and e.extra["kf_reads"] == 1
    t = e.extra["timing_s"]
    assert set(t) == {"read", "integrate", "pass1", "pass2", "results", "total"}
    assert all(v >= 0 for v in t.values())
    assert sum(v for k, v in t.items() if k != "total") <= t["total"] * 1.01
    monkeypatch.setattr(F, "KEEP_BUDGET_MB", 0.0)
    three = run_kf(iter_chunks(ten_minutes, 60.0), NAVGRADE, augment=True, reread=again)
    assert len(calls) == 2 and three.extra["kf_reads"] == 3
    assert_same_estimate(e, three)


def test_distinct_counts_median_is_numpys():
    """The streamed median of the interval lengths equals np.median of all of them."""
    rng = np.random.default_rng(3)
    for n in (1, 2, 3, 10, 101, 1000):
        x = rng.choice(0.1 + rng.normal(size=9) * 1e-15, n)
        d = _DistinctCounts()
        for part in np.array_split(x, 4):
            d.add(part)
        assert d.median() == np.median(x)
        assert len(d.values) <= 9


def _peak_mib(duration_s: float) -> float:
    sc = scenario("reciprocate", duration_s, ImuErrors.preset("navgrade", seed=74), seed=74)

    def read():
        return (ImuLog(c.t, c.omega_ib_b, c.f_ib_b, c.t_encoder, c.theta_encoder, True,
                       {"latitude_deg": 45.0}) for c in simulate_chunks(sc, 30.0))

    tracemalloc.start()
    # a fixed series spacing: the series (bounded to ~1000 rows) grows up to 1000-s logs
    run_kf(read(), NAVGRADE, augment=True, reread=read, config=KfConfig(series_dt_s=30.0))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20


@pytest.mark.slow
def test_memory_does_not_grow_with_the_log(no_budget, monkeypatch):
    """Tripling a re-read log (4 -> 12 min) adds less than 0.5 MiB of peak memory (keeping the
    interval integrals, 360 B per KF interval, would add 1.7 MiB), series spacing fixed. On one
    thread: with the chunk integrals on a thread (graph.threads) one chunk's work may overlap
    the simulating reader's, a bounded extra whose chance of peaking grows with the number of
    chunks (CI once saw +0.84 MiB), which is not what this measures."""
    monkeypatch.setenv("NORTHFINDER_THREADS", "1")
    assert _peak_mib(720.0) - _peak_mib(240.0) < 0.5
