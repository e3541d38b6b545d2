"""The lever shift (factors.lever_shift, graph.lever): the blocks' lever terms follow the z scale
and the extended gyro terms without re-linearising, in closed form and in the batch."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from northfinder.factors.imu_noise import NAVGRADE
from northfinder.factors.lever_arm import arm_jacobian, lever_matrix
from northfinder.factors.lever_shift import COLS_PER_PARAM, compressed_shift, shift_moments
from northfinder.factors.preintegration import _corrected_alpha, extended_rates
from northfinder.factors.units import ARCSEC, DPH, PPM, UG
from northfinder.graph import batch
from northfinder.graph.model import ModelOptions
from northfinder.sim import ImuErrors
from tests.sim_cases import scenario


def _lever_data(raw_w, raw_a, s, x, geom):
    """Per-sample ``[A(K) | k(K)]`` (..., 3, 5) at the gyro model ``(s, x)``: the blocks' lever
    reading as functions of the raw rates (the reference the moments are checked against)."""
    shp = raw_w.shape
    w = (extended_rates(raw_w.reshape(-1, 3), np.zeros(3), s, x) if x is not None else
         raw_w.reshape(-1, 3) / np.array([1.0, 1.0, 1.0 + s])).reshape(shp)
    a = _corrected_alpha(raw_a, w, s, x)
    Km = lever_matrix(w, a)
    z_x, z_y, (ex, ey, zz) = geom
    out = np.empty(shp[:-1] + (3, COLS_PER_PARAM))
    out[..., :4] = arm_jacobian(Km)
    out[..., 0, 4] = Km[..., 0, 2] * z_x
    out[..., 1, 4] = Km[..., 1, 2] * z_y
    out[..., 2, 4] = Km[..., 2, 0] * ex + Km[..., 2, 1] * ey + Km[..., 2, 2] * zz
    return out, w, a


@pytest.mark.parametrize("extended", [False, True])
def test_moments_are_the_lever_readings_derivatives(extended: bool) -> None:
    """``B`` equals ``H_w^T w dV/dtheta`` by central differences of the lever reading through the
    gyro model (scale, z-sensitivity, asymmetry) to 1e-7 relative."""
    rng = np.random.default_rng(5)
    Kb, Mb, n = 3, 7, 6
    raw_w = rng.normal(size=(Kb, Mb, 3)) * 0.3
    raw_w[..., 2] += 0.5
    raw_a = rng.normal(size=(Kb, Mb, 3)) * 0.2
    s = 3e-5
    x = np.array([2e-4, -1e-4, 4e-5]) if extended else None
    geom = (0.004, -0.003, (0.002, -0.001, 0.005))
    H_w = rng.normal(size=(Kb, Mb, 3, n))
    wgt = rng.uniform(0.5, 2.0, size=(Kb, Mb))
    _, w, a = _lever_data(raw_w, raw_a, s, x, geom)
    B = shift_moments(w, a, s, x, H_w, wgt, geom[0], geom[1], geom[2])
    theta = np.array([s, *x]) if extended else np.array([s])
    eps = 1e-4
    ref = np.empty_like(B)
    for j in range(len(theta)):
        tp, tm = theta.copy(), theta.copy()
        tp[j] += eps
        tm[j] -= eps
        Vp = _lever_data(raw_w, raw_a, tp[0], tp[1:] if extended else None, geom)[0]
        Vm = _lever_data(raw_w, raw_a, tm[0], tm[1:] if extended else None, geom)[0]
        dV = (Vp - Vm) / (2 * eps) * wgt[..., None, None]
        ref[..., COLS_PER_PARAM * j:COLS_PER_PARAM * (j + 1)] = np.einsum("kmrn,kmrc->knc",
                                                                           H_w, dV)
    np.testing.assert_allclose(B, ref, rtol=0, atol=1e-7 * np.abs(ref).max())


def test_shift_solves_the_row_space() -> None:
    """``dc`` satisfies ``R_u^T dc = -B v`` on a rank-deficient triangle (to 1e-10 relative)."""
    rng = np.random.default_rng(1)
    A = rng.normal(size=(2, 30, 8))
    A[:, :, 5] = A[:, :, 2] + A[:, :, 3]          # one dependent column per block
    R_u = np.linalg.qr(A, mode="r")
    B = np.swapaxes(A, 1, 2) @ rng.normal(size=(2, 30, 2 * COLS_PER_PARAM))
    d, p = np.array([1e-5, -2e-5]), np.array([0.03, 0.02, 0.01, -0.008])
    from northfinder.factors.lever_shift import shift_vector

    dc = compressed_shift(B, R_u, d, p)
    lhs = np.einsum("kji,kj->ki", R_u, dc)
    rhs = -(B @ shift_vector(d, p))
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-10 * np.abs(rhs).max())


#: installed terms small enough for the blocks to stay at their first linearisation
#: (below batch.RELIN_MISALIGN / RELIN_SCALE), large enough for their lever terms to matter
SMALL_Z_SENS = (2.0 * ARCSEC, -1.5 * ARCSEC)
SMALL_ASYM = 8 * PPM


def _small_installed(encoder: bool = True):
    from northfinder.sim import simulate
    from northfinder.sim.sensor_errors import SensorErrors

    G = np.zeros((3, 3))
    G[0, 2], G[1, 2] = SMALL_Z_SENS
    imu = ImuErrors(NAVGRADE, np.array([1.0, -2.0, 0.5]) * 0.01 * DPH,
                    np.array([50.0, -40.0, 30.0]) * UG, 25e-6)
    sc = replace(scenario("reciprocate", 180.0, imu, seed=6, encoder=encoder),
                 sensor=SensorErrors(gyro_matrix_error=G, gyro_z_asymmetry=SMALL_ASYM))
    return simulate(sc)


def _estimate(log, opts, *, forced: int | None = None, shifts: bool = True, once: bool = False):
    orig = batch._moved, batch.MAX_SHIFTS
    try:
        if forced is not None:
            batch._moved = lambda *a, **k: True
        if once:
            batch._moved = lambda *a, **k: False
        if not shifts:
            batch.MAX_SHIFTS = 0
        sol = batch.solve(log, NAVGRADE, opts, lat_rad=log.latitude_rad,
                          max_outer=forced or 4)
    finally:
        batch._moved, batch.MAX_SHIFTS = orig
    return sol, batch.estimate_from_solution(log, NAVGRADE, opts, sol, log.latitude_rad, 0.0, "t")


def test_shift_reaches_the_relinearised_answer() -> None:
    """Extended model, 180 s log with 2" z-sensitivity and 8 ppm asymmetry: the default run
    equals three forced re-linearisations within 1e-3 sigma in every parameter, one
    linearisation with the lever shift within 5e-3 (measured 2e-3: the preintegration's
    second-order remainder at the 5e-5 rad the estimate moved), and one linearisation without
    the shift is more than ten times further off (measured 0.05 sigma of accel_bias_z)."""
    log = _small_installed()
    opts = ModelOptions(instrument_model="extended")
    _, ref = _estimate(log, opts, forced=3)
    _, est = _estimate(log, opts)
    _, one = _estimate(log, opts, once=True)
    _, bare = _estimate(log, opts, once=True, shifts=False)
    d, d_one, d_bare = (np.max(np.abs(e.values - ref.values) / ref.sigmas)
                        for e in (est, one, bare))
    assert d < 1e-3, d
    assert d_one < 5e-3, d_one
    assert d_bare > 10.0 * d_one, (d_bare, d_one)


@pytest.mark.parametrize("case", ["extended", "no_encoder"])
def test_prepass_start_reaches_the_relinearised_answer(case: str, monkeypatch) -> None:
    """A log long enough for the pre-pass (here 60 s of a 180 s log, the sizes scaled down):
    the pre-pass runs once, the whole log then takes one linearisation, and the answer equals
    three forced re-linearisations from the coarse start within 1e-3 sigma (extended model with
    2" z-sensitivity; basic model without an encoder, its z scale from zero)."""
    log = _small_installed(encoder=case != "no_encoder")
    opts = ModelOptions(instrument_model="extended" if case == "extended" else "basic")
    _, ref = _estimate(log, opts, forced=3)
    calls = []
    real = batch._prepass

    def counted(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(batch, "PREPASS_S", 60.0)
    monkeypatch.setattr(batch, "_prepass", counted)
    sol, est = _estimate(log, opts)
    assert len(calls) == 1 and sol.outer == 1
    d = np.max(np.abs(est.values - ref.values) / ref.sigmas)
    assert d < 1e-3, d


def test_prepass_skipped_where_the_encoder_starts_later(monkeypatch) -> None:
    """An encoder that starts after the pre-pass's span (here 80 s into a 180 s log, the
    pre-pass scaled to 60 s): the batch starts as without a pre-pass, with the same answer."""
    log = _small_installed()
    late = log.t_encoder >= 80.0
    log = replace(log, t_encoder=log.t_encoder[late], theta_encoder=log.theta_encoder[late])
    opts = ModelOptions(instrument_model="extended")
    monkeypatch.setattr(batch, "PREPASS_MIN_RATIO", 1e9)
    _, ref = _estimate(log, opts)
    monkeypatch.setattr(batch, "PREPASS_S", 60.0)
    monkeypatch.setattr(batch, "PREPASS_MIN_RATIO", 2.5)
    _, est = _estimate(log, opts)
    np.testing.assert_array_equal(est.values, ref.values)
    np.testing.assert_array_equal(est.sigmas, ref.sigmas)
