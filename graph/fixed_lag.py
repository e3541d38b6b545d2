"""The fixed-lag window on bulk (vectorised) factors (graph.linearize)::

    min_x  sum_{stacks in window} E_s(x)  +  |e_c(x)|^2 / 2  +  |A (x [-] x_lin) - b|^2 / 2,
    x = (R(0 .. n-1) keyframe attitudes of the window, C every constant),

the window's factors kept as stacked arrays (one :class:`~northfinder.graph.factor_rows.FactorStack`
per update, keyframes renumbered from the window's first, bias segments from the window's
slots), linearised in one numpy pass per factor kind and minimised by graph.lm's
Levenberg-Marquardt. ``e_c`` are the factors on constants only (the bias random walks and, until
the first marginalisation, the priors). The marginalised past is one linear factor on the
attitudes it touches and ``C``, its error evaluated in the tangent space at its fixed
linearisation point ``x_lin`` (as ``gtsam.LinearContainerFactor``). Keyframes leaving the lag are
eliminated by QR (``eliminatePartialMultifrontal``), then the bias segments no row refers to any
more (one numpy QR of the remainder: their factors left, what stays of them is linear); their
rows leave the stacks.

Without an encoder the reported attitude is the IMU's at the first keyframe: that keyframe
(``anchor``) never leaves; it stays as the window's ``R(0)``, tied to the rest by the linear
prior. The first bias segment (the one reported) never leaves either.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, cast

import gtsam
import numpy as np

from northfinder.factors import so3
from northfinder.factors.base_motion import BaseMotion, KnotLayout
from northfinder.graph import keys as K
from northfinder.graph import linearize as lz
from northfinder.graph.factor_rows import BiasWalkRows, FactorStack, PriorRows, TiltRows
from northfinder.graph.lm import LayoutProblem, levenberg_marquardt

#: coefficients of a window's open-ended knot layout (a stream's end is unknown; only the
#: coefficients the window holds are ever evaluated)
OPEN_KNOTS = 10**9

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
    if st.tilt is not None:     # the keyframe times follow the renumbering
        parts["tilt"] = replace(st.tilt, t_kf=st.tilt.t_kf[shift:shift + n_kf])
    return replace(st, n_kf=n_kf, **parts)


def _reslot(st: FactorStack, slot: dict[int, int], n_seg: int) -> FactorStack:
    """``st`` with its rows' bias segments renumbered by ``slot`` (old -> new)."""
    def m(seg: np.ndarray) -> np.ndarray:
        return np.array([slot[int(j)] for j in seg], dtype=np.int64)

    return replace(st, n_seg=n_seg, rot=replace(st.rot, seg=m(st.rot.seg)),
                   acc=replace(st.acc, seg=m(st.acc.seg)))


def _row_keyframes(st: FactorStack) -> np.ndarray:
    """The keyframes that carry rows of ``st`` (interval or keyframe rows), ascending."""
    ks = [st.rot.k, st.acc.k] + [r.k for r in (st.enc, st.axis, st.gauge) if r is not None]
    return np.unique(np.concatenate(ks).astype(np.int64))


def linearize_stack(st: FactorStack, x: lz.GraphState, lay: lz.Layout
                    ) -> gtsam.GaussianFactorGraph:
    """:func:`graph.linearize.linearize` of the rows of ``st`` (no walk or prior rows) over the
    keyframes they span only: one ``JacobianFactor`` per keyframe that carries rows (on
    ``R(k)[, R(k+1)], C``), with the window's keys ``R(k)``."""
    g = gtsam.GaussianFactorGraph()
    ks = _row_keyframes(st)
    if not len(ks):
        return g
    lo, hi = int(ks[0]), int(ks[-1]) + 1          # R(hi): the last interval's end
    n = min(hi, len(x.R) - 1) - lo + 1
    local = restack(st, n, shift=lo)
    assert local is not None
    A_R, A_c, b, has_j, _, _ = lz.linear_blocks(
        local, lz.GraphState(x.R[lo:lo + n], x.T, x.v), replace(lay, n_kf=n))
    unit = gtsam.noiseModel.Unit.Create(A_R.shape[1])
    r_lo, kc = K.R(lo), K.C            # K.R(lo + k) == K.R(lo) + k
    A_i, A_j = A_R[..., 0:3], A_R[..., 3:6]
    couple = (has_j & (np.arange(len(has_j)) + 1 < n)).tolist()
    for k in (ks - lo).tolist():
        if couple[k]:
            g.add(gtsam.JacobianFactor(r_lo + k, A_i[k], r_lo + k + 1, A_j[k], kc, A_c[k], b[k],
                                       unit))
        else:
            g.add(gtsam.JacobianFactor(r_lo + k, A_i[k], kc, A_c[k], b[k], unit))
    return g


def column_labels(lay: lz.Layout, segs: tuple[int, ...]) -> list[tuple[str, int, int]]:
    """A name ``(block, bias segment or tilt coefficient, component)`` per column of ``C``
    (bias segment slots ``segs``: slot -> segment number; the layout's tilt coefficients by
    their global index), to carry columns across layouts."""
    out = [("T", 0, i) for i in range(3)] + [("S", 0, 0)] + [("P", 0, i) for i in range(4)]
    for blk in ("G", "A"):
        out += [(blk, j, i) for j in segs for i in range(3)]
    if lay.extended:
        out += [(blk, 0, i) for blk, d in (("M", 2), ("X", 3), ("E", 5)) for i in range(d)]
    out += [("D", lay.tilt_first + j, i) for j in range(lay.n_tilt) for i in range(lay.tilt_dim)]
    return out


def _carry(A: np.ndarray, old: list, new: list) -> np.ndarray:
    """Columns of ``A`` (.., len(old)) placed at the same labels in ``new``; new labels zero."""
    at = {lab: i for i, lab in enumerate(new)}
    out = np.zeros(A.shape[:-1] + (len(new),))
    src = [i for i, lab in enumerate(old) if lab in at]
    out[..., [at[old[i]] for i in src]] = A[..., src]
    return out


@dataclass
class LinearPrior:
    """``|A [dR_att; dC] - b|^2 / 2`` with ``dR_i = Log(R_lin_i^T R(att_i))``,
    ``dC = (Log(T_lin^T T), v - v_lin)``: the marginalised past, linearised once."""

    A: np.ndarray       #: (m, 3 len(att) + dim)
    b: np.ndarray       #: (m,)
    att: tuple[int, ...]   #: the window's keyframes it touches
    R_lin: np.ndarray   #: (len(att), 3, 3)
    T_lin: np.ndarray   #: (3, 3)
    v_lin: np.ndarray   #: (dim - 3,)

    def residual(self, x: lz.GraphState) -> np.ndarray:
        """Whitened residual (m,) at ``x``."""
        d = [so3.log1(R.T @ x.R[k]) for R, k in zip(self.R_lin, self.att, strict=True)]
        return self.A @ np.concatenate(d + [so3.log1(self.T_lin.T @ x.T), x.v - self.v_lin]) \
            - self.b

    def factor(self, x: lz.GraphState) -> gtsam.JacobianFactor:
        """The factor on ``R(att), C`` at ``x`` (the step from ``x``)."""
        parts: list[Any] = []
        for i, k in enumerate(self.att):
            parts += [K.R(k), self.A[:, 3 * i:3 * i + 3]]
        parts += [K.C, self.A[:, 3 * len(self.att):], -self.residual(x),
                  gtsam.noiseModel.Unit.Create(len(self.b))]
        return gtsam.JacobianFactor(*parts)

    def carried(self, old: list, new: list) -> LinearPrior:
        """The same prior over the columns ``new`` of ``C`` (added columns zero)."""
        n_att = 3 * len(self.att)
        return replace(self, A=np.hstack([self.A[:, :n_att], _carry(self.A[:, n_att:], old, new)]),
                       v_lin=_carry(self.v_lin, old[3:], new[3:]))


def _walk_slots(walk: BiasWalkRows | None, slot: dict[int, int]) -> BiasWalkRows | None:
    """``walk`` with its segments renumbered by ``slot`` (both segments of every row are in
    the window: a segment leaves with the walk rows that touch it)."""
    if walk is None or not len(walk.j):
        return None
    assert all(int(j) in slot and slot[int(j) - 1] == slot[int(j)] - 1 for j in walk.j)
    return BiasWalkRows(np.array([slot[int(j)] for j in walk.j], dtype=np.int64),
                        walk.sigma_g, walk.sigma_a)


def _join(a: BiasWalkRows | None, b: BiasWalkRows | None) -> BiasWalkRows | None:
    """The rows of ``a`` then ``b``."""
    if a is None or b is None:
        return a if b is None else b
    return BiasWalkRows(np.concatenate([a.j, b.j]), np.concatenate([a.sigma_g, b.sigma_g]),
                        np.concatenate([a.sigma_a, b.sigma_a]))


@dataclass
class FixedLagWindow(LayoutProblem):
    """The window: keyframes ``w0 ..`` (global numbers) as ``R(a) ..`` (``a`` = 1 once the
    ``anchor``, the first keyframe, is kept apart as ``R(0)``), the constants ``C`` with bias
    segments ``segs`` (slot -> segment), one stack per update (local numbering), the walk rows
    between slots, the priors until they join the linear prior of what left. With a moving
    base (``motion``) the tilt-spline coefficients ``tilt_first ..`` (global indices on
    ``knots``) are constants too: they enter with the first keyframe in their support, with
    their random-walk rows, and leave (marginalised) once no row's time reaches them.

    A :class:`graph.lm.Problem` over its state (``error``, ``linearize``, ``retract``)."""

    extended: bool
    anchor: bool = False
    x: lz.GraphState | None = None
    w0: int = 0
    a: int = 0
    segs: tuple[int, ...] = (0,)
    stacks: tuple[FactorStack, ...] = ()
    walk: BiasWalkRows | None = None
    prior: LinearPrior | None = None
    priors: PriorRows | None = None   #: the constants' priors (kept for the misfit)
    #: a stack without rows, whose walk and priors carry the constant-only rows
    template: FactorStack | None = None
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))   #: keyframe times [s] (n,)
    #: the last optimisation's linear system, when taken at the current state
    linear: gtsam.GaussianFactorGraph | None = None
    #: the last linearisation's data factors (one per keyframe carrying rows, stack by stack)
    #: and the state they were taken at: marginalisation takes the leaving keyframes' from it
    data_lin: tuple[lz.GraphState, gtsam.GaussianFactorGraph] | None = None
    #: each bias segment that left: its (gyro, accel) biases then
    left: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    #: the moving base (None: a fixed base), its knots (set by the first update), the global
    #: index of the first coefficient held, how many, the random-walk rows ``c_i+1 - c_i`` held
    #: (global ``i``) and whether the gauge row is
    motion: BaseMotion | None = None
    knots: KnotLayout | None = None
    tilt_first: int = 0
    n_tilt: int = 0
    tilt_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    tilt_gauge: bool = False

    @property
    def lay(self) -> lz.Layout:   # type: ignore[override]
        """The variables of the window."""
        assert self.x is not None
        return self._layout(len(self.x.R), len(self.segs), self.tilt_first, self.n_tilt)

    def _layout(self, n_kf: int, n_seg: int, tilt_first: int, n_tilt: int) -> lz.Layout:
        dim = 2 if self.motion is None else self.motion.dim
        return lz.Layout(n_kf, n_seg, self.extended, 1, n_tilt, tilt_first, dim)

    def _tilt(self, steps: np.ndarray | None = None, gauge: bool = False) -> TiltRows | None:
        """The window's moving base for its stacks (keyframe times ``t``): the coefficients
        held, the random-walk rows ``steps`` (none by default) and the gauge row if ``gauge``."""
        if self.motion is None or self.knots is None or not self.n_tilt:
            return None
        st = np.zeros(0, dtype=np.int64) if steps is None else np.asarray(steps, np.int64)
        return TiltRows(self.motion, self.knots, self.t, self.tilt_first, self.n_tilt, st,
                        gauge)

    def _stacks_now(self) -> tuple[FactorStack, ...]:
        """The window's stacks with the moving base attached (at the current keyframe times)."""
        tl = self._tilt()
        if tl is None:
            return self.stacks
        return tuple(replace(s, tilt=tl) for s in self.stacks)

    def _open_tilt(self) -> None:
        """Coefficients for every time of the window's keyframes (new ones at the last
        coefficient's value, with their random-walk rows; the first update adds the gauge)."""
        if self.motion is None:
            return
        assert self.x is not None
        if self.knots is None:   # a streaming log's end is unknown: the span is open-ended
            self.knots = KnotLayout(float(self.t[0]), self.motion.knot_s, OPEN_KNOTS)
            self.tilt_gauge = True
        hi = int(self.knots.first_support(np.array([float(self.t[-1])]))[0]) + 4
        end = self.tilt_first + self.n_tilt
        if hi <= end:
            return
        lay, old = self.lay, column_labels(self.lay, self.segs)
        d = self.motion.dim
        last = self.x.get(lay.d(end - 1)).copy() if self.n_tilt else np.zeros(d)
        self.n_tilt = hi - self.tilt_first
        labels = column_labels(self.lay, self.segs)
        v = _carry(self.x.v, old[3:], labels[3:])
        lay = self.lay
        for i in range(end, hi):
            v[lay.d(i) - 3] = last
        self.x = lz.GraphState(self.x.R, self.x.T, v)
        self.tilt_steps = np.concatenate([self.tilt_steps,
                                          np.arange(max(end - 1, 0), hi - 1, dtype=np.int64)])
        if self.prior is not None:
            self.prior = self.prior.carried(old, labels)

    def local(self, k: int) -> int:
        """Window keyframe of global keyframe ``k`` (>= ``w0``)."""
        return k - self.w0 + self.a

    def slot(self, j: int) -> int:
        """Slot of bias segment ``j``."""
        return self.segs.index(j)

    def add(self, st: FactorStack, k0: int, R_new: np.ndarray, t_new: np.ndarray,
            T: np.ndarray | None = None) -> None:
        """Add the stack of keyframe intervals ``k0 ..`` (global numbers; ``R_new`` (m, 3, 3)
        and ``t_new`` (m,) [s] the start attitudes and times of keyframes ``k0 ..``, the first
        one already in the window unless it is the first update); ``T`` the base attitude when
        it enters now (the first update: its start, or a placeholder no row touches yet)."""
        self.linear = None
        if self.x is None:
            lay = lz.Layout(len(R_new), 1, self.extended)
            T0 = np.array(R_new[0]) if T is None else np.array(T)
            self.x = lz.GraphState(np.array(R_new), T0, np.zeros(lay.dim - 3))
            self.w0, self.t = k0, np.array(t_new, dtype=float)
            self.priors = st.priors
            self.template = replace(st, walk=None, priors=None, enc=None, axis=None, gauge=None,
                                    **{n: _select(getattr(st, n), _ROW_FIELDS[n],
                                                  np.zeros(len(getattr(st, n).k), bool), 0,
                                                  True) for n in ("rot", "acc")})
        else:
            self.x = lz.GraphState(np.concatenate([self.x.R, R_new[1:]]),
                                    self.x.T if T is None else np.array(T), self.x.v)
            self.t = np.concatenate([self.t, t_new[1:]])
        seen = {int(j) for j in st.rot.seg} | (
            set() if st.walk is None else {int(j) for j in st.walk.j})
        new_segs = sorted(seen - set(self.segs))
        if new_segs:
            self._open_segments(new_segs)
        n, slot = len(self.x.R), {j: i for i, j in enumerate(self.segs)}
        new = restack(replace(st, walk=None, priors=None), n, shift=self.w0 - self.a)
        self.stacks = tuple(replace(s, n_kf=n) for s in self.stacks) + (
            (_reslot(new, slot, len(self.segs)),) if new is not None else ())
        self.walk = _join(self.walk, _walk_slots(st.walk, slot))
        self._open_tilt()

    def _open_segments(self, new: list[int]) -> None:
        """Slots for bias segments ``new``, at the last segment's biases."""
        assert self.x is not None
        lay, old = self.lay, column_labels(self.lay, self.segs)
        g, a = self.x.get(lay.g(len(self.segs) - 1)), self.x.get(lay.a(len(self.segs) - 1))
        self.segs = self.segs + tuple(new)
        labels = column_labels(self.lay, self.segs)
        v = _carry(self.x.v, old[3:], labels[3:])
        self.x = lz.GraphState(self.x.R, self.x.T, v)
        lay = self.lay
        for i in range(len(self.segs) - len(new), len(self.segs)):
            v[lay.g(i) - 3], v[lay.a(i) - 3] = g, a
        if self.prior is not None:
            self.prior = self.prior.carried(old, labels)

    def _constant_stack(self, with_priors: bool) -> FactorStack | None:
        """A stack of the constant-only rows (walks, and the priors if ``with_priors``)."""
        priors = self.priors if with_priors else None
        tilt = self._tilt(self.tilt_steps, self.tilt_gauge)
        if tilt is not None and not (len(tilt.steps) or tilt.gauge):
            tilt = None
        if self.template is None or (self.walk is None and priors is None and tilt is None):
            return None
        return replace(self.template, walk=self.walk, priors=priors, tilt=tilt)

    def residuals(self, c: int | None = None,
                  kinds: tuple[str, ...] = ("rotation", "accelerometer")
                  ) -> dict[str, np.ndarray]:
        """Whitened residual rows (n, d) of the factor ``kinds`` (graph.linearize.rows_by_kind)
        at the current state, in time order: those of the first ``c`` window keyframes (the
        rows :meth:`marginalise` takes out), or of the whole window (None)."""
        assert self.x is not None
        parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
        for s in self._stacks_now():
            part = s if c is None else restack(s, self.lay.n_kf, 0, 0, self.a + c)
            if part is None:
                continue
            for kind, r in lz.rows_by_kind(part, self.x, self.lay).items():
                if kind in kinds:
                    parts.setdefault(kind, []).append((r.k, r.e))
        out = {}
        for kind, got in parts.items():
            k = np.concatenate([g[0] for g in got])
            out[kind] = np.concatenate([g[1] for g in got])[np.argsort(k, kind="stable")]
        return out

    def rows_error(self, x: lz.GraphState) -> float:
        """Error of the window's factors at ``x`` (the linear prior left out; the priors in
        until they joined it)."""
        lay = self.lay
        e = sum(lz.error(s, x, lay) for s in self._stacks_now())
        c = self._constant_stack(self.prior is None)
        if c is not None:
            e_c, _ = lz.constant_rows(c, x, lay)
            e += 0.5 * float(e_c @ e_c)
        return float(e)

    def error(self, x: lz.GraphState) -> float:
        """Total error at ``x``."""
        e = self.rows_error(x)
        if self.prior is not None:
            r = self.prior.residual(x)
            e += 0.5 * float(r @ r)
        return float(e)

    def linearize(self, x: lz.GraphState) -> gtsam.GaussianFactorGraph:
        """The window's linear system at ``x`` (keys ``R(k)`` local, ``C``)."""
        lay = self.lay
        data = gtsam.GaussianFactorGraph()
        for s in self._stacks_now():
            data.push_back(linearize_stack(s, x, lay))
        self.data_lin = (x, data)
        g = gtsam.GaussianFactorGraph()
        g.push_back(data)
        c = self._constant_stack(self.prior is None)
        if c is not None:
            e_c, D_c = lz.constant_rows(c, x, lay)
            g.add(gtsam.JacobianFactor(K.C, D_c, -e_c, gtsam.noiseModel.Unit.Create(len(e_c))))
        if self.prior is not None:
            g.add(self.prior.factor(x))
        return g

    def optimise(self, max_iterations: int, rel_tol: float = 1e-10, abs_tol: float = 1e-9
                 ) -> tuple[int, bool]:
        """graph.lm's Levenberg-Marquardt from the current state; (iterations, converged)."""
        assert self.x is not None
        res = levenberg_marquardt(self, self.x, max_iterations=max_iterations, rel_tol=rel_tol,
                                  abs_tol=abs_tol)
        self.x = res.state
        self.linear = res.linear if res.linear_at_state else None
        return res.iterations, res.converged

    def linear_system(self) -> gtsam.GaussianFactorGraph:
        """The linear system at the current state: the last optimisation's when it was taken
        there (its last step rejected), else a new linearisation."""
        assert self.x is not None
        return self.linear if self.linear is not None else self.linearize(self.x)

    def leaving(self, t_cut: float) -> int:
        """Window keyframes (the anchor not counted) older than ``t_cut`` [s], the last one
        always kept."""
        return min(int(np.sum(self.t[self.a:] < t_cut)), len(self.t) - self.a - 1)

    def marginalise(self, c: int) -> float:
        """Eliminate the first ``c`` window keyframes (QR at the current state) and the bias
        segments no row refers to any more into the linear prior; returns the chi2 (2 x error)
        of the rows that left, at the current state."""
        assert self.x is not None and 0 < c < len(self.x.R) - self.a
        x, lay = self.x, self.lay
        stop = self.a + c                     # the first window keyframe that stays
        first_out = 1 if self.anchor else 0   # the anchor is never eliminated
        touching = gtsam.GaussianFactorGraph()
        data = self.data_lin[1] if self.data_lin is not None and self.data_lin[0] is x else None
        for f in [] if data is None else [data.at(i) for i in range(data.size())]:
            if f.keys()[0] < K.R(stop):   # linearised at x already: keyframes < stop, in order
                touching.push_back(f)
        gone, staying = 0.0, []
        for s in self._stacks_now():     # the rows at keyframes < stop (factor k: interval k
            part = restack(s, lay.n_kf, 0, 0, stop)   # and keyframe k's rows)
            if part is not None:
                if data is None:
                    touching.push_back(linearize_stack(part, x, lay))
                gone += 2.0 * lz.error(part, x, lay)
            rest = restack(s, lay.n_kf, 0, stop)
            if rest is not None:
                staying.append(replace(rest, tilt=None))
        used = {int(j) for s in staying for j in np.concatenate([s.rot.seg, s.acc.seg])}
        out = [i for i in range(1, len(self.segs) - 1) if i not in used]
        walk_out, walk_in = self._split_walk(out)
        tilt_out, steps_out, steps_in, gauge_out = self._split_tilt(stop)
        tilt_rows = self._tilt(steps_out, gauge_out)
        if tilt_rows is not None and not (len(steps_out) or gauge_out):
            tilt_rows = None
        const = replace(self.template, walk=walk_out,
                        priors=self.priors if self.prior is None else None, tilt=tilt_rows) \
            if self.template is not None else None
        if const is not None and (const.walk is not None or const.priors is not None
                                  or const.tilt is not None):
            e_c, D_c = lz.constant_rows(const, x, lay)
            touching.add(gtsam.JacobianFactor(K.C, D_c, -e_c,
                                              gtsam.noiseModel.Unit.Create(len(e_c))))
            if walk_out is not None or tilt_rows is not None:
                e_w, _ = lz.constant_rows(replace(const, priors=None), x, lay)
                gone += float(e_w @ e_w)
        if self.prior is not None:
            touching.add(self.prior.factor(x))
        att = ([0] if self.anchor else []) + [stop]
        gone_cols = [np.concatenate([lay.g(i), lay.a(i)]) for i in out]
        if tilt_out:
            gone_cols.append(lay.d(np.arange(self.tilt_first, self.tilt_first + tilt_out))
                             .reshape(-1))
        A, b = _eliminate(touching, list(range(first_out, stop)), att, lay,
                          np.concatenate(gone_cols) if gone_cols else np.zeros(0, np.int64))
        self.left = {**self.left, **{self.segs[i]: (x.get(lay.g(i)).copy(),
                                                   x.get(lay.a(i)).copy()) for i in out}}
        self.tilt_gauge = self.tilt_gauge and not gauge_out
        self._drop(stop, staying, out, walk_in, A, b, tilt_out, steps_in)
        return gone

    def _split_tilt(self, stop: int) -> tuple[int, np.ndarray, np.ndarray, bool]:
        """How many of the first tilt coefficients leave with the keyframes before ``stop``
        (no staying row's time reaches them; at least four stay), the random-walk rows that
        touch them and the others, and whether the gauge row leaves (it touches one)."""
        none = np.zeros(0, dtype=np.int64)
        if self.motion is None or self.knots is None or not self.n_tilt:
            return 0, none, self.tilt_steps, False
        fs = int(self.knots.first_support(np.array([float(self.t[stop])]))[0])
        n_out = max(0, min(fs - self.tilt_first, self.n_tilt - 4))
        if not n_out:
            return 0, none, self.tilt_steps, False
        lim = self.tilt_first + n_out
        hit = self.tilt_steps < lim
        gauge_out = self.tilt_gauge and self.tilt_first < 3
        return n_out, self.tilt_steps[hit], self.tilt_steps[~hit], gauge_out

    def _split_walk(self, out: list[int]) -> tuple[BiasWalkRows | None, BiasWalkRows | None]:
        """The walk rows touching the slots ``out`` and the others."""
        w = self.walk
        if w is None or not out:
            return None, w
        hit = np.isin(w.j, out) | np.isin(w.j - 1, out)

        def pick(m: np.ndarray) -> BiasWalkRows | None:
            return BiasWalkRows(w.j[m], w.sigma_g[m], w.sigma_a[m]) if m.any() else None

        return pick(hit), pick(~hit)

    def _drop(self, stop: int, staying: list[FactorStack], out: list[int],
              walk: BiasWalkRows | None, A: np.ndarray, b: np.ndarray, tilt_out: int = 0,
              steps: np.ndarray | None = None) -> None:
        """The window after the keyframes before ``stop``, the slots ``out`` and the first
        ``tilt_out`` tilt coefficients left (``steps``: the random-walk rows that stay), with
        the linear prior ``A, b`` (attitude columns, then the remaining ``C``)."""
        assert self.x is not None
        x, old_lay = self.x, self.lay
        self.linear = None
        keep_R = ([0] if self.anchor else []) + list(range(stop, len(x.R)))
        a_new = 1 if self.anchor else 0
        old_labels = column_labels(old_lay, self.segs)
        segs = tuple(j for i, j in enumerate(self.segs) if i not in out)
        slot = {i: segs.index(j) for i, j in enumerate(self.segs) if j in segs}
        lay = self._layout(len(keep_R), len(segs), self.tilt_first + tilt_out,
                           self.n_tilt - tilt_out)
        labels = column_labels(lay, segs)
        v = _carry(x.v, old_labels[3:], labels[3:])
        n_att = 3 * (1 + a_new)
        self.prior = LinearPrior(A, b, tuple(range(1 + a_new)), x.R[keep_R[:1 + a_new]].copy(),
                                 x.T.copy(), v.copy())
        assert A.shape[1] == n_att + lay.dim
        shift = stop - a_new
        moved = [restack(s, lay.n_kf, shift) for s in staying]
        self.stacks = tuple(_reslot(s, slot, len(segs)) for s in moved if s is not None)
        self.walk = _walk_slots(walk, slot)
        self.segs, self.x = segs, lz.GraphState(x.R[keep_R], x.T, v)
        self.tilt_first, self.n_tilt = lay.tilt_first, lay.n_tilt
        if steps is not None:
            self.tilt_steps = steps
        self.w0 += stop - self.a
        self.a = a_new
        self.t = self.t[keep_R]

    def prior_chi2(self) -> float:
        """2 x the error of the constants' priors at the current state (part of the linear
        prior once keyframes left; the misfit counts them at the final estimate)."""
        if self.priors is None or self.x is None or self.template is None:
            return 0.0
        e, _ = lz.constant_rows(replace(self.template, walk=None, priors=self.priors), self.x,
                                  self.lay)
        return float(e @ e)


def _eliminate(touching: gtsam.GaussianFactorGraph, elim: list[int], att: list[int],
               lay: lz.Layout, gone_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``touching`` with the keyframes ``elim`` and then the columns ``gone_c`` of ``C`` (bias
    slots and tilt coefficients that leave) eliminated (QR): the rows ``A [dR_att; dC'] = b``
    on the attitudes ``att`` and the remaining columns ``C'`` of ``C``, at most as many rows
    as columns."""
    rem = touching
    if elim:
        order = gtsam.Ordering()
        for k in elim:
            order.push_back(K.R(k))
        _, rem = touching.eliminatePartialMultifrontal(order, gtsam.EliminateQR)
    keys = set(rem.keys())
    keep = gtsam.Ordering()
    present = [k for k in att if K.R(k) in keys]
    for k in present:
        keep.push_back(K.R(k))
    keep.push_back(K.C)
    A0, b = rem.jacobian(keep)
    A = np.zeros((A0.shape[0], 3 * len(att) + lay.dim))   # an attitude the rows miss: zero
    for i, k in enumerate(present):                       # (an IMU gap cut the chain there)
        j = att.index(k)
        A[:, 3 * j:3 * j + 3] = A0[:, 3 * i:3 * i + 3]
    A[:, 3 * len(att):] = A0[:, 3 * len(present):]
    gone = 3 * len(att) + np.asarray(gone_c, dtype=np.int64)
    stay = np.setdiff1d(np.arange(A.shape[1]), gone)
    aug = np.hstack([A[:, gone], A[:, stay], b[:, None]])
    n_g, n_s = len(gone), len(stay)
    R = cast(np.ndarray, np.linalg.qr(aug, mode="r"))[n_g:n_g + n_s, n_g:]
    return R[:, :-1], R[:, -1]


__all__ = ["FixedLagWindow", "LinearPrior", "restack", "linearize_stack", "column_labels"]
