"""Levenberg-Marquardt over a :class:`~northfinder.graph.stack.FactorStack` with the state in
numpy (graph.bulk)::

    (J^T J + lambda I) dx = -J^T e,   x <- x (+) dx  if E(x (+) dx) <= E(x),

the same iteration, damping, acceptance and stopping rules as graph.lm's
:func:`~northfinder.graph.lm.levenberg_marquardt` over the CustomFactor graph (damping
``lambda I`` as one prior-like JacobianFactor per variable), with the linear system from
:func:`northfinder.graph.bulk.linearize` and the trial errors from
:func:`northfinder.graph.bulk.error`.
"""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from northfinder.graph import bulk
from northfinder.graph import keys as K
from northfinder.graph.stack import FactorStack


@dataclass(frozen=True)
class BulkLMResult:
    """Outcome of :func:`levenberg_marquardt_bulk`.

    ``linear`` is the last linear system and ``linear_at_state`` says whether it was taken at
    ``state`` (its last step was rejected), so a caller may reuse it for covariances.
    """

    state: bulk.BulkState
    error: float
    iterations: int
    converged: bool
    linear: gtsam.GaussianFactorGraph | None = None
    linear_at_state: bool = False


def chain_ordering(lay: bulk.Layout) -> gtsam.Ordering:
    """Keyframe attitudes in time order, then the constants (a chain: no fill beyond ``C``)."""
    order = gtsam.Ordering()
    for k in range(lay.n_kf):
        order.push_back(K.R(k))
    order.push_back(K.C)
    return order


def _damping(lay: bulk.Layout, lam: float) -> gtsam.GaussianFactorGraph:
    """``sqrt(lambda) I`` on every variable."""
    g = gtsam.GaussianFactorGraph()
    sq = float(np.sqrt(lam))
    unit3 = gtsam.noiseModel.Unit.Create(3)
    D3, z3 = sq * np.eye(3), np.zeros(3)
    for k in range(lay.n_kf):
        g.add(gtsam.JacobianFactor(K.R(k), D3, z3, unit3))
    g.add(gtsam.JacobianFactor(K.C, sq * np.eye(lay.dim), np.zeros(lay.dim),
                               gtsam.noiseModel.Unit.Create(lay.dim)))
    return g


def levenberg_marquardt_bulk(stack: FactorStack, state: bulk.BulkState, *,
                             max_iterations: int = 50, rel_tol: float = 1e-10,
                             abs_tol: float = 1e-9, lambda0: float = 1e-6) -> BulkLMResult:
    """Minimise :func:`bulk.error` from ``state``; returns the best state found."""
    lay = bulk.Layout.of(stack)
    order = chain_ordering(lay)
    lam = lambda0
    err = bulk.error(stack, state, lay)
    it = 0
    converged = False
    lin = None
    at_state = False
    while it < max_iterations:
        it += 1
        lin = bulk.linearize(stack, state, lay)
        at_state = True
        improved = False
        while lam < 1e12:
            damped = gtsam.GaussianFactorGraph()
            damped.push_back(lin)
            damped.push_back(_damping(lay, lam))
            try:
                delta = damped.optimize(order)
            except RuntimeError:  # numerically indeterminate at this damping: damp more
                lam *= 10.0
                continue
            dR, dC = bulk.split_step(delta, lay)
            cand = state.retract(dR, dC)
            new_err = bulk.error(stack, cand, lay)
            if np.isfinite(new_err) and new_err <= err:
                dec = err - new_err
                state, improved, at_state = cand, True, False
                lam = max(lam / 10.0, 1e-12)
                small_step = max(float(np.max(np.abs(dR))), float(np.max(np.abs(dC)))) < abs_tol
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
    return BulkLMResult(state, float(err), it, converged, lin, at_state)
