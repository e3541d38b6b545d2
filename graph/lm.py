"""Levenberg-Marquardt over a problem that gives its error, its linear system and a retraction::

    (J^T J + lambda I) dx = -J^T e,   x <- x (+) dx  if E(x (+) dx) <= E(x),

one loop for every solver of the library: the batch (:func:`levenberg_marquardt_stack`, a
:class:`~northfinder.graph.factor_rows.FactorStack`) and the fixed-lag window (graph.fixed_lag); any
other object with the :class:`Problem` methods can be minimised the same way (a GTSAM graph of
the same problem, graph.gtsam_graph.to_gtsam, is solved with GTSAM's own optimisers). Damping
``lambda I`` is one prior-like JacobianFactor per variable. A rejected step whose predicted
decrease on the linear system is below the stopping tolerance ends the run
(:func:`nothing_to_gain`) instead of raising lambda to 1e12 on a converged state; a run that
only creeps (:func:`crawling`) ends as not converged instead of spending its iteration budget.
"""
from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import gtsam
import numpy as np

from northfinder.graph import keys as K
from northfinder.graph import linearize as lz
from northfinder.graph.factor_rows import FactorStack


class Problem(Protocol):
    """What :func:`levenberg_marquardt` needs of a least-squares problem over states ``x``."""

    def error(self, x: Any) -> float:
        """``sum rho(|e(x)|)`` (GTSAM's ``NonlinearFactorGraph.error``)."""

    def linearize(self, x: Any) -> gtsam.GaussianFactorGraph:
        """The whitened linear system at ``x``."""

    def retract(self, x: Any, delta: gtsam.VectorValues) -> tuple[Any, float]:
        """``x (+) delta`` and the largest component of ``delta``."""

    def damping(self, lam: float) -> gtsam.GaussianFactorGraph:
        """``sqrt(lam) I`` on every variable."""

    def ordering(self) -> gtsam.Ordering | None:
        """Elimination order of the linear system (None: GTSAM's default)."""


@dataclass(frozen=True)
class LMResult:
    """Outcome of :func:`levenberg_marquardt`.

    ``linear`` is the last linear system and ``linear_at_state`` says whether it was taken at
    ``state`` (its last step was rejected), so a caller may reuse it for covariances.
    """

    state: Any
    error: float
    iterations: int
    converged: bool
    linear: gtsam.GaussianFactorGraph | None = None
    linear_at_state: bool = False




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
    below ``abs_tol``."""
    if not (np.isfinite(new_err) and new_err <= err):
        return False, False
    dec = err - new_err
    return True, bool(dec <= rel_tol * max(err, 1e-300) or dec < 1e-12 or step_max < abs_tol)


#: LM gives up (not converged) after at least :data:`CRAWL_AFTER` iterations when its last
#: :data:`CRAWL_STEPS` accepted steps together lowered the error by less than
#: :data:`CRAWL_REL` of it (:func:`crawling`)
CRAWL_AFTER, CRAWL_STEPS, CRAWL_REL = 50, 20, 1e-6


def crawling(iterations: int, decreases: list[float], err: float) -> bool:
    """Whether LM crawls: past :data:`CRAWL_AFTER` iterations, each accepted step still above
    the stopping tolerance, but the last :data:`CRAWL_STEPS` of them (``decreases``, the
    error drop of every accepted step so far) lowered the error by less than
    :data:`CRAWL_REL` relative in all. A stiff constraint against the data (a rigid table axis
    on a base that tilts, with the extended model's terms free) makes Gauss-Newton creep along
    it by ~1e-8 of the error per step; the budget of iterations would only be spent, so the
    run ends as not converged (its note says so) at once. A well-posed problem converges far
    sooner and never reaches this rule."""
    if iterations < CRAWL_AFTER or len(decreases) < CRAWL_STEPS:
        return False
    return sum(decreases[-CRAWL_STEPS:]) < CRAWL_REL * max(err, 1e-300)


#: the longest stretch of an accepted step (:func:`stretched`)
MAX_STRETCH = 16.0


def stretched(problem: Problem, x: Any, delta: gtsam.VectorValues, cand: Any,
              cand_err: float) -> tuple[Any, float]:
    """The accepted step ``delta`` from ``x`` (giving ``cand``, ``cand_err``) stretched 2x, 4x,
    ... up to :data:`MAX_STRETCH` while the error keeps falling. A Huber loss linearised as
    GTSAM's ``Robust`` (rows scaled by ``sqrt(w)``) over-weights the radial direction of rows in
    its linear part, so Gauss-Newton's steps fall short by a constant factor and LM converges
    only linearly there (on a 31-min static recording: 46 iterations, 19 with the stretch)."""
    a = 2.0
    while a <= MAX_STRETCH:
        trial, _ = problem.retract(x, delta.scale(a))
        e = problem.error(trial)
        if not (np.isfinite(e) and e < cand_err):
            break
        cand, cand_err, a = trial, e, 2.0 * a
    return cand, cand_err


def levenberg_marquardt(problem: Problem, x: Any, *, max_iterations: int = 50,
                        rel_tol: float = 1e-10, abs_tol: float = 1e-9, lambda0: float = 1e-6,
                        refresh: Callable[[Any], Problem | None] | None = None) -> LMResult:
    """Minimise ``problem.error`` from ``x``; returns the best state found. ``refresh``,
    called after every accepted step, may return a new problem on the same variables (the
    batch's lever shift): LM goes on with it from the same state, and an accepted step that
    changed the problem never ends the run (the decrease it measured was the old one's)."""
    order = problem.ordering()
    lam = lambda0
    err = problem.error(x)
    it = 0
    converged = False
    lin = None
    at_state = False
    drops: list[float] = []
    while it < max_iterations:
        if crawling(it, drops, err):
            converged = False
            break
        it += 1
        lin = problem.linearize(x)
        at_state = True
        improved = False
        while lam < 1e12:
            damped = gtsam.GaussianFactorGraph()
            damped.push_back(lin)
            damped.push_back(problem.damping(lam))
            try:
                delta = damped.optimize() if order is None else damped.optimize(order)
            except RuntimeError:  # numerically indeterminate at this damping: damp more
                lam *= 10.0
                continue
            cand, step_max = problem.retract(x, delta)
            new_err = problem.error(cand)
            ok, converged = accepted_step(err, new_err, step_max, rel_tol, abs_tol)
            if ok:
                if not converged:
                    cand, new_err = stretched(problem, x, delta, cand, new_err)
                x, improved, at_state = cand, True, False
                lam = max(lam / 10.0, 1e-12)
                drops.append(err - new_err)
                err = new_err
                new_problem = refresh(x) if refresh is not None else None
                if new_problem is not None:
                    problem, err, converged = new_problem, new_problem.error(x), False
                break
            if nothing_to_gain(lin, delta, rel_tol * max(err, 1e-300)):
                break   # more damping only shortens the step: no decrease above tolerance left
            lam *= 10.0
        if not improved:
            converged = True  # no descent direction left: at a minimum within numerical precision
            break
        if converged:
            break
    return LMResult(x, float(err), it, converged, lin, at_state)


def chain_ordering(lay: lz.Layout) -> gtsam.Ordering:
    """Keyframe attitudes in time order, then the constants (a chain: no fill beyond ``C``)."""
    order = gtsam.Ordering()
    for j in range(lay.n_var):
        order.push_back(lay.var_key(j))
    order.push_back(K.C)
    return order


@functools.lru_cache(maxsize=64)
def damping(lay: lz.Layout, lam: float) -> gtsam.GaussianFactorGraph:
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


class LayoutProblem:
    """The retraction, damping and ordering of a problem over a graph.linearize state of layout
    ``lay`` (keyframe variables in time order, then ``C``); a subclass gives its error and
    linear system."""

    lay: lz.Layout

    def retract(self, x: lz.GraphState, delta: gtsam.VectorValues
                ) -> tuple[lz.GraphState, float]:
        """:meth:`graph.linearize.GraphState.retract` of :func:`graph.linearize.split_step`."""
        dR, dC = lz.split_step(delta, self.lay)
        return x.retract(dR, dC), max(float(np.max(np.abs(dR), initial=0.0)),
                                      float(np.max(np.abs(dC))))

    def damping(self, lam: float) -> gtsam.GaussianFactorGraph:
        """:func:`damping` of the layout."""
        return damping(self.lay, lam)

    def ordering(self) -> gtsam.Ordering:
        """:func:`chain_ordering` of the layout."""
        return chain_ordering(self.lay)


@dataclass
class StackProblem(LayoutProblem):
    """The factors of a :class:`FactorStack` over a graph.linearize state (its error and
    linear system)."""

    stack: FactorStack
    lay: lz.Layout

    def error(self, x: lz.GraphState) -> float:
        """:func:`graph.linearize.error`."""
        return lz.error(self.stack, x, self.lay)

    def linearize(self, x: lz.GraphState) -> gtsam.GaussianFactorGraph:
        """:func:`graph.linearize.linearize`."""
        return lz.linearize(self.stack, x, self.lay)


#: keyframe attitudes per linear variable in the batch's LM (graph.linearize.Layout.group): the same
#: system in 4x fewer cliques; measured on 1 h, LM from a perturbed start (min of 3, shared
#: machine): 1.09 s ungrouped, 0.81 s at 4, 1.12 s at 8, 2.09 s at 16 (dense cliques grow)
LM_GROUP = 4


def levenberg_marquardt_stack(stack: FactorStack, state: lz.GraphState, *,
                             max_iterations: int = 50, rel_tol: float = 1e-10,
                             abs_tol: float = 1e-9, lambda0: float = 1e-6,
                             group: int = LM_GROUP,
                             refresh: Callable[[lz.GraphState], FactorStack | None] | None = None
                             ) -> LMResult:
    """Minimise :func:`graph.linearize.error` of ``stack`` from ``state`` (``group`` keyframes per
    linear variable). ``refresh``, called after every accepted step, may return a new stack of
    the same layout (the batch's lever shift, graph.lever): LM goes on with it from the same
    state and does not stop on that step."""
    lay = lz.Layout.of(stack, group)

    def renewed(x: lz.GraphState) -> StackProblem | None:
        new = refresh(x) if refresh is not None else None
        return None if new is None else StackProblem(new, lay)

    return levenberg_marquardt(StackProblem(stack, lay), state, max_iterations=max_iterations,
                               rel_tol=rel_tol, abs_tol=abs_tol, lambda0=lambda0,
                               refresh=renewed if refresh is not None else None)



__all__ = ["levenberg_marquardt", "stretched", "MAX_STRETCH", "crawling", "CRAWL_AFTER",
           "levenberg_marquardt_stack", "LMResult", "Problem", "LayoutProblem", "StackProblem",
           "accepted_step", "nothing_to_gain", "chain_ordering", "damping", "LM_GROUP"]
