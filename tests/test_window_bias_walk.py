"""Biases as a random walk in the sliding window (``--bias-segment-s``): a new segment's biases
enter tied to the previous one by the random-walk factor, old segments leave with their
keyframes; the window's answer is the batch's with the same segments."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from northfinder.factors.attitude import wrap_pi
from northfinder.factors.imu_noise import NAVGRADE
from northfinder.factors.units import DEG
from northfinder.graph.batch import smooth_batch
from northfinder.graph.model import ModelOptions
from northfinder.graph.window import iter_chunks, smooth_window
from northfinder.sim import ImuErrors, simulate
from northfinder.sim.profiles import reciprocate
from tests.test_window_calib import _instrument

#: bias random walks 10x navgrade's (the simulator draws them with these densities)
WALKING = replace(NAVGRADE, accelerometer_random_walk=NAVGRADE.accelerometer_random_walk * 10,
                  gyroscope_random_walk=NAVGRADE.gyroscope_random_walk * 10)
SEGMENTS = ModelOptions(bias_segment_s=60.0, instrument_model="basic")


@pytest.fixture(scope="module", params=[31, 32])
def pair(request):
    """(window, batch, log) with 60 s bias segments on a 300 s log whose biases walk."""
    imu = replace(ImuErrors.preset("navgrade", seed=request.param), noise=WALKING)
    log = simulate(_instrument(request.param, reciprocate(30 * DEG, 1, 300.0), imu))
    b = smooth_batch(log, WALKING, SEGMENTS)
    w = smooth_window(iter_chunks(log, 60.0), WALKING, SEGMENTS, window_s=60.0).estimate
    return w, b, log


def test_window_segments_agree_with_the_batch(pair):
    """Every parameter within 0.01 sigma of the batch's, every sigma within 0.1 %, the same
    five segments (four of them marginalised on the way) and chi2/dof to 0.1 %."""
    w, b, _ = pair
    assert np.all(np.abs(w.values - b.values) < 0.01 * b.sigmas)
    np.testing.assert_allclose(w.sigmas, b.sigmas, rtol=1e-3)
    ws, bs = w.extra["bias_segments"], b.extra["bias_segments"]
    assert len(ws["gyro_bias_radps"]) == len(bs["gyro_bias_radps"]) == 5
    assert w.extra["chi2_per_dof"] == pytest.approx(b.extra["chi2_per_dof"], rel=1e-3)


def test_window_segments_heading_error_is_sane(pair):
    """The window's heading is within 3 sigma of the truth, with no "not to be trusted" note."""
    w, _, log = pair
    z = wrap_pi(w.heading - log.truth["heading_deg"] * DEG) / w.heading_sigma
    assert abs(z) < 3.0
    assert not any("not to be trusted" in n for n in w.notes)


def test_window_segment_biases_are_the_batch_s(pair):
    """The segments still in the window at the end have the batch's biases to 0.05 of the prior
    sigma; those that left carry their estimate from then (less data: within 1 prior sigma of
    the batch's final one, not equal)."""
    w, b, _ = pair
    n_in = int(np.ceil(60.0 / 60.0)) + 1   # segments younger than the lag at the end
    for key, sig in (("accel_bias_mps2", NAVGRADE.accelerometer_bias_sigma),
                     ("gyro_bias_radps", NAVGRADE.gyroscope_bias_sigma)):
        ws, bs = np.array(w.extra["bias_segments"][key]), np.array(b.extra["bias_segments"][key])
        d = np.abs(ws - bs) / sig
        assert np.max(d[0]) < 0.05 and np.max(d[-n_in:]) < 0.05, d
        assert np.max(d) < 1.0, d


def test_cli_window_with_bias_segments(tmp_path):
    """``smooth --window 40 --bias-segment-s 30`` exits 0 and writes the segments to the JSON."""
    from northfinder.graph.cli.main import main

    log, out = tmp_path / "run.mcap", tmp_path / "est.json"
    assert main(["simulate", "-o", str(log), "--duration", "120", "--quiet", "--seed", "4"]) == 0
    assert main(["smooth", str(log), "--window", "40", "--bias-segment-s", "30", "--json",
                 str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert len(d["bias_segments"]["gyro_bias_radps"]) == 4
    assert set(d["timing_s"]) >= {"build", "solve", "marginalise", "covariances"}
