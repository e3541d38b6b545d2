"""The bulk path's Levenberg-Marquardt (graph.linearize): its early stop on a rejected step gives the
answer of the full damping cascade with fewer trial errors. The bulk linear system, error and
information against GTSAM's own are tests/test_gtsam_graph.py."""
from __future__ import annotations

import numpy as np
import pytest

from northfinder.factors.imu_noise import NAVGRADE
from northfinder.graph import linearize as lz
from northfinder.graph.batch import smooth_batch
from tests.test_gtsam_graph import CASES, _log


@pytest.mark.parametrize("case", ["extended", "no_encoder", "imu_gap"])
def test_lm_early_stop_same_answer_fewer_solves(case, monkeypatch):
    """LM's stop on a rejected step that predicts no decrease above tolerance
    (graph.lm.nothing_to_gain) gives the same values as the old lambda cascade to 1e12 within
    1e-5 sigma (a step the cascade still accepts is inside LM's tolerance; measured 1.6e-6,
    1.5e-8, 1.3e-11 sigma) and sigmas to 1e-8, with fewer trial errors where a step is
    rejected (these 60-s cases: 31 -> 11, 22 -> 5; the gap case, whose runs after the lever
    shift (graph.lever) start at their minimum, 12 -> 12; 10 min: 23 -> 4 extended, 12 -> 4
    basic)."""
    from northfinder.graph import lm

    opts, encoder, gap, shock = CASES[case]
    sc, log = _log(encoder, gap, shock)
    calls: list[float] = []
    real_error = lz.error

    def counted(*args, **kw):
        calls.append(0.0)
        return real_error(*args, **kw)

    monkeypatch.setattr(lm.lz, "error", counted)
    new = smooth_batch(log, NAVGRADE, opts, lat_rad=sc.latitude_rad)
    n_new = len(calls)
    monkeypatch.setattr(lm, "nothing_to_gain", lambda *a: False)
    calls.clear()
    old = smooth_batch(log, NAVGRADE, opts, lat_rad=sc.latitude_rad)
    assert n_new < len(calls) if case != "imu_gap" else n_new <= len(calls)
    np.testing.assert_allclose(new.sigmas, old.sigmas, rtol=1e-8, atol=0)
    held = old.sigmas > 0
    assert np.all(np.abs(new.values - old.values)[held] <= 1e-5 * old.sigmas[held])
    assert new.extra["iterations"] == old.extra["iterations"]
