"""The KF streams its log: pieces of any size give the whole-log answer to round-off, and its
memory grows with the KF intervals only, not with the IMU samples."""
from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from northfinder.factors.imu_log import ImuLog
from northfinder.factors.imu_noise import NAVGRADE
from northfinder.graph.kf import run_kf
from northfinder.graph.kf import stream as S
from northfinder.graph.window import iter_chunks
from northfinder.sim import ImuErrors, simulate_chunks
from tests.sim_cases import scenario, simulate_case


@pytest.fixture(scope="module")
def ten_minutes():
    """A 10-min navigation-grade reciprocating log with an encoder."""
    return simulate_case("reciprocate", 600.0, ImuErrors.preset("navgrade", seed=71), seed=71)[1]


@pytest.mark.parametrize("kw", [dict(augment=True), dict(arms=(0.03, 0.03)), dict()],
                         ids=["augment", "compensate", "ignore"])
def test_pieces_give_the_whole_log_answer(ten_minutes, monkeypatch, kw):
    """One chunk (the whole log integrated at once, as before streaming) and 7.3 s / 60 s pieces
    give the same heading, sigma, parameters and series to round-off."""
    arms = kw.pop("arms", "none")
    monkeypatch.setattr(S, "CHUNK_INTERVALS", 10**9)
    whole = run_kf(ten_minutes, NAVGRADE, arms, **kw)
    monkeypatch.undo()
    for piece_s in (7.3, 60.0):
        e = run_kf(iter_chunks(ten_minutes, piece_s), NAVGRADE, arms, **kw)
        np.testing.assert_allclose(e.values, whole.values, rtol=1e-9, atol=1e-15)
        # sigmas to 1e-8 as in test_kf_memory (the heading sigma moves by a few 1e-9
        # relative between chunkings)
        np.testing.assert_allclose(e.sigmas, whole.sigmas, rtol=1e-8, atol=1e-18)
        # rtol 1e-9 as the values (the open loop's attitude prefix products are grouped by
        # chunk: 3e-11 relative measured on the early, degree-sigma headings)
        np.testing.assert_allclose(e.series["heading_deg"], whole.series["heading_deg"],
                                   rtol=1e-9)
        assert e.duration_s == whole.duration_s and e.samples == whole.samples
        assert e.notes == whole.notes


def test_no_encoder_and_the_series_is_bounded(ten_minutes):
    """Without an encoder the pieces give the whole log's heading; the series has at most
    ~1000 rows whatever the log's length."""
    from dataclasses import replace

    log = replace(ten_minutes, t_encoder=None, theta_encoder=None)
    whole = run_kf(log, NAVGRADE, augment=True)
    e = run_kf(iter_chunks(log, 30.0), NAVGRADE, augment=True)
    assert e.heading_of == "imu_t0"
    np.testing.assert_allclose(e.values, whole.values, rtol=1e-9, atol=1e-15)
    assert len(e.series["t_s"]) <= 1001


def _peak_mib(duration_s: float) -> float:
    sc = scenario("reciprocate", duration_s, ImuErrors.preset("navgrade", seed=72), seed=72)
    pieces = (ImuLog(c.t, c.omega_ib_b, c.f_ib_b, c.t_encoder, c.theta_encoder, True,
                     {"latitude_deg": 45.0}) for c in simulate_chunks(sc, 30.0))
    tracemalloc.start()
    run_kf(pieces, NAVGRADE, augment=True)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20


@pytest.mark.slow
def test_memory_grows_with_kf_intervals_only():
    """Tripling a streamed log (5 -> 15 min) adds less than 10 MiB of peak memory (its extra
    120 k IMU samples held as per-sample arrays, as before streaming, were ~100 MiB)."""
    assert _peak_mib(900.0) - _peak_mib(300.0) < 10.0
