"""Levenberg-Marquardt driven from Python over ``graph.linearize(values)``.

GTSAM's C++ optimisers copy the whole ``Values`` into Python for every CustomFactor callback
(NOTES.md); linearising from Python passes the same object, so cost grows with the number of
factors only. Damping ``lambda I`` is added as one prior-like JacobianFactor per key. A rejected
step whose predicted decrease on the linear system is below the stopping tolerance ends the run
(:func:`nothing_to_gain`) instead of raising lambda to 1e12 on a converged state.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gtsam
import numpy as np


@dataclass(frozen=True)
class LMResult:
    """Outcome of :func:`levenberg_marquardt`."""

    values: gtsam.Values
    error: float
    iterations: int
    converged: bool
    #: the last linearisation (``graph.linearize(linear_at)``, one linear factor per factor of
    #: the graph, in its order) and where it was taken: the values before the last step
    linear: gtsam.GaussianFactorGraph | None = None
    linear_at: gtsam.Values | None = None


def nothing_to_gain(lin: gtsam.GaussianFactorGraph, delta: gtsam.VectorValues,
                     tol: float) -> bool:
    """Whether the rejected damped step ``delta`` predicts, on the linear system ``lin``, a
    decrease ``E_lin(0) - E_lin(delta)`` below ``tol`` (or 1e-12), LM's own stopping rule on an
    accepted step: a larger damping predicts less still (the damped decrease falls with
    lambda), so a later accepted step would stop LM at once with a decrease below tolerance
    (on a converged state the trials up to lambda = 1e12 only repeat the same error)."""
    pred = lin.error(gtsam.VectorValues.Zero(delta)) - lin.error(delta)
    return bool(pred <= tol or pred < 1e-12)


def accepted_step(err: float, new_err: float, step_max: float, rel_tol: float,
                  abs_tol: float) -> tuple[bool, bool]:
    """LM's rule on a trial step: ``(accept, converged)`` for the error ``err`` before and
    ``new_err`` after a step whose largest component is ``step_max``; accepted when finite and
    not worse, converged when the decrease is below ``rel_tol`` relative (or 1e-12) or the step
    below ``abs_tol`` (one rule for graph.lm and graph.bulk_lm)."""
    if not (np.isfinite(new_err) and new_err <= err):
        return False, False
    dec = err - new_err
    return True, bool(dec <= rel_tol * max(err, 1e-300) or dec < 1e-12 or step_max < abs_tol)


def levenberg_marquardt(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, *,
                        max_iterations: int = 50, rel_tol: float = 1e-10, abs_tol: float = 1e-9,
                        lambda0: float = 1e-6,
                        refresh: Callable[[gtsam.Values], gtsam.NonlinearFactorGraph | None]
                        | None = None) -> LMResult:
    """Minimise ``graph.error`` from ``values``; returns the best values found. ``refresh``,
    called after every accepted step, may return a new graph on the same keys (the batch's
    lever shift): LM goes on with it from the same values, and an accepted step that changed
    the graph never ends the run (the decrease it measured was the old graph's)."""
    keys = list(values.keys())
    zero = values.zeroVectors()
    dims = {k: len(zero.at(k)) for k in keys}
    lam = lambda0
    err = graph.error(values)
    it = 0
    converged = False
    lin, lin_at = None, values
    while it < max_iterations:
        it += 1
        lin, lin_at = graph.linearize(values), values
        improved = False
        while lam < 1e12:
            damped = gtsam.GaussianFactorGraph()
            damped.push_back(lin)
            sq = np.sqrt(lam)
            for k in keys:
                d = dims[k]
                damped.add(gtsam.JacobianFactor(k, sq * np.eye(d), np.zeros(d),
                                                gtsam.noiseModel.Unit.Create(d)))
            try:
                delta = damped.optimize()
            except RuntimeError:  # numerically indeterminate at this damping: damp more
                lam *= 10.0
                continue
            cand = values.retract(delta)
            new_err = graph.error(cand)
            ok, converged = accepted_step(err, new_err, float(np.max(np.abs(delta.vector()))),
                                          rel_tol, abs_tol)
            if ok:
                values, improved = cand, True
                lam = max(lam / 10.0, 1e-12)
                err = new_err
                new_graph = refresh(values) if refresh is not None else None
                if new_graph is not None:
                    graph, err, converged = new_graph, new_graph.error(values), False
                break
            if nothing_to_gain(lin, delta, rel_tol * max(err, 1e-300)):
                break   # more damping only shortens the step: no decrease above tolerance left
            lam *= 10.0
        if not improved:
            converged = True  # no descent direction left: at a minimum within numerical precision
            break
        if converged:
            break
    return LMResult(values, float(err), it, converged, lin, lin_at)
