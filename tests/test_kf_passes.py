"""The fast KF passes (graph/kf/passes.py: bulk-precomputed maps, the update multiplied out,
the open loop's nominal by prefix scans) give the per-interval reference recursion's answer
(tests/kf_reference.py, the code they replaced) to round-off, closed and open loop, with and
without the arm states."""
from __future__ import annotations

import numpy as np
import pytest

from northfinder.factors.earth import g_n, omega_ie_n
from northfinder.factors.imu_noise import NAVGRADE
from northfinder.graph.kf import filter as F
from northfinder.graph.kf import passes
from northfinder.graph.kf.arms import parse_arms
from northfinder.graph.kf.stream import IntervalStream
from northfinder.sim import ImuErrors
from tests import kf_reference as ref
from tests.sim_cases import simulate_case


@pytest.fixture(scope="module")
def log():
    """A 4-min navigation-grade reciprocating log with an encoder."""
    return simulate_case("reciprocate", 240.0, ImuErrors.preset("navgrade", seed=75), seed=75)[1]


def _setup(log, augment):
    cfg = F.KfConfig(coarse_s=60.0)
    spec = parse_arms((0.03, 0.03) if not augment else "none")
    w_ie, g = omega_ie_n(log.latitude_rad), g_n(log.latitude_rad, log.height_m)
    step = F._samples_per_interval(log, cfg)
    s = IntervalStream(spec, augment, step, cfg.coarse_s, cfg.domega_window_s, log.rate_hz,
                       w_ie, g, True, 1)
    chunks = list(s.chunks([log]))
    m = F._model(NAVGRADE, spec, cfg, augment, s.kf_interval_s())
    return chunks, s.C_coarse, m, w_ie, g


def _same(new, old):
    sd = np.sqrt(np.diag(old.P_end))
    np.testing.assert_allclose(new.P_end, old.P_end, rtol=1e-7, atol=1e-12 * sd.max() ** 2)
    np.testing.assert_allclose(np.sqrt(np.diag(new.P_end)), sd, rtol=1e-7)
    assert np.abs(new.C_end - old.C_end).max() < 1e-4 * sd[:3].min()   # 1e-5 measured
    for a, b, s in ((new.eps, old.eps, sd[6:9]), (new.nab, old.nab, sd[9:12]),
                    (new.xi, old.xi, sd[12:15])):
        assert np.all(np.abs(a - b) < 1e-6 * s)
    assert new.rec_j == old.rec_j and new.intervals == old.intervals
    for Pn, Po in zip(new.rec_P, old.rec_P, strict=True):
        np.testing.assert_allclose(np.sqrt(np.diag(Pn)), np.sqrt(np.diag(Po)), rtol=1e-8)


@pytest.mark.parametrize("augment", [True, False], ids=["augment", "compensate"])
def test_closed_and_open_loop_passes_match_the_reference(log, augment):
    """Closed loop from the coarse attitude, then the open loop about its result: estimates
    within 1e-6 sigma (the attitude 1e-4), sigmas to 1e-7 relative (4e-9 measured), the
    recorded epochs and their sigmas too."""
    chunks, C_coarse, m, w_ie, g = _setup(log, augment)
    nz = passes.Noise(m.Qc, m.R)
    old1 = ref._filter_pass(chunks, C_coarse, m.P0, m.Qc, m.R, w_ie, g, 50)
    new1 = passes.closed_loop_pass(chunks, C_coarse, m.P0, nz, w_ie, g, 50)
    _same(new1, old1)
    n = m.P0.shape[0]
    x0 = np.zeros(n)
    C0 = passes.rot(*old1.xi.tolist()) @ C_coarse
    x0[passes.PHI] = x0[passes.XI] = F._log_rot(C_coarse @ C0.T)
    x0[passes.EPS], x0[passes.NAB] = -old1.eps, -old1.nab
    nominal = (old1.eps, old1.nab, old1.dp)
    old2 = ref._filter_pass(chunks, C0, m.P0, m.Qc, m.R, w_ie, g, 50, closed_loop=False,
                            nominal=nominal, x0=x0)
    new2 = passes.open_loop_pass(chunks, C0, m.P0, nz, w_ie, g, 50, nominal=nominal, x0=x0)
    _same(new2, old2)


def test_rodrigues_and_prefix_scans_are_exact():
    """The float Rodrigues equals factors.so3.exp; the prefix product and the affine scan equal
    their sequential loops."""
    from northfinder.factors.so3 import exp

    rng = np.random.default_rng(5)
    for v in (rng.normal(size=3), 1e-9 * rng.normal(size=3), np.zeros(3)):
        np.testing.assert_allclose(passes.rot(*v.tolist()), exp(v), atol=1e-15)
    D = exp(0.1 * rng.normal(size=(37, 3)))
    seq = [D[0]]
    for d in D[1:]:
        seq.append(seq[-1] @ d)
    np.testing.assert_allclose(passes._prefix_matmul(D), np.array(seq), atol=1e-13)
    A = np.eye(3) + 0.01 * rng.normal(size=(37, 3, 3))
    c, v0 = rng.normal(size=(37, 3)), rng.normal(size=3)
    v, out = v0, []
    for k in range(37):
        v = A[k] @ v + c[k]
        out.append(v)
    np.testing.assert_allclose(passes._affine_scan(A, c, v0), np.array(out), atol=1e-12)


def test_blocked_quaternion_scan_equals_the_full_scan():
    """mechanisation.quat_scan (blocks + a scan of their totals) gives the rotations of
    factors.so3.quat_prefix_product over the whole array, for lengths around the block size."""
    from northfinder.factors.so3 import quat_exp, quat_prefix_product, quat_to_matrix
    from northfinder.graph.kf.mechanisation import quat_scan

    rng = np.random.default_rng(6)
    for n in (1, 15, 16, 17, 1000):
        q = quat_exp(0.05 * rng.normal(size=(n, 3)))
        np.testing.assert_allclose(quat_to_matrix(quat_scan(q)),
                                   quat_to_matrix(quat_prefix_product(q, renormalise=True)),
                                   atol=1e-14)
