"""Reliability of the streaming window next to the batch: the same misfit check and notes, and a
Ctrl-C anywhere in the stream (between pieces or inside an update) returns the estimate of
the last completed update, flagged as interrupted."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from northfinder.factors.imu_noise import NAVGRADE
from northfinder.graph.batch import smooth_batch
from northfinder.graph.misfit import MAX_CHI2_PER_DOF
from northfinder.graph.model import ModelOptions
from northfinder.graph.results import heading_error
from northfinder.graph.window import iter_chunks, smooth_window
from northfinder.sim import ImuErrors
from tests.sim_cases import simulate_case


@pytest.fixture(scope="module")
def case():
    """A 200 s navigation-grade reciprocating log with its scenario."""
    return simulate_case("reciprocate", 200.0, ImuErrors.preset("navgrade", seed=61), seed=61)


def _drop_imu(log, t0, t1):
    keep = (log.t < t0) | (log.t > t1)
    return replace(log, t=log.t[keep], omega_ib_b=log.omega_ib_b[keep], f_ib_b=log.f_ib_b[keep])


def test_window_misfit_matches_the_batch_on_a_clean_log(case):
    """On a clean log the window's chi2/dof is the batch's to 2 % and neither adds a note."""
    _, log = case
    b = smooth_batch(log, NAVGRADE)
    w = smooth_window(iter_chunks(log, 60.0), NAVGRADE, window_s=60.0).estimate
    assert w.extra["chi2_per_dof"] == pytest.approx(b.extra["chi2_per_dof"], rel=0.02)
    assert w.extra["stationary"] and b.extra["stationary"]
    assert not any("not to be trusted" in n for n in w.notes + b.notes)


def test_window_notes_a_misfit_like_the_batch(case):
    """A swaying base (0.01 m/s^2 at 1/60 Hz on the x accelerometer): window and batch both
    report the misfit with the same note text."""
    _, log = case
    f = log.f_ib_b.copy()
    f[:, 0] += 0.01 * np.sin(2 * np.pi * log.t / 60.0)
    bad = replace(log, f_ib_b=f)
    b = smooth_batch(bad, NAVGRADE)
    w = smooth_window(iter_chunks(bad, 60.0), NAVGRADE, window_s=60.0).estimate
    for est in (b, w):
        assert est.extra["chi2_per_dof"] > MAX_CHI2_PER_DOF and not est.extra["stationary"]
    note = [n for n in b.notes if "not to be trusted" in n]
    assert note and [n.split("(chi2")[0] for n in w.notes if "not to be trusted" in n] == \
        [n.split("(chi2")[0] for n in note]


@pytest.mark.parametrize("encoder", [True, False])
def test_imu_gap_restarts_the_keyframe_chain(encoder):
    """A 15 s IMU gap (84-138 deg off before): no factor spans it, the chain restarts with the
    constants kept; the batch lands within 0.2 sigma of its gap-free answer, the window within
    0.1 sigma of the batch and within 3 sigma of the truth, with no misfit note (without an
    encoder LM places the restarted chain)."""
    sc, log = simulate_case("reciprocate", 200.0, ImuErrors.preset("navgrade", seed=61),
                           seed=61, encoder=encoder)
    bad = _drop_imu(log, 100.0, 115.0)
    basic = ModelOptions(instrument_model="basic")
    clean, b = smooth_batch(log, NAVGRADE, basic), smooth_batch(bad, NAVGRADE, basic)
    w = smooth_window(iter_chunks(bad, 60.0), NAVGRADE, basic, window_s=60.0).estimate
    assert abs(b.values[0] - clean.values[0]) < 0.2 * clean.sigmas[0]
    assert b.extra["stationary"] and not any("not to be trusted" in n for n in b.notes)
    assert w.extra["stationary"] and not any("not to be trusted" in n for n in w.notes)
    assert w.extra["chi2_per_dof"] < 1.3
    assert abs(w.values[0] - b.values[0]) < 0.1 * b.sigmas[0]
    assert abs(heading_error(w.values[0], sc.heading_rad)) < 3.0 * w.sigmas[0]


def _check_interrupted(r, t_max):
    est = r.estimate
    assert est.extra["interrupted"] and np.all(np.isfinite(est.values))
    assert np.all(np.isfinite(est.sigmas)) and est.sigmas[0] > 0
    assert est.duration_s <= t_max and "interrupted" in est.notes[-1]
    assert len(r.series["t_s"]) and r.series["t_s"][-1] <= est.duration_s + 1e-9


@pytest.mark.parametrize("n_pieces", [8, 13, 19])
def test_ctrl_c_between_pieces(case, n_pieces):
    """KeyboardInterrupt from the stream after N pieces of 10 s: an estimate, flagged."""
    _, log = case

    def pieces():
        for i, p in enumerate(iter_chunks(log, 10.0)):
            if i == n_pieces:
                raise KeyboardInterrupt
            yield p

    _check_interrupted(smooth_window(pieces(), NAVGRADE, window_s=30.0), 10.0 * n_pieces)


@pytest.mark.parametrize("after_calls", [0, 2, 5])
def test_ctrl_c_inside_an_update(case, monkeypatch, after_calls):
    """KeyboardInterrupt raised inside the window's linearisation of the fourth update (the window
    already holds its new keyframes): the estimate of the last completed update is returned,
    flagged, with finite sigmas."""
    import northfinder.graph.fixed_lag as FL

    _, log = case
    real, state = FL.linearize_stack, {"updates": 0, "calls": 0}
    real_add = FL.FixedLagWindow.add

    def add(self, *a, **k):
        state["updates"] += 1
        return real_add(self, *a, **k)

    def lin(*a, **k):
        if state["updates"] >= 4:
            state["calls"] += 1
            if state["calls"] == after_calls + 1:
                raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(FL.FixedLagWindow, "add", add)
    monkeypatch.setattr(FL, "linearize_stack", lin)
    r = smooth_window(iter_chunks(log, 10.0), NAVGRADE, window_s=30.0)
    assert state["calls"] > after_calls   # the interrupt came from inside the fourth update
    _check_interrupted(r, 60.0)


def test_ctrl_c_before_the_first_update_propagates(case):
    """Nothing completed yet: the KeyboardInterrupt reaches the caller (the CLI exits 130)."""
    _, log = case

    def pieces():
        yield from iter_chunks(log.slice_time(0.0, 61.0), 10.0)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        smooth_window(pieces(), NAVGRADE, window_s=30.0, update_s=200.0)


def _drop_encoder(log, t0, t1):
    keep = (log.t_encoder < t0) | (log.t_encoder > t1)
    return replace(log, t_encoder=log.t_encoder[keep], theta_encoder=log.theta_encoder[keep])


@pytest.mark.parametrize("t0, t1", [(100.0, 130.0), (-1.0, 40.0), (150.0, 1e9)],
                         ids=["encoder-gap", "late-encoder", "encoder-stops"])
def test_encoder_gaps_batch_and_window_agree_and_cover_the_truth(case, t0, t1):
    """A 30 s encoder gap, an encoder starting 40 s late or stopping 50 s early: no encoder
    factor is interpolated across the missing part, so batch and window agree (to a tenth of a
    sigma), fit (chi2/dof < 1.5) and are within 4 sigma of the true heading (they were 20-140
    deg off)."""
    sc, log = case
    bad = _drop_encoder(log, t0, t1)
    b = smooth_batch(bad, NAVGRADE)
    w = smooth_window(iter_chunks(bad, 60.0), NAVGRADE, window_s=60.0).estimate
    for est in (b, w):
        err = (est.values[0] - sc.heading_rad + np.pi) % (2 * np.pi) - np.pi
        assert abs(err) < 4.0 * est.sigmas[0]
        assert est.extra["chi2_per_dof"] < 1.5 and est.heading_of == "base"
    assert abs(w.values[0] - b.values[0]) < 0.1 * b.sigmas[0]


def test_encoder_covered_rule():
    """Encoder readings only on a stamp or between stamps at most 6.5 periods apart."""
    from northfinder.factors.imu_log import ImuLog
    from northfinder.graph.model import encoder_covered

    te = np.concatenate([np.arange(0.0, 1.0, 0.01), np.arange(1.05, 2.0, 0.01),
                         np.arange(3.0, 4.0, 0.01)])
    log = ImuLog(te, np.zeros((len(te), 3)), np.zeros((len(te), 3)), te, np.zeros(len(te)))
    q = np.array([-0.01, 0.0, 0.5, 1.02, 2.5, 3.985, 4.2])
    assert encoder_covered(log, q).tolist() == [False, True, True, True, False, True, False]


def _encoder_from(log, t0):
    keep = log.t_encoder >= t0
    return replace(log, t_encoder=log.t_encoder[keep], theta_encoder=log.theta_encoder[keep])


@pytest.mark.parametrize("streamed", [True, False])
def test_encoder_starting_after_the_window_start_is_refused(case, streamed):
    """An encoder starting at 80 s, after the start the window decides encoder or not from (the
    first 60 s, read in 10 s slices): the window refuses with one line pointing to the batch,
    which uses the encoder (base heading within 3 sigma of the truth), instead of silently
    reporting the IMU's heading at t0."""
    from northfinder.graph.errors import NorthfinderError

    sc, log = case
    late = _encoder_from(log, 80.0)
    b = smooth_batch(late, NAVGRADE)
    assert b.heading_of == "base"
    assert abs(heading_error(b.values[0], sc.heading_rad)) < 3.0 * b.sigmas[0]
    with pytest.raises(NorthfinderError) as err:
        smooth_window(iter_chunks(late, 10.0) if streamed else late, NAVGRADE, window_s=60.0)
    msg = str(err.value)
    assert "\n" not in msg and "encoder starts at 80.0 s" in msg and "drop --window" in msg


@pytest.mark.parametrize(("t_encoder", "slice_s"), [(30.0, 10.0), (80.0, 60.0)])
def test_encoder_starting_inside_the_window_start_is_used_like_the_batch(case, t_encoder,
                                                                           slice_s):
    """An encoder starting inside the start the window reads before deciding (30 s of 60 s in
    10 s slices; 80 s in 60 s slices, whose first two make the start): window and batch both
    report the base heading, within 0.1 sigma of each other."""
    _, log = case
    late = _encoder_from(log, t_encoder)
    b = smooth_batch(late, NAVGRADE)
    w = smooth_window(iter_chunks(late, slice_s), NAVGRADE, window_s=60.0).estimate
    assert w.heading_of == b.heading_of == "base"
    assert abs(w.values[0] - b.values[0]) < 0.1 * b.sigmas[0]


def test_cli_window_refuses_a_late_encoder(tmp_path, capsys):
    """``smooth --window 60`` on a file whose encoder starts at 130 s (the reader's 60 s pieces:
    after the first two, the start): exit 2 and one ``northfinder: error:`` line;
    ``--no-encoder`` runs it."""
    from northfinder.graph.cli.main import main
    from northfinder.graph.io import LogWriter, read_log

    src, dst = tmp_path / "a.mcap", tmp_path / "late.mcap"
    assert main(["simulate", "-o", str(src), "--duration", "200", "--quiet", "--seed",
                 "3"]) == 0
    log = _encoder_from(read_log(src), 130.0)
    with LogWriter(dst, site=log.site) as w:
        w.write_imu(log.t, log.omega_ib_b, log.f_ib_b)
        w.write_encoder(log.t_encoder, log.theta_encoder)
    capsys.readouterr()
    assert main(["smooth", str(dst), "--window", "60", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("northfinder: error: the encoder starts at 130.0")
    assert main(["smooth", str(dst), "--window", "60", "--quiet", "--no-encoder"]) == 0


def test_iter_chunks_equals_slice_time():
    """iter_chunks (bisection) gives exactly the pieces slice_time gives, encoder included."""
    import math

    from northfinder.graph.window import iter_chunks
    from northfinder.sim import ImuErrors
    from tests.sim_cases import simulate_case

    _, log = simulate_case("reciprocate", 45.0, ImuErrors.preset("navgrade", seed=1), seed=1)
    t0 = float(log.t[0])
    n = int(math.ceil((float(log.t[-1]) - t0) / 7.0 + 1e-9)) + 1
    ref = [p for p in (log.slice_time(t0 + i * 7.0, t0 + (i + 1) * 7.0) for i in range(n)) if p.n]
    got = list(iter_chunks(log, 7.0))
    assert len(got) == len(ref) > 5
    for a, b in zip(got, ref, strict=True):
        for name in ("t", "omega_ib_b", "f_ib_b", "t_encoder", "theta_encoder"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
