"""Instrument model of the truth simulator: every term checked against a closed form."""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from northfinder.factors.attitude import Rx, Ry, Rz
from northfinder.factors.earth import OMEGA_IE, C_en, g_n, omega_ie_n
from northfinder.factors.units import ARCSEC, DEG, DPH, G0, PPM, UG
from northfinder.sim import (
    EncoderModel,
    ImuErrors,
    Installation,
    Scenario,
    SensorErrors,
    instantaneous_truth,
    simulate,
    simulate_chunks,
)
from northfinder.sim.bias_instability import (
    GaussMarkovStream,
    fit_flat_floor,
    gm_allan_variance,
)
from northfinder.sim.instruments import PRESET_NAMES, instrument_from_spec
from northfinder.sim.profiles import (
    concat,
    constant_rate,
    dwell,
    indexed,
    reciprocate,
    with_vibration,
)

#: SHA-256 of the arrays of the two reference scenarios below, computed on the simulator BEFORE
#: the instrument model was added (commit 02b9f3a); the all-off instrument must reproduce them.
REFERENCE_SHA256 = {
    "cli-default": "0a5d06d6874593ba6e912e40fa567253640c3686aace55aedf81a75cd93ceafa",
    "wobble-gradient": "cf439096025b15189dc49ffcc17f5e678d367eb11bc63524fa97090bae9f2ae8",
}


def _digest(log) -> str:
    h = hashlib.sha256()
    for a in (log.t, log.omega_ib_b, log.f_ib_b, log.t_encoder, log.theta_encoder):
        h.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
    return h.hexdigest()


def _reference_scenarios() -> dict[str, Scenario]:
    cli = Scenario.with_arms(45 * DEG, 50.0, 30 * DEG, 0.5 * DEG, -0.3 * DEG,
                             reciprocate(30 * DEG, 1.0, 170.0, ramp_s=2.0),
                             ImuErrors.preset("navgrade", seed=0), r1_m=0.03, r2_m=0.03,
                             outer_arm_m=(0.01, -0.008), seed=0)
    prof = with_vibration(concat(dwell(1.0013), indexed(90 * DEG, 0.5, 0.3, 8.0)), 0.1 * DEG, 50.0)
    wob = Scenario.with_arms(-33 * DEG, 700.0, 200 * DEG, -0.2 * DEG, 0.4 * DEG, prof,
                             ImuErrors.preset("tactical", seed=4), r1_m=0.02, r2_m=-0.015,
                             outer_arm_m=(0.003, 0.004), z_offsets_m=(0.001, -0.002, 0.003),
                             wobble_rad=2e-4, wobble_phase_rad=0.4,
                             encoder=EncoderModel(rate_hz=37.0), seed=9, gravity_gradient=True,
                             rate_hz=400.0)
    return {"cli-default": cli, "wobble-gradient": wob}


def test_all_off_instrument_reproduces_the_logs_of_the_unchanged_simulator():
    """With every new term off, seeded logs are bit-identical to those of the simulator before."""
    for name, sc in _reference_scenarios().items():
        assert _digest(simulate(sc)) == REFERENCE_SHA256[name], name


# --------------------------------------------------------------------------------------------
# closed-form checks of each term
# --------------------------------------------------------------------------------------------
LAT = 45.0 * DEG
H = 50.0
IDEAL = ImuErrors.preset("ideal")
NO_ENC = EncoderModel(0.0, 0.0)


def _level(profile, **kw) -> Scenario:
    """Level base, ideal IMU, proof masses at the case origin, exact encoder."""
    kw.setdefault("encoder", NO_ENC)
    return Scenario(LAT, H, 30 * DEG, 0.0, 0.0, profile, IDEAL, **kw)


def _g() -> float:
    return float(-g_n(LAT, H)[2])


def test_mount_tilt_tilts_the_gravity_reading_by_exactly_the_tilt():
    """Case tilted (tx, ty) on a level table at rest reads f = g (-sin ty cos tx, sin tx, cos tx cos ty)."""
    tx, ty = 90 * ARCSEC, -40 * ARCSEC
    sc = _level(dwell(2.0), installation=Installation(mount_tilt_rad=(tx, ty)))
    log = simulate(sc)
    g = _g()
    f = g * np.array([-math.sin(ty) * math.cos(tx), math.sin(tx), math.cos(tx) * math.cos(ty)])
    assert np.max(np.abs(log.f_ib_b - f)) < 1e-13 * g
    om = (Rx(tx) @ Ry(ty)).T @ sc.C_nt.T @ omega_ie_n(LAT)
    assert np.max(np.abs(log.omega_ib_b - om)) < 1e-13 * OMEGA_IE
    # and the tilt is really there: 90" of tilt is 436 ug on y
    assert abs(log.f_ib_b[0, 1]) > 400 * UG


def test_mount_azimuth_turns_the_case_heading():
    """A mount azimuth psi reads like the table turned by psi: earth rate in b is Rz(theta+psi)^T."""
    psi = 0.3
    sc = replace(_level(dwell(1.0)), pitch_rad=0.01,
                 installation=Installation(mount_azimuth_rad=psi))
    om, _ = instantaneous_truth(sc, np.array([0.5]))
    ref = Rz(psi).T @ sc.C_nt.T @ omega_ie_n(LAT)
    assert np.max(np.abs(om[0] - ref)) < 1e-15


def test_rotor_wobble_cones_with_the_table_angle():
    """Axis wobble eps, phase phi: at rest at theta the case reads g Rz(theta)^T Ry(b)^T Rx(a)^T e_z."""
    eps, phi = 60 * ARCSEC, 0.7
    sc = _level(indexed(90 * DEG, 1.0, 2.0, 12.0, pattern="forward"), wobble_rad=eps,
                wobble_phase_rad=phi)
    log = simulate(sc)
    g = _g()
    for k in np.nonzero(np.abs(sc.profile.evaluate(log.t)[1]) + np.abs(np.r_[1.0, np.diff(
            sc.profile.evaluate(log.t)[0])]) == 0)[0][::50]:
        th = float(sc.profile.evaluate(log.t[k])[0])
        a, b = eps * math.cos(th + phi), eps * math.sin(th + phi)
        f = g * (Rz(th).T @ Ry(b).T @ Rx(a).T @ np.array([0.0, 0.0, 1.0]))
        assert np.max(np.abs(log.f_ib_b[k] - f)) < 1e-13 * g, th
    # the axis cones with theta, so the case sees the SAME tilt at every rest angle (to first
    # order g eps (-sin phi, cos phi)): at rest a synchronous runout looks like a mount tilt
    assert np.allclose(log.f_ib_b[:, 0], -g * eps * math.sin(phi), rtol=1e-3, atol=0)
    assert np.allclose(log.f_ib_b[:, 1], g * eps * math.cos(phi), rtol=1e-3, atol=0)


def test_encoder_counts_per_rev_quantise_theta():
    """EncoderModel.from_counts(n) reads theta on the 2 pi / n grid."""
    enc = EncoderModel.from_counts(2**16, noise_arcsec=0.0)
    log = simulate(_level(constant_rate(10 * DEG, 5.0), encoder=enc))
    q = log.theta_encoder / (2 * math.pi / 2**16)
    assert np.max(np.abs(q - np.round(q))) < 1e-6
    err = log.theta_encoder - _level(constant_rate(10 * DEG, 5.0)).profile.evaluate(log.t)[0]
    assert np.max(np.abs(err)) <= math.pi / 2**16 * (1 + 1e-9)
    with pytest.raises(ValueError, match="counts_per_rev"):
        EncoderModel.from_counts(0)


def test_gyro_z_sensitivity_adds_m_times_the_z_rate_to_the_x_gyro():
    """dKg[0, 2] = m makes the x gyro read m * omega_z more, nothing else changes."""
    m = 25 * ARCSEC
    se = SensorErrors.from_datasheet(gyro_misalignment_arcsec=[[0, 0, 25], [0, 0, 0], [0, 0, 0]])
    assert math.isclose(se.gyro_matrix_error[0][2], m)
    sc = _level(constant_rate(30 * DEG, 10.0))
    ideal, log = simulate(sc), simulate(replace(sc, sensor=se))
    assert np.max(np.abs(log.omega_ib_b[:, 0] - ideal.omega_ib_b[:, 0]
                         - m * ideal.omega_ib_b[:, 2])) < 1e-17
    assert np.array_equal(log.omega_ib_b[:, 1:], ideal.omega_ib_b[:, 1:])
    late = log.t > 3.0
    assert np.allclose(log.omega_ib_b[late, 0] - ideal.omega_ib_b[late, 0],
                       m * (30 * DEG + OMEGA_IE * math.sin(LAT)), rtol=1e-9, atol=0)


def test_z_scale_asymmetry_shows_as_different_rates_cw_and_ccw():
    """With scale s and asymmetry a the z gyro reads (1 + s +- a/2) w for w > 0 / w < 0."""
    s, a = 40 * PPM, 30 * PPM
    se = SensorErrors.from_datasheet(gyro_z_asymmetry_ppm=30.0)
    imu = ImuErrors(None, gyro_z_scale=s)
    ratio = {}
    for sign in (+1, -1):
        sc = _level(constant_rate(sign * 20 * DEG, 10.0))
        ideal = simulate(sc)
        log = simulate(replace(sc, imu=imu, sensor=se))
        late = log.t > 3.0
        ratio[sign] = np.mean(log.omega_ib_b[late, 2] / ideal.omega_ib_b[late, 2]) - 1.0
    assert abs(ratio[+1] - (s + a / 2)) < 1e-12
    assert abs(ratio[-1] - (s - a / 2)) < 1e-12
    # apparent rate difference CW vs CCW: a |w|, 0.6 deg/h at 20 deg/s
    assert abs((ratio[+1] - ratio[-1]) * 20 * DEG / DPH - 30e-6 * 20 * 3600) < 1e-6


def test_accelerometer_scale_misalignment_and_k2_at_rest():
    """Level and at rest: f_z = g (1 + k_z) + K2 g^2, f_x = dKa[0, 2] g, f_y = dKa[1, 2] g."""
    se = SensorErrors.from_datasheet(accel_scale_ppm=[0, 0, 300],
                                     accel_misalignment_arcsec=[[0, 0, 20], [0, 0, -30], [0, 0, 0]],
                                     accel_k2_ug_per_g2=[0, 0, 50])
    assert se.needs_full_specific_force
    log = simulate(_level(dwell(1.0), sensor=se))
    g = _g()
    k2 = 50 * UG / G0**2
    assert np.allclose(log.f_ib_b[:, 2], g * (1 + 300 * PPM) + k2 * g * g, rtol=0, atol=1e-13)
    assert np.allclose(log.f_ib_b[:, 0], 20 * ARCSEC * g, rtol=0, atol=1e-13)
    assert np.allclose(log.f_ib_b[:, 1], -30 * ARCSEC * g, rtol=0, atol=1e-13)
    assert abs(k2 * g * g / UG - 50 * (g / G0) ** 2) < 1e-9  # 50 ug at 1 g


def test_cross_axis_accelerometer_uses_the_force_at_its_own_proof_mass():
    """dKa[0, 1] scales the y component of the force at the X proof mass (centripetal there)."""
    w, r = 30 * DEG, 0.05
    k = 1e-3
    se = SensorErrors(accel_matrix_error=[[0, k, 0], [0, 0, 0], [0, 0, 0]])
    sc = _level(constant_rate(w, 8.0), rho_x_b=(0.0, r, 0.0))  # x mass on the y axis
    ideal, log = simulate(sc), simulate(replace(sc, sensor=se))
    late = log.t > 3.0
    # at the x mass the y force is the centripetal -r w^2 (and a Coriolis term 2 Omega_z w r)
    fy_at_x = -r * w * w - 2 * OMEGA_IE * math.sin(LAT) * w * r
    assert np.allclose(log.f_ib_b[late, 0] - ideal.f_ib_b[late, 0], k * fy_at_x, rtol=1e-9,
                       atol=0)


def test_gyro_scale_matrix_and_g_sensitivity_at_rest():
    """Tilted base at rest: gyro error = dKg omega + G f exactly (G in deg/h/g)."""
    mis = [[0, 10, -5], [7, 0, 3], [-2, 4, 0]]
    se = SensorErrors.from_datasheet(gyro_scale_ppm=[100, -50, 20], gyro_misalignment_arcsec=mis,
                                     gyro_g_sensitivity_dph_per_g=[[0, 0, 1.0], [0, 0, -2.0],
                                                                   [0, 0, 0.5]])
    sc = replace(_level(dwell(1.0)), pitch_rad=0.02, roll_rad=-0.01)
    ideal, log = simulate(sc), simulate(replace(sc, sensor=se))
    K = np.diag([100, -50, 20]) * PPM + np.array(mis) * ARCSEC
    G = np.array([[0, 0, 1.0], [0, 0, -2.0], [0, 0, 0.5]]) * DPH / G0
    exp = ideal.omega_ib_b @ K.T + ideal.f_ib_b @ G.T
    assert np.max(np.abs(log.omega_ib_b - ideal.omega_ib_b - exp)) < 1e-18
    assert abs(exp[0, 0] / DPH - 1.0 * _g() / G0) < 0.01  # ~1 deg/h from 1 g on x


def test_encoder_harmonics_and_latency_appear_with_amplitude_and_phase():
    """At constant rate the encoder error is -w L + A1 sin(theta + p1 - w L) + A2 sin(2 theta + p2 - 2 w L)."""
    w, L = 20 * DEG, 1e-3
    A, P = (10 * ARCSEC, 6 * ARCSEC), (0.5, -1.0)
    inst = Installation(encoder_harmonics_rad=A, encoder_harmonic_phases_rad=P,
                        encoder_latency_s=L)
    sc = _level(constant_rate(w, 40.0), installation=inst)
    log = simulate(sc)
    late = log.t_encoder > 3.0
    th = sc.profile.evaluate(log.t_encoder[late])[0]
    err = log.theta_encoder[late] - th
    X = np.column_stack([np.ones_like(th), np.sin(th), np.cos(th), np.sin(2 * th), np.cos(2 * th)])
    c = np.linalg.lstsq(X, err, rcond=None)[0]
    assert abs(c[0] + w * L) < 1e-3 * w * L            # latency: the angle lags by w L
    for k, (a_k, p_k) in enumerate(zip(A, P), start=1):
        amp, ph = math.hypot(c[2 * k - 1], c[2 * k]), math.atan2(c[2 * k], c[2 * k - 1])
        assert abs(amp - a_k) < 1e-3 * a_k
        assert abs(ph - (p_k - k * w * L)) < 1e-4
    assert np.array_equal(simulate(replace(sc, installation=Installation())).omega_ib_b,
                          log.omega_ib_b)  # the encoder errors do not touch the IMU


def test_base_tilt_drift_moves_gravity_at_the_asked_rate():
    """Linear + sinusoidal base tilt: f = g D(t)^T e_z and the x gyro gains the tilt rate."""
    rate = 3600 * ARCSEC / 3600.0        # 1 deg/h about base x
    amp, per = 20 * ARCSEC, 40.0          # sinusoid about base y
    inst = Installation(base_tilt_rate_radps=(rate, 0.0), base_tilt_amplitude_rad=(0.0, amp),
                        base_tilt_period_s=per)
    sc = _level(dwell(60.0), installation=inst)
    t = np.linspace(0.0, 60.0, 301)
    om, f = instantaneous_truth(sc, t)
    dx, dy = rate * t, amp * np.sin(2 * math.pi * t / per)
    g = _g()
    assert np.max(np.abs(f[:, 1] - g * np.sin(dx))) < 1e-13 * g
    assert np.max(np.abs(f[:, 0] + g * np.sin(dy) * np.cos(dx))) < 1e-13 * g
    slope = np.polyfit(t, f[:, 1], 1)[0]
    assert abs(slope - g * rate) < 1e-6 * g * rate     # the asked rate
    om_ie_t = sc.C_nt.T @ omega_ie_n(LAT)
    exp_x = np.array([(Ry(b).T @ Rx(a).T @ om_ie_t)[0] for a, b in zip(dx, dy)]) + rate * np.cos(dy)
    assert np.max(np.abs(om[:, 0] - exp_x)) < 1e-16


def _fd_truth(sc: Scenario, t0: float, h: float = 2e-3) -> tuple[np.ndarray, np.ndarray]:
    """Independent truth at ``t0`` by differencing the explicit chain C_eb(t) numerically."""
    inst = sc.installation

    def C_eb(t: float) -> np.ndarray:
        th = float(sc.profile.evaluate(np.array([t]))[0][0])
        (bx, _, _), (by, _, _) = inst.base_tilt(np.array([t]))
        a, b = sc.wobble_rad * math.cos(th + sc.wobble_phase_rad), sc.wobble_rad * math.sin(
            th + sc.wobble_phase_rad)
        return (C_en(sc.latitude_rad, 0.0) @ sc.C_nt @ Rx(float(bx[0])) @ Ry(float(by[0]))
                @ Rx(a) @ Ry(b) @ Rz(th) @ inst.C_rb)

    st = np.array([-2, -1, 0, 1, 2]) * h
    d1 = np.array([1, -8, 0, 8, -1]) / (12 * h)
    d2 = np.array([-1, 16, -30, 16, -1]) / (12 * h * h)
    Cs = [C_eb(t0 + s) for s in st]
    C0 = Cs[2]
    Om = C0.T @ sum(c * C for c, C in zip(d1, Cs))
    om_eb = np.array([Om[2, 1], Om[0, 2], Om[1, 0]])
    om_ie_e = np.array([0.0, 0.0, OMEGA_IE])
    om = C0.T @ om_ie_e + om_eb
    g_e = C_en(sc.latitude_rad, 0.0) @ g_n(sc.latitude_rad, sc.height_m)
    f = np.empty(3)
    for k, rho in enumerate(sc.rho_b):
        R = [C @ rho for C in Cs]  # ECEF position minus the constant site position
        v = sum(c * r for c, r in zip(d1, R))
        acc = sum(c * r for c, r in zip(d2, R))
        f[k] = (C0.T @ (acc + 2 * np.cross(om_ie_e, v) - g_e))[k]
    return om, f


def test_full_chain_matches_numerical_differentiation_of_the_explicit_rotations():
    """Mount + wobble + base drift + arms: gyro and accelerometers equal d/dt of the explicit chain."""
    inst = Installation(mount_tilt_rad=(2e-3, -1.5e-3), mount_azimuth_rad=0.4,
                        base_tilt_rate_radps=(2e-4, -1e-4), base_tilt_amplitude_rad=(1e-3, 5e-4),
                        base_tilt_period_s=3.0)
    prof = concat(dwell(1.0), constant_rate(60 * DEG, 6.0, ramp_s=2.0))
    sc = Scenario.with_arms(LAT, H, 30 * DEG, 0.01, -0.02, prof, IDEAL, r1_m=0.05, r2_m=0.04,
                            outer_arm_m=(0.01, -0.02), z_offsets_m=(0.01, 0.02, -0.03),
                            wobble_rad=3e-3, wobble_phase_rad=0.7, installation=inst)
    for t0 in (0.5, 1.7, 2.6, 5.3):
        om, f = instantaneous_truth(sc, np.array([t0]))
        om_fd, f_fd = _fd_truth(sc, t0)
        assert np.max(np.abs(om[0] - om_fd)) < 1e-10, t0
        assert np.max(np.abs(f[0] - f_fd)) < 1e-9, t0   # FD error ~1e-11; the terms are 1e-4 g
    # the installation terms are large enough here to be seen by the check
    _, f0 = instantaneous_truth(replace(sc, installation=Installation()), np.array([2.6]))
    assert np.max(np.abs(instantaneous_truth(sc, np.array([2.6]))[1] - f0)) > 1e-3


def test_quantisation_residual_stays_below_one_quantum_over_a_long_run():
    """Sums of quantised increments stay within one quantum of the true sums; outputs are whole quanta."""
    qa, qv = 1 * ARCSEC, 50e-6
    se = SensorErrors(angle_quantum_rad=qa, velocity_quantum_mps=qv)
    sc = Scenario.with_arms(LAT, H, 30 * DEG, 0.005, -0.003, reciprocate(30 * DEG, 1.0, 300.0),
                            ImuErrors.preset("navgrade", seed=2), r1_m=0.03, r2_m=0.03, seed=2)
    raw, q = simulate(sc), simulate(replace(sc, sensor=se))
    dt = 1.0 / sc.rate_hz
    for y_raw, y_q, quantum in ((raw.omega_ib_b, q.omega_ib_b, qa), (raw.f_ib_b, q.f_ib_b, qv)):
        counts = y_q * dt / quantum
        assert np.max(np.abs(counts - np.round(counts))) < 1e-6
        resid = np.cumsum(y_q * dt, axis=0) - np.cumsum(y_raw * dt, axis=0)
        assert np.max(np.abs(resid)) <= 0.5 * quantum * (1 + 1e-6)
        # rounding each sample instead would let the error walk far past one quantum
        naive = np.round(y_raw * dt / quantum) * quantum
        assert np.max(np.abs(np.cumsum(naive - y_raw * dt, axis=0))) > 3 * quantum


def test_gauss_markov_fit_is_flat_across_its_band():
    """The fitted Gauss-Markov sum has an analytic Allan deviation within 3 % of the floor in band."""
    corr, sig = fit_flat_floor(2.0, (1.0, 3000.0))
    tau = np.logspace(0, math.log10(3000.0), 40)
    adev = np.sqrt(sum(gm_allan_variance(tau, s, c) for c, s in zip(corr, sig)))
    assert np.max(np.abs(adev / 2.0 - 1.0)) < 0.03
    # a single process is NOT flat: it peaks near 1.9 T and falls off on both sides
    one = np.sqrt(gm_allan_variance(tau, 1.0, 10.0))
    assert one.max() / one.min() > 5


def test_bias_instability_gives_the_allan_floor_asked():
    """A seeded 6 h Gauss-Markov stream has an Allan deviation within 20 % of the floor, 3-300 s."""
    allantools = pytest.importorskip("allantools")
    floor = 0.002 * DPH
    corr, sig = fit_flat_floor(1.0)
    x = GaussMarkovStream(7, 6, corr, sig, 0.05).take(0, 6 * 3600 * 20) * floor
    for axis in range(3):
        _, adev, _, _ = allantools.oadev(x[:, axis], rate=20.0, data_type="freq",
                                         taus=np.array([3.0, 10.0, 30.0, 100.0, 300.0]))
        assert np.max(np.abs(adev / floor - 1.0)) < 0.2, axis


def test_simulated_bias_instability_is_the_seeded_stream_and_chunk_independent():
    """The gyro gains floor * the Gauss-Markov stream of its seed; chunking does not change a bit."""
    se = SensorErrors.from_datasheet(gyro_bias_instability_dph=[0.01, 0.02, 0.03],
                                     accel_bias_instability_ug=5.0, angle_quantum_arcsec=0.5)
    sc = _level(dwell(200.0), sensor=se, seed=5)
    log = simulate(sc)
    ideal = simulate(replace(sc, sensor=SensorErrors(angle_quantum_rad=se.angle_quantum_rad)))
    corr, sig = fit_flat_floor(1.0, se.bias_instability_band_s)
    gm = GaussMarkovStream(5, 6, corr, sig, 1 / sc.rate_hz).take(0, log.n)
    dg = log.omega_ib_b - ideal.omega_ib_b
    # both logs are quantised (0.5"): their sums differ from the true sums by < 1/2 quantum each
    assert np.max(np.abs(np.cumsum(dg - gm * np.array(se.gyro_bias_instability), axis=0)
                         / sc.rate_hz)) < 1.01 * se.angle_quantum_rad
    # ... while the bias instability itself integrates to many quanta (the check has teeth)
    assert np.max(np.abs(np.cumsum(gm[:, 2]) * 0.03 * DPH / sc.rate_hz)) > 5 * se.angle_quantum_rad
    for chunk_s in (7.3, 100.0):
        ch = list(simulate_chunks(sc, chunk_s=chunk_s))
        assert np.array_equal(np.concatenate([c.omega_ib_b for c in ch]), log.omega_ib_b)
        assert np.array_equal(np.concatenate([c.f_ib_b for c in ch]), log.f_ib_b)
    other = simulate(replace(sc, seed=6))
    assert not np.array_equal(other.f_ib_b, log.f_ib_b)


# --------------------------------------------------------------------------------------------
# presets, truth, validation, CLI
# --------------------------------------------------------------------------------------------
def test_presets_set_their_figures_and_installed_variants_add_the_issue_sizes():
    """Each preset's datasheet figures land in SI; -installed adds 1.5' tilt, 25", 30 ppm, 10", 1 ms."""
    mems = instrument_from_spec("tactical-mems")
    assert math.isclose(mems.sensor.gyro_bias_instability[0], 0.5 * DPH)
    assert math.isclose(mems.noise.gyroscope_noise_density, 0.15 * DEG / 60)
    assert mems.installation.is_off
    for base in ("nav-fog", "rlg-dithered", "tactical-mems"):
        assert base in PRESET_NAMES and base + "-installed" in PRESET_NAMES
        inst = instrument_from_spec(base + "-installed")
        i = inst.installation
        assert math.isclose(math.hypot(*i.mount_tilt_rad), 90 * ARCSEC)
        assert math.isclose(max(abs(inst.sensor.gyro_matrix_error[0][2]),
                                abs(inst.sensor.gyro_matrix_error[1][2])), 25 * ARCSEC)
        assert math.isclose(inst.sensor.gyro_z_asymmetry, 30 * PPM)
        assert inst.gyro_z_scale >= 40 * PPM - 1e-15
        assert math.isclose(max(i.encoder_harmonics_rad), 10 * ARCSEC)
        assert math.isclose(i.encoder_latency_s, 1e-3)
    assert instrument_from_spec("rlg-dithered").sensor.angle_quantum_rad == ARCSEC


def test_truth_records_every_instrument_term_json_able_and_absent_when_off():
    """truth['instrument'] holds the terms in SI; the all-off truth has no such key."""
    inst = instrument_from_spec("nav-fog-installed")
    sc = Scenario(LAT, H, 0.3, 0.0, 0.0, dwell(1.0), **inst.scenario_kwargs(3))
    tr = json.loads(json.dumps(sc.truth_dict()))
    ins = tr["instrument"]
    assert ins["installation"]["mount_tilt_rad"] == list(inst.installation.mount_tilt_rad)
    assert ins["installation"]["encoder_latency_s"] == 1e-3
    assert ins["sensor"]["gyro_z_asymmetry"] == inst.sensor.gyro_z_asymmetry
    assert np.allclose(ins["sensor"]["gyro_matrix_error"], inst.sensor.gyro_matrix_error)
    assert tr["gyro_z_scale"] == inst.gyro_z_scale and tr["imu"] == "nav-fog-installed"
    assert "instrument" not in _reference_scenarios()["cli-default"].truth_dict()


def test_instrument_validation_messages():
    """Bad instrument parameters fail with a message that names the term and the unit."""
    with pytest.raises(ValueError, match="unknown instrument 'bogus'"):
        instrument_from_spec("bogus")
    with pytest.raises(ValueError, match="mount_tilt_arcsec"):
        instrument_from_spec({"preset": "nav-fog", "mount_tilt": [1, 2]})
    with pytest.raises(ValueError, match="arcsec"):
        Installation(mount_tilt_rad=(90.0, 0.0))   # arcsec given as radians
    with pytest.raises(ValueError, match="ppm"):
        SensorErrors(gyro_matrix_error=np.eye(3) * 40.0)
    with pytest.raises(ValueError, match="zero diagonal"):
        SensorErrors.from_datasheet(gyro_misalignment_arcsec=np.eye(3))
    with pytest.raises(ValueError, match="arw_dpsh"):
        instrument_from_spec({"mount_tilt_arcsec": [1, 2]})
    with pytest.raises(ValueError, match="installation must be"):
        Scenario(LAT, H, 0.0, 0.0, 0.0, dwell(1.0), IDEAL, installation="tilted")


def test_cli_instrument_flag_and_scenario_table(tmp_path, capsys):
    """--instrument and a scenario [instrument] table reach the log; a bad name is a one-line error."""
    from northfinder.graph.cli.main import main
    from northfinder.graph.io import read_log

    out = tmp_path / "a.mcap"
    assert main(["simulate", "-o", str(out), "--duration", "5", "--quiet",
                 "--instrument", "tactical-mems-installed"]) == 0
    log = read_log(out)
    assert log.site["imu"]["model"] == "tactical-mems-installed"
    assert log.truth["instrument"]["installation"]["encoder_latency_s"] == 1e-3
    scen = tmp_path / "s.toml"
    scen.write_text('duration = 5\n[instrument]\npreset = "nav-fog"\nmount_tilt_arcsec = [60, 0]\n')
    out2 = tmp_path / "b.mcap"
    assert main(["simulate", "-o", str(out2), "--scenario", str(scen), "--quiet"]) == 0
    assert read_log(out2).truth["instrument"]["installation"]["mount_tilt_rad"][0] == 60 * ARCSEC
    capsys.readouterr()
    assert main(["simulate", "-o", str(tmp_path / "c.mcap"), "--instrument", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("northfinder: error: unknown instrument 'nope'")


def test_installed_preset_log_is_the_same_for_any_chunk_size():
    """Every term on (full Ka, quantisers, Gauss-Markov, drift, encoder): chunking changes no bit."""
    inst = instrument_from_spec("rlg-dithered-installed")
    sc = Scenario.with_arms(LAT, H, 30 * DEG, 0.005, -0.003, reciprocate(30 * DEG, 1.0, 170.0),
                            r1_m=0.03, r2_m=0.03, seed=4, encoder=EncoderModel(rate_hz=37.0),
                            wobble_rad=5e-5, **inst.scenario_kwargs(4))
    sc = replace(sc, sensor=replace(sc.sensor, accel_matrix_error=np.full((3, 3), 1e-5)))
    assert sc.sensor.needs_full_specific_force and sc.n_samples > 32768
    whole = simulate(sc)
    for chunk_s in (7.3, 100.0):
        ch = list(simulate_chunks(sc, chunk_s=chunk_s))
        assert np.array_equal(np.concatenate([c.omega_ib_b for c in ch]), whole.omega_ib_b)
        assert np.array_equal(np.concatenate([c.f_ib_b for c in ch]), whole.f_ib_b)
        assert np.array_equal(np.concatenate([c.theta_encoder for c in ch]), whole.theta_encoder)
