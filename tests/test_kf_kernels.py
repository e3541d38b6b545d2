"""The compiled KF recursion (graph/kf/kernels.py) gives the numpy recursion's answer
(graph/kf/passes.py with ``compiled=False``) to round-off: closed and open loop, with and
without the arm states, with records across chunk boundaries and changing interval lengths;
and run_kf end to end gives the same estimate either way."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from northfinder.factors.earth import g_n, omega_ie_n
from northfinder.factors.imu_noise import NAVGRADE
from northfinder.graph.kf import filter as F
from northfinder.graph.kf import passes
from northfinder.graph.kf.arms import parse_arms
from northfinder.graph.kf.stream import IntervalStream
from northfinder.sim import ImuErrors
from tests.sim_cases import simulate_case


@pytest.fixture(scope="module")
def log():
    """A 4-min navigation-grade reciprocating log with an encoder (2400 KF intervals, four
    chunks)."""
    return simulate_case("reciprocate", 240.0, ImuErrors.preset("navgrade", seed=76), seed=76)[1]


def _setup(log, augment, uneven):
    cfg = F.KfConfig(coarse_s=60.0)
    spec = parse_arms((0.03, 0.03) if not augment else "none")
    w_ie, g = omega_ie_n(log.latitude_rad), g_n(log.latitude_rad, log.height_m)
    s = IntervalStream(spec, augment, F._samples_per_interval(log, cfg), cfg.coarse_s,
                       cfg.domega_window_s, log.rate_hz, w_ie, g, True, 1)
    chunks = list(s.chunks([log]))
    if uneven:      # every 97th interval 3 % longer: the length-dependent matrices change
        out = []
        for c in chunks:
            T = c.ii.T.copy()
            T[(c.j0 + np.arange(len(T))) % 97 == 0] *= 1.03
            out.append(dataclasses.replace(c, ii=dataclasses.replace(c.ii, T=T)))
        chunks = out
    m = F._model(NAVGRADE, spec, cfg, augment, s.kf_interval_s())
    return chunks, s.C_coarse, m, w_ie, g


def _close(a, b):
    """The two passes agree to round-off: covariances to 1e-8 of sqrt(P_ii P_kk), estimates to
    1e-7 sigma, attitudes to 1e-4 of the tilt sigma (the closed loop's 2400 fed-back
    rotations: 1.2e-5 measured, as between the numpy passes and tests/kf_reference.py), the
    same records, every update's NIS to 1e-6 relative."""
    sd = np.sqrt(np.diag(b.P_end))
    (sa, na), (sb, nb) = a.nis.blocks(), b.nis.blocks()
    assert a.nis.block == b.nis.block == 1 and np.all(na == 1) and np.all(nb == 1)
    assert len(sa) == len(sb) == a.intervals and np.all(sb > 0)
    np.testing.assert_allclose(sa, sb, rtol=1e-6, atol=0.0)
    assert (np.abs(a.P_end - b.P_end) / np.outer(sd, sd)).max() < 1e-8
    for x, y, s in ((a.eps, b.eps, sd[6:9]), (a.nab, b.nab, sd[9:12]), (a.xi, b.xi, sd[12:15])):
        assert np.all(np.abs(x - y) < 1e-7 * s)
    assert np.abs(a.C_end - b.C_end).max() < 1e-4 * sd[:3].min()
    assert a.rec_j == b.rec_j and a.rec_t == b.rec_t and a.intervals == b.intervals
    for Pa, Pb, xa, xb in zip(a.rec_P, b.rec_P, a.rec_x, b.rec_x, strict=True):
        s = np.sqrt(np.diag(Pb))
        assert (np.abs(Pa - Pb) / np.outer(s, s)).max() < 1e-8
        assert np.all(np.abs(xa - xb)[:6] < 1e-7 * s[6:12])


@pytest.mark.parametrize("uneven", [False, True], ids=["even", "uneven"])
@pytest.mark.parametrize("augment", [True, False], ids=["augment", "compensate"])
def test_compiled_passes_equal_the_numpy_passes(log, augment, uneven):
    """Closed loop from the coarse attitude and open loop about its result, recorded every 7th
    interval (records in every chunk, across the 600-interval chunk boundaries): compiled and
    numpy agree to round-off (measured ~1e-10 of the covariances' scale)."""
    chunks, C_coarse, m, w_ie, g = _setup(log, augment, uneven)
    nz = passes.Noise(m.Qc, m.R)
    a1, b1 = (passes.closed_loop_pass(chunks, C_coarse, m.P0, nz, w_ie, g, 7, compiled=c)
              for c in (True, False))
    assert len(a1.rec_j) == 2400 // 7 + 1
    _close(a1, b1)
    cfg = F.KfConfig(coarse_s=60.0)      # two passes: the open loop about b1's result
    (a2, _), (b2, _) = (F._final_pass(b1, chunks, C_coarse, w_ie, g, m, cfg, 7, compiled=c)
                        for c in (True, False))
    _close(a2, b2)
    # and the passes did estimate: the heading sigma fell from its 10-deg prior
    assert np.sqrt(a2.P_end[2, 2]) < 1e-2 * np.sqrt(m.P0[2, 2])


@pytest.mark.parametrize("arms,augment", [("none", False), ((0.03, 0.03), False), ("none", True)],
                         ids=["kf-none", "kf-comp", "kf-aug"])
def test_run_kf_gives_the_same_estimate_compiled_or_not(log, monkeypatch, arms, augment):
    """run_kf with the compiled recursion (forced on this 2400-interval log) and with the numpy
    one (what a log this short runs by default): the same parameters within 1e-6 sigma, the
    same sigmas to 1e-7 relative (4e-9 measured), the same NIS check and notes, the same
    convergence series; and each run took the path it was meant to."""
    calls = {"compiled": 0, "numpy": 0}

    def counted(f, key):
        def wrapped(*a, **k):
            calls[key] += 1
            return f(*a, **k)
        return wrapped

    for name, key in (("_per_interval_compiled", "compiled"), ("_open_compiled", "compiled"),
                      ("_per_interval", "numpy"), ("_open_numpy", "numpy")):
        monkeypatch.setattr(passes, name, counted(getattr(passes, name), key))

    def run(min_intervals):
        monkeypatch.setattr(F, "COMPILED_MIN_INTERVALS", min_intervals)
        return F.run_kf(log, NAVGRADE, arms=arms, augment=augment,
                        latitude_deg=log.site.get("latitude_deg"))

    default = F.COMPILED_MIN_INTERVALS
    est = run(0)
    assert calls == {"compiled": 8, "numpy": 0}      # 2 passes x 4 chunks
    ref = run(default)                                # the default: 2400 < 9000 intervals
    assert calls == {"compiled": 8, "numpy": 8}
    ok = ref.sigmas > 0
    assert np.all(np.abs(est.values - ref.values)[ok] < 1e-6 * ref.sigmas[ok])
    np.testing.assert_allclose(est.sigmas, ref.sigmas, rtol=1e-7, atol=0.0)
    assert est.extra["nis"]["updates"] == ref.extra["nis"]["updates"] == 2400
    np.testing.assert_allclose(est.extra["nis"]["window_mean"], ref.extra["nis"]["window_mean"],
                               rtol=1e-7, atol=0.0)
    assert est.notes == ref.notes
    assert est.series is not None and ref.series is not None
    assert est.series["t_s"] == ref.series["t_s"]
    np.testing.assert_allclose(est.series["heading_deg"], ref.series["heading_deg"],
                               rtol=0.0, atol=1e-6 * min(ref.series["heading_sigma_deg"]))


def test_a_numba_that_cannot_compile_leaves_the_numpy_recursion(log, monkeypatch):
    """When loading the kernels fails (a numba that cannot compile here), run_kf warns once and
    runs the numpy recursion: the same estimate as the numpy run, no exception."""
    from northfinder.graph.kf import kernels

    def broken(n_states=(15, 19)):
        raise RuntimeError("no LLVM target here")

    monkeypatch.setattr(kernels, "warm", broken)
    monkeypatch.setattr(passes, "_UNUSABLE", [])
    monkeypatch.setattr(F, "COMPILED_MIN_INTERVALS", 0)
    used = []
    orig = passes._per_interval
    monkeypatch.setattr(passes, "_per_interval", lambda *a, **k: used.append(1) or orig(*a, **k))
    with pytest.warns(RuntimeWarning, match="compiled recursion could not be loaded"):
        est = F.run_kf(log, NAVGRADE, latitude_deg=log.site.get("latitude_deg"))
    assert used and passes._UNUSABLE == ["RuntimeError: no LLVM target here"]
    monkeypatch.setattr(F, "COMPILED_MIN_INTERVALS", 10**9)
    ref = F.run_kf(log, NAVGRADE, latitude_deg=log.site.get("latitude_deg"))
    np.testing.assert_array_equal(est.values, ref.values)
