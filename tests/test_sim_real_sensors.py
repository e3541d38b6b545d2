"""What real sensors have, in the truth simulator: output counts, a dither residual, bias warm-up,
and a base that settles and breathes; each against a closed form."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from northfinder.factors.attitude import Rx, Ry
from northfinder.factors.earth import g_n, omega_ie_n
from northfinder.factors.imu_noise import ImuNoise
from northfinder.factors.units import ARCSEC, DEG, DPH, UG
from northfinder.graph.analysis.allan import fit_noise, overlapping_adev, tau_multipliers
from northfinder.sim import (
    EncoderModel,
    ImuErrors,
    Installation,
    Scenario,
    SensorErrors,
    instantaneous_truth,
    simulate,
)
from northfinder.sim.instruments import instrument_from_spec
from northfinder.sim.profiles import dwell
from tests.test_sim_instrument import _fd_truth

LAT = 34.25 * DEG
H = 380.0
RATE = 100.0


def _static(duration_s: float, imu: ImuErrors | None = None, **kw) -> Scenario:
    """A level static 100 Hz scenario at the recording's latitude, masses at the case origin."""
    return Scenario(LAT, H, 90.6 * DEG, 0.0, 0.0, dwell(duration_s),
                    imu if imu is not None else ImuErrors.preset("ideal"),
                    encoder=EncoderModel(0.0, 0.0), rate_hz=RATE, **kw)


def _white(gyro_density: float, accel_density: float) -> ImuErrors:
    noise = ImuNoise(gyroscope_noise_density=gyro_density,
                     accelerometer_noise_density=accel_density, gyroscope_random_walk=0.0,
                     accelerometer_random_walk=0.0)
    return ImuErrors(noise=noise, gyro_bias_rw=False, accel_bias_rw=False)


def test_angle_counts_add_the_quantisation_allan_term_3q2_over_tau2():
    """0.1" counts on the running angle add 3 Q^2 / tau^2 with Q = q / sqrt(12) to the Allan
    variance (white noise of one count per sample keeps the rounding uniform): within 10 % at
    0.01-0.1 s, and the IEEE fit of the quantised log returns that Q within 15 %."""
    q = 0.1 * ARCSEC
    sc = _static(600.0, _white(q / math.sqrt(1.0 / RATE), 1e-5), seed=5)
    raw = simulate(sc)
    qd = simulate(replace(sc, sensor=SensorErrors(angle_quantum_rad=q)))
    m = tau_multipliers(raw.n)
    tau, a_raw, _ = overlapping_adev(raw.omega_ib_b, RATE, m)
    _, a_q, n = overlapping_adev(qd.omega_ib_b, RATE, m)
    Q = q / math.sqrt(12.0)
    short = tau <= 0.1
    added = a_q[short] ** 2 - a_raw[short] ** 2                  # (K, 3)
    expect = 3.0 * Q**2 / tau[short] ** 2
    assert np.allclose(added, expect[:, None], rtol=0.10)
    slope = np.polyfit(np.log(tau[short]), np.log(added.mean(axis=1)), 1)[0]
    assert slope == pytest.approx(-2.0, abs=0.05)                 # tau^-2 in variance
    for c in range(3):
        f = fit_noise(tau, a_q[:, c], n, qd.duration_s)
        assert f.quantisation == pytest.approx(Q, rel=0.15)


def test_velocity_counts_are_whole_counts_of_the_running_integral():
    """rlg-lab's 1.2 mm/s accelerometer counts: every output is a whole number of counts and the
    running velocity stays within half a count of the unquantised one."""
    inst = instrument_from_spec("rlg-lab")
    qv = inst.sensor.velocity_quantum_mps
    assert qv == pytest.approx(125e-6 * 9.780327)
    sc = _static(60.0, _white(1e-7, 3e-4), seed=2)
    raw = simulate(sc)
    qd = simulate(replace(sc, sensor=SensorErrors(velocity_quantum_mps=qv)))
    counts = qd.f_ib_b / RATE / qv
    assert np.max(np.abs(counts - np.round(counts))) < 1e-6
    resid = np.cumsum((qd.f_ib_b - raw.f_ib_b) / RATE, axis=0)
    assert np.max(np.abs(resid)) <= 0.5 * qv * (1 + 1e-9)


def test_warm_up_is_the_exact_interval_mean_of_its_exponential():
    """Gyro and accelerometer warm-up A exp(-t/tau): the reading minus the cold-free one is
    A tau (exp(-(t-dt)/tau) - exp(-t/tau)) / dt (to 1e-9 of A: the cancellation), and a
    log-linear fit of it returns tau to 1e-9."""
    A_g = np.array([0.02, -0.015, 0.01]) * DPH
    A_a = np.array([20.0, -15.0, 10.0]) * UG
    tau_w = 240.0
    se = SensorErrors(gyro_warmup=A_g, accel_warmup=A_a, warmup_time_s=tau_w)
    sc = _static(900.0)
    base, warm = simulate(sc), simulate(replace(sc, sensor=se))
    t, dt = base.t, 1.0 / RATE
    mean = tau_w * (np.exp(-(t - dt) / tau_w) - np.exp(-t / tau_w)) / dt
    assert np.allclose(warm.omega_ib_b - base.omega_ib_b, np.outer(mean, A_g), rtol=0,
                       atol=1e-9 * np.max(np.abs(A_g)))
    assert np.allclose(warm.f_ib_b - base.f_ib_b, np.outer(mean, A_a), rtol=0,
                       atol=1e-9 * np.max(np.abs(A_a)))
    d = (warm.omega_ib_b - base.omega_ib_b)[:, 0]
    k = t > 1.0
    assert -1.0 / np.polyfit(t[k], np.log(d[k] / A_g[0]), 1)[0] == pytest.approx(tau_w, rel=1e-9)


def test_dither_residual_is_a_bounded_angle_and_its_bump_is_left_out_of_the_fit():
    """A 0.5" dither residual at 402.3 Hz: its angle stays within the amplitude (the increments
    telescope), it aliases to 2.3 Hz, its Allan curve equals allantools.oadev, its bump near
    0.37 / 2.3 Hz is dropped from the fit, and the white noise density under it is still found
    within 15 %."""
    a = 0.5 * ARCSEC
    N = 0.0035 * DEG / 60.0                               # 0.0035 deg/sqrt(h)
    se = SensorErrors(gyro_dither_amplitude_rad=a, dither_frequency_hz=402.3)
    sc = _static(1800.0, _white(N, 1e-5), seed=8)
    base, dith = simulate(sc), simulate(replace(sc, sensor=se))
    ang = np.cumsum((dith.omega_ib_b - base.omega_ib_b) / RATE, axis=0)
    assert np.max(np.abs(ang)) <= 2.0 * a * (1 + 1e-9)
    f_alias = abs(402.3 - round(402.3 / RATE) * RATE)
    spec = np.abs(np.fft.rfft(dith.omega_ib_b[:, 0] - base.omega_ib_b[:, 0]))
    freqs = np.fft.rfftfreq(dith.n, 1.0 / RATE)
    assert freqs[int(np.argmax(spec))] == pytest.approx(f_alias, abs=0.01)
    tau, adev, n = overlapping_adev(dith.omega_ib_b, RATE)
    allantools = pytest.importorskip("allantools")
    _, ref, _, _ = allantools.oadev(dith.omega_ib_b[:, 0], rate=RATE, data_type="freq",
                                    taus=tau)
    assert np.allclose(adev[:, 0], ref, rtol=1e-9, atol=0)     # the curve itself, independently
    peak = 0.371 / f_alias
    for c in range(3):
        f = fit_noise(tau, adev[:, c], n, dith.duration_s)
        assert any(lo <= peak <= hi for lo, hi in f.fit.bumps), f.fit.bumps
        assert f.density == pytest.approx(N, rel=0.15)
        assert not f.flat_found        # the dip after the bump is no bias-instability floor


def test_base_settling_tilt_seen_by_accelerometers_and_its_rate_by_gyros_agree():
    """A base settling by (0.3, 0.1) deg with 10 min: the y accelerometer reads g sin(dx(t)) and
    the x gyro reads the earth rate in the tilted frame plus dx'(t) cos(dy), with
    dx = S (1 - exp(-t/tau)); the tilt rate from differencing the accelerometer tilt equals the
    gyro's (earth rate removed) to 1e-6 of it."""
    S = (0.3 * DEG, 0.1 * DEG)
    ts = 600.0
    inst = Installation(base_settle_rad=S, base_settle_time_s=ts)
    sc = _static(1800.0, installation=inst)
    t = np.linspace(0.0, 1800.0, 3601)
    om, f = instantaneous_truth(sc, t)
    e = np.exp(-t / ts)
    dx, dy = S[0] * (1 - e), S[1] * (1 - e)
    g = float(-g_n(LAT, H)[2])
    assert np.max(np.abs(f[:, 1] - g * np.sin(dx))) < 1e-12 * g
    om_ie_t = sc.C_nt.T @ omega_ie_n(LAT)
    earth_x = np.array([(Ry(b).T @ Rx(a).T @ om_ie_t)[0] for a, b in zip(dx, dy, strict=True)])
    rate_gyro = (om[:, 0] - earth_x) / np.cos(dy)
    assert np.allclose(rate_gyro, S[0] / ts * e, rtol=1e-9, atol=1e-18)
    tilt_acc = np.arcsin(f[:, 1] / g)
    rate_acc = np.gradient(tilt_acc, t, edge_order=2)
    inner = slice(5, -5)
    assert np.max(np.abs(rate_acc[inner] - rate_gyro[inner])) < 1e-6 * S[0] / ts


def test_settling_and_thermal_base_match_numerical_differentiation_of_the_chain():
    """Settling plus a thermal cycle: gyros and accelerometers equal d/dt of the explicit chain
    C_eb(t) (finite differences), so the tilt and its rate come from one rigid-body motion."""
    _assert_one_rigid_motion(Installation(base_settle_rad=(3e-3, -2e-3), base_settle_time_s=4.0,
                                          base_tilt_amplitude_rad=(1e-3, 5e-4),
                                          base_tilt_period_s=3.0), (0.3, 1.7, 5.2))


def _assert_one_rigid_motion(inst: Installation, times: tuple[float, ...]) -> None:
    """Gyros and accelerometers of a dwell on ``inst`` equal d/dt of the chain at ``times``."""
    sc = Scenario.with_arms(LAT, H, 30 * DEG, 0.01, -0.02, dwell(8.0), ImuErrors.preset("ideal"),
                            r1_m=0.05, r2_m=0.04, outer_arm_m=(0.01, -0.02), installation=inst)
    for t0 in times:
        om, f = instantaneous_truth(sc, np.array([t0]))
        om_fd, f_fd = _fd_truth(sc, t0)
        assert np.max(np.abs(om[0] - om_fd)) < 1e-10, t0
        assert np.max(np.abs(f[0] - f_fd)) < 1e-9, t0


def test_settling_with_an_onset_starts_then_and_is_one_rigid_motion():
    """A settling that starts at t0 = 2 s: no tilt and no tilt rate before t0, S (1 - exp(-(t -
    t0) / tau)) after it, and the sensors equal d/dt of the chain (finite differences) on both
    sides; the datasheet key is in minutes."""
    inst = Installation(base_settle_rad=(3e-3, -2e-3), base_settle_time_s=4.0,
                        base_settle_start_s=2.0)
    (dx, rx, ax), (dy, _, _) = inst.base_tilt(np.array([0.0, 1.9, 2.0, 6.0]))
    assert np.all(dx[:2] == 0.0) and np.all(rx[:2] == 0.0) and np.all(ax[:2] == 0.0)
    assert dx[2] == 0.0 and rx[2] == pytest.approx(3e-3 / 4.0)
    assert dx[3] == pytest.approx(3e-3 * (1 - np.exp(-1.0)))
    assert dy[3] == pytest.approx(-2e-3 * (1 - np.exp(-1.0)))
    _assert_one_rigid_motion(inst, (0.7, 3.1, 6.5))
    assert Installation.from_datasheet(base_settle_start_min=15).base_settle_start_s == 900.0
    with pytest.raises(ValueError, match="base_settle_start_s"):
        Installation(base_settle_start_s=-1.0)


def test_rlg_lab_presets_carry_the_real_sensor_terms():
    """rlg-lab: 0.1" / 1.2 mm/s counts, a 0.5" dither residual, warm-up with 15 min; its
    -installed variant adds a 0.2 / 0.08 deg settling base with 15 min and a 1 h thermal cycle;
    scenario keys override them."""
    lab = instrument_from_spec("rlg-lab")
    s = lab.sensor
    assert s.angle_quantum_rad == pytest.approx(0.1 * ARCSEC)
    assert s.gyro_dither_amplitude_rad == pytest.approx((0.5 * ARCSEC,) * 3)
    assert s.warmup_time_s == 900.0 and s.gyro_warmup[0] == pytest.approx(0.02 * DPH)
    assert lab.installation.is_off
    i = instrument_from_spec("rlg-lab-installed").installation
    assert i.base_settle_rad == pytest.approx((720 * ARCSEC, 290 * ARCSEC))
    assert i.base_settle_time_s == 900.0 and i.base_tilt_period_s == 3600.0
    own = instrument_from_spec({"preset": "rlg-lab-installed", "base_settle_arcsec": [0, 360],
                                "warmup_time_min": 10})
    assert own.installation.base_settle_rad == pytest.approx((0.0, 360 * ARCSEC))
    assert own.sensor.warmup_time_s == 600.0


@pytest.mark.parametrize("kw,msg", [
    ({"warmup_time_s": 0.0}, "warmup_time_s"),
    ({"dither_frequency_hz": -1.0}, "dither_frequency_hz"),
    ({"gyro_dither_amplitude_rad": 1.0}, "radians"),
])
def test_real_sensor_terms_are_validated(kw, msg):
    """A zero time constant, a negative frequency or a dither in arcsec given as radians fail
    with the term named."""
    with pytest.raises(ValueError, match=msg):
        SensorErrors(**kw)
    with pytest.raises(ValueError, match="base_settle_time_s"):
        Installation(base_settle_time_s=0.0)
    with pytest.raises(ValueError, match="base_settle_rad"):
        Installation(base_settle_rad=(0.1, 0.0))


def test_allan_noise_file_makes_smooth_fit_a_quantised_dithered_warming_log(tmp_path):
    """rlg-lab at rest (0.1" / 1.2 mm/s counts, 0.5" dither residual, warm-up, bias
    instability), 900 s at 100 Hz: smooth --imu with the file allan writes from the same log
    converges with chi2/dof in [0.5, 1.5] and no 'not to be trusted'; the default navgrade
    model on the same log is a misfit (chi2/dof > 10 before plain smooth takes the noise levels
    from the log, graph.noise_fit), so the file is what fixes it."""
    import json

    from northfinder.graph.cli.main import main

    log, noise = tmp_path / "lab.mcap", tmp_path / "lab.yaml"
    assert main(["simulate", "-o", str(log), "--profile", "dwell", "--instrument", "rlg-lab",
                 "--duration", "900", "--rate", "100", "--lat", "34.25", "--quiet"]) == 0
    assert main(["allan", str(log), "-o", str(noise), "--quiet"]) == 0
    chi2 = {}
    for tag, extra in (("file", ["--imu", str(noise)]), ("default", [])):
        out = tmp_path / f"{tag}.json"
        assert main(["smooth", str(log), *extra, "--json", str(out), "--quiet"]) == 0
        d = json.loads(out.read_text())
        chi2[tag] = d["noise"]["chi2_per_dof_before"] if tag == "default" else d["chi2_per_dof"]
        if tag == "file":
            assert d["noise"]["source"] == "file"
            assert d["converged"]
            assert not any("not to be trusted" in n for n in d["notes"]), d["notes"]
    assert 0.5 <= chi2["file"] <= 1.5, chi2
    assert chi2["default"] > 10.0, chi2


def test_scenario_file_sets_the_real_sensor_terms_and_chunks_change_no_bit(tmp_path):
    """A scenario [instrument] table with warm-up, dither and settling keys reaches the log's
    truth in SI, and the log is bit-identical for any chunk size (the terms are functions of
    the sample index, not of the chunk)."""
    from northfinder.graph.cli.main import main
    from northfinder.graph.io import read_log
    from northfinder.sim import simulate_chunks

    scen = tmp_path / "s.toml"
    scen.write_text('duration = 20\n[instrument]\npreset = "rlg-lab-installed"\n'
                    'gyro_dither_arcsec = [0.4, 0.5, 0.6]\nwarmup_time_min = 5\n'
                    'base_settle_arcsec = [360, 0]\nbase_settle_time_min = 2\n')
    out = tmp_path / "a.mcap"
    assert main(["simulate", "-o", str(out), "--scenario", str(scen), "--quiet"]) == 0
    tr = read_log(out).truth["instrument"]
    assert tr["sensor"]["gyro_dither_amplitude_rad"] == pytest.approx(
        [0.4 * ARCSEC, 0.5 * ARCSEC, 0.6 * ARCSEC])
    assert tr["sensor"]["warmup_time_s"] == 300.0
    assert tr["installation"]["base_settle_rad"] == pytest.approx([360 * ARCSEC, 0.0])
    sc = replace(_static(20.0), **instrument_from_spec("rlg-lab-installed").scenario_kwargs(1))
    whole = simulate(sc)
    parts = list(simulate_chunks(sc, chunk_s=3.7))
    assert np.array_equal(np.concatenate([c.omega_ib_b for c in parts]), whole.omega_ib_b)
    assert np.array_equal(np.concatenate([c.f_ib_b for c in parts]), whole.f_ib_b)
