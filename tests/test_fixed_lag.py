"""graph.fixed_lag: a window that folds what leaves its lag into a linear prior gives the full
problem's answer on what stays (exactly for a linear-Gaussian chain, to the linearisation error
on a rotation chain), and bounds the number of variables and factors it holds."""
from __future__ import annotations

import gtsam
import numpy as np

from northfinder.graph.fixed_lag import FixedLagGraph

C = gtsam.symbol("c", 0)   # a constant seen by every measurement (re-stamped, never leaves)


def _x(k: int) -> int:
    return gtsam.symbol("r", k)


def _chain(n: int, rng: np.random.Generator, rot: bool) -> list[gtsam.NonlinearFactorGraph]:
    """Per step k: a relative measurement x_{k-1} -> x_k, an absolute one of x_k + c (vectors)
    or of x_k (rotations), and at k = 0 priors on x_0 and c."""
    out = []
    for k in range(n):
        g = gtsam.NonlinearFactorGraph()
        if rot:
            if k == 0:
                g.add(gtsam.PriorFactorRot3(_x(0), gtsam.Rot3(), gtsam.noiseModel.Isotropic.Sigma(3, 0.1)))
            else:
                d = gtsam.Rot3.Expmap(np.array([0.0, 0.0, 0.3]) + 0.01 * rng.standard_normal(3))
                g.add(gtsam.BetweenFactorRot3(_x(k - 1), _x(k), d,
                                              gtsam.noiseModel.Isotropic.Sigma(3, 0.01)))
            z = gtsam.Rot3.Expmap(np.array([0.0, 0.0, 0.3 * k]) + 0.05 * rng.standard_normal(3))
            g.add(gtsam.PriorFactorRot3(_x(k), z, gtsam.noiseModel.Isotropic.Sigma(3, 0.05)))
        else:
            if k == 0:
                g.add(gtsam.PriorFactorVector(_x(0), np.zeros(2), gtsam.noiseModel.Isotropic.Sigma(2, 1.0)))
                g.add(gtsam.PriorFactorVector(C, np.zeros(2), gtsam.noiseModel.Isotropic.Sigma(2, 1.0)))
            else:
                g.add(gtsam.BetweenFactorVector(_x(k - 1), _x(k), rng.standard_normal(2),
                                                gtsam.noiseModel.Isotropic.Sigma(2, 0.1)))
            # a measurement of x_k + c: x_k and c correlate through the whole chain
            noise = gtsam.noiseModel.Isotropic.Sigma(2, 0.3)
            z = rng.standard_normal(2)
            g.add(gtsam.CustomFactor(noise, [_x(k), C], _sum_error(z)))
        out.append(g)
    return out


def _sum_error(z: np.ndarray):
    def f(this, v, H):
        if H is not None:
            H[0] = np.eye(2)
            H[1] = np.eye(2)
        return v.atVector(this.keys()[0]) + v.atVector(this.keys()[1]) - z
    return f


def _run(steps: list[gtsam.NonlinearFactorGraph], lag: float, rot: bool
         ) -> tuple[FixedLagGraph, gtsam.Values, list[int]]:
    fl, full = FixedLagGraph(), gtsam.NonlinearFactorGraph()
    start = gtsam.Values()
    sizes = []
    for k, g in enumerate(steps):
        v = gtsam.Values()
        if rot:
            v.insert(_x(k), gtsam.Rot3.Expmap(np.array([0.0, 0.0, 0.3 * k])))
        else:
            v.insert(_x(k), np.zeros(2))
            if k == 0:
                v.insert(C, np.zeros(2))
        stamps = {_x(k): float(k)}
        if not rot:
            stamps[C] = float(k)
        fl.add(g, v, stamps)
        fl.optimise(100)
        fl.marginalise_older_than(k - lag)
        sizes.append(len(fl.factors))
        full.push_back(g)
        start.insert(v)
    res = gtsam.LevenbergMarquardtOptimizer(full, start).optimize()
    return fl, res, sizes


def test_linear_chain_marginalisation_is_exact():
    """A linear-Gaussian chain of 60 steps with a lag of 5: the window's estimate of the last
    state and the constant equal the full least-squares solution to 1e-9, and the window holds
    at most lag + 2 variables and a bounded number of factors."""
    rng = np.random.default_rng(1)
    fl, full, sizes = _run(_chain(60, rng, rot=False), 5.0, rot=False)
    for key in (_x(59), C):
        np.testing.assert_allclose(fl.values.atVector(key), full.atVector(key), atol=1e-9)
    assert fl.values.size() <= 5 + 2
    assert max(sizes[20:]) == max(sizes[10:20])


def test_rotation_chain_matches_the_full_problem():
    """A Rot3 chain (nonlinear): the window's last attitude is the full problem's to 1e-3 of a
    measurement's 0.05 rad sigma (the marginalised factors keep their linearisation at the
    estimate of when they left: measured 1.7e-5 rad)."""
    rng = np.random.default_rng(2)
    fl, full, _ = _run(_chain(40, rng, rot=True), 4.0, rot=True)
    d = gtsam.Rot3.Logmap(full.atRot3(_x(39)).between(fl.values.atRot3(_x(39))))
    assert np.max(np.abs(d)) < 5e-5


def test_marginalised_keys_are_reported():
    """marginalise_older_than returns the keys it removed with their estimates then."""
    rng = np.random.default_rng(3)
    fl = FixedLagGraph()
    for k, g in enumerate(_chain(4, rng, rot=False)):
        v = gtsam.Values()
        v.insert(_x(k), np.zeros(2))
        if k == 0:
            v.insert(C, np.zeros(2))
        fl.add(g, v, {_x(k): float(k), C: float(k)})
    fl.optimise(100)
    x0 = fl.values.atVector(_x(0)).copy()
    gone = fl.marginalise_older_than(1.5)
    assert set(gone.keys) == {_x(0), _x(1)}
    np.testing.assert_array_equal(gone.values.atVector(_x(0)), x0)
    assert not fl.values.exists(_x(0)) and fl.values.exists(_x(2)) and fl.values.exists(C)
