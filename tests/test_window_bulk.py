"""The sliding window on bulk factors (graph.window_bulk, graph.bulk_window) gives the answer of
the window on the per-factor CustomFactor graph (graph.fixed_lag) to round-off: same problem,
same marginalisation, the linear system built in one numpy pass per factor kind."""
from __future__ import annotations

import numpy as np
import pytest

from northfinder.factors.imu_noise import NAVGRADE
from northfinder.graph import window as W
from northfinder.graph.model import ModelOptions
from northfinder.graph.window import iter_chunks, smooth_window
from northfinder.sim import ImuErrors
from tests.sim_cases import simulate_case


@pytest.fixture(scope="module")
def log():
    """A 240 s navigation-grade reciprocating log with encoder (several marginalisations)."""
    return simulate_case("reciprocate", 240.0, ImuErrors.preset("navgrade", seed=71), seed=71)[1]


def _both(log, opts, monkeypatch):
    out = []
    for bulk in (False, True):
        monkeypatch.setattr(W, "USE_BULK", bulk)
        out.append(smooth_window(iter_chunks(log, 60.0), NAVGRADE, opts, window_s=40.0))
    return out


@pytest.mark.parametrize("opts", [ModelOptions(), ModelOptions(robust_k=1.5),
                                  ModelOptions(instrument_model="extended")],
                         ids=["basic", "huber", "extended"])
def test_bulk_window_equals_the_custom_factor_window(log, opts, monkeypatch):
    """Every value within 1e-5 sigma, every sigma to 1e-6, the series' headings to 1e-3 sigma
    (the first updates, of a few keyframes, stop at LM's tolerance: measured 1.6e-4), chi2/dof
    to 1e-3 (the misfit counts each row once either way, at nearly the same estimate)."""
    c, b = _both(log, opts, monkeypatch)
    ce, be = c.estimate, b.estimate
    assert np.all(np.abs(be.values - ce.values) < 1e-5 * ce.sigmas)
    np.testing.assert_allclose(be.sigmas, ce.sigmas, rtol=1e-6)
    assert be.extra["chi2_per_dof"] == pytest.approx(ce.extra["chi2_per_dof"], rel=1e-3)
    np.testing.assert_array_equal(b.series["t_s"], c.series["t_s"])
    dh = np.abs(b.series["heading_deg"] - c.series["heading_deg"]) / c.series["heading_sigma_deg"]
    assert dh.max() < 1e-3
    assert be.notes == ce.notes and be.observable == ce.observable


def test_bulk_window_is_used_with_an_encoder_only(log, monkeypatch):
    """The bulk path serves a log with encoder and constant biases; bias segments take the
    CustomFactor graph (their own keys leave the window one by one)."""
    seen = []
    real = W.WindowSmoother.add

    def add(self, *a, **k):
        t = real(self, *a, **k)
        seen.append(self.bw is not None)
        return t

    monkeypatch.setattr(W.WindowSmoother, "add", add)
    smooth_window(iter_chunks(log, 60.0), NAVGRADE, window_s=40.0)
    assert seen and all(seen)
    seen.clear()
    smooth_window(iter_chunks(log, 60.0), NAVGRADE, ModelOptions(bias_segment_s=60.0),
                  window_s=40.0)
    assert seen and not any(seen)
