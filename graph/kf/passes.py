"""The KF's passes over the interval integrals: the closed-loop and the open-loop recursion.

Per KF interval ``j`` (:mod:`.filter` for the model, :mod:`.mechanisation` for the integrals)::

    predict   P = Phi_j P Phi_j^T + Qc T_j            x = Phi_j x   (open loop only)
    update    S = P_vv + R,  P -= P_:v S^-1 P_v:,     x -= P_:v S^-1 (x_v - v_j)

with ``P_:v`` the velocity columns before the update (``H = [0 I 0 ...]``: the zero-velocity
measurement ``z = v_computed``). This is the Joseph form ``(I-KH) P (I-KH)^T + K R K^T`` of
``K = P_:v S^-1`` multiplied out (equal to round-off), symmetrised every :data:`SYM_EVERY`
intervals and wherever it is read. What does not depend on the filter's state is computed per
chunk in bulk (an open-loop pass's ``Phi_j``, nominal attitudes and velocities; a closed-loop
pass's stacked ``[-Q M N W]`` maps); the sequential loops run compiled (:mod:`.kernels`) or,
as the fallback, in numpy here.
"""
from __future__ import annotations

import math
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from northfinder.factors.so3 import exp as exp_batch
from northfinder.factors.so3 import skew
from northfinder.graph.kf.innovation import NisSums
from northfinder.graph.kf.mechanisation import IntervalIntegrals
from northfinder.graph.kf.stream import Chunk

#: state slices (see :mod:`.filter`)
PHI, DV, EPS, NAB, XI, ARM = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12),
                              slice(12, 15), slice(15, 19))
#: slices of a recorded estimate ``[eps (3), nabla (3), dp (4), xi (3)]``
REC_EPS, REC_NAB, REC_DP, REC_XI = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13)


def rot(x: float, y: float, z: float) -> np.ndarray:
    """``Exp([x, y, z])`` (3, 3) by Rodrigues' formula in floats (no numpy call per term)."""
    t2 = x * x + y * y + z * z
    if t2 < 1e-16:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    return np.array([[1.0 - b * (y * y + z * z), b * x * y - a * z, b * x * z + a * y],
                     [b * x * y + a * z, 1.0 - b * (x * x + z * z), b * y * z - a * x],
                     [b * x * z - a * y, b * y * z + a * x, 1.0 - b * (x * x + y * y)]])


def _inv3(S: np.ndarray) -> np.ndarray:
    """Inverse of a 3x3 matrix by cofactors in floats."""
    a, b, c, d, e, f, g, h, i = S.ravel().tolist()
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    r = 1.0 / (a * A + b * B + c * C)
    return np.array([[A * r, (c * h - b * i) * r, (b * f - c * e) * r],
                     [B * r, (a * i - c * g) * r, (c * d - a * f) * r],
                     [C * r, (b * g - a * h) * r, (a * e - b * d) * r]])


#: the covariance is symmetrised every this many intervals (and wherever it is read): the
#: update ``P - P_:v S^-1 P_v:`` keeps it symmetric to round-off in between
SYM_EVERY = 16


@dataclass
class PassOut:
    """Estimates at the end of a pass and at the recorded epochs (interval ``rec_j`` ending at
    ``rec_t`` [s]; ``rec_x``: ``[eps (3), nabla (3), dp (4), xi (3)]``, attitude ``rec_C``);
    ``intervals`` and ``samples``: the KF intervals and IMU samples the pass saw; ``nis``: the
    updates' normalised innovations squared ``r^T S^-1 r`` in block sums (:mod:`.innovation`)."""

    C_end: np.ndarray
    P_end: np.ndarray
    eps: np.ndarray
    nab: np.ndarray
    dp: np.ndarray
    xi: np.ndarray
    rec_j: list[int]
    rec_t: list[float]
    rec_C: list[np.ndarray]
    rec_P: list[np.ndarray]
    rec_x: list[np.ndarray]
    intervals: int
    samples: int
    nis: NisSums = field(default_factory=NisSums)


@dataclass
class _Recorder:
    """Estimates at the recorded epochs."""

    j: list[int] = field(default_factory=list)
    t: list[float] = field(default_factory=list)
    C: list[np.ndarray] = field(default_factory=list)
    P: list[np.ndarray] = field(default_factory=list)
    x: list[np.ndarray] = field(default_factory=list)

    def append(self, j: int, t: float, C: np.ndarray, P: np.ndarray, xh: np.ndarray,
               nominal: tuple[np.ndarray, ...], aug: bool) -> None:
        """Record interval ``j`` (ending at ``t`` [s]): the attitude and ``[eps, nabla, dp,
        xi]`` with the filter's current (not fed back) correction ``xh`` applied."""
        eps, nab, dp, xi = nominal
        dp_x = xh[ARM] if aug else np.zeros(4)
        self.j.append(j)
        self.t.append(t)
        self.C.append(rot(*xh[PHI].tolist()) @ C)
        self.P.append(P.copy())
        self.x.append(np.concatenate([eps + xh[EPS], nab + xh[NAB], dp + dp_x, xi + xh[XI]]))

    def out(self, P: np.ndarray, intervals: int, samples: int, nis: NisSums) -> PassOut:
        """The pass's result (the last record is the end)."""
        x = self.x[-1]
        return PassOut(self.C[-1], P, x[REC_EPS], x[REC_NAB], x[REC_DP], x[REC_XI], self.j,
                       self.t, self.C, self.P, self.x, intervals, samples, nis)


@dataclass(frozen=True)
class Noise:
    """Process and measurement noise: ``Qc`` (n, n) continuous [per s], ``R`` (3, 3)."""

    Qc: np.ndarray
    R: np.ndarray


class _Steps:
    """Interval-length dependent matrices, cached per distinct length ``T`` [s]."""

    def __init__(self, w_ie: np.ndarray, Qc: np.ndarray) -> None:
        self.w_ie, self.Om, self.Qc = w_ie, skew(w_ie), Qc
        self.cache: dict[float, tuple[np.ndarray, ...]] = {}

    def at(self, T: float) -> tuple[np.ndarray, ...]:
        """``(E_T = Exp(-w_ie T), I - Om T, I - 2 Om T, Qc T)``."""
        got = self.cache.get(T)
        if got is None:
            w = -self.w_ie * T
            got = (rot(*w.tolist()), np.eye(3) - self.Om * T, np.eye(3) - 2.0 * self.Om * T,
                   self.Qc * T)
            self.cache[T] = got
        return got


def _maps(ii: IntervalIntegrals, n: int) -> np.ndarray:
    """``X_j`` (J, 3, n + 5) laid out on the KF state ``[phi dv eps nabla xi (dp)]`` and then
    ``W U -M``: ``[0 0 -Q M 0 (N) W U -M]``. One ``C_nb @ X_j`` gives the ``Phi[dv, eps:]``
    block (``Phi[dv, xi] = 0``), ``-C M`` (``Phi[phi, eps]``) and ``C W``, and with the
    fed-back vector ``s`` of :class:`_State`, ``C u = C U - C [-Q M N] y = (C X_j) s``."""
    J = len(ii.T)
    X = np.zeros((J, 3, n + 5))
    X[:, :, EPS] = -ii.Q
    X[:, :, NAB] = ii.M
    if n > 15 and ii.N is not None:
        X[:, :, ARM] = ii.N
    X[:, :, n] = ii.W
    X[:, :, n + 1] = ii.U
    X[:, :, n + 2:] = -ii.M
    return X


def _skew3(x: float, y: float, z: float) -> np.ndarray:
    """``[v]x`` (3, 3) of one vector given as floats."""
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


#: why the compiled recursion failed to load in this process (then the numpy one runs)
_UNUSABLE: list[str] = []


def _compiled(compiled: bool) -> Any:
    """The compiled recursion (:mod:`.kernels`) when asked for, numba imports and the kernels
    loaded, else None (the numpy recursion: the same answers to round-off)."""
    if not compiled or _UNUSABLE:
        return None
    try:
        from northfinder.graph.kf import kernels
    except ImportError:                   # numba missing or broken: the numpy recursion
        return None
    return kernels


def warm_kernels(n: int) -> None:
    """Import numba and load (or compile) the kernels for an ``n``-state filter, so that a
    caller can have it done on a thread while it reads the log (:func:`.filter.run_kf`). A
    numba that cannot compile them here leaves the numpy recursion in use, with a warning."""
    kern = _compiled(True)
    if kern is None:
        return
    try:
        kern.warm((n,))
    except Exception as e:  # numba's errors share no base class; any of them: the reference
        _UNUSABLE.append(f"{type(e).__name__}: {e}")
        warnings.warn("the KF's compiled recursion could not be loaded "
                      f"({type(e).__name__}); running the numpy one (same answers, slower)",
                      RuntimeWarning, stacklevel=2)


def _records(j0: int, J: int, rec_every: int) -> int:
    """How many of the global intervals ``j0 .. j0 + J - 1`` are recorded (``(j + 1) %
    rec_every == 0``)."""
    return (j0 + J) // rec_every - j0 // rec_every


def closed_loop_pass(chunks: Iterable[Chunk], C_nb0: np.ndarray, P0: np.ndarray, nz: Noise,
                     w_ie: np.ndarray, g: np.ndarray, rec_every: int,
                     compiled: bool = True) -> PassOut:
    """One closed-loop pass from ``C_nb0`` (the estimates fed back into the mechanisation
    after every update, prior mean zero); records every ``rec_every``-th interval and the
    last. ``compiled``: the recursion of :mod:`.kernels` (False: the numpy loop, the
    reference; the two agree to round-off). The feedback follows every update (not every
    few intervals), so that the answer does not depend on a block length.
    """
    n = P0.shape[0]
    aug = n > 15
    steps = _Steps(w_ie, nz.Qc)
    s0 = np.zeros(n + 5)
    s0[n + 1] = 1.0
    st = _State(np.array(C_nb0, dtype=float), P0.copy(), s0)
    rec = _Recorder()
    kern = _compiled(compiled)
    j, t_j, k_end = -1, math.nan, -1
    nis = NisSums()
    for c in chunks:
        J = len(c.t_end)
        if not J:
            continue
        nis_c = np.zeros(J)
        if kern is not None:
            st = _per_interval_compiled(kern, c, st, steps, nz, g, aug, rec, rec_every, nis_c)
        else:
            st = _per_interval(c, st, steps, nz, g, aug, rec, rec_every, nis_c)
        nis.add(nis_c)
        j, t_j, k_end = c.j0 + J - 1, float(c.t_end[-1]), int(c.ii.k_end[-1])
    if j < 0:
        raise ValueError("log gives no KF interval")
    P = 0.5 * (st.P + st.P.T)
    if not rec.j or rec.j[-1] != j:
        rec.append(j, t_j, st.C, P, np.zeros(n), _split(st.s, aug), aug)
    return rec.out(P, j + 1, k_end + 1, nis)


@dataclass
class _State:
    """A closed loop's fed-back state: attitude, covariance and ``s`` (n + 5) on the KF state's
    layout, ``s = [* v -eps -nabla -xi (-dp) 0 1 0 0 0]`` (velocity [m/s]; ``y = [eps, nabla,
    (dp)]`` and the t0 attitude correction ``xi`` negated, so that one ``s[:n] -= x`` feeds a
    whole correction back; ``*``: the attitude's corrections, unused, against zero columns of
    :func:`_maps`; then the weights of ``W U -M``)."""

    C: np.ndarray
    P: np.ndarray
    s: np.ndarray


def _per_interval(c: Chunk, st: _State, steps: _Steps, nz: Noise, g: np.ndarray, aug: bool,
                  rec: _Recorder, rec_every: int, nis: np.ndarray) -> _State:
    """The intervals of chunk ``c``, fed back after every update; each update's NIS into
    ``nis`` (J,)."""
    ii = c.ii
    n = st.P.shape[0]
    Om, R = steps.Om, nz.R
    C, P, s = st.C, st.P, st.s.copy()
    Phi = np.eye(n)
    X = _maps(ii, n)
    Mm, C_end, T_prev = ii.M, ii.C_end, math.nan
    E_T = A_vv = QT = gT = np.eye(3)
    for jl, T in enumerate(ii.T.tolist()):
        if T != T_prev:
            E_T, A_pp, A_vv, QT = steps.at(T)
            gT, T_prev = g * T, T
            Phi[PHI, PHI] = A_pp
            Phi[DV, DV] = A_vv
        CX = C @ X[jl]
        Cu = CX @ s                            # C U - C [-Q M N] y
        v = A_vv @ s[DV] + (Cu - Om @ CX[:, n]) + gT
        C = E_T @ C @ rot(*(Mm[jl] @ s[EPS]).tolist()) @ C_end[jl]
        Phi[PHI, EPS] = CX[:, n + 2:]
        Phi[DV, PHI] = _skew3(*Cu.tolist())
        Phi[DV, EPS.start:] = CX[:, EPS.start:n]
        P = Phi @ P @ Phi.T + QT
        r = np.concatenate((P[DV], v[:, None]), axis=1)
        G = _inv3(r[:, DV] + R) @ r            # S^-1 [P_v: | v]
        nis[jl] = v @ G[:, n]                  # innovation v (x = 0 before the update)
        W = P[:, DV] @ G
        xh = W[:, n]                           # x = 0 before the update (fed back)
        P = P - W[:, :n]
        if not jl % SYM_EVERY:
            P = 0.5 * (P + P.T)
        C = rot(*xh[PHI].tolist()) @ C
        s[DV] = v
        s[:n] -= xh
        if (c.j0 + jl + 1) % rec_every == 0:
            rec.append(c.j0 + jl, float(c.t_end[jl]), C, 0.5 * (P + P.T), np.zeros(n),
                       _split(s, aug), aug)
    return _State(C, P, s)


def _per_interval_compiled(kern: Any, c: Chunk, st: _State, steps: _Steps, nz: Noise,
                           g: np.ndarray, aug: bool, rec: _Recorder, rec_every: int,
                           nis: np.ndarray) -> _State:
    """:func:`_per_interval` by the compiled recursion (:func:`.kernels.closed_loop`)."""
    ii = c.ii
    n, J = st.P.shape[0], len(ii.T)
    C, P, s = (np.array(a, dtype=float, order="C") for a in (st.C, st.P, st.s))
    k = _records(c.j0, J, rec_every)
    rec_jl = np.zeros(k, dtype=np.int64)
    rec_C, rec_P, rec_s = np.zeros((k, 3, 3)), np.zeros((k, n, n)), np.zeros((k, n + 5))
    got = kern.closed_loop(_maps(ii, n), np.ascontiguousarray(ii.M, dtype=float),
                           np.ascontiguousarray(ii.C_end, dtype=float),
                           np.ascontiguousarray(ii.T, dtype=float), C, P, s,
                           np.asarray(steps.w_ie, dtype=float), steps.Om, nz.Qc, nz.R,
                           np.asarray(g, dtype=float), c.j0, rec_every, SYM_EVERY,
                           rec_jl, rec_C, rec_P, rec_s, nis)
    for i in range(got):
        jl = int(rec_jl[i])
        rec.append(c.j0 + jl, float(c.t_end[jl]), rec_C[i], rec_P[i], np.zeros(n),
                   _split(rec_s[i], aug), aug)
    return _State(C, P, s)


def _split(s: np.ndarray, aug: bool) -> tuple[np.ndarray, ...]:
    """``(eps, nabla, dp, xi)`` from the fed-back vector ``s`` of :class:`_State`."""
    return -s[EPS], -s[NAB], (-s[ARM] if aug else np.zeros(4)), -s[XI]


def _prefix_matmul(D: np.ndarray) -> np.ndarray:
    """``out[k] = D_0 D_1 ... D_k`` for (K, 3, 3) by a Hillis-Steele scan."""
    out = np.array(D, dtype=float, copy=True)
    s = 1
    while s < len(out):
        out[s:] = out[:-s] @ out[s:]
        s *= 2
    return out


def _affine_scan(A: np.ndarray, c: np.ndarray, v0: np.ndarray) -> np.ndarray:
    """``v_k`` after ``v_{k+1} = A_k v_k + c_k`` from ``v0``: (K, 3), ``v_1 .. v_K``."""
    A, c = np.array(A, dtype=float, copy=True), np.array(c, dtype=float, copy=True)
    s = 1
    while s < len(A):                          # compose (A_k, c_k) o (A_{k-s}, c_{k-s})
        c[s:] = np.einsum("kab,kb->ka", A[s:], c[:-s]) + c[s:]
        A[s:] = A[s:] @ A[:-s]
        s *= 2
    return np.einsum("kab,b->ka", A, v0) + c


class _Nominal:
    """The open-loop mechanisation with fixed ``(eps, nabla, dp)``, chunk by chunk in bulk:
    ``C_{j+1} = E_T C_j Exp(-M_j eps) C_end_j`` as ``C_j = Exp(-w_ie t_j) C_0 B_j`` with
    ``B_j`` a prefix product (the earth rotations all share one axis), and the velocity
    ``v_{j+1} = (I - 2 Om T) v_j + C_j u_j - Om C_j W_j + g T`` by an affine scan."""

    def __init__(self, C_nb0: np.ndarray, nominal: tuple[np.ndarray, ...], w_ie: np.ndarray,
                 g: np.ndarray, aug: bool) -> None:
        self.C0 = np.array(C_nb0, dtype=float)
        self.eps, self.nab, self.dp = (np.array(a, dtype=float) for a in nominal)
        self.w_ie, self.Om, self.g, self.aug = w_ie, skew(w_ie), g, aug
        self.B = np.eye(3)                     # B at the chunk's first interval start
        self.tau = 0.0                         # time of the chunk's first interval start [s]
        self.v = np.zeros(3)

    def chunk(self, ii: IntervalIntegrals) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(C at each interval start and at the last end (J + 1, 3, 3), u_j (J, 3), v at each
        interval end (J, 3))."""
        D = exp_batch(-(ii.M @ self.eps)) @ ii.C_end
        Bc = _prefix_matmul(np.concatenate([self.B[None], D]))          # B_j0 .. B_j0+J
        tau = self.tau + np.concatenate([[0.0], np.cumsum(ii.T)])
        E = exp_batch(-self.w_ie[None, :] * tau[:, None])
        Cs = E @ self.C0 @ Bc                                           # (J + 1, 3, 3)
        u = ii.U - ii.M @ self.nab + ii.Q @ self.eps
        if self.aug and ii.N is not None:
            u = u - ii.N @ self.dp
        Cj = Cs[:-1]
        c = (np.einsum("jab,jb->ja", Cj, u)
             - np.einsum("ab,jbc,jc->ja", self.Om, Cj, ii.W) + self.g[None, :] * ii.T[:, None])
        A = np.eye(3)[None] - 2.0 * self.Om[None] * ii.T[:, None, None]
        v = _affine_scan(A, c, self.v)
        self.B, self.tau, self.v = Bc[-1], float(tau[-1]), v[-1]
        return Cs, u, v


def open_loop_pass(chunks: Iterable[Chunk], C_nb0: np.ndarray, P0: np.ndarray, nz: Noise,
                   w_ie: np.ndarray, g: np.ndarray, rec_every: int,
                   nominal: tuple[np.ndarray, ...], x0: np.ndarray,
                   compiled: bool = True) -> PassOut:
    """One open-loop pass: the mechanisation runs with the fixed ``nominal = (eps, nabla,
    dp)`` from ``C_nb0`` and the filter estimates the deviation of the truth from that nominal
    trajectory, from the prior mean ``x0`` relative to it; records every ``rec_every``-th
    interval and the last. ``compiled``: the recursion of :mod:`.kernels.open_loop` (False:
    the numpy loop, the reference)."""
    n = P0.shape[0]
    aug = n > 15
    steps = _Steps(w_ie, nz.Qc)
    nom = _Nominal(C_nb0, nominal, w_ie, g, aug)
    M = np.concatenate([P0, np.asarray(x0, float)[:, None]], axis=1)    # [P | x]
    rec = _Recorder()
    kern = _compiled(compiled)
    j, t_j, k_end, C_last = -1, math.nan, -1, np.array(C_nb0, dtype=float)
    nis = NisSums()
    for c in chunks:
        ii = c.ii
        Cs, u, v = nom.chunk(ii)
        nis_c = np.zeros(len(ii.T))
        if kern is not None:
            _open_compiled(kern, c, Cs, _phi_rows(ii, Cs[:-1], u, steps, aug), v, M, nz, rec,
                           rec_every, nom, aug, nis_c)
        else:
            M = _open_numpy(c, Cs, _phi_open(ii, Cs[:-1], u, steps, aug), v, M, steps, nz,
                            rec, rec_every, nom, aug, nis_c)
        nis.add(nis_c)
        if len(c.t_end):
            j, t_j, k_end = c.j0 + len(c.t_end) - 1, float(c.t_end[-1]), int(ii.k_end[-1])
            C_last = Cs[-1]
    if j < 0:
        raise ValueError("log gives no KF interval")
    Pm = M[:, :n]
    M[:, :n] = 0.5 * (Pm + Pm.T)
    if not rec.j or rec.j[-1] != j:
        rec.append(j, t_j, C_last, M[:, :n], M[:, n], (nom.eps, nom.nab, nom.dp, np.zeros(3)),
                   aug)
    return rec.out(np.array(M[:, :n]), j + 1, k_end + 1, nis)


def _open_compiled(kern: Any, c: Chunk, Cs: np.ndarray, A6: np.ndarray, v: np.ndarray,
                   M: np.ndarray, nz: Noise, rec: _Recorder, rec_every: int, nom: _Nominal,
                   aug: bool, nis: np.ndarray) -> None:
    """One chunk of the open loop by :func:`.kernels.open_loop`, in place on ``M``; each
    update's NIS into ``nis`` (J,)."""
    n = M.shape[0]
    J = len(c.ii.T)
    k = _records(c.j0, J, rec_every)
    rec_jl, rec_M = np.zeros(k, dtype=np.int64), np.zeros((k, n, n + 1))
    got = kern.open_loop(A6, np.ascontiguousarray(v, dtype=float),
                         np.ascontiguousarray(c.ii.T, dtype=float), M, nz.Qc, nz.R, c.j0,
                         rec_every, SYM_EVERY, rec_jl, rec_M, nis)
    for i in range(got):
        jl = int(rec_jl[i])
        rec.append(c.j0 + jl, float(c.t_end[jl]), Cs[jl + 1], rec_M[i, :, :n], rec_M[i, :, n],
                   (nom.eps, nom.nab, nom.dp, np.zeros(3)), aug)


def _open_numpy(c: Chunk, Cs: np.ndarray, Phi: np.ndarray, v: np.ndarray, M: np.ndarray,
                steps: _Steps, nz: Noise, rec: _Recorder, rec_every: int, nom: _Nominal,
                aug: bool, nis: np.ndarray) -> np.ndarray:
    """One chunk of the open loop by the numpy recursion (the reference); the new ``M``;
    each update's NIS into ``nis`` (J,)."""
    ii, R = c.ii, nz.R
    n = M.shape[0]
    PhiT = np.ascontiguousarray(np.transpose(Phi, (0, 2, 1)))
    Vz = np.zeros((len(ii.T), 3, n + 1))
    Vz[:, :, n] = v                        # the residual rows [P_v: | x_v - v_j]
    QTs = [steps.at(T)[3] for T in ii.T.tolist()]
    for jl, (Phi_j, PhiT_j, V_j, QT) in enumerate(zip(Phi, PhiT, Vz, QTs, strict=True)):
        M = Phi_j @ M
        M[:, :n] = M[:, :n] @ PhiT_j + QT
        r = M[DV] - V_j
        G = _inv3(r[:, DV] + R) @ r            # S^-1 [P_v: | x_v - v_j]
        nis[jl] = r[:, n] @ G[:, n]
        M -= M[:, DV] @ G
        if not jl % SYM_EVERY:
            Pm = M[:, :n]
            M[:, :n] = 0.5 * (Pm + Pm.T)
        if (c.j0 + jl + 1) % rec_every == 0:
            Pm = M[:, :n]
            M[:, :n] = 0.5 * (Pm + Pm.T)
            rec.append(c.j0 + jl, float(c.t_end[jl]), Cs[jl + 1], M[:, :n],
                       M[:, n], (nom.eps, nom.nab, nom.dp, np.zeros(3)), aug)
    return M


def _phi_rows(ii: IntervalIntegrals, Cj: np.ndarray, u: np.ndarray, steps: _Steps,
              aug: bool) -> np.ndarray:
    """The rows ``Phi_j[:6]`` (J, 6, n) of an open-loop chunk's transitions (the nominal fixes
    every entry; the rows below are the identity)."""
    J = len(ii.T)
    n = 19 if aug else 15
    A = np.zeros((J, 6, n))
    Om, T = steps.Om, ii.T[:, None, None]
    CM = Cj @ ii.M
    A[:, PHI, PHI] = np.eye(3) - Om * T
    A[:, PHI, EPS] = -CM
    A[:, DV, PHI] = skew(np.einsum("jab,jb->ja", Cj, u))
    A[:, DV, DV] = np.eye(3) - 2.0 * Om * T
    A[:, DV, EPS] = -(Cj @ ii.Q)
    A[:, DV, NAB] = CM
    if aug and ii.N is not None:
        A[:, DV, ARM] = Cj @ ii.N
    return A


def _phi_open(ii: IntervalIntegrals, Cj: np.ndarray, u: np.ndarray, steps: _Steps,
              aug: bool) -> np.ndarray:
    """``Phi_j`` (J, n, n) of an open-loop chunk: :func:`_phi_rows` over the identity."""
    A = _phi_rows(ii, Cj, u, steps, aug)
    n = A.shape[2]
    Phi = np.broadcast_to(np.eye(n), (len(A), n, n)).copy()
    Phi[:, :6] = A
    return Phi


__all__ = ["Noise", "PassOut", "closed_loop_pass", "open_loop_pass", "rot", "warm_kernels"]
