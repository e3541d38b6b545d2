"""The KF's first read on a producer thread (graph.kf.pipeline, on with NORTHFINDER_THREADS >= 2):
the answer of the sequential run, the read's errors as before (in run_kf and as the CLI's one
line), no thread by default or with 1, a fallback when the overlapped pass's model cannot
stand, and Ctrl-C."""
from __future__ import annotations

import signal
import sys
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

from northfinder.factors.imu_noise import NAVGRADE
from northfinder.graph.cli.main import main
from northfinder.graph.kf import filter as F
from northfinder.graph.kf import run_kf
from northfinder.graph.threads import BACKGROUND_NAME, _fast_switching
from northfinder.graph.window import iter_chunks
from northfinder.sim import ImuErrors
from tests.kf_view import assert_same_estimate
from tests.sim_cases import simulate_case

THREAD_NAME = "northfinder-kf-read"


@pytest.fixture(scope="module")
def five_minutes():
    """A 5-min navigation-grade reciprocating log with an encoder (the first chunk holds the
    120 s coarse window, then 60 s chunks)."""
    return simulate_case("reciprocate", 300.0, ImuErrors.preset("navgrade", seed=91), seed=91)[1]


@pytest.fixture
def passes(monkeypatch):
    """The threads closed_loop_pass ran on (one entry per call)."""
    calls: list[str] = []
    orig = F.closed_loop_pass

    def counted(*a, **k):
        calls.append(threading.current_thread().name)
        return orig(*a, **k)

    monkeypatch.setattr(F, "closed_loop_pass", counted)
    return calls


def _no_producer_left(timeout_s: float = 5.0) -> bool:
    deadline = time.time() + timeout_s
    while any(t.name == THREAD_NAME for t in threading.enumerate()):
        if time.time() > deadline:
            return False
        time.sleep(0.01)
    return True


def _record_thread_starts(monkeypatch) -> list[str]:
    """The names of the threads started from now on (the package's Background threads, named
    BACKGROUND_NAME, compute chunk integrals; the KF's producer is THREAD_NAME)."""
    names: list[str] = []
    orig_start = threading.Thread.start

    def start(self):
        names.append(self.name)
        return orig_start(self)

    monkeypatch.setattr(threading.Thread, "start", start)
    return names


@pytest.mark.parametrize("kw", [dict(augment=True), dict(arms=(0.03, 0.03, 0.01, -0.008))],
                         ids=["augment", "compensate"])
def test_threads_on_and_off_give_the_same_answer(five_minutes, kw, passes, monkeypatch):
    """With the producer thread the one closed-loop pass runs on its chunks as they come (no
    second pass) and gives the sequential (NORTHFINDER_THREADS=1) answer to 1e-9 (sigmas 1e-8:
    the heading sigma's finite-difference Euler Jacobian turns the pass's round-off, its model
    from the first chunk's median interval, into 2e-9 relative)."""
    arms = kw.pop("arms", "none")
    monkeypatch.setenv("NORTHFINDER_THREADS", "1")
    ref = run_kf(iter_chunks(five_minutes, 60.0), NAVGRADE, arms, **kw)
    assert passes == ["MainThread"]
    monkeypatch.setenv("NORTHFINDER_THREADS", "2")
    producers = _record_thread_starts(monkeypatch)
    _fast_switching()             # what any threaded run of the package leaves (graph.threads)
    switch = sys.getswitchinterval()
    e = run_kf(iter_chunks(five_minutes, 60.0), NAVGRADE, arms, **kw)
    assert sys.getswitchinterval() == switch          # restored after the overlap
    assert [n for n in producers if n != BACKGROUND_NAME] == [THREAD_NAME]
    assert passes == ["MainThread"] * 2
    assert_same_estimate(e, ref, rtol=1e-9, sigma_rtol=1e-8)
    assert _no_producer_left()


@pytest.mark.parametrize("threads", [None, "1"])
def test_no_producer_thread_unless_asked(five_minutes, passes, monkeypatch, threads):
    """Without NORTHFINDER_THREADS (the default: the overlap was slower on the shared machine)
    or with 1, the KF starts no thread: one closed-loop pass after the read."""
    if threads is None:
        monkeypatch.delenv("NORTHFINDER_THREADS", raising=False)
    else:
        monkeypatch.setenv("NORTHFINDER_THREADS", threads)
    started = _record_thread_starts(monkeypatch)
    run_kf(iter_chunks(five_minutes, 60.0), NAVGRADE, augment=True)
    assert [n for n in started if n != BACKGROUND_NAME] == [] and passes == ["MainThread"]


def test_a_first_chunk_model_that_differs_is_run_again(five_minutes, passes, monkeypatch):
    """Stamps stretched by 1e-6 after 130 s (57 % of the intervals): the first chunk's (0-121 s)
    median KF interval is not the log's, so the overlapped pass is discarded and run again
    after the read, giving the sequential answer to 1e-12."""
    t = five_minutes.t.copy()
    late = t > 130.0
    t[late] = 130.0 + (t[late] - 130.0) * (1.0 + 1e-6)
    log = replace(five_minutes, t=t)
    monkeypatch.setenv("NORTHFINDER_THREADS", "1")
    ref = run_kf(iter_chunks(log, 60.0), NAVGRADE, augment=True)
    monkeypatch.setenv("NORTHFINDER_THREADS", "2")
    e = run_kf(iter_chunks(log, 60.0), NAVGRADE, augment=True)
    assert passes == ["MainThread"] * 3
    assert_same_estimate(e, ref, rtol=1e-12, sigma_rtol=1e-12)


@pytest.mark.parametrize("threads", ["1", "2"])
def test_a_read_error_midway_is_raised_as_before(five_minutes, threads, monkeypatch):
    """A piece with a NaN at 200 s: the same ValueError with or without the thread, and no
    producer thread is left running."""
    monkeypatch.setenv("NORTHFINDER_THREADS", threads)

    def pieces():
        for p in iter_chunks(five_minutes, 60.0):
            if p.t[0] > 190.0:
                w = p.omega_ib_b.copy()
                w[5, 1] = np.nan
                p = replace(p, omega_ib_b=w)
            yield p

    with pytest.raises(ValueError, match="log contains non-finite IMU samples"):
        run_kf(pieces(), NAVGRADE, augment=True)
    assert _no_producer_left()


def _write_mcap(path, log) -> None:
    from northfinder.graph.io import LogWriter

    with LogWriter(path, site=log.site, truth=log.truth) as w:
        w.write_imu(log.t, log.omega_ib_b, log.f_ib_b)
        w.write_encoder(log.t_encoder, log.theta_encoder)


def test_cli_validation_failure_midway_is_the_same_one_line(five_minutes, tmp_path, capsys,
                                                             monkeypatch):
    """An accelerometer switched to g units at 200 s, refused when its piece is checked (on the
    producer thread): the same single error line and exit 2 as on one thread, no JSON."""
    f = five_minutes.f_ib_b.copy()
    f[five_minutes.t >= 200.0] /= 9.80665
    p = tmp_path / "g.mcap"
    _write_mcap(p, replace(five_minutes, f_ib_b=f))
    out = tmp_path / "k.json"
    errs = []
    for threads in ("1", "2"):
        monkeypatch.setenv("NORTHFINDER_THREADS", threads)
        assert main(["kf", str(p), "--json", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("northfinder: error: accelerometer looks "
                                                   "like it is in g"), err
        errs.append(err[0])
    assert errs[0] == errs[1] and not out.exists()
    assert _no_producer_left()


def test_cli_bad_thread_count_is_one_line(five_minutes, tmp_path, capsys, monkeypatch):
    """NORTHFINDER_THREADS=two: one error line naming it, exit 2."""
    p = tmp_path / "x.mcap"
    _write_mcap(p, five_minutes)
    monkeypatch.setenv("NORTHFINDER_THREADS", "two")
    assert main(["kf", str(p), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "NORTHFINDER_THREADS" in err[0], err


def test_ctrl_c_during_the_overlapped_read_stops_both(five_minutes, tmp_path, capsys,
                                                      monkeypatch):
    """SIGINT to the main thread while the producer reads (the third piece): the CLI exits 130
    with its one 'interrupted' line and no JSON, and the producer stops at its next chunk
    instead of reading the rest of the log."""
    p = tmp_path / "x.mcap"
    _write_mcap(p, five_minutes)
    monkeypatch.setenv("NORTHFINDER_THREADS", "2")
    seen = []
    orig = F._checked

    def checked(pieces):
        for i, piece in enumerate(orig(pieces)):
            seen.append(threading.current_thread().name)
            if i == 2:
                signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
                time.sleep(0.5)       # the main thread takes the signal while we still read
            yield piece

    monkeypatch.setattr(F, "_checked", checked)
    out = tmp_path / "k.json"
    assert main(["kf", str(p), "--json", str(out)]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "interrupted" in err[0], err
    assert _no_producer_left() and not out.exists()
    assert set(seen) == {THREAD_NAME}
    assert len(seen) < 5, seen        # 5 pieces in all: it stopped before the end
