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

import functools
from collections.abc import Callable
from dataclasses import dataclass

import gtsam
import numpy as np

from northfinder.graph import bulk
from northfinder.graph import keys as K
from northfinder.graph.lm import accepted_step, nothing_to_gain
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
    for j in range(lay.n_var):
        order.push_back(lay.var_key(j))
    order.push_back(K.C)
    return order


@functools.lru_cache(maxsize=64)
def damping(lay: bulk.Layout, lam: float) -> gtsam.GaussianFactorGraph:
    """``sqrt(lambda) I`` on every variable of ``lay``, built once per (layout, lambda) and
    shared (LM only reads it; lambda takes few values and a window's layouts repeat: building
    it per trial step cost ~5 % of a 1 h sliding-window run)."""
    g = gtsam.GaussianFactorGraph()
    sq = float(np.sqrt(lam))
    units: dict[int, gtsam.noiseModel.Diagonal] = {}
    for j in range(lay.n_var):
        d = lay.var_dim(j)
        if d not in units:
            units[d] = gtsam.noiseModel.Unit.Create(d)
        g.add(gtsam.JacobianFactor(lay.var_key(j), sq * np.eye(d), np.zeros(d), units[d]))
    g.add(gtsam.JacobianFactor(K.C, sq * np.eye(lay.dim), np.zeros(lay.dim),
                               gtsam.noiseModel.Unit.Create(lay.dim)))
    return g


#: keyframe attitudes per linear variable in the batch's LM (graph.bulk.Layout.group): the same
#: system in 4x fewer cliques; measured on 1 h, LM from a perturbed start (min of 3, shared
#: machine): 1.09 s ungrouped, 0.81 s at 4, 1.12 s at 8, 2.09 s at 16 (dense cliques grow)
LM_GROUP = 4


def levenberg_marquardt_bulk(stack: FactorStack, state: bulk.BulkState, *,
                             max_iterations: int = 50, rel_tol: float = 1e-10,
                             abs_tol: float = 1e-9, lambda0: float = 1e-6,
                             group: int = LM_GROUP,
                             refresh: Callable[[bulk.BulkState], FactorStack | None] | None = None
                             ) -> BulkLMResult:
    """Minimise :func:`bulk.error` from ``state``; returns the best state found (``group``
    keyframes per linear variable). ``refresh``, called after every accepted step, may return
    a new stack of the same layout (the batch's lever shift, graph.lever): LM goes on with it
    from the same state and does not stop on that step (as graph.lm's ``refresh``)."""
    lay = bulk.Layout.of(stack, group)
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
            damped.push_back(damping(lay, lam))
            try:
                delta = damped.optimize(order)
            except RuntimeError:  # numerically indeterminate at this damping: damp more
                lam *= 10.0
                continue
            dR, dC = bulk.split_step(delta, lay)
            cand = state.retract(dR, dC)
            new_err = bulk.error(stack, cand, lay)
            step_max = max(float(np.max(np.abs(dR))), float(np.max(np.abs(dC))))
            ok, converged = accepted_step(err, new_err, step_max, rel_tol, abs_tol)
            if ok:
                state, improved, at_state = cand, True, False
                lam = max(lam / 10.0, 1e-12)
                err = new_err
                new_stack = refresh(state) if refresh is not None else None
                if new_stack is not None:
                    stack, err, converged = new_stack, bulk.error(new_stack, state, lay), False
                break
            if nothing_to_gain(lin, delta, rel_tol * max(err, 1e-300)):
                break   # more damping only shortens the step: no decrease above tolerance left
            lam *= 10.0
        if not improved:
            converged = True  # no descent direction left: at a minimum within numerical precision
            break
        if converged:
            break
    return BulkLMResult(state, float(err), it, converged, lin, at_state)
