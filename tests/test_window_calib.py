"""Sliding-window smoother and arm self-calibration."""
from __future__ import annotations

import json

import numpy as np
import pytest

from northfinder.factors.imu_noise import NAVGRADE
from northfinder.factors.units import DEG, MM
from northfinder.graph.batch import smooth_batch
from northfinder.graph.calibration import calibrate
from northfinder.graph.io.calibfile import load_calibration, save_calibration
from northfinder.graph.model import ModelOptions
from northfinder.graph.window import smooth_window
from northfinder.sim import ImuErrors, Scenario, simulate
from northfinder.sim.profiles import constant_rate, reciprocate
from tests.sim_cases import simulate_case


@pytest.mark.parametrize("encoder", [True, False])
def test_window_ends_within_a_tenth_sigma_of_batch(encoder):
    """The fixed-lag smoother (60 s lag, an update every 10 s: one series row each) ends within
    0.1 sigma of the batch on the same log, and its time series of sigmas shrinks."""
    sc, log = simulate_case("reciprocate", 240.0, ImuErrors.preset("navgrade", seed=7),
                            encoder=encoder, seed=7)
    b = smooth_batch(log, NAVGRADE)
    w = smooth_window(log, NAVGRADE, window_s=60.0, update_s=10.0)
    e = w.estimate
    assert abs(e.heading - b.heading) < 0.1 * b.heading_sigma
    assert np.all(np.abs(e.arms[:2] - b.arms[:2]) < 0.1 * b.arms_sigma[:2])
    assert np.all(np.abs(e.accel_bias - b.accel_bias) < 0.1 * b.accel_bias_sigma)
    assert e.heading_sigma == pytest.approx(b.heading_sigma, rel=0.05)
    s = w.series["heading_sigma_deg"]
    assert len(s) >= 20 and s[-1] < 0.5 * s[0]
    assert set(w.series) >= {"t_s", "heading_deg", "r1_m", "r1_sigma_m", "accel_bias_mps2"}


def _instrument(seed: int, profile, imu: ImuErrors) -> Scenario:
    return Scenario.with_arms(40 * DEG, 100.0, 123 * DEG, 0.2 * DEG, 0.4 * DEG, profile, imu,
                              r1_m=25 * MM, r2_m=35 * MM, outer_arm_m=(12 * MM, -6 * MM),
                              seed=seed)


def test_calibration_then_constant_rate_run(tmp_path):
    """Calibrate the arms on a reciprocating run, write/read the YAML, then a constant-rate run of
    the same instrument holds them as a prior: its accelerometer bias becomes observable and
    lands within 3 sigma, where without the file it is not observable."""
    imu = ImuErrors.preset("navgrade", seed=21)           # one instrument, two runs
    log1 = simulate(_instrument(1, reciprocate(30 * DEG, 1, 300.0), imu))
    cal, est1 = calibrate(log1, NAVGRADE, source="run1")
    assert cal.observable["r1"] and cal.observable["r2"]
    assert abs(cal.r1_m - 25 * MM) < 3 * cal.sigmas[0] and cal.sigmas[0] < 1 * MM
    save_calibration(cal, tmp_path / "arms.yaml", tmp_path / "arms.json")
    back = load_calibration(tmp_path / "arms.yaml")
    assert np.allclose(back.vector, cal.vector) and np.allclose(back.covariance, cal.covariance)
    assert json.loads((tmp_path / "arms.json").read_text())["northfinder"]["r1_m"] == cal.r1_m

    from northfinder.graph.io.validate import check_log

    log2, _ = check_log(simulate(_instrument(2, constant_rate(30 * DEG, 305.0, ramp_s=2.0), imu))
                        .slice_time(5.0, 305.0))
    plain = smooth_batch(log2, NAVGRADE)
    assert not plain.observable["accel_bias_x"]
    held = smooth_batch(log2, NAVGRADE, ModelOptions(calib=back))
    assert held.observable["accel_bias_x"] and held.observable["accel_bias_y"]
    err = held.accel_bias - np.array(log2.truth["accel_bias_mps2"])
    assert np.all(np.abs(err) < 3 * held.accel_bias_sigma)


def test_calibrate_refuses_a_log_that_cannot_see_the_arms():
    """A constant-rate log cannot calibrate the arms: a clear error instead of a file that only
    repeats the prior."""
    from northfinder.graph.errors import NorthfinderError
    from northfinder.graph.io.validate import check_log

    imu = ImuErrors.preset("navgrade", seed=22)
    log, _ = check_log(simulate(_instrument(3, constant_rate(30 * DEG, 125.0, ramp_s=2.0), imu))
                       .slice_time(5.0, 125.0))
    with pytest.raises(NorthfinderError, match="not observable"):
        calibrate(log, NAVGRADE)


def test_random_walk_biases_batch():
    """Biases as a random walk (one per 60 s segment, built-in between factors): on a log whose
    accelerometer biases wander 10x the navgrade rate, the first segment's bias (compared with
    the initial truth: the walk moves it ~0.8 ug within the segment) and the heading are within
    3 sigma, and each bias segment is a separate estimate."""
    from dataclasses import replace as dc_replace

    from northfinder.factors.imu_noise import ImuNoise
    from northfinder.factors.units import UG

    noisy = dc_replace(NAVGRADE, accelerometer_random_walk=NAVGRADE.accelerometer_random_walk * 10)
    imu = dc_replace(ImuErrors.preset("navgrade", seed=31), noise=noisy)
    sc = _instrument(31, reciprocate(30 * DEG, 1, 300.0), imu)
    log = simulate(sc)
    est = smooth_batch(log, noisy, ModelOptions(bias_segment_s=60.0))
    segs = est.extra["bias_segments"]
    assert segs is not None and len(segs["accel_bias_mps2"]) == 5
    err = est.accel_bias - np.array(log.truth["accel_bias_mps2"])
    assert np.all(np.abs(err) < 3 * est.accel_bias_sigma), err / UG
    from northfinder.factors.attitude import wrap_pi

    assert abs(wrap_pi(est.heading - log.truth["heading_deg"] * DEG)) < 3 * est.heading_sigma
    assert isinstance(noisy, ImuNoise)


def test_window_streams_from_file_like_in_memory(tmp_path):
    """smooth_window over northfinder.graph.io.iter_log pieces of a file gives the same answer as over the
    in-memory log (the streaming path that bounds memory on long logs)."""
    from northfinder.graph.cli.main import main
    from northfinder.graph.io import iter_log, read_log

    p = tmp_path / "run.mcap"
    assert main(["simulate", "-o", str(p), "--duration", "150", "--quiet", "--seed", "9"]) == 0
    a = smooth_window(read_log(p), NAVGRADE, window_s=40.0).estimate
    b = smooth_window(iter_log(p, chunk_s=25.0), NAVGRADE, window_s=40.0).estimate
    assert abs(a.heading - b.heading) < 1e-6 * a.heading_sigma
    assert np.allclose(a.arms, b.arms, rtol=0, atol=1e-6 * a.arms_sigma.max())
    assert a.samples == b.samples
