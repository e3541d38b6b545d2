"""Batch smoother: coarse alignment, noise-free recovery, consistency with the Cramer-Rao bound,
start errors, observability verdicts."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from northfinder.factors.attitude import Rz, euler_from_C, wrap_pi
from northfinder.factors.earth import OMEGA_IE
from northfinder.factors.imu_noise import NAVGRADE
from northfinder.factors.units import ARCSEC, DEG, DPH, MM, UG
from northfinder.graph.batch import smooth_batch
from northfinder.graph.coarse import inertial_alignment
from northfinder.graph.model import ModelOptions
from northfinder.sim import ImuErrors, Scenario, simulate
from northfinder.sim.profiles import constant_rate, dwell, reciprocate
from tests.sim_cases import simulate_case

#: priors so weak that a noise-free solve is limited by the model, not by the priors
WEAK = replace(NAVGRADE, gyroscope_bias_sigma=1e-4, accelerometer_bias_sigma=0.1,
               gyro_z_scale_sigma=0.1)


def _errors(est, tr):
    dh = float(wrap_pi(est.heading - tr["heading_deg"] * DEG))
    arms = est.arms - np.array([tr["r1_m"], tr["r2_m"], *tr["outer_arm_m"]])
    return dh, arms, est.accel_bias - np.array(tr["accel_bias_mps2"])


@pytest.mark.parametrize("heading_deg", [0.0, 135.0, 271.0])
def test_coarse_alignment_within_a_few_degrees(heading_deg):
    """Inertial-frame coarse alignment gives the heading within 3 deg while the table turns."""
    sc, log = simulate_case("reciprocate", 120.0, ImuErrors.preset("tactical", seed=2),
                            heading_deg=heading_deg)
    h = euler_from_C(inertial_alignment(log))[0]
    assert abs(wrap_pi(h - heading_deg * DEG)) < 3 * DEG


@pytest.mark.parametrize("profile,encoder", [("reciprocate", False), ("indexed", True),
                                             ("oscillate", False)])
def test_noise_free_recovery(profile, encoder):
    """Noise-free 10-min log from a coarse start: heading < 0.5 arcsec, r1, r2 < 10 um, accel
    biases < 0.1 ug."""
    sc, log = simulate_case(profile, 600.0, encoder=encoder)
    if encoder:
        from northfinder.sim.scenario import EncoderModel

        sc = replace(sc, encoder=EncoderModel(resolution_rad=0.0, noise_rad=0.0))
        log = simulate(sc)
    est = smooth_batch(log, WEAK, ModelOptions(encoder_noise_rad=0.1 * ARCSEC,
                                               encoder_resolution_rad=0.0))
    dh, darm, dba = _errors(est, log.truth)
    assert abs(dh) < 0.5 * ARCSEC, f"heading error {dh / ARCSEC:.3f} arcsec"
    assert np.all(np.abs(darm[:2]) < 10e-6), f"arm errors {darm * 1e6} um"
    assert np.all(np.abs(dba) < 0.1 * UG), f"accel bias errors {dba / UG} ug"


def _crb_heading(noise, lat, T):
    return noise.gyroscope_noise_density / (OMEGA_IE * math.cos(lat) * math.sqrt(T))


@pytest.mark.slow
def test_navgrade_consistency_and_cramer_rao():
    """Seeded Monte Carlo on navgrade 10-min reciprocating logs (3 cm arms, outer arm): heading
    within 3 sigma, sigma <= 1.2x the gyrocompass bound, r1/r2 within 3 sigma with sigma < 1 mm,
    and the normalised errors of heading, arms and accel biases have unit variance."""
    z = []
    for seed in range(6):
        imu = ImuErrors.preset("navgrade", seed=100 + seed)
        sc = Scenario.with_arms(45 * DEG, 50.0, (37.0 + 50 * seed) * DEG, 0.5 * DEG, -0.3 * DEG,
                                reciprocate(30 * DEG, 1, 600.0), imu, r1_m=30 * MM,
                                r2_m=30 * MM, outer_arm_m=(10 * MM, -8 * MM), seed=100 + seed)
        log = simulate(sc)
        est = smooth_batch(log, NAVGRADE)
        dh, darm, dba = _errors(est, log.truth)
        crb = _crb_heading(NAVGRADE, sc.latitude_rad, log.duration_s)
        assert est.heading_sigma <= 1.2 * crb, f"sigma {est.heading_sigma / ARCSEC:.1f} arcsec"
        assert abs(dh) < 3 * est.heading_sigma
        assert np.all(np.abs(darm[:2]) < 3 * est.arms_sigma[:2])
        assert np.all(est.arms_sigma[:2] < 1 * MM)
        z.extend([dh / est.heading_sigma, *(darm / est.arms_sigma), *(dba / est.accel_bias_sigma)])
    z = np.array(z)
    # 48 normalised errors: their mean square lies in the chi-square 99.8 % band
    from scipy import stats

    lo, hi = stats.chi2.ppf([0.001, 0.999], len(z)) / len(z)
    assert lo < np.mean(z**2) < hi, f"mean z^2 = {np.mean(z**2):.2f}"


@pytest.mark.parametrize("offset_deg", [90.0, 180.0, 270.0])
def test_start_error_anywhere_converges(offset_deg):
    """A start heading off by 90/180/270 deg converges to the same answer as the coarse start."""
    sc, log = simulate_case("reciprocate", 180.0, ImuErrors.preset("navgrade", seed=4),
                            encoder=False)
    ref = smooth_batch(log, NAVGRADE)
    C0 = sc.C_nt @ Rz(sc.profile.evaluate(np.array([0.0]))[0][0])
    est = smooth_batch(log, NAVGRADE, C0=Rz(-offset_deg * DEG) @ C0)
    assert abs(wrap_pi(est.heading - ref.heading)) < 0.01 * ref.heading_sigma


def test_constant_rate_arms_not_observable():
    """Constant table rate: arms and accel bias merge; both are reported at their priors with a
    plain-words note, not as noisy numbers."""
    imu = ImuErrors.preset("navgrade", seed=5)
    sc = Scenario.with_arms(45 * DEG, 50.0, 30 * DEG, 0.5 * DEG, -0.3 * DEG,
                            constant_rate(30 * DEG, 300.0, ramp_s=2.0), imu, r1_m=30 * MM, r2_m=30 * MM,
                            outer_arm_m=(10 * MM, -8 * MM), seed=5)
    from northfinder.graph.io.validate import check_log

    log, _ = check_log(simulate(sc).slice_time(5.0, 300.0))  # leave out the ramp-up
    est = smooth_batch(log, NAVGRADE, ModelOptions(instrument_model="basic"))
    assert not est.observable["r1"] and not est.observable["r2"]
    assert est.arms[0] == 0.0 and est.arms_sigma[0] == pytest.approx(0.1)
    assert any("constant rate" in n for n in est.notes)
    assert est.observable["heading"]


def test_no_rotation_gyro_bias_vs_heading():
    """No rotation: horizontal gyro biases are not separable from heading; the verdict says so,
    naming the prior the bias was given (turn-on spread and bias instability, root-sum-squared),
    and the heading sigma reflects that prior."""
    imu = ImuErrors.preset("navgrade", seed=6)
    sc = Scenario.with_arms(45 * DEG, 50.0, 30 * DEG, 0.5 * DEG, -0.3 * DEG, dwell(300.0), imu,
                            r1_m=30 * MM, r2_m=30 * MM, seed=6)
    log = simulate(sc)
    noise = replace(NAVGRADE, gyroscope_bias_instability=0.02 * DPH)
    est = smooth_batch(log, noise)
    assert not est.observable["gyro_bias_x"] and not est.observable["gyro_bias_y"]
    prior = noise.bias_prior_sigmas()[0]
    assert prior > 2.0 * noise.gyroscope_bias_sigma
    assert any("does not turn" in n and f"prior ({prior / DPH:.3g} deg/h" in n
               for n in est.notes), est.notes
    bias_limit = prior / (OMEGA_IE * math.cos(sc.latitude_rad))
    assert est.heading_sigma > 0.5 * bias_limit
    assert np.isfinite(est.heading) and abs(wrap_pi(est.heading - 30 * DEG)) < 4 * est.heading_sigma


def test_dither_solves_and_arms_are_consistent():
    """A +-2 deg, 5 Hz dither: the batch solves (QR Schur complement, not Cholesky), the arm
    estimates are within 3.5 sigma (the angular-acceleration filter follows the dither's band),
    and the heading within 3 sigma."""
    from northfinder.sim.profiles import oscillate

    sc = Scenario.with_arms(45 * DEG, 50.0, 20 * DEG, 0.5 * DEG, -0.3 * DEG,
                            oscillate(2 * DEG, 5.0, 300.0), ImuErrors.preset("navgrade", seed=8),
                            r1_m=30 * MM, r2_m=30 * MM, outer_arm_m=(10 * MM, -8 * MM), seed=8)
    log = simulate(sc)
    est = smooth_batch(log, NAVGRADE)
    dh, darm, _ = _errors(est, log.truth)
    assert abs(dh) < 3 * est.heading_sigma
    assert np.all(np.abs(darm) < 3.5 * est.arms_sigma), darm / est.arms_sigma


def test_one_duration_rule_for_every_entry_point(tmp_path, capsys):
    """A 1.5 s log with 1 s keyframes is refused with the same one-line NorthfinderError by
    solve, smooth_batch, calibrate and the report command (graph.batch.check_duration)."""
    from northfinder.graph.batch import solve
    from northfinder.graph.calibration import calibrate
    from northfinder.graph.cli.main import main
    from northfinder.graph.errors import NorthfinderError
    from northfinder.graph.io import LogWriter

    sc, log = simulate_case("reciprocate", 20.0)
    short = log.slice_time(0.0, 1.5)
    msg = "shorter than two keyframe intervals"
    for run in (lambda: solve(short, NAVGRADE, ModelOptions(), lat_rad=sc.latitude_rad),
                lambda: smooth_batch(short, NAVGRADE, lat_rad=sc.latitude_rad),
                lambda: calibrate(short, NAVGRADE, lat_rad=sc.latitude_rad)):
        with pytest.raises(NorthfinderError, match=msg):
            run()
    path = tmp_path / "short.mcap"
    with LogWriter(path, site={"latitude_deg": sc.latitude_rad / DEG}, truth=None) as w:
        w.write_imu(short.t, short.omega_ib_b, short.f_ib_b)
        w.write_encoder(short.t_encoder, short.theta_encoder)
    assert main(["report", str(path), "-o", str(tmp_path / "rep"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and msg in err[0]
