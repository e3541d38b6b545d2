"""Truth simulator: physics checks against closed forms, the paper, quadrature and an independent peer."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import quad, quad_vec

from northfinder.factors.attitude import Rz
from northfinder.factors.earth import OMEGA_IE, g_n, omega_ie_n
from northfinder.factors.imu_noise import NAVGRADE, ImuNoise
from northfinder.factors.units import ARCSEC, DEG, MG
from northfinder.sim.imu_model import ImuErrors
from northfinder.sim.profiles import (
    concat,
    constant_rate,
    dwell,
    indexed,
    oscillate,
    reciprocate,
    with_vibration,
)
from northfinder.sim.scenario import EncoderModel, Scenario
from northfinder.sim.simulator import instantaneous_truth, simulate, simulate_chunks

LAT = 45.0 * DEG
IDEAL = ImuErrors.preset("ideal")


def _scenario(profile, *, imu=IDEAL, pitch=0.5 * DEG, roll=-0.3 * DEG, rate=200.0, **kw):
    kw.setdefault("r1_m", 0.03)
    kw.setdefault("r2_m", 0.025)
    kw.setdefault("outer_arm_m", (0.01, -0.008))
    return Scenario.with_arms(LAT, 50.0, 30.0 * DEG, pitch, roll, profile, imu, rate_hz=rate, **kw)


def _f1(x: float) -> float:
    return quad(lambda t: x * math.sin(t) * math.sin(x * math.sin(t)), 0.0, math.pi / 2,
                epsabs=1e-15, epsrel=1e-13)[0]


def test_stationary_readings_are_earth_rate_and_gravity():
    """At rest every sample is C_bn omega_ie_n and C_bn(-g_n), whatever the arms (to 1e-9 rel)."""
    sc = _scenario(dwell(5.0))
    log = simulate(sc)
    C_bn = sc.C_nt.T
    om = C_bn @ omega_ie_n(LAT)
    f = C_bn @ -g_n(LAT, 50.0)
    assert np.max(np.abs(log.omega_ib_b - om)) < 1e-9 * OMEGA_IE
    assert np.max(np.abs(log.f_ib_b - f)) < 1e-9 * 9.8
    assert log.interval_mean and log.n == 1001 and log.t[-1] == 5.0


def test_full_turn_integrates_to_two_pi():
    """Interval-mean z rates of a 360 deg move sum to 2 pi plus the vertical earth rate."""
    prof = indexed(2 * math.pi, 5.0, 2.0, 9.0, pattern="forward")
    sc = _scenario(prof, pitch=0.0, roll=0.0, encoder=EncoderModel(noise_rad=0.0))
    log = simulate(sc)
    dt = 1.0 / sc.rate_hz
    total = np.sum(log.omega_ib_b[1:, 2]) * dt
    assert abs(total - OMEGA_IE * math.sin(LAT) * 9.0 - 2 * math.pi) < 1e-11
    assert abs(log.theta_encoder[-1] - 2 * math.pi) <= 0.5 * ARCSEC + 1e-12


def test_proof_mass_on_radius_reads_centripetal():
    """x proof mass at radius r, constant rate w: f_x = -r w^2 - 2 Omega_z w r (Coriolis), f_y = 0."""
    w, r = 30.0 * DEG, 0.05
    sc = Scenario(LAT, 50.0, 0.3, 0.0, 0.0, constant_rate(w, 10.0, ramp_s=2.0), IDEAL,
                  rho_x_b=(r, 0.0, 0.0))
    log = simulate(sc)
    late = log.t > 2.5
    om_z = OMEGA_IE * math.sin(LAT)
    assert np.max(np.abs(log.f_ib_b[late, 0] - (-r * w * w - 2 * om_z * w * r))) < 1e-12
    assert np.max(np.abs(log.f_ib_b[late, 1])) < 1e-12
    # the Coriolis part is kept: the reading is NOT the bare -r w^2 (0.27 ug off)
    assert np.min(np.abs(log.f_ib_b[late, 0] + r * w * w)) > 2e-6


@pytest.mark.parametrize("amp_deg,freq_hz,r", [(0.1, 50.0, 0.10), (0.05, 50.0, 0.10),
                                               (0.2, 25.0, 0.05), (0.1, 10.0, 0.02)])
def test_paper_eq18_oscillation_constant_bias(amp_deg, freq_hz, r):
    """theta = A sin(W t) gives the constant bias -W^2 A^2 r / 2 on f_x (paper eq. 18)."""
    A, W = amp_deg * DEG, 2 * math.pi * freq_hz
    sc = Scenario(LAT, 50.0, 0.3, 0.0, 0.0, oscillate(A, freq_hz, 1.0), IDEAL, rate_hz=2000.0,
                  rho_x_b=(r, 0.0, 0.0), encoder=None)
    log = simulate(sc)
    g = -g_n(LAT, 50.0)[2]
    bias = np.mean(log.f_ib_b[1:, 0])  # samples 1..N-1 cover [0, 1 s]: whole periods
    expected = -W * W * A * A * r / 2
    assert abs(bias - expected) < 1e-9 * abs(expected)
    assert abs(np.mean(log.f_ib_b[1:, 2]) - g) < 1e-12
    if (amp_deg, freq_hz, r) == (0.1, 50.0, 0.10):
        assert abs(-bias / MG - 1.50) < 0.05  # the paper's 1.50 mg example


@pytest.mark.parametrize("outer", [(0.0, 0.0), (0.04, -0.03)])
def test_paper_eq9_13_velocity_increment_independent_of_centre(outer):
    """Over one period of phi0 sin(W t), dv_x = -4 r1 W f1(phi0, 0, pi/2), dv_y likewise with r2."""
    phi0, freq = 10.0 * DEG, 2.0
    W, T = 2 * math.pi * freq, 1.0 / freq
    r1, r2 = 0.06, 0.035
    sc = Scenario.with_arms(LAT, 50.0, 0.3, 0.5 * DEG, -0.3 * DEG, oscillate(phi0, freq, 2.0),
                            IDEAL, r1_m=r1, r2_m=r2, outer_arm_m=outer)
    x, wq = np.polynomial.legendre.leggauss(200)
    t0 = 0.3
    t = t0 + 0.5 * T * (x + 1.0)
    _, f = instantaneous_truth(sc, t)
    theta = sc.profile.evaluate(t)[0]
    C_bn = np.einsum("nji,jk->nik", np.array([Rz(a) for a in theta]), sc.C_nt.T)
    f_kin = f - C_bn @ -g_n(LAT, 50.0)  # minus the gravity part
    f_t = np.einsum("nij,nj->ni", np.array([Rz(a) for a in theta]), f_kin)
    dv = 0.5 * T * (wq @ f_t)
    F1 = _f1(phi0)
    assert abs(dv[0] - (-4 * r1 * W * F1)) < 1e-5 * 4 * r1 * W * F1
    assert abs(dv[1] - (-4 * r2 * W * F1)) < 1e-5 * 4 * r2 * W * F1
    # the exact f1 matters: the small-angle value phi0^2 pi / 4 is off by far more
    assert abs(dv[0] + r1 * W * math.pi * phi0**2) > 1e-3 * abs(dv[0])


def _fine_mean(sc, k):
    """Reference interval mean of sample k by adaptive quadrature, split at breakpoints."""
    lo, hi = (k - 1) / sc.rate_hz, k / sc.rate_hz
    bps = sc.profile.breakpoints()
    pts = [b for b in bps if lo < b < hi]

    def fun(t):
        om, f = instantaneous_truth(sc, np.array([t]))
        return np.concatenate((om[0], f[0]))

    val, _ = quad_vec(fun, lo, hi, epsabs=1e-15, epsrel=1e-14, points=pts or None, limit=500)
    return val / (hi - lo)


def test_interval_means_match_fine_quadrature_through_transitions_and_vibration():
    """Interval means agree with adaptive quadrature to 1e-6 of the navgrade per-sample noise."""
    base = concat(dwell(1.0013), reciprocate(30 * DEG, 0.05, 2.2, ramp_s=0.5),
                  indexed(90 * DEG, 0.5, 0.3, 2.0))
    prof = with_vibration(base, 0.1 * DEG, 50.0)
    sc = _scenario(prof, wobble_rad=2e-4, wobble_phase_rad=0.4)
    log = simulate(sc)
    bps = prof.breakpoints()
    ks = sorted({int(math.ceil(b * sc.rate_hz)) for b in bps if 0 < b < prof.duration_s}
                | {3, 77, 150, 333, 501, 777})
    assert any(abs(b * 200 - round(b * 200)) > 1e-6 for b in bps)  # some joins fall inside
    dt = 1.0 / sc.rate_hz
    # required: 1e-3 of the per-sample noise (8e-9 rad/s, 1.4e-6 m/s^2); checked 1000x tighter
    tol_g = 1e-6 * NAVGRADE.gyro_sigma(dt)
    tol_a = 1e-6 * NAVGRADE.accel_sigma(dt)
    assert tol_g < 1e-11 and tol_a < 1.5e-9
    for k in ks:
        ref = _fine_mean(sc, k)
        assert np.max(np.abs(log.omega_ib_b[k] - ref[:3])) < tol_g, k
        assert np.max(np.abs(log.f_ib_b[k] - ref[3:])) < tol_a, k


def test_instantaneous_samples_are_the_truth_at_the_stamps():
    """instantaneous=True returns the error-free truth at t_k, which differs from interval means."""
    sc = _scenario(with_vibration(constant_rate(30 * DEG, 3.0, 1.0), 0.1 * DEG, 50.0))
    inst = simulate(sc, instantaneous=True)
    om, f = instantaneous_truth(sc, inst.t)
    assert not inst.interval_mean
    assert np.array_equal(inst.omega_ib_b, om) and np.array_equal(inst.f_ib_b, f)
    mean = simulate(sc)
    assert np.max(np.abs(mean.omega_ib_b[:, 2] - om[:, 2])) > 1e-3


def test_chunks_concatenate_to_the_whole_log_for_any_chunk_size():
    """Chunked generation (any chunk size, noise blocks crossed) equals simulate() bit for bit."""
    imu = ImuErrors.preset("tactical", seed=3)
    sc = _scenario(reciprocate(30 * DEG, 1, 180.0), imu=imu, seed=11,
                   encoder=EncoderModel(rate_hz=37.0))
    whole = simulate(sc)
    assert whole.n > 32768  # crosses a noise block
    for chunk_s in (7.3, 100.0):
        ch = list(simulate_chunks(sc, chunk_s=chunk_s))
        assert np.array_equal(np.concatenate([c.omega_ib_b for c in ch]), whole.omega_ib_b)
        assert np.array_equal(np.concatenate([c.f_ib_b for c in ch]), whole.f_ib_b)
        assert np.array_equal(np.concatenate([c.t_encoder for c in ch]), whole.t_encoder)
        assert np.array_equal(np.concatenate([c.theta_encoder for c in ch]), whole.theta_encoder)
    assert np.allclose(np.diff(whole.t_encoder), 1 / 37.0)
    assert whole.t_encoder[-1] <= whole.t[-1]


def test_seeds_are_deterministic_and_distinct():
    """Same seed, same numbers; another seed, other noise."""
    imu = ImuErrors.preset("navgrade", seed=1)
    a = simulate(_scenario(dwell(2.0), imu=imu, seed=5))
    b = simulate(_scenario(dwell(2.0), imu=imu, seed=5))
    c = simulate(_scenario(dwell(2.0), imu=imu, seed=6))
    assert np.array_equal(a.f_ib_b, b.f_ib_b) and np.array_equal(a.theta_encoder, b.theta_encoder)
    assert not np.any(a.f_ib_b == c.f_ib_b)
    assert ImuErrors.preset("navgrade", seed=1) == imu
    assert ImuErrors.preset("navgrade", seed=2).gyro_bias_radps != imu.gyro_bias_radps


def test_white_noise_std_matches_density():
    """Per-sample noise std is density / sqrt(dt) (biases and scale applied exactly)."""
    noise = ImuNoise(1e-5, 2e-4, name="test")
    imu = ImuErrors(noise, (1e-6, -2e-6, 3e-6), (1e-3, 0.0, -1e-3), 0.0, False, False)
    sc = _scenario(dwell(60.0), imu=imu, seed=2)
    truth = simulate(replace(sc, imu=IDEAL))
    log = simulate(sc)
    dg = log.omega_ib_b - truth.omega_ib_b
    da = log.f_ib_b - truth.f_ib_b
    dt = 1 / sc.rate_hz
    assert np.allclose(dg.std(axis=0) / noise.gyro_sigma(dt), 1.0, atol=0.03)
    assert np.allclose(da.std(axis=0) / noise.accel_sigma(dt), 1.0, atol=0.03)
    assert np.allclose(dg.mean(axis=0), imu.gyro_bias_radps, atol=4 * noise.gyro_sigma(dt) / 100)
    assert np.allclose(da.mean(axis=0), imu.accel_bias_mps2, atol=4 * noise.accel_sigma(dt) / 100)
    assert abs(np.corrcoef(da[1:, 0], da[:-1, 0])[0, 1]) < 0.03  # white


def test_bias_random_walk_steps_match_density():
    """Bias random walk steps have std K sqrt(dt) and start at the given bias."""
    noise = ImuNoise(1e-12, 1e-12, gyroscope_random_walk=1e-5, accelerometer_random_walk=1e-3)
    imu = ImuErrors(noise, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, True, True)
    sc = _scenario(dwell(60.0), imu=imu, seed=4, encoder=None)
    d = simulate(sc).f_ib_b - simulate(replace(sc, imu=IDEAL)).f_ib_b
    dt = 1 / sc.rate_hz
    assert np.max(np.abs(d[0])) < 1e-9
    assert np.allclose(np.diff(d, axis=0).std(axis=0) / (1e-3 * math.sqrt(dt)), 1.0, atol=0.03)


def test_gyro_z_scale_error_multiplies_true_rate():
    """The z gyro reads (1 + s) true_z + bias; x, y are unscaled."""
    imu = ImuErrors(None, (0.0, 0.0, 1e-7), (0.0, 0.0, 0.0), 50e-6)
    sc = _scenario(constant_rate(20 * DEG, 5.0), imu=imu)
    log, truth = simulate(sc), simulate(replace(sc, imu=IDEAL))
    assert np.allclose(log.omega_ib_b[:, 2], 1.00005 * truth.omega_ib_b[:, 2] + 1e-7,
                       rtol=0, atol=1e-15)
    assert np.array_equal(log.omega_ib_b[:, :2], truth.omega_ib_b[:, :2])


def test_encoder_is_quantised_noisy_theta():
    """Encoder readings sit on the resolution grid and scatter about theta by the noise sigma."""
    res, sig = 2 * ARCSEC, 5 * ARCSEC
    sc = _scenario(constant_rate(10 * DEG, 30.0), encoder=EncoderModel(res, sig), seed=9)
    log = simulate(sc)
    q = log.theta_encoder / res
    assert np.max(np.abs(q - np.round(q))) < 1e-6
    err = log.theta_encoder - sc.profile.evaluate(log.t_encoder)[0]
    assert abs(err.std() / math.hypot(sig, res / math.sqrt(12)) - 1.0) < 0.05
    assert simulate(replace(sc, encoder=None)).t_encoder is None


def test_stationary_readings_agree_with_python_ins():
    """Stationary gyro and accelerometer truth agree with python-ins (NED/FRD) generate_imu."""
    pytest.importorskip("pyins")
    from pyins import sim as psim
    from pyins import transform

    lat_deg, h = 45.0, 50.0
    sc = Scenario(lat_deg * DEG, h, 30 * DEG, 0.5 * DEG, -0.3 * DEG, dwell(2.0), IDEAL)
    om, f = instantaneous_truth(sc, np.array([0.0]))
    T = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # ENU<->NED, RFU<->FRD
    rph = transform.mat_to_rph(T @ sc.C_nt @ T.T)
    t = np.arange(0.0, 2.0, 0.01)
    _, imu = psim.generate_imu(t, np.tile([lat_deg, 0.0, h], (len(t), 1)), np.tile(rph, (len(t), 1)))
    g_p = T.T @ imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[50]
    a_p = T.T @ imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[50]
    assert np.max(np.abs(g_p - om[0])) < 1e-7 * OMEGA_IE
    # gravity models differ (their gravitation + centrifugal vs WGS-84 normal gravity): 5e-6 g
    assert np.max(np.abs(a_p - f[0])) < 5e-6 * 9.8


def test_gravity_gradient_option_changes_readings_slightly():
    """The optional gravity gradient shifts a 10 cm arm by about (g/R) 0.1 m, off by default."""
    sc = Scenario(LAT, 0.0, 0.0, 0.0, 0.0, dwell(1.0), IDEAL, rho_z_b=(0.0, 0.0, 0.1))
    a = simulate(sc).f_ib_b[0, 2]
    b = simulate(replace(sc, gravity_gradient=True)).f_ib_b[0, 2]
    assert 0.5 * 2 * 9.8 / 6.37e6 * 0.1 < a - b < 1.5 * 2 * 9.8 / 6.37e6 * 0.1


def test_wobble_adds_tilting_rate_and_keeps_z_turn():
    """A wobbling axis adds x/y rates of order eps w while the z rate stays about w."""
    w, eps = 30 * DEG, 1e-3
    sc = _scenario(constant_rate(w, 10.0), pitch=0.0, roll=0.0, wobble_rad=eps)
    om, _ = instantaneous_truth(sc, np.linspace(3.0, 9.0, 500))
    base, _ = instantaneous_truth(replace(sc, wobble_rad=0.0), np.linspace(3.0, 9.0, 500))
    dxy = np.hypot(*(om[:, :2] - base[:, :2]).T)
    assert np.allclose(dxy, eps * w, rtol=1e-2)
    assert np.max(np.abs(om[:, 2] - base[:, 2])) < 1e-5 * w


def test_scenario_validation_messages():
    """Bad scenarios fail with a precise one-line message."""
    with pytest.raises(ValueError, match="latitude"):
        Scenario(95 * DEG, 0.0, 0.0, 0.0, 0.0, dwell(1.0), IDEAL)
    with pytest.raises(ValueError, match="over 1 m"):
        Scenario(LAT, 0.0, 0.0, 0.0, 0.0, dwell(1.0), IDEAL, rho_x_b=(1.5, 0.0, 0.0))
    with pytest.raises(ValueError, match="rate_hz"):
        Scenario(LAT, 0.0, 0.0, 0.0, 0.0, dwell(1.0), IDEAL, rate_hz=-1.0)
    with pytest.raises(ValueError, match="unknown IMU preset"):
        ImuErrors.preset("bogus")


def test_truth_and_site_dicts_round_trip_the_arms():
    """truth_dict reports r1, r2 and the outer arm given to with_arms; site_dict has Kalibr keys."""
    imu = ImuErrors.preset("navgrade", seed=7)
    sc = _scenario(dwell(3.0), imu=imu, r1_m=0.031, r2_m=0.027, outer_arm_m=(0.012, -0.009))
    tr = sc.truth_dict()
    assert math.isclose(tr["r1_m"], 0.031) and math.isclose(tr["r2_m"], 0.027)
    assert np.allclose(tr["outer_arm_m"], [0.012, -0.009])
    assert tr["rho_x_b_m"] == [0.031 + 0.012, -0.009, 0.0]
    assert math.isclose(tr["heading_deg"], 30.0) and tr["imu"] == "navgrade"
    assert tr["gyro_bias_radps"] == list(imu.gyro_bias_radps) and tr["duration_s"] == 3.0
    site = sc.site_dict()
    assert site["imu"]["model"] == "navgrade"
    assert site["imu"]["gyroscope_noise_density"] == NAVGRADE.gyroscope_noise_density
    assert math.isclose(site["latitude_deg"], 45.0)


def test_imu_errors_from_yaml(tmp_path):
    """A Kalibr imu.yaml with explicit biases in edge units is read as given."""
    p = tmp_path / "imu.yaml"
    p.write_text("gyroscope_noise_density: 1.0e-6\naccelerometer_noise_density: 1.0e-4\n"
                 "gyroscope_bias_dph: [0.01, -0.02, 0.03]\naccelerometer_bias_ug: [50, 0, -50]\n"
                 "gyro_z_scale_ppm: 20\nbias_random_walk: false\n")
    imu = ImuErrors.from_yaml(p, seed=0)
    assert np.allclose(imu.gyro_bias_radps, np.array([0.01, -0.02, 0.03]) * DEG / 3600)
    assert math.isclose(imu.gyro_z_scale, 20e-6) and imu.gyro_rw_density == 0.0
    assert imu.name == "imu"
    bad = tmp_path / "bad.yaml"
    bad.write_text("gyroscope_noise_density: 1.0e-6\n")
    with pytest.raises(ValueError, match="accelerometer_noise_density"):
        ImuErrors.from_yaml(bad)
