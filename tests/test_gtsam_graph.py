"""graph.gtsam_graph as the oracle of the bulk path: the GTSAM graph of a problem has the bulk
path's error and linear system, GTSAM's own Levenberg-Marquardt finds the batch's solution, and
the Schur complement of GTSAM's Hessian is the bulk information."""
from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest

from northfinder.factors import so3
from northfinder.factors.base_motion import BaseMotion
from northfinder.factors.imu_noise import NAVGRADE
from northfinder.factors.preintegration import keyframe_indices
from northfinder.graph import keys as K
from northfinder.graph import linearize as lz
from northfinder.graph import parameters as P
from northfinder.graph.batch import constant_blocks, initial_values, solve
from northfinder.graph.calibration import ArmCalibration
from northfinder.graph.coarse import inertial_alignment
from northfinder.graph.gtsam_graph import to_gtsam
from northfinder.graph.information import covariance_of_information, solution_information
from northfinder.graph.model import (
    Linearization,
    ModelOptions,
    base_motion_of,
    bias_segments,
    build_graph,
    calibration_information,
    prior_information,
    tilt_rows,
)
from northfinder.sim import ImuErrors, simulate
from northfinder.sim.installation import Installation
from tests.sim_cases import scenario

CALIB = ArmCalibration(0.030, 0.030, np.array([0.010, -0.008]), 1e-5,
                       covariance=np.diag([1e-8, 2e-8, 1e-8, 1e-8, 1e-10]))

#: name -> (options, encoder, IMU gap, shock on the base); the default options have the
#: moving base (factors.base_motion), ``fixed_*`` hold the base fixed, ``tilting*`` run on a base
#: that tilts
FIXED = ModelOptions(instrument_model="basic", base_motion=None)
CASES = {
    "basic": (ModelOptions(instrument_model="basic"), True, False, False),
    "fixed_base": (FIXED, True, False, False),
    "fixed_base_no_encoder": (FIXED, False, False, False),
    "tilting": (ModelOptions(instrument_model="basic", base_motion=BaseMotion(knot_s=15.0)),
                True, False, False),
    "tilting_no_encoder": (ModelOptions(instrument_model="basic",
                                        base_motion=BaseMotion(knot_s=15.0)), False, False, False),
    "tilting_extended": (ModelOptions(instrument_model="extended",
                                      base_motion=BaseMotion(knot_s=15.0)), True, False, False),
    "extended": (ModelOptions(instrument_model="extended"), True, False, False),
    "no_encoder": (ModelOptions(instrument_model="basic"), False, False, False),
    "extended_no_encoder": (ModelOptions(instrument_model="extended"), False, False, False),
    "robust_shock": (ModelOptions(robust_k=1.5, instrument_model="basic"), True, False, True),
    "bias_segments": (ModelOptions(bias_segment_s=20.0, instrument_model="basic"), True, False, False),
    "imu_gap": (ModelOptions(instrument_model="basic"), True, True, False),
    "imu_gap_no_encoder": (ModelOptions(instrument_model="basic"), False, True, False),
    "calib_prior": (ModelOptions(calib=CALIB, instrument_model="basic"), True, False, False),
    "robust_shock_fixed_base": (ModelOptions(robust_k=1.5, instrument_model="basic"), True,
                                False, True),
    "imu_gap_no_encoder_fixed_base": (FIXED, False, True, False),
}


def _log(encoder: bool, gap: bool, shock: bool, duration: float = 60.0, tilt: bool = False):
    sc = scenario("reciprocate", duration, ImuErrors.preset("navgrade", seed=5), seed=5,
                  encoder=encoder)
    if tilt:
        sc = replace(sc, installation=TILTING)
    log = simulate(sc)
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


#: a base that tilts 0.5 and -0.25 deg/h plus a 6-minute cycle of 100 / 60 arcsec
TILTING = Installation.from_datasheet(base_tilt_rate_arcsec_per_h=(1800.0, -900.0),
                                      base_tilt_amplitude_arcsec=(100.0, 60.0),
                                      base_tilt_period_h=0.1)


def _tilt_shape(log, kf, opts) -> tuple[int, int]:
    """(coefficients, components) of the moving base of ``opts`` on ``log`` ((0, 2): fixed)."""
    tl = tilt_rows(log.t[kf], base_motion_of(NAVGRADE, opts))
    return (0, 2) if tl is None else (tl.n_coef, tl.dim)


def _tangent_columns(lay: lz.Layout, values: gtsam.Values) -> np.ndarray:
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
def test_linear_system_and_error_equal_gtsams(case):
    """At a perturbed point the bulk error equals the GTSAM graph's ``error`` and the bulk dense
    Hessian and gradient (keyframes ungrouped and grouped by 3) equal GTSAM's
    ``graph.linearize(values)`` to round-off (1e-12 of the largest entry); with the shock the
    Huber loss is active on some block."""
    opts, encoder, gap, shock = CASES[case]
    sc, log = _log(encoder, gap, shock, tilt=case.startswith("tilting"))
    kf = keyframe_indices(log.t, opts.keyframe_s)
    n_seg = int(bias_segments(log.t, kf, opts)[-1]) + 1
    v0, R_kf = initial_values(log, kf, np.eye(3), encoder, sc.latitude_rad, n_seg,
                              opts.extended, None, *_tilt_shape(log, kf, opts))
    lin = Linearization(np.zeros(3), 0.0, R_kf, np.zeros(3) if opts.extended else None)
    built = build_graph(log, NAVGRADE, opts, kf, lin, lat_rad=sc.latitude_rad)
    lay = lz.Layout.of(built.stack)
    rng = np.random.default_rng(1)
    x = lz.GraphState.from_values(v0, lay).retract(rng.normal(size=(lay.n_kf, 3)) * 1e-4,
                                                    rng.normal(size=lay.dim) * 1e-5)
    graph, values = to_gtsam(built.stack, x)
    assert lz.error(built.stack, x, lay) == pytest.approx(graph.error(values), rel=1e-12)
    H_ref, g_ref = graph.linearize(values).hessian()
    p = _tangent_columns(lay, values)
    for group in (1, 3):    # per keyframe, and 3 keyframes per variable (the last one short)
        H, g = lz.linearize(built.stack, x, lz.Layout.of(built.stack, group)).hessian()
        assert H.shape == H_ref.shape
        np.testing.assert_allclose(H[np.ix_(p, p)], H_ref, rtol=0,
                                   atol=1e-12 * np.abs(H_ref).max())
        np.testing.assert_allclose(g[p], g_ref, rtol=0, atol=1e-12 * np.abs(g_ref).max())
    if shock:
        acc = lz.accel_rows(built.stack, x, lay, False)
        d = np.linalg.norm(acc.e, axis=-1)
        assert acc.huber is not None and np.any(d > acc.huber)


def _parameter_offset(a: lz.GraphState, b: lz.GraphState, lay: lz.Layout, encoder: bool,
                      blocks: tuple[tuple[int, slice], ...]) -> np.ndarray:
    """``b - a`` on the parameter vector (attitude as the right tangent of ``T`` or ``R(0)``)."""
    out = np.zeros(max(sl.stop for _, sl in blocks))
    Ra, Rb = (a.T, b.T) if encoder else (a.R[0], b.R[0])
    out[P.ATTITUDE] = so3.log(Ra.T @ Rb)
    for key, sl in blocks:
        cols = lay.columns(key)
        out[sl] = b.get(cols) - a.get(cols)
    return out


@pytest.mark.parametrize("case", ["basic", "extended", "no_encoder", "robust_shock_fixed_base",
                                  "bias_segments", "imu_gap_no_encoder_fixed_base",
                                  "calib_prior", "fixed_base", "tilting", "tilting_no_encoder"])
def test_gtsam_levenberg_marquardt_finds_the_batch_solution(case):
    """GTSAM's LevenbergMarquardtOptimizer on the batch's final graph (graph.gtsam_graph), from
    the coarse start, converges to the batch's solution with the same error (1e-9 relative;
    measured 1e-13): attitude and every constant within 3e-6 sigma of the batch's covariance
    (measured 3e-11 to 4e-10 sigma on the basic model, 1.2e-6 on the extended model's encoder
    latency, a direction so flat that the error resolves ~1e-6 sigma), 3e-5 sigma with the
    Huber loss active (measured 1.2e-5 on the z scale: its reweighted steps converge linearly,
    and both solvers stop on the same error to 6e-14). With the moving base, GTSAM's LM from
    the coarse start stops in a worse local minimum on the shocked log and cannot leave the
    start across the IMU gap without an encoder: those two cases run on the fixed base."""
    opts, encoder, gap, shock = CASES[case]
    sc, log = _log(encoder, gap, shock, tilt=case.startswith("tilting"))
    sol = solve(log, NAVGRADE, opts, lat_rad=sc.latitude_rad)
    stack, lay = sol.built.stack, lz.Layout.of(sol.built.stack)
    kf = sol.built.kf
    n_seg = int(bias_segments(log.t, kf, opts)[-1]) + 1
    C0 = inertial_alignment(log, lat_rad=sc.latitude_rad)
    v0, _ = initial_values(log, kf, C0, encoder, sc.latitude_rad, n_seg, opts.extended, None,
                           *_tilt_shape(log, kf, opts))
    graph, _ = to_gtsam(stack, sol.state)
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(1e-14)
    params.setMaxIterations(200)
    result = gtsam.LevenbergMarquardtOptimizer(graph, v0, params).optimize()
    x = lz.GraphState.from_values(result, lay)
    blocks = constant_blocks(opts)
    full, _ = solution_information(stack, sol.state, encoder, blocks,
                                   prior_information(NAVGRADE, opts))
    sigma = np.sqrt(np.diag(covariance_of_information(full)))
    d = _parameter_offset(sol.state, x, lay, encoder, blocks)
    assert np.max(np.abs(d) / sigma) < (3e-5 if shock else 3e-6)
    assert graph.error(result) == pytest.approx(sol.error, rel=1e-9)


def _schur(H: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Dense Schur complement of ``H`` on the columns ``keep`` (the rest eliminated)."""
    elim = np.setdiff1d(np.arange(len(H)), keep)
    H_ee = H[np.ix_(elim, elim)]
    H_ek = H[np.ix_(elim, keep)]
    return H[np.ix_(keep, keep)] - H_ek.T @ np.linalg.solve(H_ee, H_ek)


@pytest.mark.parametrize("case", ["basic", "no_encoder", "extended", "calib_prior",
                                  "bias_segments", "fixed_base", "tilting",
                                  "tilting_no_encoder"])
def test_information_is_the_schur_complement_of_gtsams_hessian(case):
    """The bulk information at the batch's solution (one QR elimination; data = full less the
    weak priors' information) equals the dense Schur complement of GTSAM's Hessian of the same
    graph with and without its priors (plus the calibration file's information), Jacobi-scaled
    to 1e-8; the covariances' diagonals to 2e-7 relative (measured up to 4.9e-8: the dense
    reference solves the normal equations, which square the condition number QR keeps)."""
    opts, encoder, gap, shock = CASES[case]
    sc, log = _log(encoder, gap, shock, tilt=case.startswith("tilting"))
    sol = solve(log, NAVGRADE, opts, lat_rad=sc.latitude_rad)
    stack, lay = sol.built.stack, lz.Layout.of(sol.built.stack)
    blocks = constant_blocks(opts)
    full, data = solution_information(stack, sol.state, encoder, blocks,
                                      prior_information(NAVGRADE, opts))
    n = max(sl.stop for _, sl in blocks)
    refs = []
    for with_priors in (True, False):
        graph, values = to_gtsam(stack, sol.state, with_priors)
        H, _ = graph.linearize(values).hessian()
        cols = _tangent_columns(lay, values)          # GTSAM's column -> bulk column
        where = {int(c): i for i, c in enumerate(cols)}
        att = np.arange(3) if encoder else lay.dim + np.arange(3)
        mine = [(att, P.ATTITUDE)] + [(np.arange(lay.columns(k).start, lay.columns(k).stop), sl)
                                      for k, sl in blocks]
        keep = np.array([where[int(c)] for cs, _ in mine for c in cs])
        ref = np.zeros((n, n))
        dst = np.concatenate([np.arange(sl.start, sl.stop) for _, sl in mine])
        ref[np.ix_(dst, dst)] = _schur(H, keep)
        refs.append(ref)
    full_ref, data_ref = refs[0], refs[1] + calibration_information(opts)
    d = np.sqrt(np.diag(full_ref))
    scale = np.outer(d, d)
    for got, ref in ((full, full_ref), (data, data_ref)):
        assert np.max(np.abs(got - ref) / scale) < 1e-8
    P_got, P_ref = covariance_of_information(full), covariance_of_information(full_ref)
    np.testing.assert_allclose(np.diag(P_got), np.diag(P_ref), rtol=2e-7, atol=0)
