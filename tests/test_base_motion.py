"""The moving base (factors.base_motion): spline basis, Jacobians of every key, zero residual at a
simulated tilting base's truth, whitened residuals and the random-walk prior N(0, 1)."""
from __future__ import annotations

import math
from dataclasses import replace

import gtsam
import numpy as np
import pytest
from scipy import stats

from northfinder.factors import base_motion as bm
from northfinder.factors import so3
from northfinder.factors.attitude import Rx, Ry, Rz_batch
from northfinder.factors.axis_factor import axis_error
from northfinder.factors.earth import omega_ie_n
from northfinder.factors.encoder_factor import encoder_error, encoder_sigmas
from northfinder.factors.mount import mount_rotation
from northfinder.factors.units import ARCSEC, DEG
from northfinder.sim import Scenario, simulate
from northfinder.sim.installation import Installation
from northfinder.sim.scenario import EncoderModel
from northfinder.sim.simulator import instantaneous_truth
from tests.factor_check import check_callback
from tests.sim_cases import PROFILES, RHO, errors_all_on

KT0, KR, KM, KE = 1, 2, 3, 4
KC = (10, 11, 12, 13)
TILT_ONLY = bm.BaseMotion()
WITH_YAW = bm.BaseMotion(yaw_random_walk=3e-5)


def _layout() -> bm.KnotLayout:
    return bm.BaseMotion(knot_s=20.0).layout(3.0, 203.0)


# --- basis ----------------------------------------------------------------------------------

def test_basis_partition_of_unity():
    """The four weights at any time in the span are >= 0 and sum to 1, on consecutive indices."""
    L = _layout()
    t = np.concatenate([np.random.default_rng(0).uniform(L.t0, L.t_end, 500),
                        L.t0 + L.knot_s * np.arange(L.n_coef - 2)])
    idx, w = L.basis(t)
    assert np.all(w >= -1e-15)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-14)
    assert np.all(np.diff(idx, axis=1) == 1) and idx.min() == 0 and idx.max() == L.n_coef - 1
    for d in (1, 2):                      # derivatives of a partition of unity sum to 0
        np.testing.assert_allclose(L.basis(t, d)[1].sum(axis=1), 0.0, atol=1e-14)


def test_basis_is_c2_and_not_c3_at_knots():
    """Value, rate and acceleration of a random spline agree from both sides of every inner
    knot, while its third derivative jumps (so the comparison can fail)."""
    L = _layout()
    c = np.random.default_rng(1).normal(size=(L.n_coef, 2))
    for s in range(L.n_coef - 4):
        for d in (0, 1, 2):
            left = bm._weights(np.array(1.0), d) @ c[s:s + 4]
            right = bm._weights(np.array(0.0), d) @ c[s + 1:s + 5]
            np.testing.assert_allclose(left, right, atol=1e-13)
        jerk = np.array([-1.0, 3.0, -3.0, 1.0])
        assert np.abs(jerk @ c[s:s + 4] - jerk @ c[s + 1:s + 5]).max() > 1e-3


def test_basis_derivatives_match_differences():
    """The rate and acceleration weights equal central differences of the public basis in time."""
    L = _layout()
    c = np.random.default_rng(2).normal(size=(L.n_coef, 3))
    t = L.t0 + L.knot_s * (np.arange(L.n_coef - 3) + 0.37)
    dt = 1e-3
    f = [bm.tilt_at(t + k * dt, c, L) for k in (-1, 0, 1)]
    np.testing.assert_allclose(bm.tilt_at(t, c, L, 1), (f[2] - f[0]) / (2 * dt), atol=1e-8)
    np.testing.assert_allclose(bm.tilt_at(t, c, L, 2), (f[2] - 2 * f[1] + f[0]) / dt**2,
                               atol=1e-5)


def test_spline_reproduces_cubics():
    """Least-squares coefficients reproduce a cubic polynomial exactly (cubic B-spline
    precision), so the weights are those of a cubic B-spline."""
    L = _layout()
    t = np.linspace(L.t0, L.t_end, 400)
    x = (t - 100.0) / 50.0
    y = np.stack([1e-3 * (x**3 - 2 * x + 0.5), 2e-3 * x**2], axis=1)
    c = bm.fit_coefficients(t, y, L)
    ts = np.random.default_rng(3).uniform(L.t0, L.t_end, 300)
    xs = (ts - 100.0) / 50.0
    want = np.stack([1e-3 * (xs**3 - 2 * xs + 0.5), 2e-3 * xs**2, 0 * xs], axis=1)
    np.testing.assert_allclose(bm.tilt_at(ts, c, L), want, atol=1e-15)


def test_layout_and_local_support():
    """Coefficient count, first support index and support intervals agree with the weights:
    no coefficient below ``first_support(t)`` acts at or after ``t``."""
    m = bm.BaseMotion(knot_s=60.0)
    assert m.layout(0.0, 600.0).n_coef == 13 and m.layout(0.0, 601.0).n_coef == 14
    assert m.layout(5.0, 5.0).n_coef == 4
    L = m.layout(10.0, 1000.0)
    t = np.linspace(L.t0, L.t_end, 2001)
    idx, w = L.basis(t)
    dense = np.zeros((len(t), L.n_coef))
    np.put_along_axis(dense, idx, w, axis=1)
    for i in range(L.n_coef):
        lo, hi = L.support_interval(i)
        on = dense[:, i] > 0
        assert np.all((t[on] >= lo - 1e-9) & (t[on] <= hi + 1e-9))
        assert np.all(dense[(t > lo + 1e-6) & (t < hi - 1e-6), i] > 0)
    first = L.first_support(t)
    for k in range(0, len(t), 97):
        assert not np.any(dense[k:, :first[k]])
        window = L.active(t[k], t[min(k + 300, len(t) - 1)])
        used = np.flatnonzero(np.any(dense[k:k + 301] > 0, axis=0))
        assert set(used) <= set(window) and len(window) <= len(used) + 2
    with pytest.raises(ValueError, match="span"):
        L.basis(np.array([L.t_end + 1.0]))


def test_parameters_validate_and_convert_units():
    """BaseMotion refuses bad figures by name, and 1500 arcsec/sqrt(h) is 0.29 deg in 30 min."""
    m = bm.BaseMotion.from_datasheet(knot_s=30.0, tilt_random_walk_arcsec_per_sqrt_h=1500.0,
                                     gauge_sigma_arcsec=0.5)
    assert math.isclose(math.degrees(m.tilt_random_walk * math.sqrt(1800.0)), 0.2946, rel_tol=1e-3)
    assert math.isclose(m.gauge_sigma, 0.5 * ARCSEC) and m.dim == 2
    assert m.step_sigma.shape == (2,) and WITH_YAW.step_sigma.shape == (3,)
    for kw, word in (({"knot_s": 0.0}, "knot_s"), ({"tilt_random_walk": -1.0}, "tilt_random_walk"),
                     ({"yaw_random_walk": float("nan")}, "yaw_random_walk"),
                     ({"gauge_sigma": 0.0}, "gauge_sigma")):
        with pytest.raises(ValueError, match=word):
            bm.BaseMotion(**kw)
    with pytest.raises(ValueError, match="t_start <= t_end"):
        m.layout(10.0, 0.0)
    with pytest.raises(ValueError, match="shape"):
        bm.base_attitude(np.eye(3), np.zeros((3, 2)), [0.0], m.layout(0.0, 100.0))


# --- Jacobians --------------------------------------------------------------------------------

def _case(rng: np.random.Generator, dim: int, n: int = 4):
    """A random state whose residuals are up to ~1 rad (clear of Log's branch at pi)."""
    L = _layout()
    T0, c = so3.exp(rng.normal(size=3)), rng.normal(size=(L.n_coef, dim)) * 0.05
    t, theta = rng.uniform(L.t0, L.t_end, n), rng.uniform(-np.pi, np.pi, n)
    R = bm.base_attitude(T0, c, t, L) @ Rz_batch(theta) @ so3.exp(rng.normal(size=(n, 3)) * 0.4)
    return dict(T0=T0, coeffs=c, R=R, t=t, layout=L, theta=theta, m=rng.normal(size=2) * 0.01,
                enc=np.concatenate([rng.normal(size=4) * 1e-4, [2e-3]]),
                rate=rng.normal(size=n), accel=rng.normal(size=n))


_FUNCS = {
    "encoder": (lambda k, T0, c, R, m, enc, **kw: bm.moving_encoder_error(
        T0, c, R, k["theta"], k["t"], k["layout"], **kw), False, False),
    "mounted encoder": (lambda k, T0, c, R, m, enc, **kw: bm.moving_mounted_encoder_error(
        T0, c, R, k["theta"], k["t"], k["layout"], m, **kw), True, False),
    "encoder model": (lambda k, T0, c, R, m, enc, **kw: bm.moving_encoder_model_error(
        T0, c, R, k["theta"], k["rate"], k["accel"], k["t"], k["layout"], m, enc, **kw),
        True, True),
    "axis": (lambda k, T0, c, R, m, enc, **kw: bm.moving_axis_error(
        T0, c, R, k["t"], k["layout"], **kw), False, False),
    "mounted axis": (lambda k, T0, c, R, m, enc, **kw: bm.moving_mounted_axis_error(
        T0, c, R, k["t"], k["layout"], m, **kw), True, False),
}


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("name", list(_FUNCS))
def test_vectorised_jacobians_every_key(name, dim):
    """Each moving-base error function: D_err_T0, D_err_R, D_err_m, D_err_enc and D_err_c of
    every coefficient match central differences (right perturbations on the rotations)."""
    fn, mounted, model = _FUNCS[name]
    k = _case(np.random.default_rng(len(name) + dim), dim)
    args = dict(T0=k["T0"], c=k["coeffs"], R=k["R"], m=k["m"], enc=k["enc"])

    def ev(**over):
        return fn(k, **{**args, **over})

    out = ev(jacobians=True)
    e, D_T0, D_R = out[0], out[1], out[2]
    D_c, idx = out[-2], out[-1]
    np.testing.assert_allclose(e, ev(), atol=1e-15)
    h = 1e-6
    N, m_dim = e.shape

    def num(perturb, width):
        J = np.zeros((N, m_dim, width))
        for j in range(width):
            d = np.zeros(width)
            d[j] = h
            J[:, :, j] = (ev(**perturb(d)) - ev(**perturb(-d))) / (2 * h)
        return J

    np.testing.assert_allclose(D_T0, num(lambda d: {"T0": k["T0"] @ so3.exp(d)}, 3), atol=1e-7)
    for n in range(N):   # each R row acts on its own residual only
        def pert_R(d, n=n):
            R = k["R"].copy()
            R[n] = R[n] @ so3.exp(d)
            return {"R": R}
        np.testing.assert_allclose(D_R[n], num(pert_R, 3)[n], atol=1e-7)
    if mounted:
        np.testing.assert_allclose(out[3], num(lambda d: {"m": k["m"] + d}, 2), atol=1e-7)
    if model:
        np.testing.assert_allclose(out[4], num(lambda d: {"enc": k["enc"] + d}, 5), atol=1e-7)
    n_coef = k["coeffs"].shape[0]
    dense = num(lambda d: {"c": k["coeffs"] + d.reshape(n_coef, dim)}, n_coef * dim)
    dense = dense.reshape(N, m_dim, n_coef, dim)
    for n in range(N):
        want = np.zeros((m_dim, n_coef, dim))
        want[:, idx[n], :] = D_c[n]
        np.testing.assert_allclose(dense[n], want, atol=1e-7)


def test_zero_tilt_is_the_fixed_base():
    """With zero coefficients the moving-base residuals and T0 Jacobians are the fixed-base
    factor's own (the composition through T^T R changes nothing)."""
    k = _case(np.random.default_rng(7), 2)
    c0 = np.zeros_like(k["coeffs"])
    e, D_T0, D_R, *_ = bm.moving_encoder_error(k["T0"], c0, k["R"], k["theta"], k["t"],
                                               k["layout"], jacobians=True)
    e1, D_T1, D_R1 = encoder_error(k["T0"], k["R"], k["theta"], jacobians=True)
    for a, b in ((e, e1), (D_T0, D_T1), (D_R, D_R1)):
        np.testing.assert_allclose(a, b, atol=1e-12)
    ea, D_Ta, *_ = bm.moving_axis_error(k["T0"], c0, k["R"], k["t"], k["layout"], jacobians=True)
    eb, D_Tb, _ = axis_error(k["T0"], k["R"], jacobians=True)
    np.testing.assert_allclose(ea, eb, atol=1e-12)
    np.testing.assert_allclose(D_Ta, D_Tb, atol=1e-12)


def _values(k: dict, n: int, idx: np.ndarray) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(KT0, gtsam.Rot3(k["T0"]))
    v.insert(KR, gtsam.Rot3(k["R"][n]))
    for j, key in enumerate(KC):
        v.insert(key, k["coeffs"][idx[n, j]].copy())
    v.insert(KM, k["m"].copy())
    v.insert(KE, k["enc"].copy())
    return v


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("extra", [0, 1, 2])
def test_encoder_custom_factor_jacobians(extra, dim):
    """Moving encoder CustomFactor (plain, mounted, with encoder errors): every H has the right
    shape and matches central differences for every key; its error equals the vectorised one."""
    k = _case(np.random.default_rng(10 + extra + dim), dim)
    idx = k["layout"].basis(k["t"])[0]
    keys = (KT0, KR, *KC, KM, KE)[:6 + extra]
    vec = (bm.moving_encoder_error(k["T0"], k["coeffs"], k["R"], k["theta"], k["t"], k["layout"]),
           bm.moving_mounted_encoder_error(k["T0"], k["coeffs"], k["R"], k["theta"], k["t"],
                                           k["layout"], k["m"]),
           bm.moving_encoder_model_error(k["T0"], k["coeffs"], k["R"], k["theta"], k["rate"],
                                         k["accel"], k["t"], k["layout"], k["m"], k["enc"]))[extra]
    for n in range(len(k["t"])):
        f = bm.moving_encoder_callback(keys, k["theta"][n], k["t"][n], k["layout"],
                                       k["rate"][n], k["accel"][n])
        e, H, num = check_callback(f, list(keys), _values(k, n, idx), 3)
        np.testing.assert_allclose(e, vec[n], atol=1e-13)
        for a, b in zip(H, num, strict=True):
            np.testing.assert_allclose(a, b, atol=1e-7)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("extra", [0, 1])
def test_axis_custom_factor_jacobians(extra, dim):
    """Moving single-axis CustomFactor (plain, mounted): every H has the right shape and matches
    central differences for every key; its error equals the vectorised one."""
    k = _case(np.random.default_rng(20 + extra + dim), dim)
    idx = k["layout"].basis(k["t"])[0]
    keys = (KT0, KR, *KC, KM)[:6 + extra]
    vec = (bm.moving_axis_error(k["T0"], k["coeffs"], k["R"], k["t"], k["layout"]),
           bm.moving_mounted_axis_error(k["T0"], k["coeffs"], k["R"], k["t"], k["layout"],
                                        k["m"]))[extra]
    for n in range(len(k["t"])):
        f = bm.moving_axis_callback(keys, k["t"][n], k["layout"])
        e, H, num = check_callback(f, list(keys), _values(k, n, idx), 2)
        np.testing.assert_allclose(e, vec[n], atol=1e-13)
        for a, b in zip(H, num, strict=True):
            np.testing.assert_allclose(a, b, atol=1e-7)


def test_wrappers_refuse_wrong_key_counts():
    """A moving-base factor with the wrong number of keys is refused before GTSAM sees it."""
    L = _layout()
    with pytest.raises(ValueError, match="keys"):
        bm.make_moving_axis_factor((KT0, KR, *KC[:3]), 10.0, L, 1e-5)
    with pytest.raises(ValueError, match="rate"):
        bm.moving_encoder_callback((KT0, KR, *KC, KM, KE), 0.1, 10.0, L)


# --- the truth of a simulated tilting base ------------------------------------------------------

def _tilting_scenario(encoder: EncoderModel, duration_s: float = 240.0) -> Scenario:
    """Fast oscillation (60 deg/s peak), biases, arms, mount tilt and a base that tilts by a
    rate plus a 6-minute cycle (0.5 deg/h and 300 arcsec amplitude about x)."""
    inst = Installation.from_datasheet(mount_tilt_arcsec=(120.0, -60.0),
                                       base_tilt_rate_arcsec_per_h=(1800.0, -900.0),
                                       base_tilt_amplitude_arcsec=(300.0, 200.0),
                                       base_tilt_period_h=0.1)
    return Scenario(45 * DEG, 50.0, 30 * DEG, 0.5 * DEG, -0.3 * DEG,
                    PROFILES["oscillate"](duration_s), errors_all_on(), rate_hz=20.0,
                    encoder=encoder, installation=inst, seed=5, **RHO)


def _truth(sc: Scenario, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(delta (N, 3) with C_nt(t) = C_nt0 Exp(delta), C_nt(t), C_nb(t)) of the simulator's base
    drift D(t) = Rx(dx) Ry(dy), profile angle and mount (sim.installation's chain)."""
    (dx, _, _), (dy, _, _) = sc.installation.base_tilt(t)
    D = np.array([Rx(a) @ Ry(b) for a, b in zip(dx, dy, strict=True)])
    C_nt = sc.C_nt @ D
    theta = np.asarray(sc.profile.evaluate(t)[0], float)
    C_nb = C_nt @ Rz_batch(theta) @ sc.installation.C_rb
    return so3.log(D), C_nt, C_nb


def test_truth_attitude_turns_at_the_simulators_gyro_rate():
    """The truth C_nb(t) these tests compose (base drift, rotor angle, mount) turns at the
    simulator's own error-free gyro rate minus the earth rate, tilt rate included."""
    sc = _tilting_scenario(EncoderModel(resolution_rad=0.0, noise_rad=0.0))
    t = np.linspace(1.0, 230.0, 57)
    dt = 1e-4
    C_m, C_p = _truth(sc, t - dt)[2], _truth(sc, t + dt)[2]
    C_nb = _truth(sc, t)[2]
    W = so3.T(C_nb) @ (C_p - C_m) / (2 * dt)
    omega_nb_b = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1)
    om = instantaneous_truth(sc, t)[0]
    want = om - (so3.T(C_nb) @ omega_ie_n(sc.latitude_rad)[:, None])[..., 0]
    np.testing.assert_allclose(omega_nb_b, want, atol=1e-9)
    (dx_rate, _), (dy_rate, _) = [x[1:] for x in sc.installation.base_tilt(t)]
    assert np.abs(np.stack([dx_rate, dy_rate])).max() > 1e-5       # the tilt rate is in it


def test_zero_residual_at_truth_on_a_tilting_base():
    """Noise-free simulated log with a tilting base: at the truth (spline fitted to the
    simulator's tilt) the moving encoder and axis residuals are at the spline's approximation
    error (< 1e-9 rad), while the fixed-base factor misses by the tilt itself."""
    sc = _tilting_scenario(EncoderModel(resolution_rad=0.0, noise_rad=0.0))
    log = simulate(sc)
    t, theta = log.t_encoder, log.theta_encoder
    m = np.array(sc.installation.mount_tilt_rad)
    delta, C_nt, C_nb = _truth(sc, t)
    np.testing.assert_allclose(C_nt, sc.C_nt @ so3.exp(delta), atol=1e-14)
    for motion in (WITH_YAW, TILT_ONLY):
        motion = replace(motion, knot_s=4.0)
        L = motion.layout(t[0], t[-1])
        tf = np.linspace(t[0], t[-1], 20001)
        c = bm.fit_coefficients(tf, _truth(sc, tf)[0][:, :motion.dim], L)
        fit_err = np.abs(bm.tilt_at(t, c, L)[:, :motion.dim] - delta[:, :motion.dim]).max()
        assert fit_err < 1e-10
        np.testing.assert_allclose(bm.base_attitude(sc.C_nt, c, t, L)[::50],
                                   C_nt[::50], atol=1e-6 if motion.dim == 2 else 1e-10)
        e_enc = bm.moving_mounted_encoder_error(sc.C_nt, c, C_nb, theta, t, L, m)
        e_ax = bm.moving_mounted_axis_error(sc.C_nt, c, C_nb, t, L, m)
        unmodelled = 0.0 if motion.dim == 3 else np.abs(delta[:, 2]).max()  # dx dy / 2
        assert np.abs(e_enc).max() <= 1.01 * unmodelled + 4 * fit_err + 1e-12
        assert np.abs(e_ax).max() <= 4 * fit_err + 1e-12 + 2 * unmodelled * np.abs(m).max()
        if motion.dim == 3:
            assert np.abs(e_enc).max() < 1e-9 and np.abs(e_ax).max() < 1e-9
    fixed = encoder_error(sc.C_nt @ mount_rotation(m), C_nb, theta)   # base held at t = 0
    assert np.abs(fixed).max() > 100 * ARCSEC


def _chi2_checks(z: np.ndarray, name: str) -> None:
    n = z.size
    assert abs(z.mean()) < 4.0 / math.sqrt(n), f"{name}: mean {z.mean():.4f} over {n}"
    assert abs(z.var() - 1.0) < 4.0 * math.sqrt(2.0 / n), f"{name}: var {z.var():.4f} over {n}"
    chi2 = float(z @ z)
    assert min(stats.chi2.cdf(chi2, n), stats.chi2.sf(chi2, n)) > 1e-3, \
        f"{name}: chi2/dof {chi2 / n:.4f} over {n}"


def test_whitened_residuals_are_standard_normal_on_noisy_data():
    """Noisy encoder (the simulator's noise) and attitudes tilted with the factors' own sigma:
    the moving encoder and axis CustomFactors' whitened residuals have mean 0, variance 1 and a
    chi-square inside its two-sided 0.1 % band, per component."""
    enc = EncoderModel(resolution_rad=0.0, noise_rad=3.0 * ARCSEC, rate_hz=5.0)
    sc = _tilting_scenario(enc, duration_s=400.0)
    log = simulate(sc)
    t, theta = log.t_encoder, log.theta_encoder
    m = np.array(sc.installation.mount_tilt_rad)
    delta, _, C_nb = _truth(sc, t)
    motion = replace(WITH_YAW, knot_s=4.0)
    L = motion.layout(t[0], t[-1])
    tf = np.linspace(t[0], t[-1], 20001)
    c = bm.fit_coefficients(tf, _truth(sc, tf)[0], L)
    sigma_tilt = 5.0 * ARCSEC
    rng = np.random.default_rng(11)
    n_xy = np.concatenate([rng.normal(size=(len(t), 2)) * sigma_tilt, np.zeros((len(t), 1))], 1)
    R = C_nb @ so3.exp(n_xy)
    sig = encoder_sigmas(enc.noise_rad, enc.resolution_rad, sigma_tilt)
    idx = L.basis(t)[0]
    z_enc, z_ax = [], []
    for n in range(len(t)):
        v = gtsam.Values()
        v.insert(KT0, gtsam.Rot3(sc.C_nt))
        v.insert(KR, gtsam.Rot3(R[n]))
        for j, key in enumerate(KC):
            v.insert(key, c[idx[n, j]].copy())
        v.insert(KM, m.copy())
        keys = (KT0, KR, *KC, KM)
        z_enc.append(bm.make_moving_encoder_factor(keys, theta[n], t[n], L, sig).whitenedError(v))
        z_ax.append(bm.make_moving_axis_factor(keys, t[n], L, sigma_tilt).whitenedError(v))
    z_enc, z_ax = np.array(z_enc), np.array(z_ax)
    for i, name in enumerate(("encoder tilt x", "encoder tilt y", "encoder angle")):
        _chi2_checks(z_enc[:, i], name)
    for i in range(2):
        _chi2_checks(z_ax[:, i], f"axis {i}")
    # the same data on the fixed base are far off: the statistics above can fail
    fixed = encoder_error(sc.C_nt @ mount_rotation(m), R, theta) / sig
    assert np.abs(fixed[:, :2]).max() > 10.0


# --- the prior ----------------------------------------------------------------------------------

@pytest.mark.parametrize("motion", [TILT_ONLY, WITH_YAW], ids=["tilt", "tilt+yaw"])
def test_prior_whitened_residuals_of_a_random_walk(motion):
    """Coefficients sampled at the knots from a fine simulated random walk of the model's
    density (gauge set with its own sigma) give whitened prior residuals N(0, 1); the GTSAM
    prior factors give the same residuals and their information matrix is the rows'."""
    rng = np.random.default_rng(5)
    n_coef, sub = 3000, 20
    dt = motion.knot_s / sub
    q = np.sqrt(motion.step_sigma**2 / motion.knot_s)
    walk = np.cumsum(rng.normal(size=(n_coef * sub, motion.dim)) * q * math.sqrt(dt), axis=0)
    c = walk[::sub]
    c = c - (c[0] + 4 * c[1] + c[2]) / 6 + rng.normal(size=motion.dim) * motion.gauge_sigma
    z = bm.tilt_prior_whitened(c, motion)
    _chi2_checks(z[:-motion.dim], "random-walk steps")
    assert np.abs(z[-motion.dim:]).max() < 4.0
    # a random walk twice as fast is refused by the same check (it can fail)
    with pytest.raises(AssertionError):
        _chi2_checks(bm.tilt_prior_whitened(2 * (c - c[0]), motion)[:-motion.dim], "2x walk")
    keys = list(range(100, 100 + 8))
    v = gtsam.Values()
    for i, key in enumerate(keys):
        v.insert(key, c[i].copy())
    graph = gtsam.NonlinearFactorGraph()
    for f in bm.make_tilt_prior_factors(keys, motion):
        graph.add(f)
    z8 = np.concatenate([graph.at(i).whitenedError(v) for i in range(graph.size())])
    ref = bm.tilt_prior_whitened(c[:8], motion)
    np.testing.assert_allclose(z8, ref, rtol=1e-9, atol=1e-9)
    lin = graph.linearize(v)
    ordering = gtsam.Ordering()
    for key in keys:
        ordering.push_back(key)
    info = lin.hessian(ordering)[0]
    np.testing.assert_allclose(info, bm.tilt_prior_information(8, motion), rtol=1e-9)
    assert np.linalg.matrix_rank(bm.tilt_prior_information(8, motion)) == 8 * motion.dim
