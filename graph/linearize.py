"""Bulk evaluation of a :class:`~northfinder.graph.factor_rows.FactorStack`: the total error and one
linear system per linearisation, every factor kind in one numpy pass::

    E(x) = sum_f rho_f(|W_f e_f(x)|),   e_f(x (+) dx) ~ e_f(x) + D_f dx,

with GTSAM's semantics: ``rho = |.|^2 / 2`` (Gaussian), or ``gtsam.noiseModel.mEstimator.Huber``
(``d^2 / 2`` up to the threshold ``k``, ``k (d - k / 2)`` above), linearised as GTSAM's
``Robust.WhitenSystem`` does (rows and right-hand side scaled by ``sqrt(w(d))``, ``w = k / d``
above ``k``). The state lives in numpy (:class:`GraphState`: keyframe attitudes and one vector of
constants); rotations retract as this GTSAM wheel's ``Rot3.retract``, ``R Exp(dx)``.

The linear variables are ``R(k)`` (3 each, the keyframe attitudes' right tangents) and ONE key
:data:`~northfinder.graph.keys.C` holding every constant (:class:`Layout`: base attitude
tangent, scale, arms, the bias segments, the extended terms): all rows of a keyframe interval
(rotation, accelerometer block, the encoder / axis / gauge rows of its first keyframe) become ONE
``gtsam.JacobianFactor`` on ``R(k), R(k+1), C`` (this GTSAM's Python takes at most three keys per
factor), so the elimination stays in C++ with K+1 factors.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import gtsam
import numpy as np

from northfinder.factors import base_motion as bm
from northfinder.factors import so3
from northfinder.factors.accel_factor import SL_BA, SL_BG, SL_P, SL_S, SL_X, accel_block_error
from northfinder.factors.axis_factor import axis_error, mounted_axis_error
from northfinder.factors.encoder_factor import (
    encoder_error,
    encoder_model_error,
    mounted_encoder_error,
)
from northfinder.factors.rotation_factor import rotation_error
from northfinder.graph import keys as K
from northfinder.graph.factor_rows import FactorStack


@dataclass(frozen=True)
class Layout:
    """Where each constant sits in the constant key ``C`` (tangent columns).

    ``[T (3), S (1), P (4), G_0 .. G_n-1 (3 each), A_0 .. A_n-1 (3 each), M (2), X (3), E (5),
    D_0 .. D_m-1 (tilt_dim each)]`` (``M, X, E`` with the extended model only, the tilt-spline
    coefficients ``D`` with a moving base only). ``T`` is a rotation (right tangent); the rest
    are vectors, stored in :attr:`GraphState.v` at the same offsets less 3.
    """

    n_kf: int
    n_seg: int
    extended: bool
    #: keyframe attitudes per linear variable: 1 gives the keys ``K.R(k)``; ``g > 1`` groups
    #: ``R(g j) .. R(g j + g - 1)`` into one variable ``v_j`` (:meth:`var_key`): the same
    #: linear system in g-fold fewer variables and factors (fewer cliques to eliminate)
    group: int = 1
    #: moving base: tilt-spline coefficients held (0: a fixed base), the global index of the
    #: first, and the components of each
    n_tilt: int = 0
    tilt_first: int = 0
    tilt_dim: int = 2

    @property
    def n_var(self) -> int:
        """Keyframe-attitude variables."""
        return -(-self.n_kf // self.group)

    def var_key(self, j: int) -> int:
        """Key of keyframe variable ``j``."""
        return K.R(j) if self.group == 1 else gtsam.symbol("v", j)

    def var_dim(self, j: int) -> int:
        """Tangent dimension of keyframe variable ``j``."""
        return 3 * (min(self.n_kf, self.group * (j + 1)) - self.group * j)

    @property
    def dim(self) -> int:
        """Tangent dimension of ``C``."""
        return self.tilt_start + self.n_tilt * self.tilt_dim

    @property
    def tilt_start(self) -> int:
        """First column of the tilt-spline coefficients."""
        return 8 + 6 * self.n_seg + (10 if self.extended else 0)

    def d(self, i: int | np.ndarray) -> np.ndarray:
        """Columns (.., tilt_dim) of tilt coefficient(s) ``i`` (global indices)."""
        i = np.asarray(i) - self.tilt_first
        return self.tilt_start + self.tilt_dim * i[..., None] + np.arange(self.tilt_dim)

    def g(self, j: int | np.ndarray) -> np.ndarray:
        """Columns (.., 3) of the gyro bias of segment(s) ``j``."""
        return 8 + 3 * np.asarray(j)[..., None] + np.arange(3)

    def a(self, j: int | np.ndarray) -> np.ndarray:
        """Columns (.., 3) of the accelerometer bias of segment(s) ``j``."""
        return 8 + 3 * self.n_seg + 3 * np.asarray(j)[..., None] + np.arange(3)

    def vector_slots(self) -> list[tuple[int, slice]]:
        """``(key, columns)`` of every vector constant, in the graph's keys."""
        out = [(K.S, slice(3, 4)), (K.P, slice(4, 8))]
        for j in range(self.n_seg):
            o = 8 + 3 * j
            out.append((K.gyro_bias_segment(j), slice(o, o + 3)))
            o = 8 + 3 * self.n_seg + 3 * j
            out.append((K.accel_bias_segment(j), slice(o, o + 3)))
        if self.extended:
            o = 8 + 6 * self.n_seg
            out += [(K.M, slice(o, o + 2)), (K.X, slice(o + 2, o + 5)),
                    (K.E, slice(o + 5, o + 10))]
        o, d = self.tilt_start, self.tilt_dim
        for i in range(self.n_tilt):
            out.append((K.tilt_coefficient(self.tilt_first + i),
                        slice(o + d * i, o + d * (i + 1))))
        return out

    @functools.cached_property
    def _columns(self) -> dict[int, slice]:
        """:meth:`columns` of every constant (the linearisation asks for some per factor kind)."""
        return {K.T: slice(0, 3), **dict(self.vector_slots())}

    def columns(self, key: int) -> slice:
        """Columns of constant ``key`` (``K.T`` included) in ``C``."""
        if key not in self._columns:
            raise KeyError(f"{gtsam.Symbol(key)} is not a constant of this layout")
        return self._columns[key]

    @property
    def m(self) -> slice:
        """Mount tilt columns (extended)."""
        return self.columns(K.M)

    @property
    def x(self) -> slice:
        """Extended gyro terms' columns."""
        return self.columns(K.X)

    @property
    def e(self) -> slice:
        """Encoder errors' columns (extended)."""
        return self.columns(K.E)

    @classmethod
    def of(cls, stack: FactorStack, group: int = 1) -> Layout:
        """The layout of a stack's keys (``group`` keyframes per linear variable)."""
        tl = stack.tilt
        if tl is None:
            return cls(stack.n_kf, stack.n_seg, stack.extended, group)
        return cls(stack.n_kf, stack.n_seg, stack.extended, group, tl.n_coef, tl.first, tl.dim)


@dataclass
class GraphState:
    """A point of the graph in numpy.

    Attributes
    ----------
    R : ndarray, shape (K+1, 3, 3)
        Keyframe attitudes ``C_nb(t_k)``.
    T : ndarray, shape (3, 3)
        Base attitude ``C_nt`` (or the IMU's at the first sample without an encoder).
    v : ndarray, shape (Layout.dim - 3,)
        The vector constants at their layout offsets less 3 (SI).
    """

    R: np.ndarray
    T: np.ndarray
    v: np.ndarray

    def get(self, cols: slice | np.ndarray) -> np.ndarray:
        """Vector constant at layout columns ``cols`` (``C`` offsets)."""
        if isinstance(cols, slice):
            return self.v[cols.start - 3:cols.stop - 3]
        return self.v[np.asarray(cols) - 3]

    def retract(self, dR: np.ndarray, dC: np.ndarray) -> GraphState:
        """``R_k Exp(dR_k)``, ``T Exp(dC[:3])``, ``v + dC[3:]`` (GTSAM's Rot3 / vector retract).

        Parameters
        ----------
        dR : ndarray, shape (K+1, 3)
            Keyframe attitude steps [rad].
        dC : ndarray, shape (Layout.dim,)
            Constant steps (SI, [rad] for T).
        """
        return GraphState(self.R @ so3.exp(dR), self.T @ so3.exp(dC[:3]), self.v + dC[3:])

    @classmethod
    def from_values(cls, values: gtsam.Values, layout: Layout) -> GraphState:
        """The state of ``values`` (keys of graph.keys)."""
        R = np.array([values.atRot3(K.R(k)).matrix() for k in range(layout.n_kf)])
        v = np.zeros(layout.dim - 3)
        for key, sl in layout.vector_slots():
            v[sl.start - 3:sl.stop - 3] = values.atVector(key)
        return cls(R, values.atRot3(K.T).matrix(), v)

    def to_values(self, layout: Layout) -> gtsam.Values:
        """``gtsam.Values`` with the keys of graph.keys."""
        out = gtsam.Values()
        out.insert(K.T, gtsam.Rot3(self.T))
        for k in range(layout.n_kf):
            out.insert(K.R(k), gtsam.Rot3(self.R[k]))
        for key, sl in layout.vector_slots():
            out.insert(key, np.array(self.get(sl)))
        return out


@dataclass(frozen=True)
class Rows:
    """Whitened residual rows of one factor kind, with their Jacobians (linearised only).

    Attributes
    ----------
    k : ndarray, shape (n,)
        Keyframe whose group (:func:`linearize`) the rows join: ``R(k)`` and ``R(k + 1)``.
    e : ndarray, shape (n, d)
        Whitened residuals.
    huber : float or None
        Huber threshold on ``|e|`` per factor.
    D_i, D_j : ndarray, shapes (n, d, 3), (n, d, 3) or None
        Whitened Jacobians in ``R(k)`` and ``R(k + 1)``.
    parts : list of (columns, block)
        The whitened Jacobian in ``C`` by blocks: ``columns`` (n, w) or (w,) of ``C``, ``block``
        (n, d, w); columns no block names are zero.
    """

    k: np.ndarray
    e: np.ndarray
    huber: float | None = None
    D_i: np.ndarray | None = None
    D_j: np.ndarray | None = None
    parts: list[tuple[np.ndarray, np.ndarray]] | None = None


def _put(A: np.ndarray, kk: slice | np.ndarray, sl: slice, c0: int,
         parts: list[tuple[np.ndarray, np.ndarray]], w: np.ndarray) -> None:
    """Add ``w`` x each block to ``A[kk, sl, c0 + columns]``; columns shared by every row
    (1-D, consecutive) are a plain slice assignment, not fancy indexing."""
    for cols, block in parts:
        blk = block * w
        cols = np.asarray(cols)
        if cols.ndim == 2 and np.all(cols == cols[:1]):
            cols = cols[0]
        if cols.ndim == 1 and np.all(np.diff(cols) == 1):
            A[kk, sl, c0 + cols[0]:c0 + cols[-1] + 1] += blk
            continue
        n = blk.shape[0]
        rows = np.arange(A.shape[0])[kk]
        if cols.ndim == 2 and np.all(np.diff(cols, axis=1) == 1):
            first = cols[:, 0]   # a few column runs (bias segments): one slice each
            for c in np.unique(first):
                m = first == c
                A[rows[m], sl, c0 + c:c0 + c + cols.shape[1]] += blk[m]
            continue
        cols = np.broadcast_to(cols, (n, blk.shape[-1]))
        idx = np.arange(A.shape[1])[sl]
        A[rows[:, None, None], idx[None, :, None], c0 + cols[:, None, :]] += blk


def rotation_rows(st: FactorStack, x: GraphState, lay: Layout, jac: bool) -> Rows:
    """Whitened rotation residuals (n, 3) (factors.rotation_factor) and Jacobians."""
    r = st.rot
    b_g = x.get(lay.g(r.seg))
    s = x.get(slice(3, 4))[0]
    ext = r.J_x is not None
    xg = x.get(lay.x) if ext else None
    out = rotation_error(x.R[r.k], x.R[r.k + 1], b_g, s, r.dR, r.J_g, r.J_s, r.E_ie, st.b_g_lin,
                         st.s_lin, jac, r.J_x, xg, st.x_lin)
    w = (1.0 / r.sigma)[:, None]
    if not jac:
        return Rows(r.k, out * w)
    e, D_i, D_j, D_g, D_s = out[:5]
    ww = w[..., None]
    parts = [(lay.g(r.seg), D_g * ww), (np.arange(3, 4), D_s * ww)]
    if ext:
        parts.append((np.arange(lay.x.start, lay.x.stop), out[5] * ww))
    return Rows(r.k, e * w, None, D_i * ww, D_j * ww, parts)


def accel_rows(st: FactorStack, x: GraphState, lay: Layout, jac: bool) -> Rows:
    """Whitened accelerometer-block residuals (n, nz) (factors.accel_factor) and Jacobians."""
    a = st.acc
    ext = st.x_lin is not None
    out = accel_block_error(a.R_u, a.c, x.R[a.k], x.get(lay.g(a.seg)), x.get(slice(3, 4))[0],
                            x.get(lay.a(a.seg)), x.get(slice(4, 8)), st.b_g_lin, st.s_lin, jac,
                            x.get(lay.x) if ext else None, st.x_lin)
    if not jac:
        return Rows(a.k, out, st.robust_acc)
    e, D_R, D_g, D_s, D_a, D_p = out[:6]
    parts = _accel_runs(a.R_u, a.seg, lay, ext)
    if parts is None:
        parts = [(lay.g(a.seg), D_g), (np.arange(3, 4), D_s), (lay.a(a.seg), D_a),
                 (np.arange(4, 8), D_p)]
        if ext:
            parts.append((np.arange(lay.x.start, lay.x.stop), out[6]))
    return Rows(a.k, e, st.robust_acc, D_R, None, parts)


def _accel_runs(R_u: np.ndarray, seg: np.ndarray, lay: Layout, ext: bool
                ) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """The accelerometer blocks' Jacobian in ``C`` (columns of ``R_u``: factors.accel_factor)
    as one block per run of consecutive layout columns, gathered in one ``take`` each (a few
    wide copies instead of one narrow strided copy per parameter); None when the blocks span
    several bias segments."""
    if not len(seg) or np.any(seg != seg[0]):
        return None
    j = int(seg[0])
    cols = [lay.g(j), np.arange(3, 4), lay.a(j), np.arange(4, 8)]
    src = [np.arange(SL_BG.start, SL_BG.stop), np.arange(SL_S.start, SL_S.stop),
           np.arange(SL_BA.start, SL_BA.stop), np.arange(SL_P.start, SL_P.stop)]
    if ext:
        cols.append(np.arange(lay.x.start, lay.x.stop))
        src.append(np.arange(SL_X.start, SL_X.stop))
    c, sidx = np.concatenate(cols), np.concatenate(src)
    order = np.argsort(c)
    c, sidx = c[order], sidx[order]
    cuts = np.nonzero(np.diff(c) != 1)[0] + 1
    return [(cc, np.take(R_u, ss, axis=-1))
            for cc, ss in zip(np.split(c, cuts), np.split(sidx, cuts), strict=True)]


def table_rows(st: FactorStack, x: GraphState, lay: Layout, jac: bool) -> list[Rows]:
    """Whitened encoder, axis and gauge residuals (factors.encoder_factor, axis_factor) and
    Jacobians."""
    out: list[Rows] = []
    tl = st.tilt
    if st.enc is not None and len(st.enc.k):
        en = st.enc
        R = x.R[en.k]
        if tl is not None:
            res = _moving_encoder(st, x, lay, R, jac)
        elif en.rate is not None:
            res = encoder_model_error(x.T, R, en.theta, en.rate, en.accel, x.get(lay.m),
                                      x.get(lay.e), jac)
        elif en.mounted:
            res = mounted_encoder_error(x.T, R, en.theta, x.get(lay.m), jac)
        else:
            res = encoder_error(x.T, R, en.theta, jac)
        out.append(_table(en.k, res, 1.0 / en.sigmas, st.robust_enc, lay, jac,
                          [np.arange(lay.m.start, lay.m.stop) if en.mounted else None,
                           np.arange(lay.e.start, lay.e.stop) if en.rate is not None else None],
                          tl is not None))
    if st.axis is not None and len(st.axis.k):
        ax = st.axis
        R = x.R[ax.k]
        if tl is not None:
            t, c = tl.t_kf[ax.k], _tilt_coeffs(st, x, lay)
            res = (bm.moving_mounted_axis_error(x.T, c, R, t, tl.knots, x.get(lay.m), jac)
                   if ax.mounted else bm.moving_axis_error(x.T, c, R, t, tl.knots, jac))
        else:
            res = (mounted_axis_error(x.T, R, x.get(lay.m), jac) if ax.mounted
                   else axis_error(x.T, R, jac))
        out.append(_table(ax.k, res, np.full(2, 1.0 / ax.sigma), None, lay, jac,
                          [np.arange(lay.m.start, lay.m.stop) if ax.mounted else None],
                          tl is not None))
    if st.gauge is not None and len(st.gauge.k):
        g = st.gauge
        res = encoder_error(x.T, x.R[g.k], np.zeros(len(g.k)), jac)
        out.append(_table(g.k, res, 1.0 / g.sigmas, None, lay, jac, []))
    return out


def _tilt_coeffs(st: FactorStack, x: GraphState, lay: Layout) -> np.ndarray:
    """The whole log's tilt coefficients (knots.n_coef, dim) [rad]: the stack's from ``x``,
    zero elsewhere (no row of the stack reaches them)."""
    tl = st.tilt
    assert tl is not None
    c = np.zeros((tl.knots.n_coef, tl.dim))
    c[tl.first:tl.first + tl.n_coef] = x.get(
        slice(lay.tilt_start, lay.tilt_start + tl.n_coef * tl.dim)).reshape(tl.n_coef, tl.dim)
    return c


def _moving_encoder(st: FactorStack, x: GraphState, lay: Layout, R: np.ndarray, jac: bool):
    """The encoder rows' residual (and Jacobians) on the moving base (factors.base_motion)."""
    en, tl = st.enc, st.tilt
    assert en is not None and tl is not None
    t, c = tl.t_kf[en.k], _tilt_coeffs(st, x, lay)
    if en.rate is not None:
        return bm.moving_encoder_model_error(x.T, c, R, en.theta, en.rate, en.accel, t, tl.knots,
                                             x.get(lay.m), x.get(lay.e), jac)
    if en.mounted:
        return bm.moving_mounted_encoder_error(x.T, c, R, en.theta, t, tl.knots, x.get(lay.m),
                                               jac)
    return bm.moving_encoder_error(x.T, c, R, en.theta, t, tl.knots, jac)


def _table(k: np.ndarray, res, w: np.ndarray, huber: float | None, lay: Layout, jac: bool,
           cols: list[np.ndarray | None], moving: bool = False) -> Rows:
    """Whiten one table kind's residual (and Jacobians: T (columns 0-2), R, then the blocks
    of ``cols``, None where the factor lacks the key; ``moving``: then the tilt coefficients'
    ``D_c`` (n, d, 4, dim) and their indices (n, 4))."""
    if not jac:
        return Rows(k, res * w, huber)
    if moving:
        *res, D_c, idx = res
    e, D_T, D_R, *rest = res
    ww = np.broadcast_to(w, e.shape)[..., None]
    parts: list[tuple[np.ndarray, np.ndarray]] = [(np.arange(3), D_T * ww)]
    parts += [(c, D * ww) for c, D in zip(cols, rest, strict=False) if c is not None]
    if moving:
        n, d = e.shape
        parts.append((lay.d(idx).reshape(n, -1), D_c.reshape(n, d, -1) * ww))
    return Rows(k, e * w, huber, D_R * ww, None, parts)


def constant_rows(st: FactorStack, x: GraphState, lay: Layout) -> tuple[np.ndarray, np.ndarray]:
    """Whitened residual (p,) and Jacobian (p, Layout.dim) of the factors on constants only:
    the bias random walks and the priors (all linear)."""
    es, Ds = [], []
    if st.walk is not None:
        for j, sg, sa in zip(st.walk.j, st.walk.sigma_g, st.walk.sigma_a, strict=True):
            for where, sig in ((lay.g, sg), (lay.a, sa)):
                D = np.zeros((3, lay.dim))
                D[np.arange(3), where(j)] = 1.0 / sig
                D[np.arange(3), where(j - 1)] = -1.0 / sig
                es.append((x.get(where(j)) - x.get(where(j - 1))) / sig)
                Ds.append(D)
    if st.priors is not None:
        for keys, mean, W in st.priors.blocks:
            cols = np.concatenate([np.arange(lay.columns(k).start, lay.columns(k).stop)
                                   for k in keys])
            D = np.zeros((len(mean), lay.dim))
            D[:, cols] = W
            es.append(W @ (x.get(cols) - mean))
            Ds.append(D)
    if st.tilt is not None:
        e_t, D_t = tilt_rows(st, x, lay)
        es.append(e_t)
        Ds.append(D_t)
    if not es:
        return np.zeros(0), np.zeros((0, lay.dim))
    return np.concatenate(es), np.vstack(Ds)


def tilt_rows(st: FactorStack, x: GraphState, lay: Layout) -> tuple[np.ndarray, np.ndarray]:
    """Whitened residual and Jacobian (p, Layout.dim) of the tilt prior rows the stack holds
    (factors.base_motion.tilt_prior_rows: the random-walk steps ``st.tilt.steps`` and the
    gauge)."""
    tl = st.tilt
    assert tl is not None
    d = tl.dim
    step = tl.motion.step_sigma
    c = x.get(slice(lay.tilt_start, lay.dim)).reshape(tl.n_coef, d)
    n_rows = d * len(tl.steps) + (d if tl.gauge else 0)
    D = np.zeros((n_rows, lay.dim))
    e = np.zeros(n_rows)
    r = np.arange(d)
    for j, i in enumerate(np.asarray(tl.steps, dtype=np.int64)):
        rows = d * j + r
        D[rows, lay.d(i + 1)] = 1.0 / step
        D[rows, lay.d(i)] = -1.0 / step
        e[rows] = (c[i + 1 - tl.first] - c[i - tl.first]) / step
    if tl.gauge:
        rows = d * len(tl.steps) + r
        B0 = bm.gauge_weights()
        g = np.zeros(d)
        for j in range(3):
            D[rows, lay.d(j)] = B0[j] / tl.motion.gauge_sigma
            g += B0[j] * c[j - tl.first]
        e[rows] = g / tl.motion.gauge_sigma
    return e, D


def all_rows(st: FactorStack, x: GraphState, lay: Layout, jac: bool) -> list[Rows]:
    """Every data factor kind's :class:`Rows` (empty kinds left out)."""
    out = []
    if len(st.rot.k):
        out.append(rotation_rows(st, x, lay, jac))
    if len(st.acc.k):
        out.append(accel_rows(st, x, lay, jac))
    return out + table_rows(st, x, lay, jac)


def rows_by_kind(st: FactorStack, x: GraphState, lay: Layout, jac: bool = False
                 ) -> dict[str, Rows]:
    """Every data factor kind's :class:`Rows` by name: ``rotation``, ``accelerometer``,
    ``encoder``, ``axis``, ``gauge`` (empty kinds left out)."""
    out: dict[str, Rows] = {}
    if len(st.rot.k):
        out["rotation"] = rotation_rows(st, x, lay, jac)
    if len(st.acc.k):
        out["accelerometer"] = accel_rows(st, x, lay, jac)
    table = [n for n, r in (("encoder", st.enc), ("axis", st.axis), ("gauge", st.gauge))
             if r is not None and len(r.k)]
    out.update(zip(table, table_rows(st, x, lay, jac), strict=True))
    return out


def huber_loss(d: np.ndarray, k: float) -> np.ndarray:
    """GTSAM's ``Huber.loss``: ``d^2 / 2`` for ``|d| <= k``, else ``k (|d| - k / 2)``."""
    a = np.abs(d)
    return np.where(a <= k, 0.5 * d * d, k * (a - 0.5 * k))


def huber_sqrt_weight(d: np.ndarray, k: float) -> np.ndarray:
    """``sqrt`` of GTSAM's ``Huber.weight``: 1 for ``|d| <= k``, else ``sqrt(k / |d|)``."""
    a = np.abs(d)
    return np.where(a <= k, 1.0, np.sqrt(k / np.maximum(a, 1e-300)))


def error(st: FactorStack, x: GraphState, lay: Layout | None = None) -> float:
    """Total error of the stack's factors at ``x`` (GTSAM's ``NonlinearFactorGraph.error``)."""
    lay = Layout.of(st) if lay is None else lay
    total = 0.0
    for r in all_rows(st, x, lay, False):
        if r.huber is None:
            total += 0.5 * float(np.sum(r.e * r.e))
        else:
            total += float(np.sum(huber_loss(np.linalg.norm(r.e, axis=-1), r.huber)))
    e_c, _ = constant_rows(st, x, lay)
    return total + 0.5 * float(e_c @ e_c)


def linear_blocks(st: FactorStack, x: GraphState, lay: Layout, n_rows: int | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                             np.ndarray]:
    """Per-keyframe groups of robust-reweighted whitened rows, the keyframe columns apart from
    the constants': ``A_R`` (n_rows, m, 6) over ``[R(k) | R(k+1)]``, ``A_C`` (n_rows, m, dim)
    over ``C``, ``b`` (n_rows, m) (``= -e``), which groups touch ``R(k+1)`` (n_rows,), and the
    constant-only rows ``A_c`` (p, dim), ``b_c`` (p,). ``n_rows`` (default ``K + 1``, at least
    that) pads with zero groups; rows a group lacks are zero. Two contiguous arrays, so that
    a keyframe group's constant block is a view (:func:`linearize` copies it once, into GTSAM)."""
    rows = all_rows(st, x, lay, True)
    m = sum(r.e.shape[-1] for r in rows)
    n = max(lay.n_kf, lay.n_kf if n_rows is None else n_rows)
    A_R = np.zeros((n, m, 6))
    A_C = np.zeros((n, m, lay.dim))
    b = np.zeros((n, m))
    has_j = np.zeros(n, dtype=bool)
    o = 0
    for r in rows:
        d = r.e.shape[-1]
        w = (np.ones(len(r.k)) if r.huber is None
             else huber_sqrt_weight(np.linalg.norm(r.e, axis=-1), r.huber))[:, None]
        sl = slice(o, o + d)
        assert r.D_i is not None and r.parts is not None, "rows without Jacobians"
        # each kind has at most one factor per keyframe: its rows are assigned, not summed
        kk: slice | np.ndarray = r.k
        if len(r.k) and r.k[-1] - r.k[0] + 1 == len(r.k) and np.all(np.diff(r.k) == 1):
            kk = slice(int(r.k[0]), int(r.k[-1]) + 1)
        b[kk, sl] = -r.e * w
        A_R[kk, sl, 0:3] = r.D_i * w[..., None]
        if r.D_j is not None:
            A_R[kk, sl, 3:6] = r.D_j * w[..., None]
            has_j[kk] = True
        _put(A_C, kk, sl, 0, r.parts, w[..., None])
        o += d
    e_c, D_c = constant_rows(st, x, lay)
    return A_R, A_C, b, has_j, D_c, -e_c


def linear_system(st: FactorStack, x: GraphState, lay: Layout
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`linear_blocks` with the columns side by side: ``A`` (K+1, m, 6 + dim) over
    ``[R(k) | R(k+1) | C]``, ``b``, ``has_j``, ``A_c``, ``b_c``."""
    A_R, A_C, b, has_j, A_c, b_c = linear_blocks(st, x, lay)
    return np.concatenate([A_R, A_C], axis=-1), b, has_j, A_c, b_c


_UNIT: dict[int, gtsam.noiseModel.Diagonal] = {}


def _unit(d: int) -> gtsam.noiseModel.Diagonal:
    if d not in _UNIT:
        _UNIT[d] = gtsam.noiseModel.Unit.Create(d)
    return _UNIT[d]


def linearize(st: FactorStack, x: GraphState, lay: Layout | None = None
              ) -> gtsam.GaussianFactorGraph:
    """The stack's linear system at ``x`` as a ``gtsam.GaussianFactorGraph``: one
    ``JacobianFactor`` per keyframe variable ``j`` (every row of its intervals and keyframes) on
    ``v_j[, v_j+1], C`` (``K.R(k)`` for ``Layout.group == 1``), one on ``C`` (priors, bias
    walks). Its solution is the step of :meth:`GraphState.retract` (:func:`split_step`). Equal to
    the CustomFactor graph's ``graph.linearize(values)`` up to round-off and the variables'
    grouping."""
    lay = Layout.of(st) if lay is None else lay
    A_R, A_C, b, has_j, A_c, b_c = linear_blocks(st, x, lay, lay.n_var * lay.group)
    V, W, C, bg, couple = _grouped(A_R, A_C, b, has_j, lay)
    gfg = gtsam.GaussianFactorGraph()
    unit = _unit(V.shape[1])
    kc = K.C
    for j in range(lay.n_var):
        d, key = lay.var_dim(j), lay.var_key(j)
        if couple[j]:
            gfg.add(gtsam.JacobianFactor(key, V[j, :, :d], lay.var_key(j + 1),
                                         W[j, :, :lay.var_dim(j + 1)], kc, C[j], bg[j], unit))
        else:
            gfg.add(gtsam.JacobianFactor(key, V[j, :, :d], kc, C[j], bg[j], unit))
    if len(b_c):
        gfg.add(gtsam.JacobianFactor(kc, A_c, b_c, _unit(len(b_c))))
    return gfg


def _grouped(A_R: np.ndarray, A_C: np.ndarray, b: np.ndarray, has_j: np.ndarray, lay: Layout
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The per-keyframe rows of :func:`linear_blocks` (padded to ``n_var * group`` groups)
    stacked per keyframe variable: the blocks ``V`` (n_var, g m, 3 g) on ``v_j``, ``W``
    (n_var, g m, 3 g) on ``v_j+1`` and ``C`` (n_var, g m, dim) on the constants (a view of
    ``A_C``), ``b`` (n_var, g m) and whether ``v_j+1`` appears (n_var,); keyframes past the end
    are zero rows."""
    g, n, m = lay.group, lay.n_kf, A_R.shape[1]
    nv = lay.n_var
    assert len(A_R) == nv * g, "linear_blocks must pad to n_var * group groups"
    A = A_R.reshape(nv, g, m, 6)
    has_j = has_j.reshape(nv, g).copy()
    has_j[-1, (n - 1) - g * (nv - 1)] = False        # the last keyframe has no successor
    V = np.zeros((nv, g, m, 3 * g))
    W = np.zeros((nv, g, m, 3 * g))
    for i in range(g):
        V[:, i, :, 3 * i:3 * i + 3] = A[:, i, :, 0:3]
        nxt = V[:, i, :, 3 * (i + 1):3 * (i + 1) + 3] if i + 1 < g else W[:, i, :, 0:3]
        nxt[...] = A[:, i, :, 3:6]                    # v_j's next or v_j+1's first
    couple = has_j[:, -1] & (np.arange(nv) + 1 < nv)
    return (V.reshape(nv, g * m, -1), W.reshape(nv, g * m, -1),
            A_C.reshape(nv, g * m, -1), b.reshape(nv, g * m), couple)


def split_step(delta: gtsam.VectorValues, lay: Layout) -> tuple[np.ndarray, np.ndarray]:
    """``(dR (K+1, 3), dC (dim,))`` of a solution of :func:`linearize`'s graph (every key
    present; VectorValues orders by key, and ``C`` < ``R(0)`` < ``R(1)`` ... or ``C`` < ``v_0``
    < ``v_1`` ...: the keyframes' tangents in time order either way)."""
    v = delta.vector()
    return v[lay.dim:lay.dim + 3 * lay.n_kf].reshape(lay.n_kf, 3), v[:lay.dim]
