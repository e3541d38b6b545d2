"""Noise levels and the bias random walk from the log itself (graph.noise_fit): the variance
components recover a wrong default's densities, a noise file is never rescaled, a fitting log is
left alone, and an exponential bias warm-up turns the bias random walk on."""
from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from northfinder.factors.imu_noise import NAVGRADE
from northfinder.factors.units import ARCSEC, DPH, UG
from northfinder.graph.batch import solve
from northfinder.graph.linearize import Layout, rows_by_kind
from northfinder.graph.misfit import WHITE_STRETCHES, WHITE_Z, whiteness
from northfinder.graph.model import ModelOptions
from northfinder.graph.noise_fit import (
    MIN_SEGMENT_S,
    MIN_SEGMENTS,
    drifting,
    segment_length,
    smooth_adaptive,
    variance_components,
)
from northfinder.graph.results import heading_error
from northfinder.sim import ImuErrors, simulate
from northfinder.sim.sensor_errors import SensorErrors
from tests.sim_cases import scenario


def _case(factor: float, seed: int, duration_s: float = 600.0, profile: str = "indexed",
          sensor: SensorErrors | None = None):
    """(scenario, log) whose white noise is ``factor`` x navgrade's (bias walks navgrade's)."""
    imu = replace(ImuErrors.preset("navgrade", seed=seed),
                  noise=NAVGRADE.scaled(gyro=factor, accel=factor), name="custom")
    sc = scenario(profile, duration_s, imu, seed=seed, encoder=False)
    if sensor is not None:
        sc = replace(sc, sensor=sensor)
    return sc, simulate(sc)


def test_scaled_scales_the_named_figures_only():
    """ImuNoise.scaled multiplies the densities and each sensor's walk and instability, keeps the
    priors, and refuses a non-positive ratio."""
    base = replace(NAVGRADE, gyroscope_bias_instability=1e-8, accelerometer_bias_instability=2e-6)
    n = base.scaled(gyro=2.0, accel=3.0, gyro_walk=4.0, accel_walk=5.0)
    assert n.gyroscope_noise_density == 2.0 * base.gyroscope_noise_density
    assert n.accelerometer_noise_density == 3.0 * base.accelerometer_noise_density
    assert n.gyroscope_random_walk == 4.0 * base.gyroscope_random_walk
    assert n.gyroscope_bias_instability == 4.0 * base.gyroscope_bias_instability
    assert n.accelerometer_random_walk == 5.0 * base.accelerometer_random_walk
    assert n.accelerometer_bias_instability == 5.0 * base.accelerometer_bias_instability
    assert n.gyroscope_bias_sigma == base.gyroscope_bias_sigma
    assert n.bias_segment_sigmas(60.0)[1] == pytest.approx(5.0 * base.bias_segment_sigmas(60.0)[1])
    with pytest.raises(ValueError, match="positive"):
        base.scaled(gyro=0.0)


def test_segment_length_balances_the_step_against_the_white_noise():
    """The segment length solves N^2 / T = K^2 T + 2 (0.664 B)^2 and stays within its bounds."""
    n = replace(NAVGRADE, gyroscope_random_walk=NAVGRADE.gyroscope_noise_density / 300.0)
    assert segment_length(n, 1e6, 1.0) == pytest.approx(300.0, rel=1e-9)   # K only: T = N / K
    b = replace(NAVGRADE, gyroscope_random_walk=0.0, gyroscope_bias_instability=1e-7)
    T = segment_length(b, 1e6, 1.0)
    assert b.gyroscope_noise_density ** 2 / T == pytest.approx(
        b.bias_segment_sigmas(T)[0] ** 2, rel=1e-3)
    assert segment_length(NAVGRADE, 1200.0, 1.0) == 1200.0 / MIN_SEGMENTS     # N / K = 4 h
    assert segment_length(b, 100.0, 1.0) == MIN_SEGMENT_S


def test_whiteness_is_one_for_white_rows_and_grows_with_a_drift():
    """W of N(0, 1) rows (seeded, 20 draws) stays inside the white band; the same rows with a
    slow drift of a fifth of their sigma are well outside it (1.5 x the band)."""
    rng = np.random.default_rng(0)
    band = WHITE_Z * math.sqrt(2.0 / (WHITE_STRETCHES * 3))
    for _ in range(20):
        e = rng.standard_normal((3000, 3))
        assert abs(whiteness(e) - 1.0) < band
    drift = e + 0.2 * np.linspace(-1.0, 1.0, 3000)[:, None]
    assert whiteness(drift) > 1.0 + 1.5 * band
    assert whiteness(e[:10]) is None


def test_drift_is_judged_against_white_noise_through_the_same_fit():
    """At rest with the tilt free per keyframe the fit smooths the white rotation residuals
    (little redundancy): their raw W is far outside the white band, but drifting(), which
    divides W by W_0 of white draws through the same fit, finds no drift; a bias warm-up on the
    same kind of log is still found."""
    sc, log = _case(1.0, 3, duration_s=600.0, profile="dwell")
    opts = ModelOptions(tilt_sigma_rad=3600.0 * ARCSEC, instrument_model="basic")
    sol = solve(log, NAVGRADE, opts, lat_rad=sc.latitude_rad)
    rows = rows_by_kind(sol.built.stack, sol.state, Layout.of(sol.built.stack))["rotation"]
    band = 1.0 + WHITE_Z * math.sqrt(2.0 / (WHITE_STRETCHES * 3))
    assert whiteness(rows.e) > 3.0 * band
    assert drifting(sol) == {}
    sc, log = _case(1.0, 3, duration_s=600.0, profile="dwell", sensor=WARMUP)
    assert drifting(solve(log, NAVGRADE, opts, lat_rad=sc.latitude_rad))


def test_redundancies_make_each_kind_fit_with_the_true_noise():
    """With the simulator's own noise model the rotation and accelerometer kinds' residual sums
    of squares match their redundancies (chi2 / r near 1: the dof are counted right; the
    accelerometer's compressed rows and what their compression set aside each), and the
    redundancies of all kinds stay below their row counts."""
    sc, log = _case(1.0, 5, duration_s=300.0)
    sol = solve(log, NAVGRADE, ModelOptions(), lat_rad=sc.latitude_rad)
    comp = variance_components(sol)
    assert abs(comp.ratio("rotation") - 1.0) < 0.15, comp
    assert abs(comp.ratio("accelerometer") - 1.0) < 0.08, comp   # sd ~0.02 (6 000 dof)
    assert abs(comp.ratio("accel_rest") - 1.0) < 0.03, comp      # sd ~0.005
    assert comp.dof["accel_rest"] == sol.built.rest_dof
    assert comp.dof["rotation"] < 3 * sol.built.n_rot


def test_a_fitting_log_keeps_the_model_without_extra_passes():
    """A log that the given noise model fits: no extra solve, the same noise object, the source
    'model', and no bias walk."""
    sc, log = _case(1.0, 6, duration_s=300.0)
    fit = smooth_adaptive(log, NAVGRADE, lat_rad=sc.latitude_rad)
    info = fit.estimate.extra["noise"]
    assert info["passes"] == 0 and info["source"] == "model", info
    assert fit.noise is NAVGRADE
    assert fit.estimate.extra["bias_walk"] == {"bias_segment_s": None, "source": "off"}
    assert not any("estimated from the log" in n for n in fit.estimate.notes)


def test_a_noise_file_is_never_rescaled():
    """With the noise marked the user's (``--imu``) a 3x-noisy log keeps the file's densities,
    and the misfit note stays."""
    sc, log = _case(3.0, 7, duration_s=300.0)
    fit = smooth_adaptive(log, NAVGRADE, lat_rad=sc.latitude_rad, noise_fixed=True)
    assert fit.noise is NAVGRADE
    assert fit.estimate.extra["noise"]["source"] == "file"
    assert fit.estimate.extra["chi2_per_dof"] > 3.0
    assert any("not to be trusted" in n for n in fit.estimate.notes)


@pytest.mark.slow
@pytest.mark.parametrize("factor", [3.0, 0.3])
def test_wrong_default_densities_are_recovered_from_the_log(factor):
    """Logs whose white noise is 3x (0.3x) navgrade's, three seeds each, solved with the
    navgrade default: the adaptive batch recovers both densities within 10 %, fits (chi2/dof in
    [0.8, 1.3]), says so in a note without 'not to be trusted', and its heading is within 3
    sigma of the truth on each."""
    for seed in range(3):
        sc, log = _case(factor, seed)
        fit = smooth_adaptive(log, NAVGRADE, lat_rad=sc.latitude_rad)
        est, info = fit.estimate, fit.estimate.extra["noise"]
        assert info["source"] == "log" and info["passes"] >= 1, info
        assert info["gyro_scale"] == pytest.approx(factor, rel=0.10), info
        assert info["accel_scale"] == pytest.approx(factor, rel=0.10), info
        assert info["accel_sample_scale"] == pytest.approx(factor, rel=0.10), info
        assert 0.8 <= est.extra["chi2_per_dof"] <= 1.3, est.extra["chi2_per_dof"]
        assert any("noise levels estimated from the log" in n for n in est.notes), est.notes
        assert not any("not to be trusted" in n for n in est.notes), est.notes
        z = heading_error(est.heading, sc.heading_rad) / est.heading_sigma
        assert abs(z) < 3.0, (seed, z)


WARMUP = SensorErrors(gyro_warmup=(0.05 * DPH, -0.05 * DPH, 0.025 * DPH),
                      accel_warmup=(50.0 * UG, -50.0 * UG, 25.0 * UG), warmup_time_s=600.0)


def test_output_counts_go_to_the_sample_rate_figure_not_the_keyframes_density():
    """A 5-min navgrade log whose velocity increments come in coarse counts (1.2 mm/s): what the
    block compression sets aside (the sample rate) reads the counts, while the keyframes' rows,
    over which the counts telescope, read far less of them (accel_sample_scale over 1.5x
    accel_scale); the fit is in [0.8, 1.3] and the heading within 3 sigma."""
    sc, log = _case(1.0, 2, duration_s=300.0, sensor=SensorErrors(velocity_quantum_mps=1.2e-3))
    fit = smooth_adaptive(log, NAVGRADE, lat_rad=sc.latitude_rad)
    info, est = fit.estimate.extra["noise"], fit.estimate
    assert info["source"] == "log", info
    assert info["accel_sample_scale"] > 1.5 * info["accel_scale"], info
    assert fit.noise.accelerometer_sample_excess == pytest.approx(
        info["accel_sample_scale"] / info["accel_scale"])
    assert 0.8 <= est.extra["chi2_per_dof"] <= 1.3, est.extra["chi2_per_dof"]
    z = heading_error(est.heading, sc.heading_rad) / est.heading_sigma
    assert abs(z) < 3.0, z


@pytest.mark.slow
def test_a_bias_warm_up_turns_the_bias_walk_on_and_fits():
    """A 20-min log whose biases warm up exponentially (10-min time constant; navgrade noise):
    the residuals' drift turns bias segments on (note and JSON key), the fit is in [0.8, 1.3]
    with white residuals after it (no 'not to be trusted')
    and the heading within 3 sigma; an explicit segment length is kept as given."""
    sc, log = _case(1.0, 1, duration_s=1200.0, sensor=WARMUP)
    fit = smooth_adaptive(log, NAVGRADE, lat_rad=sc.latitude_rad)
    est, walk = fit.estimate, fit.estimate.extra["bias_walk"]
    assert walk["source"] == "log" and walk["bias_segment_s"] > 0, walk
    assert fit.opts.bias_segment_s == walk["bias_segment_s"]
    assert any("bias random walk turned on" in n for n in est.notes), est.notes
    assert not any("not to be trusted" in n for n in est.notes), est.notes
    assert 0.8 <= est.extra["chi2_per_dof"] <= 1.3, est.extra["chi2_per_dof"]
    z = heading_error(est.heading, sc.heading_rad) / est.heading_sigma
    assert abs(z) < 3.0, z
    kept = smooth_adaptive(log, NAVGRADE, ModelOptions(bias_segment_s=300.0),
                           lat_rad=sc.latitude_rad, noise_fixed=True)
    assert kept.opts.bias_segment_s == 300.0
    assert kept.estimate.extra["bias_walk"]["source"] == "options"


def test_cli_smooth_keeps_the_imu_file_and_reports_the_noise(tmp_path):
    """``smooth --imu navgrade`` on a tactical log keeps navgrade's densities in the JSON with
    source 'file' and the misfit note; without --imu the log's own (tactical) model fits and is
    kept (source 'model'); both validate against the estimate schema."""
    from northfinder.graph.cli.main import main
    from northfinder.graph.schema import validate

    log, a, b = tmp_path / "t.mcap", tmp_path / "a.json", tmp_path / "b.json"
    assert main(["simulate", "-o", str(log), "--imu", "tactical", "--duration", "120",
                 "--seed", "2", "--quiet"]) == 0
    assert main(["smooth", str(log), "--imu", "navgrade", "--json", str(a), "--quiet"]) == 0
    da = json.loads(a.read_text())
    validate("estimate", da)
    assert da["noise"]["source"] == "file"
    assert da["imu_noise"]["gyroscope_noise_density"] == NAVGRADE.gyroscope_noise_density
    assert any("not to be trusted" in n for n in da["notes"])
    assert main(["smooth", str(log), "--json", str(b), "--quiet"]) == 0
    db = json.loads(b.read_text())
    validate("estimate", db)
    assert db["noise"]["source"] == "model" and db["noise"]["passes"] == 0, db["noise"]
    assert math.isfinite(db["heading_deg"]) and np.isfinite(db["chi2_per_dof"])
