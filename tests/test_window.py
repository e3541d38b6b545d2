"""The one fixed-lag window (graph.window over graph.fixed_lag) against the batch on the same log:
with and without an encoder, basic and extended model, Huber loss and bias segments; its state
stays bounded by the lag, and it is minimised by graph.lm's Levenberg-Marquardt."""
from __future__ import annotations

import numpy as np
import pytest

from northfinder.factors.base_motion import BaseMotion
from northfinder.factors.imu_noise import NAVGRADE
from northfinder.graph import fixed_lag
from northfinder.graph import window as W
from northfinder.graph.batch import smooth_batch
from northfinder.graph.calibration import ArmCalibration
from northfinder.graph.model import ModelOptions
from northfinder.graph.window import iter_chunks, smooth_window
from northfinder.sim import ImuErrors
from tests.sim_cases import simulate_case

OPTIONS = {"basic": ModelOptions(instrument_model="basic"),
           "fixed_base": ModelOptions(instrument_model="basic", base_motion=None), "huber": ModelOptions(robust_k=1.5, instrument_model="basic"),
           "segments": ModelOptions(bias_segment_s=60.0, instrument_model="basic"),
           "extended": ModelOptions(instrument_model="extended"),
           # a calibration prior (correlated arms and z scale: one Gaussian on (P, S))
           "calib": ModelOptions(instrument_model="basic", calib=ArmCalibration(
               0.03, 0.03, np.array([0.01, -0.008]), 1e-5,
               np.diag([4e-8, 4e-8, 1e-6, 1e-6, 1e-10]) + 1e-9 * np.ones((5, 5))))}
#: heading tolerance against the batch [sigma]: the window's marginalised past keeps its
#: linearisation; measured on these logs (lag 60 s): basic / huber / segments 3e-4 with an
#: encoder, 7e-4 without; calib 3e-4 / 4e-3; extended 0.06 (its z asymmetry and z-sensitivity
#: move between the window's updates while the marginalised rows stay where they were
#: linearised)
HEADING_TOL = {"basic": 1e-3, "fixed_base": 1e-3, "huber": 1e-3, "segments": 1e-3,
               "calib": 1e-2, "extended": 0.1}


@pytest.fixture(scope="module", params=[True, False], ids=["encoder", "no-encoder"])
def log(request):
    """A 240 s navigation-grade reciprocating log, with or without encoder."""
    return simulate_case("reciprocate", 240.0, ImuErrors.preset("navgrade", seed=7),
                         encoder=request.param, seed=7)[1]


@pytest.mark.parametrize("name", sorted(OPTIONS))
def test_window_agrees_with_the_batch(log, name):
    """Window (lag 60 s) and batch on the same log: heading within HEADING_TOL sigma, every
    value within 0.1 sigma, every sigma within 5 % (measured: 0.15 % at most), chi2/dof to
    0.2 %, the same attitude reported (base with an encoder, the IMU's at t0 without)."""
    opts = OPTIONS[name]
    b = smooth_batch(log, NAVGRADE, opts)
    w = smooth_window(iter_chunks(log, 60.0), NAVGRADE, opts, window_s=60.0).estimate
    held = b.sigmas > 0
    assert abs(w.values[0] - b.values[0]) < HEADING_TOL[name] * b.sigmas[0]
    assert np.all(np.abs(w.values - b.values)[held] < 0.1 * b.sigmas[held])
    np.testing.assert_allclose(w.sigmas[held], b.sigmas[held], rtol=0.05)
    assert w.extra["chi2_per_dof"] == pytest.approx(b.extra["chi2_per_dof"], rel=2e-3)
    assert w.heading_of == b.heading_of == ("base" if log.has_encoder else "imu_t0")
    assert w.observable == b.observable
    if name == "segments":
        assert len(w.extra["bias_segments"]["gyro_bias_radps"]) == 4


def test_window_state_is_bounded_by_the_lag(log, monkeypatch):
    """After every update the window holds at most lag + one update of keyframes (plus the
    first keyframe without an encoder) and, with 30 s bias segments, at most the segments
    those keyframes span plus the first: memory does not grow with the log."""
    sizes: list[tuple[int, int]] = []
    real = W.WindowSmoother.add

    def add(self, *a, **k):
        t = real(self, *a, **k)
        sizes.append((len(self.fw.x.R), len(self.fw.segs)))
        return t

    monkeypatch.setattr(W.WindowSmoother, "add", add)
    smooth_window(iter_chunks(log, 60.0), NAVGRADE, ModelOptions(bias_segment_s=30.0),
                  window_s=40.0, update_s=20.0)
    n_kf, n_seg = np.array(sizes).T
    assert len(sizes) >= 10
    assert n_kf.max() <= 40 + 20 + 2 and n_seg.max() <= (40 + 20) // 30 + 2
    assert n_seg[-1] < 240 // 30   # segments left on the way


def test_window_is_minimised_by_the_one_levenberg_marquardt(log, monkeypatch):
    """Every update of the window runs graph.lm.levenberg_marquardt on the window itself (the
    window is a graph.lm problem: error, linearize, retract)."""
    calls: list[object] = []
    real = fixed_lag.levenberg_marquardt

    def lm(problem, x, **kw):
        calls.append(problem)
        return real(problem, x, **kw)

    monkeypatch.setattr(fixed_lag, "levenberg_marquardt", lm)
    r = smooth_window(iter_chunks(log, 60.0), NAVGRADE, window_s=60.0)
    assert len(calls) >= len(r.series["t_s"]) > 3
    assert all(isinstance(p, fixed_lag.FixedLagWindow) for p in calls)


def test_window_agrees_with_the_batch_on_a_tilting_base():
    """On a reciprocating navigation-grade log whose base tilts (0.5 / -0.25 deg/h and a
    6-minute cycle), window (lag 60 s) and batch with the moving base agree: heading within
    5e-3 sigma, every sigma within 5 %, chi2/dof to 0.2 %; both within 3 sigma of the truth."""
    from dataclasses import replace

    from northfinder.sim import simulate
    from northfinder.sim.installation import Installation
    from tests.sim_cases import scenario

    inst = Installation.from_datasheet(base_tilt_rate_arcsec_per_h=(1800.0, -900.0),
                                       base_tilt_amplitude_arcsec=(100.0, 60.0),
                                       base_tilt_period_h=0.1)
    sc = replace(scenario("reciprocate", 240.0, ImuErrors.preset("navgrade", seed=8), seed=8),
                 installation=inst)
    log = simulate(sc)
    opts = ModelOptions(instrument_model="basic", base_motion=BaseMotion())
    b = smooth_batch(log, NAVGRADE, opts)
    w = smooth_window(iter_chunks(log, 60.0), NAVGRADE, opts, window_s=60.0).estimate
    held = b.sigmas > 0
    assert abs(w.values[0] - b.values[0]) < 5e-3 * b.sigmas[0]
    np.testing.assert_allclose(w.sigmas[held], b.sigmas[held], rtol=0.05)
    assert w.extra["chi2_per_dof"] == pytest.approx(b.extra["chi2_per_dof"], rel=2e-3)
    err = (b.values[0] - sc.heading_rad + np.pi) % (2 * np.pi) - np.pi
    assert abs(err) < 3 * b.sigmas[0]
