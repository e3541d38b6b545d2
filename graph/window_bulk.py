"""One update of the sliding window on bulk factors (graph.bulk_window) for
graph.window's :class:`~northfinder.graph.window.WindowSmoother`::

    add the update's FactorStack, iterate (R(window), C) to convergence, record the posterior
    of (T, constants) (one QR elimination), fold keyframes older than the lag into the prior,

with the batch's misfit bookkeeping: every row's chi2 is counted once, at the estimate just
before its keyframes leave (or at the end). Used with an encoder from the first keyframe and
constant biases; the window's CustomFactor path (graph.fixed_lag) serves the rest.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import gtsam
import numpy as np

from northfinder.graph import bulk
from northfinder.graph import keys as K
from northfinder.graph.batch import MAX_LM_ITERATIONS, covariance_of_information, data_dof, misfit
from northfinder.graph.bulk_info import bulk_schur_information
from northfinder.graph.bulk_window import BulkWindow
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.model import BuiltGraph


@dataclass
class BulkFit:
    """chi2 of the rows that left (and of the blocks' compression), their residual dimensions
    and parameters; ``bw`` the window at the snapshot (its rows counted at :meth:`value`)."""

    chi2: float = 0.0
    dof: int = 0
    n_par: int = 0
    bw: BulkWindow | None = None

    def copy(self) -> BulkFit:
        """An independent copy (the window's arrays are never changed in place)."""
        return replace(self, bw=None if self.bw is None else replace(self.bw))

    def value(self, _values: Any = None) -> float:
        """chi2/dof with the rows still in the window evaluated at its estimate."""
        final = 0.0
        if self.bw is not None and self.bw.x is not None:
            final = 2.0 * self.bw.data_error(self.bw.x)
            if self.bw.prior is not None:   # the priors joined the linear prior
                final += self.bw.prior_chi2()
        return misfit(self.chi2 + final, self.dof, self.n_par)


def values_of(x: bulk.BulkState, lay: bulk.Layout) -> gtsam.Values:
    """The base attitude and the constants of ``x`` as ``gtsam.Values`` (graph.keys)."""
    out = gtsam.Values()
    out.insert(K.T, gtsam.Rot3(x.T))
    for key, sl in lay.vector_slots():
        out.insert(key, np.array(x.get(sl)))
    return out


def add_bulk(sm: Any, built: BuiltGraph, k0: int, k1: int, R_kf: np.ndarray, t_kf: np.ndarray,
             T_new: np.ndarray | None, t_now: float, tic: float) -> np.ndarray | None:
    """One update of ``sm`` (a WindowSmoother with ``sm.bw``) by the stack of intervals
    ``k0 .. k1`` (start attitudes ``R_kf`` and times ``t_kf`` of keyframes ``k0 .. k1``);
    returns the joint posterior information of (T, constants), or None before it is defined."""
    bw: BulkWindow = sm.bw
    first = bw.x is None
    bw.add(built.stack, k0, R_kf, t_kf, T_new if first else None)
    fit: BulkFit = sm.fit
    fit.chi2 += built.rest_chi2
    fit.dof += data_dof(built, first)
    fit.n_par += 3 * (k1 - k0 + int(first)) + (bw.layout.dim if first else 0)
    sm.first, sm.has_T = False, True
    sm.timing["build"] += time.perf_counter() - tic
    tic = time.perf_counter()
    sm.settle_steps, sm.converged = bw.optimise(MAX_LM_ITERATIONS)
    sm.timing["solve"] += time.perf_counter() - tic
    tic = time.perf_counter()
    x, lay = bw.x, bw.layout
    assert x is not None
    sm.b_g = x.get(lay.columns(K.G)).copy()
    sm.s_z = float(x.get(lay.columns(K.S))[0])
    if sm.x_g is not None:
        sm.x_g = x.get(lay.columns(K.X)).copy()
    sm.R_last = x.R[k1 - bw.w0].copy()
    H = bulk_schur_information(bw.linearize(x), lay, True, sm.blocks)
    info: np.ndarray | None = H
    try:
        sm.row(values_of(x, lay), covariance_of_information(H), t_now)
    except NorthfinderError:   # not yet determined (a few keyframes): no row
        info = None
    sm.timing["covariances"] += time.perf_counter() - tic
    tic = time.perf_counter()
    c = min(int(np.sum(bw.t < t_now - sm.lag)), len(bw.t) - 1)
    if c > 0:
        fit.chi2 += bw.marginalise(c)
    sm.timing["marginalise"] += time.perf_counter() - tic
    return info


__all__ = ["BulkFit", "add_bulk", "values_of"]
