"""A fixed-lag nonlinear least-squares window with a linear prior for its marginalised past::

    min_x  sum_{i in window} |e_i(x)|^2  +  |A (x [-] x_lin) - b|^2
    marginalise keys older than the lag:  [A_m A_s] -> QR -> A_s' on the separator s

Each update adds factors, iterates the window to convergence (Levenberg-Marquardt, graph.lm), and
folds every factor that touches a key leaving the window into one linear Gaussian factor on what
remains, by a QR partial elimination of the leaving keys at their current estimate. The result is
kept as a ``gtsam.LinearContainerFactor``: linearised once, its error evaluated in the tangent
space at its fixed linearisation point (``x [-] x_lin``), so nothing that has left is ever
re-linearised, and the window's cost per update is bounded by the lag, not by the log.
"""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from northfinder.graph.lm import LMResult, levenberg_marquardt

#: the symbol character of the keyframe attitudes (graph.keys.R): eliminated in time order
_KEYFRAME_CHR = ord("r")


def _time_order(keys: list[int]) -> gtsam.Ordering:
    """``keys`` as an elimination order: keyframe attitudes in time order (a chain) first."""
    def rank(key: int) -> tuple[int, int]:
        s = gtsam.Symbol(key)
        return (0, s.index()) if s.chr() == _KEYFRAME_CHR else (1, key)

    order = gtsam.Ordering()
    for key in sorted(keys, key=rank):
        order.push_back(key)
    return order


@dataclass
class Marginalised:
    """What one marginalisation removed: the keys and their estimates at that moment."""

    keys: tuple[int, ...]
    values: gtsam.Values


class FixedLagGraph:
    """The window's variables (``values``), its factors and the time stamp of every variable
    [s]; a variable stamped before the cut of :meth:`marginalise_older_than` leaves the window.
    """

    def __init__(self) -> None:
        self.values = gtsam.Values()
        self.factors: list[gtsam.NonlinearFactor] = []
        self.stamps: dict[int, float] = {}
        #: the last optimisation's final linearisation (one linear factor per factor, in
        #: order) and where it was taken; None once the factors changed
        self.linear: gtsam.GaussianFactorGraph | None = None
        self.linear_at: gtsam.Values | None = None

    def add(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
            stamps: dict[int, float]) -> None:
        """Add factors, new variables (start values) and (re-)stamp variables [s]."""
        self.values.insert(values)
        for i in range(graph.size()):
            f = graph.at(i)
            if f is not None:
                self.factors.append(f)
        self.stamps.update(stamps)
        self.linear = self.linear_at = None

    def graph(self) -> gtsam.NonlinearFactorGraph:
        """Every factor of the window (its linear prior included), as a new graph."""
        g = gtsam.NonlinearFactorGraph()
        for f in self.factors:
            g.add(f)
        return g

    def optimise(self, max_iterations: int) -> LMResult:
        """Iterate the window to convergence from its current values (kept in ``values``)."""
        res = levenberg_marquardt(self.graph(), self.values, max_iterations=max_iterations)
        self.values = res.values
        self.linear, self.linear_at = res.linear, res.linear_at
        return res

    def linearised(self) -> tuple[gtsam.GaussianFactorGraph, gtsam.Values]:
        """The window's factors linearised (the last optimisation's final linearisation, taken
        before its last, converged step, when the factors have not changed since) and where."""
        if self.linear is None or self.linear_at is None:
            self.linear, self.linear_at = self.graph().linearize(self.values), self.values
        return self.linear, self.linear_at

    def leaving(self, t_cut: float) -> list[int]:
        """Keys stamped before ``t_cut`` [s]."""
        return [k for k, t in self.stamps.items() if t < t_cut]

    def marginalise_older_than(self, t_cut: float) -> Marginalised:
        """Fold every factor touching a key stamped before ``t_cut`` [s] into a linear Gaussian
        factor on the keys that stay (QR partial elimination at the current estimate)."""
        out = self.leaving(t_cut)
        gone = gtsam.Values()
        if not out:
            return Marginalised((), gone)
        leave = set(out)
        lin_all, at = self.linearised()
        touching = gtsam.GaussianFactorGraph()
        staying: list[gtsam.NonlinearFactor] = []
        for i, f in enumerate(self.factors):
            if leave.intersection(f.keys()):
                touching.push_back(lin_all.at(i))
            else:
                staying.append(f)
        _, rem = touching.eliminatePartialMultifrontal(_time_order(out), gtsam.EliminateQR)
        prior = gtsam.LinearContainerFactor.ConvertLinearGraph(rem, at)
        for i in range(prior.size()):
            staying.append(prior.at(i))
        self.factors = staying
        self.linear = self.linear_at = None
        gone = _extract(self.values, out)
        for key in out:
            self.values.erase(key)
            del self.stamps[key]
        return Marginalised(tuple(out), gone)


def _extract(values: gtsam.Values, keys: list[int]) -> gtsam.Values:
    """A copy of ``values`` restricted to ``keys`` (Rot3 or vector variables)."""
    out = gtsam.Values()
    for key in keys:
        try:
            out.insert(key, values.atRot3(key))
        except RuntimeError:
            out.insert(key, np.asarray(values.atVector(key)))
    return out


__all__ = ["FixedLagGraph", "Marginalised"]
