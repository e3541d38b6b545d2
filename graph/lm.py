"""Levenberg-Marquardt driven from Python over ``graph.linearize(values)``.

GTSAM's C++ optimisers copy the whole ``Values`` into Python for every CustomFactor callback
(NOTES.md); linearising from Python passes the same object, so cost grows with the number of
factors only. Damping ``lambda I`` is added as one prior-like JacobianFactor per key.
"""
from __future__ import annotations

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


def levenberg_marquardt(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, *,
                        max_iterations: int = 50, rel_tol: float = 1e-10, abs_tol: float = 1e-9,
                        lambda0: float = 1e-6) -> LMResult:
    """Minimise ``graph.error`` from ``values``; returns the best values found."""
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
            if np.isfinite(new_err) and new_err <= err:
                dec = err - new_err
                values, improved = cand, True
                lam = max(lam / 10.0, 1e-12)
                small_step = float(np.max(np.abs(delta.vector()))) < abs_tol
                if dec <= rel_tol * max(err, 1e-300) or dec < 1e-12 or small_step:
                    converged = True
                err = new_err
                break
            lam *= 10.0
        if not improved:
            converged = True  # no descent direction left: at a minimum within numerical precision
            break
        if converged:
            break
    return LMResult(values, float(err), it, converged, lin, lin_at)
