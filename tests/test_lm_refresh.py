"""graph.lm's ``refresh`` hook (the batch's lever shift inside one LM run): a problem handed back
after an accepted step is the one LM goes on minimising, and a step that changed it never ends
the run; and its crawl rule: a run that only creeps ends, not converged, long before its budget."""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from northfinder.graph.lm import levenberg_marquardt

KEY = gtsam.symbol("q", 0)


@dataclass
class GraphProblem:
    """A ``gtsam.NonlinearFactorGraph`` over ``gtsam.Values`` as a :class:`Problem` (a user's
    own graph, or the CustomFactor graph of graph.factor_rows.custom_graph); ``dims`` the tangent
    dimension of every variable (:meth:`of`)."""

    graph: gtsam.NonlinearFactorGraph
    dims: dict[int, int]

    @classmethod
    def of(cls, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> GraphProblem:
        """The problem of ``graph`` over the variables of ``values``."""
        zero = values.zeroVectors()
        return cls(graph, {k: len(zero.at(k)) for k in values.keys()})

    def error(self, x: gtsam.Values) -> float:
        """``graph.error(x)``."""
        return float(self.graph.error(x))

    def linearize(self, x: gtsam.Values) -> gtsam.GaussianFactorGraph:
        """``graph.linearize(x)``."""
        return self.graph.linearize(x)

    def retract(self, x: gtsam.Values, delta: gtsam.VectorValues) -> tuple[gtsam.Values, float]:
        """``x.retract(delta)``."""
        return x.retract(delta), float(np.max(np.abs(delta.vector()), initial=0.0))

    def damping(self, lam: float) -> gtsam.GaussianFactorGraph:
        """``sqrt(lam) I`` on every variable."""
        g = gtsam.GaussianFactorGraph()
        sq = np.sqrt(lam)
        for key, d in self.dims.items():
            g.add(gtsam.JacobianFactor(key, sq * np.eye(d), np.zeros(d),
                                       gtsam.noiseModel.Unit.Create(d)))
        return g

    def ordering(self) -> None:
        """GTSAM's default (COLAMD)."""
        return None


def _graph(mean: np.ndarray) -> gtsam.NonlinearFactorGraph:
    g = gtsam.NonlinearFactorGraph()
    g.add(gtsam.PriorFactorVector(KEY, mean, gtsam.noiseModel.Isotropic.Sigma(3, 0.1)))
    return g


def test_refreshed_graph_is_minimised() -> None:
    """A prior whose mean moves once after the first accepted step: LM ends at the new mean
    (to 1e-9), with the refreshed graph's error, after more iterations than without it."""
    v0 = gtsam.Values()
    v0.insert(KEY, np.zeros(3))
    first, moved = np.array([1.0, -2.0, 0.5]), np.array([1.1, -1.9, 0.4])
    calls: list[int] = []

    def refresh(values: gtsam.Values) -> GraphProblem | None:
        calls.append(1)
        return GraphProblem.of(_graph(moved), values) if len(calls) == 1 else None

    plain = levenberg_marquardt(GraphProblem.of(_graph(first), v0), v0)
    res = levenberg_marquardt(GraphProblem.of(_graph(first), v0), v0, refresh=refresh)
    np.testing.assert_allclose(plain.state.atVector(KEY), first, atol=1e-9)
    np.testing.assert_allclose(res.state.atVector(KEY), moved, atol=1e-9)
    assert res.error < 1e-12 and res.converged
    assert res.iterations > plain.iterations and len(calls) >= 2


@dataclass
class CreepingProblem(GraphProblem):
    """The prior's problem whose linear system understates the residual by ``shrink``: every
    Gauss-Newton step goes ``shrink`` of the way (x16 with graph.lm's step stretch) and lowers
    the error by ~``32 shrink`` of it, as LM creeps along a stiff constraint."""

    shrink: float = 1e-9

    def linearize(self, x: gtsam.Values) -> gtsam.GaussianFactorGraph:
        """The true Jacobian with the right-hand side scaled by ``shrink``."""
        r = x.atVector(KEY) - np.array([100.0, 0.0, 0.0])
        g = gtsam.GaussianFactorGraph()
        g.add(gtsam.JacobianFactor(KEY, np.eye(3) / 0.1, -self.shrink * r / 0.1,
                                   gtsam.noiseModel.Unit.Create(3)))
        return g


def test_a_creeping_run_ends_not_converged_after_the_crawl_rule() -> None:
    """A run whose every step lowers the error by only ~3e-8 of it (above the stopping
    tolerance) ends, not converged, at graph.lm.CRAWL_AFTER iterations instead of spending its
    budget; the same problem with honest steps (shrink 1) converges in a few."""
    from northfinder.graph.lm import CRAWL_AFTER

    x0 = gtsam.Values()
    x0.insert(KEY, np.zeros(3))
    graph = _graph(np.array([100.0, 0.0, 0.0]))
    dims = {KEY: 3}
    slow = levenberg_marquardt(CreepingProblem(graph, dims), x0, max_iterations=1000)
    assert not slow.converged and slow.iterations == CRAWL_AFTER, slow.iterations
    assert slow.error < GraphProblem(graph, dims).error(x0)
    fast = levenberg_marquardt(CreepingProblem(graph, dims, shrink=1.0), x0, max_iterations=1000)
    assert fast.converged and fast.iterations < 10 and fast.error < 1e-12
