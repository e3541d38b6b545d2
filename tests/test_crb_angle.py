"""The free-table-angle Cramer-Rao bound (benchmarks.crb_angle) for logs without an encoder."""
from __future__ import annotations

import numpy as np
import pytest

from northfinder.benchmarks import crb as CRB
from northfinder.benchmarks import crb_angle as CA
from northfinder.benchmarks import real_instruments as RI
from northfinder.factors.units import PPM
from northfinder.graph.batch import smooth_batch
from northfinder.graph.model import ModelOptions
from northfinder.sim import simulate


def test_bspline_sums_to_one_and_its_derivatives_are_its_slopes():
    """The cubic B-spline's shifts sum to 1 (their derivatives to 0), B(0) = 2/3, B(1) = 1/6,
    it is 0 from |u| = 2 on, and dB, ddB equal central differences of B and dB."""
    u = np.linspace(-3.0, 3.0, 1201)
    B, dB, ddB = zip(*(CA.bspline3(u - j) for j in range(-5, 6)), strict=True)
    assert np.sum(B, axis=0)[200:1001] == pytest.approx(1.0, abs=1e-14)
    assert np.sum(dB, axis=0)[200:1001] == pytest.approx(0.0, abs=1e-13)
    assert CA.bspline3(np.array([0.0, 1.0, -1.0]))[0] == pytest.approx([2 / 3, 1 / 6, 1 / 6])
    assert np.all(np.array(CA.bspline3(np.array([2.0, -2.0, 2.5, -7.0]))) == 0.0)
    h, u = 1e-6, u + 1.3e-3          # away from the knots, where ddB has its kinks
    b0, d0, dd0 = CA.bspline3(u)
    bp, dp, _ = CA.bspline3(u + h)
    bm, dm, _ = CA.bspline3(u - h)
    assert (bp - bm) / (2 * h) == pytest.approx(d0, abs=1e-8)
    assert (dp - dm) / (2 * h) == pytest.approx(dd0, abs=1e-6)


def test_spline_angle_rate_and_acceleration_are_consistent():
    """spline_angle's rate and acceleration are the time derivatives of its angle and rate."""
    rng = np.random.default_rng(3)
    c = rng.normal(size=9)
    t = np.linspace(0.01, 6.9, 400)
    h, knot_s = 1e-6, 0.8
    th, w, al = CA.spline_angle(t, knot_s, -1, c)
    thp, wp, _ = CA.spline_angle(t + h, knot_s, -1, c)
    thm, wm, _ = CA.spline_angle(t - h, knot_s, -1, c)
    assert (thp - thm) / (2 * h) == pytest.approx(w, abs=1e-7)
    assert (wp - wm) / (2 * h) == pytest.approx(al, abs=1e-5)


def test_constraint_basis_keeps_the_angle_at_the_first_sample():
    """Every direction of the constrained knot basis leaves theta(0) unchanged, and the basis
    has full column rank (one constraint only)."""
    j = CA.knot_indices(12.0, 1.0)
    N = CA.constraint_basis(j)
    assert N.shape == (len(j), len(j) - 1)
    for col in N.T:
        assert abs(CA.spline_angle(np.array([0.0]), 1.0, int(j[0]), col)[0][0]) < 1e-15
    assert np.linalg.matrix_rank(N) == len(j) - 1


def test_knot_columns_equal_single_knot_simulations():
    """The stride trick (knots STRIDE apart perturbed in one simulation) gives each knot the
    column a simulation of that knot alone gives, and that column is zero outside its range."""
    sc, noise = RI.make_scenario("reciprocating", 0, 8.0, 1.0, False)
    x0 = CRB.param_vector(sc, "extended")
    knot_s, block = 1.0, 4

    def outputs(s):
        return CRB._outputs(s, x0, block)

    kc = CA.knot_columns(sc, outputs, knot_s, block / sc.rate_hz, np.ones(6))
    for i in (0, 3, 7):
        c = np.zeros(len(kc.j))
        c[i] = CA.KNOT_STEP
        yp, _ = outputs(CA.with_angle_spline(sc, knot_s, int(kc.j[0]), c))
        ym, _ = outputs(CA.with_angle_spline(sc, knot_s, int(kc.j[0]), -c))
        D = (yp - ym) / (2 * CA.KNOT_STEP)
        assert np.abs(D[kc.lo[i]:kc.hi[i]]).max() > 1e-3
        assert np.allclose(kc.cols[i], D[kc.lo[i]:kc.hi[i]], rtol=1e-6, atol=1e-9)
        outside = np.ones(len(D), bool)
        outside[kc.lo[i]:kc.hi[i]] = False
        assert np.abs(D[outside]).max() < 1e-9


def test_free_angle_bound_refuses_modes_too_and_knots_below_a_block():
    """theta_knot_s and theta_modes are alternatives; knots closer than a block are refused."""
    sc, noise = RI.make_scenario("reciprocating", 0, 5.0, 1.0, False)
    with pytest.raises(ValueError, match="alternatives"):
        CRB.crb(sc, noise, theta_modes=2, theta_knot_s=1.0)
    with pytest.raises(ValueError, match="exceed one block"):
        CRB.crb(sc, noise, block=100, theta_knot_s=0.25)


def test_no_encoder_bound_is_the_extended_estimators_sigma():
    """Without an encoder the benchmark's bound (table angle a free function) equals fg-ext's
    heading sigma to 1 % on a 2-min reciprocating log (measured 173.5" vs 173.6"; the slow
    angle modes gave 161.9", 7 % below), and so does the asymmetry's (the term that needs the
    fast angle freedom) to 3 %: the bound's Fisher matrix and the estimator's information model
    the same thing."""
    sc, noise = RI.make_scenario("reciprocating", 0, 120.0, 1.0, False)
    est = smooth_batch(simulate(sc), noise, ModelOptions(instrument_model="extended"))
    bound = RI.crb_task("reciprocating", 120.0, 1.0, encoder=False)
    assert bound["heading_ext"] == pytest.approx(est.sigmas[0], rel=0.01)
    a_est = est.extra["instrument"]["gyro_z_scale_asymmetry"]["sigma"]
    a_crb = bound["sigma_ext"]["gyro_z_scale_asymmetry"]
    assert a_crb == pytest.approx(a_est, rel=0.03)
    assert 20 * PPM < a_crb < 90 * PPM      # far from both its 100 ppm prior and ~2 ppm
