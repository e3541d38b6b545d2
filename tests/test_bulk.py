"""The bulk linearisation (graph.bulk) against the per-factor CustomFactor graph it replaces:
the same linear system and error at a perturbed point, the same batch answer, and one
elimination's covariances equal to the two eliminations'."""
from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest

from northfinder.factors.imu_noise import NAVGRADE
from northfinder.factors.preintegration import keyframe_indices
from northfinder.graph import bulk
from northfinder.graph import keys as K
from northfinder.graph.batch import (
    constant_blocks,
    covariance_of_information,
    data_information,
    initial_values,
    schur_information,
    smooth_batch,
    solution_information,
    solve,
)
from northfinder.graph.calibration import ArmCalibration
from northfinder.graph.model import (
    Linearization,
    ModelOptions,
    bias_segments,
    build_graph,
    calibration_information,
)
from northfinder.sim import ImuErrors
from tests.sim_cases import simulate_case

CALIB = ArmCalibration(0.030, 0.030, np.array([0.010, -0.008]), 1e-5,
                       covariance=np.diag([1e-8, 2e-8, 1e-8, 1e-8, 1e-10]))

#: name -> (options, encoder, IMU gap, shock on the base)
CASES = {
    "basic": (ModelOptions(), True, False, False),
    "extended": (ModelOptions(instrument_model="extended"), True, False, False),
    "no_encoder": (ModelOptions(), False, False, False),
    "extended_no_encoder": (ModelOptions(instrument_model="extended"), False, False, False),
    "robust_shock": (ModelOptions(robust_k=1.5), True, False, True),
    "bias_segments": (ModelOptions(bias_segment_s=20.0), True, False, False),
    "imu_gap": (ModelOptions(), True, True, False),
    "imu_gap_no_encoder": (ModelOptions(), False, True, False),
    "calib_prior": (ModelOptions(calib=CALIB), True, False, False),
}


def _log(encoder: bool, gap: bool, shock: bool, duration: float = 60.0):
    sc, log = simulate_case("reciprocate", duration, ImuErrors.preset("navgrade", seed=5),
                            seed=5, encoder=encoder)
    if shock:   # 2 s of 20 Hz base vibration, 0.5 m/s^2: the Huber loss caps those blocks
        m = (log.t > 30.0) & (log.t < 32.0)
        f = log.f_ib_b.copy()
        f[m, :2] += 0.5 * np.sin(2 * np.pi * 20 * log.t[m])[:, None]
        log = replace(log, f_ib_b=f)
    if gap:     # 6 s without IMU samples
        keep = (log.t < 20.0) | (log.t > 26.0)
        log = replace(log, t=log.t[keep], omega_ib_b=log.omega_ib_b[keep],
                      f_ib_b=log.f_ib_b[keep])
    return sc, log


def _tangent_columns(lay: bulk.Layout, values: gtsam.Values) -> np.ndarray:
    """For GTSAM's dense Hessian of ``values``' keys (ordered by key), the bulk columns."""
    cols: list[int] = []
    for key in sorted(values.keys()):
        if key == K.T:
            cols += [0, 1, 2]
        elif gtsam.Symbol(key).chr() == ord("r"):
            o = lay.dim + 3 * int(gtsam.Symbol(key).index())
            cols += [o, o + 1, o + 2]
        else:
            sl = lay.columns(key)
            cols += list(range(sl.start, sl.stop))
    return np.array(cols)


@pytest.mark.parametrize("case", sorted(CASES))
def test_linear_system_and_error_equal_the_custom_factor_graphs(case):
    """At a perturbed point the bulk error equals graph.error and the bulk dense Hessian and
    gradient (keyframes ungrouped and grouped by 3) equal the CustomFactor graph's
    linearisation to round-off (1e-12 of the largest entry); with the shock the Huber loss is
    active on some block."""
    opts, encoder, gap, shock = CASES[case]
    sc, log = _log(encoder, gap, shock)
    kf = keyframe_indices(log.t, opts.keyframe_s)
    n_seg = int(bias_segments(log.t, kf, opts)[-1]) + 1
    v0, R_kf = initial_values(log, kf, np.eye(3), encoder, sc.latitude_rad, n_seg,
                              opts.extended)
    lin = Linearization(np.zeros(3), 0.0, R_kf, np.zeros(3) if opts.extended else None)
    built = build_graph(log, NAVGRADE, opts, kf, lin, lat_rad=sc.latitude_rad)
    lay = bulk.Layout.of(built.stack)
    rng = np.random.default_rng(1)
    x = bulk.BulkState.from_values(v0, lay).retract(rng.normal(size=(lay.n_kf, 3)) * 1e-4,
                                                    rng.normal(size=lay.dim) * 1e-5)
    values = x.to_values(lay)
    graph = built.graph
    assert bulk.error(built.stack, x, lay) == pytest.approx(graph.error(values), rel=1e-12)
    H_ref, g_ref = graph.linearize(values).hessian()
    p = _tangent_columns(lay, values)
    for group in (1, 3):    # per keyframe, and 3 keyframes per variable (the last one short)
        H, g = bulk.linearize(built.stack, x, bulk.Layout.of(built.stack, group)).hessian()
        assert H.shape == H_ref.shape
        np.testing.assert_allclose(H[np.ix_(p, p)], H_ref, rtol=0,
                                   atol=1e-12 * np.abs(H_ref).max())
        np.testing.assert_allclose(g[p], g_ref, rtol=0, atol=1e-12 * np.abs(g_ref).max())
    if shock:
        acc = bulk.accel_rows(built.stack, x, lay, False)
        d = np.linalg.norm(acc.e, axis=-1)
        assert acc.huber is not None and np.any(d > acc.huber)


def _vector(est):
    return np.concatenate([est.values, est.sigmas])


@pytest.mark.parametrize("case", sorted(CASES))
def test_smooth_batch_same_answer_both_paths(case):
    """smooth_batch via the bulk path and via the CustomFactor graph: every sigma equal to
    1e-8 relative (measured: 2e-9 on the no-encoder log with a gap, whose weak yaw gauge makes
    it the worst conditioned, 1e-12 elsewhere); heading, attitude, arms, biases and scale
    within 1e-6 sigma (what LM's
    stopping rule leaves free when round-off differs: measured 1.5e-7 sigma on the no-encoder
    log with a gap, 1.5e-8 without the gap, below 1e-9 with an encoder); the same verdict,
    notes and iteration count."""
    opts, encoder, gap, shock = CASES[case]
    sc, log = _log(encoder, gap, shock)
    a = smooth_batch(log, NAVGRADE, opts, lat_rad=sc.latitude_rad)
    b = smooth_batch(log, NAVGRADE, opts, lat_rad=sc.latitude_rad, bulk=False)
    np.testing.assert_allclose(a.sigmas, b.sigmas, rtol=1e-8, atol=0)
    held = b.sigmas > 0
    assert np.all(np.abs(a.values - b.values)[held] < 1e-6 * b.sigmas[held])
    assert np.all(a.values[~held] == b.values[~held])
    assert a.observable == b.observable and a.notes == b.notes
    assert a.extra["iterations"] == b.extra["iterations"]
    assert a.extra["chi2_per_dof"] == pytest.approx(b.extra["chi2_per_dof"], rel=1e-9)
    if "instrument" in b.extra:
        for n, item in b.extra["instrument"].items():
            assert a.extra["instrument"][n]["sigma"] == pytest.approx(item["sigma"], rel=1e-9)


@pytest.mark.parametrize("case", ["basic", "no_encoder", "extended", "calib_prior",
                                  "bias_segments"])
def test_one_elimination_equals_two(case):
    """Full information and data information from one elimination of the bulk system (data =
    full - prior information) equal the two QR eliminations of the CustomFactor graphs (with
    and without priors) at the same solution: Jacobi-scaled by the full information's diagonal,
    to 1e-9; the covariances' diagonals to 1e-9 relative."""
    opts, encoder, gap, shock = CASES[case]
    sc, log = _log(encoder, gap, shock)
    sol = solve(log, NAVGRADE, opts, lat_rad=sc.latitude_rad)
    att = K.T if encoder else K.R(0)
    blocks = constant_blocks(opts)
    full, data = solution_information(sol, NAVGRADE, opts, att, blocks)
    no_priors = replace(sol.built, stack=replace(sol.built.stack, priors=None), _graph=None)
    full_ref = schur_information(sol.graph, sol.values, att, blocks)
    data_ref = (data_information(replace(sol, built=no_priors), att, blocks)
                + calibration_information(opts))
    d = np.sqrt(np.diag(full_ref))
    scale = np.outer(d, d)
    for got, ref in ((full, full_ref), (data, data_ref)):
        assert np.max(np.abs(got - ref) / scale) < 1e-9
    P, P_ref = covariance_of_information(full), covariance_of_information(full_ref)
    np.testing.assert_allclose(np.diag(P), np.diag(P_ref), rtol=1e-9, atol=0)


@pytest.mark.parametrize("case", ["extended", "no_encoder", "imu_gap"])
def test_lm_early_stop_same_answer_fewer_solves(case, monkeypatch):
    """LM's stop on a rejected step that predicts no decrease above tolerance
    (graph.lm.nothing_to_gain) gives the same values as the old lambda cascade to 1e12 within
    1e-5 sigma (a step the cascade still accepts is inside LM's tolerance; measured 1.6e-6,
    1.5e-8, 1.3e-11 sigma) and sigmas to 1e-8, with fewer trial errors where a step is
    rejected (these 60-s cases: 31 -> 11, 22 -> 5; the gap case, whose runs after the lever
    shift (graph.lever) start at their minimum, 12 -> 12; 10 min: 23 -> 4 extended, 12 -> 4
    basic)."""
    from northfinder.graph import lm

    opts, encoder, gap, shock = CASES[case]
    sc, log = _log(encoder, gap, shock)
    calls: list[float] = []
    real_error = bulk.error

    def counted(*args, **kw):
        calls.append(0.0)
        return real_error(*args, **kw)

    monkeypatch.setattr(lm.bulk, "error", counted)
    new = smooth_batch(log, NAVGRADE, opts, lat_rad=sc.latitude_rad)
    n_new = len(calls)
    monkeypatch.setattr(lm, "nothing_to_gain", lambda *a: False)
    calls.clear()
    old = smooth_batch(log, NAVGRADE, opts, lat_rad=sc.latitude_rad)
    assert n_new < len(calls) if case != "imu_gap" else n_new <= len(calls)
    np.testing.assert_allclose(new.sigmas, old.sigmas, rtol=1e-8, atol=0)
    held = old.sigmas > 0
    assert np.all(np.abs(new.values - old.values)[held] <= 1e-5 * old.sigmas[held])
    assert new.extra["iterations"] == old.extra["iterations"]
