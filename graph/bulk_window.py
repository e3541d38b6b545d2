"""The fixed-lag window on bulk (vectorised) factors (graph.bulk)::

    min_x  sum_{stacks in window} E_s(x)  +  |A (x [-] x_lin) - b|^2 / 2,
    x = (R(0 .. n-1) keyframe attitudes of the window, C every constant),

the same problem as graph.fixed_lag's, with the window's factors kept as stacked arrays (one
:class:`~northfinder.graph.stack.FactorStack` per update, keyframes renumbered from the
window's first) and linearised in one numpy pass per factor kind; the marginalised past is one
linear factor on ``(R(0), C)``, its error evaluated in the tangent space at its fixed
linearisation point ``x_lin`` (as ``gtsam.LinearContainerFactor``). Keyframes leaving the lag
are eliminated by QR (``eliminatePartialMultifrontal``); their rows leave the stacks. The priors
on the constants are linear: they join the linear factor at the first marginalisation.
Constant biases only (one bias segment).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import gtsam
import numpy as np

from northfinder.factors import so3
from northfinder.graph import bulk
from northfinder.graph import keys as K
from northfinder.graph.bulk_lm import chain_ordering, damping
from northfinder.graph.lm import accepted_step, nothing_to_gain
from northfinder.graph.stack import FactorStack, PriorRows

#: per-row fields of each row kind of a FactorStack (the rest are per kind)
_ROW_FIELDS = {"rot": ("k", "seg", "dR", "J_g", "J_s", "E_ie", "sigma", "J_x"),
               "acc": ("k", "seg", "R_u", "c"), "enc": ("k", "theta", "rate", "accel"),
               "axis": ("k",), "gauge": ("k", "sigmas")}


def _select(rows, names: tuple[str, ...], keep: np.ndarray, shift: int, required: bool):
    """``rows`` with only the rows ``keep`` (bool), keyframes shifted down by ``shift``; None
    when none is left, unless ``required`` (the rotation and accelerometer rows: then empty)."""
    if rows is None or not (keep.any() or required):
        return None
    upd = {n: getattr(rows, n)[keep] for n in names if getattr(rows, n) is not None}
    upd["k"] = upd["k"] - shift
    return replace(rows, **upd)


def restack(st: FactorStack, n_kf: int, shift: int = 0, k_min: int = 0,
            k_max: int | None = None) -> FactorStack | None:
    """The rows of ``st`` at keyframes ``k_min <= k < k_max``, renumbered ``k - shift``, in a
    key range of ``n_kf`` keyframes (None when no interval or keyframe row is left)."""
    hi = np.iinfo(np.int64).max if k_max is None else k_max
    parts: dict[str, Any] = {}
    for name, names in _ROW_FIELDS.items():
        rows = getattr(st, name)
        parts[name] = None if rows is None else _select(
            rows, names, (rows.k >= k_min) & (rows.k < hi), shift, name in ("rot", "acc"))
    if not len(parts["rot"].k) and not len(parts["acc"].k) and all(
            parts[n] is None for n in ("enc", "axis", "gauge")):
        return None
    return replace(st, n_kf=n_kf, **parts)


def _row_keyframes(st: FactorStack) -> np.ndarray:
    """The keyframes that carry rows of ``st`` (interval or keyframe rows), ascending."""
    ks = [st.rot.k, st.acc.k] + [r.k for r in (st.enc, st.axis, st.gauge) if r is not None]
    return np.unique(np.concatenate(ks).astype(np.int64))


def linearize_stack(st: FactorStack, x: bulk.BulkState, extended: bool
                    ) -> gtsam.GaussianFactorGraph:
    """:func:`graph.bulk.linearize` of ``st`` over the keyframes its rows span only: one
    ``JacobianFactor`` per keyframe that carries rows (on ``R(k)[, R(k+1)], C``) and one on
    ``C`` (priors), with the window's keys ``R(k)``."""
    g = gtsam.GaussianFactorGraph()
    ks = _row_keyframes(st)
    if len(ks):
        lo, hi = int(ks[0]), int(ks[-1]) + 1          # R(hi): the last interval's end
        n = min(hi, len(x.R) - 1) - lo + 1
        local = restack(st, n, shift=lo)
        assert local is not None
        lay = bulk.Layout(n, 1, extended)
        A, b, has_j, A_c, b_c = bulk.linear_system(local, bulk.BulkState(x.R[lo:lo + n], x.T,
                                                                          x.v), lay)
        unit = gtsam.noiseModel.Unit.Create(A.shape[1])
        for k in ks - lo:
            if has_j[k] and k + 1 < n:
                g.add(gtsam.JacobianFactor(K.R(lo + k), A[k, :, 0:3], K.R(lo + k + 1),
                                           A[k, :, 3:6], K.C, A[k, :, 6:], b[k], unit))
            else:
                g.add(gtsam.JacobianFactor(K.R(lo + k), A[k, :, 0:3], K.C, A[k, :, 6:], b[k],
                                           unit))
    else:                                             # priors only
        e, A_c = bulk.constant_rows(st, x, bulk.Layout(len(x.R), 1, extended))
        b_c = -e
    if len(b_c):
        g.add(gtsam.JacobianFactor(K.C, A_c, b_c, gtsam.noiseModel.Unit.Create(len(b_c))))
    return g


@dataclass
class LinearPrior:
    """``|A [dR_0; dC] - b|^2 / 2`` with ``dR_0 = Log(R_lin^T R(0))``, ``dC = (Log(T_lin^T
    T), v - v_lin)``: the marginalised past, linearised once at ``(R_lin, T_lin, v_lin)``."""

    A: np.ndarray       #: (m, 3 + dim)
    b: np.ndarray       #: (m,)
    R_lin: np.ndarray   #: (3, 3)
    T_lin: np.ndarray   #: (3, 3)
    v_lin: np.ndarray   #: (dim - 3,)

    def residual(self, x: bulk.BulkState) -> np.ndarray:
        """Whitened residual (m,) at ``x``."""
        d = np.concatenate([so3.log1(self.R_lin.T @ x.R[0]), so3.log1(self.T_lin.T @ x.T),
                            x.v - self.v_lin])
        return self.A @ d - self.b

    def factor(self, x: bulk.BulkState) -> gtsam.JacobianFactor:
        """The factor on ``R(0), C`` at ``x`` (the step from ``x``)."""
        return gtsam.JacobianFactor(K.R(0), self.A[:, :3], K.C, self.A[:, 3:],
                                    -self.residual(x), gtsam.noiseModel.Unit.Create(len(self.b)))


@dataclass
class BulkWindow:
    """The window: keyframes ``w0 ..`` (global numbers) as ``R(0) ..``, the constants ``C``,
    one stack per update (local numbering) and the linear prior of what left."""

    extended: bool
    x: bulk.BulkState | None = None
    w0: int = 0
    stacks: tuple[FactorStack, ...] = ()
    prior: LinearPrior | None = None
    priors: PriorRows | None = None   #: the constants' priors (kept for the misfit)
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))   #: keyframe times [s] (n,)

    @property
    def layout(self) -> bulk.Layout:
        """The variables of the window."""
        assert self.x is not None
        return bulk.Layout(len(self.x.R), 1, self.extended)

    def add(self, st: FactorStack, k0: int, R_new: np.ndarray, t_new: np.ndarray,
            T0: np.ndarray | None = None) -> None:
        """Add the stack of keyframe intervals ``k0 ..`` (global numbers; ``R_new`` (m, 3, 3)
        and ``t_new`` (m,) [s] the start attitudes and times of keyframes ``k0 ..``, the first
        one already in the window unless it is the first update, where ``T0`` is the start base
        attitude)."""
        if self.x is None:
            assert T0 is not None
            lay = bulk.Layout(len(R_new), 1, self.extended)
            self.x = bulk.BulkState(np.array(R_new), np.array(T0), np.zeros(lay.dim - 3))
            self.w0, self.t = k0, np.array(t_new, dtype=float)
            self.priors = st.priors
        else:
            self.x = bulk.BulkState(np.concatenate([self.x.R, R_new[1:]]), self.x.T, self.x.v)
            self.t = np.concatenate([self.t, t_new[1:]])
        n = len(self.x.R)
        new = restack(st, n, shift=self.w0)
        self.stacks = tuple(replace(s, n_kf=n) for s in self.stacks) + (
            (new,) if new is not None else ())

    def data_error(self, x: bulk.BulkState) -> float:
        """Error of the stacks' factors at ``x`` (the linear prior left out)."""
        lay = self.layout
        return float(sum(bulk.error(s, x, lay) for s in self.stacks))

    def error(self, x: bulk.BulkState) -> float:
        """Total error at ``x``."""
        e = self.data_error(x)
        if self.prior is not None:
            r = self.prior.residual(x)
            e += 0.5 * float(r @ r)
        return float(e)

    def linearize(self, x: bulk.BulkState) -> gtsam.GaussianFactorGraph:
        """The window's linear system at ``x`` (keys ``R(k)`` local, ``C``)."""
        lay = self.layout
        g = gtsam.GaussianFactorGraph()
        for s in self.stacks:
            g.push_back(linearize_stack(s, x, lay.extended))
        if self.prior is not None:
            g.add(self.prior.factor(x))
        return g

    def optimise(self, max_iterations: int, rel_tol: float = 1e-10, abs_tol: float = 1e-9
                 ) -> tuple[int, bool]:
        """Levenberg-Marquardt from the current state, on graph.lm's rules (``accepted_step``,
        and ``nothing_to_gain`` ending the damping loop on a rejected step whose predicted
        decrease is below tolerance); (iterations, converged)."""
        assert self.x is not None
        lay = self.layout
        order = chain_ordering(lay)
        x, lam, err = self.x, 1e-6, self.error(self.x)
        it, converged = 0, False
        while it < max_iterations:
            it += 1
            lin = self.linearize(x)
            improved = False
            while lam < 1e12:
                damped = gtsam.GaussianFactorGraph()
                damped.push_back(lin)
                damped.push_back(damping(lay, lam))
                try:
                    delta = damped.optimize(order)
                except RuntimeError:
                    lam *= 10.0
                    continue
                dR, dC = bulk.split_step(delta, lay)
                cand = x.retract(dR, dC)
                new_err = self.error(cand)
                step_max = max(float(np.max(np.abs(dR))), float(np.max(np.abs(dC))))
                ok, converged = accepted_step(err, new_err, step_max, rel_tol, abs_tol)
                if ok:
                    x, improved = cand, True
                    lam = max(lam / 10.0, 1e-12)
                    err = new_err
                    break
                if nothing_to_gain(lin, delta, rel_tol * max(err, 1e-300)):
                    break   # more damping only shortens the step: no decrease above tolerance
                lam *= 10.0
            if not improved or converged:
                converged = True
                break
        self.x = x
        return it, converged

    def marginalise(self, c: int) -> float:
        """Eliminate the first ``c`` keyframes (QR at the current state) into the linear
        prior; returns the chi2 (2 x error) of the rows that left, at the current state."""
        assert self.x is not None and 0 < c < len(self.x.R)
        x, lay = self.x, self.layout
        touching = gtsam.GaussianFactorGraph()
        gone = 0.0
        for s in self.stacks:            # the rows at keyframes < c (factor k: interval k and
            part = restack(replace(s, priors=None), lay.n_kf, 0, 0, c)   # keyframe k's rows)
            if part is None:
                continue
            # every factor of ``part`` touches a keyframe that leaves
            touching.push_back(linearize_stack(part, x, lay.extended))
            gone += 2.0 * bulk.error(part, x, lay)
        if self.prior is not None:
            touching.add(self.prior.factor(x))
        elif self.priors is not None:    # the priors are linear: they join the prior once
            e, D = self._prior_rows(x, lay)
            touching.add(gtsam.JacobianFactor(K.C, D, -e, gtsam.noiseModel.Unit.Create(len(e))))
        order = gtsam.Ordering()
        for k in range(c):
            order.push_back(K.R(k))
        _, rem = touching.eliminatePartialMultifrontal(order, gtsam.EliminateQR)
        keys = set(rem.keys())
        keep = gtsam.Ordering()
        if K.R(c) in keys:
            keep.push_back(K.R(c))
        keep.push_back(K.C)
        A, b = rem.jacobian(keep)
        if K.R(c) not in keys:   # an IMU gap cut the chain there: the prior is on C alone
            A = np.hstack([np.zeros((A.shape[0], 3)), A])
        n = len(x.R) - c
        self.prior = LinearPrior(A, b, x.R[c].copy(), x.T.copy(), x.v.copy())
        stacks = []
        for s in self.stacks:
            r = restack(replace(s, priors=None), n, c, c)
            if r is not None:
                stacks.append(r)
        self.stacks = tuple(stacks)
        self.x = bulk.BulkState(x.R[c:], x.T, x.v)
        self.w0 += c
        self.t = self.t[c:]
        return gone

    def _prior_rows(self, x: bulk.BulkState, lay: bulk.Layout) -> tuple[np.ndarray, np.ndarray]:
        """Whitened residual and Jacobian on ``C`` of the constants' priors (graph.bulk)."""
        assert self.stacks and self.priors is not None
        return bulk.constant_rows(replace(self.stacks[0], walk=None, priors=self.priors), x, lay)

    def prior_chi2(self) -> float:
        """2 x the error of the constants' priors at the current state (part of the linear
        prior once keyframes left; the misfit counts them at the final estimate)."""
        if self.priors is None or self.x is None or not self.stacks:
            return 0.0
        e, _ = self._prior_rows(self.x, self.layout)
        return float(e @ e)


__all__ = ["BulkWindow", "LinearPrior", "restack"]
