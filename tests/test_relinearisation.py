"""The batch's linearisation point: the z scale started from the encoder, and the outer loop
stopping only where one more re-linearisation would not move the answer (the lever terms use the
linearisation point's rates)."""
from __future__ import annotations

import numpy as np
import pytest

from northfinder.factors.imu_noise import NAVGRADE
from northfinder.factors.preintegration import keyframe_indices
from northfinder.factors.units import DPH, UG
from northfinder.graph import batch
from northfinder.graph.model import ModelOptions
from northfinder.sim import ImuErrors
from tests.sim_cases import simulate_case


def _errors(noise, s_z: float) -> ImuErrors:
    return ImuErrors(noise, np.array([1.0, -2.0, 0.5]) * 0.01 * DPH,
                     np.array([50.0, -40.0, 30.0]) * UG, s_z)


@pytest.mark.parametrize("s_true", [-2e-5, 35e-6])
def test_encoder_scale_start_is_the_scale(s_true: float) -> None:
    """On a noise-free log the encoder start is the simulated z scale to 1e-7; 0 without one."""
    _, log = simulate_case("reciprocate", 60.0, _errors(None, s_true), seed=2)
    kf = keyframe_indices(log.t, 1.0)
    assert batch.encoder_scale_start(log, kf) == pytest.approx(s_true, abs=1e-7)
    _, bare = simulate_case("reciprocate", 60.0, _errors(None, s_true), seed=2, encoder=False)
    assert batch.encoder_scale_start(bare, kf) == 0.0


def _solve(log, opts, force_passes: int | None = None):
    if force_passes is None:
        sol = batch.solve(log, NAVGRADE, opts, lat_rad=log.latitude_rad)
    else:
        orig = batch._moved
        batch._moved = lambda *a, **k: True
        try:
            sol = batch.solve(log, NAVGRADE, opts, lat_rad=log.latitude_rad,
                              max_outer=force_passes)
        finally:
            batch._moved = orig
    est = batch.estimate_from_solution(log, NAVGRADE, opts, sol, log.latitude_rad, 0.0, "t")
    return sol, est


@pytest.mark.parametrize("extended", [False, True])
def test_batch_stops_at_its_fixed_point(extended: bool) -> None:
    """With a 20 ppm z scale (below the old 30 ppm re-linearisation step) the answer equals the
    one after three forced re-linearisations within 2e-3 sigma in every parameter."""
    _, log = simulate_case("reciprocate", 180.0, _errors(NAVGRADE, 20e-6), seed=4)
    opts = ModelOptions(instrument_model="extended" if extended else "basic")
    sol, est = _solve(log, opts)
    _, ref = _solve(log, opts, force_passes=3)
    d = np.abs(est.values - ref.values) / ref.sigmas
    assert float(np.max(d)) < 2e-3, (sol.outer, np.round(d, 4))
