"""The KF passes' per-interval recursion, compiled (numba)::

    P = Phi_j P Phi_j^T + Qc T_j,    S = P_vv + R,    P -= P_:v S^-1 P_v:,
    x -= P_:v S^-1 (x_v - v_j)

The same arithmetic as the numpy loops of :mod:`.passes` (the fallback where numba cannot be
imported), in one call per chunk instead of ~30 numpy calls per interval, whose dispatch
dominates on small matrices. The transition's rows below ``dv`` are the identity (constant
states), so ``Phi P Phi^T`` takes the six rows ``A = Phi[:6]`` only::

    P'[:6, :6] = A P A^T,   P'[:6, 6:] = A P[:, 6:],   P'[6:, :6] = P[6:, :] A^T,
    P'[6:, 6:] = P[6:, 6:]

Sums run in another order than numpy's, so the two paths agree to round-off, not to the bit.
Compiled on first use and cached on disk (numba's ``cache=True``); imported by the passes on
their first run only, so that ``import northfinder`` never imports numba.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numba
import numpy as np


def _jit(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` compiled, cached on disk where numba finds a writable place, else not cached."""
    try:
        return numba.njit(cache=True)(fn)
    except RuntimeError:                      # no cache locator (read-only install, no home)
        return numba.njit(cache=False)(fn)


@_jit
def _inv3(S: np.ndarray, out: np.ndarray) -> None:
    """``out = S^-1`` (3, 3) by cofactors (as :func:`.passes._inv3`)."""
    a, b, c = S[0, 0], S[0, 1], S[0, 2]
    d, e, f = S[1, 0], S[1, 1], S[1, 2]
    g, h, i = S[2, 0], S[2, 1], S[2, 2]
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    r = 1.0 / (a * A + b * B + c * C)
    out[0, 0], out[0, 1], out[0, 2] = A * r, (c * h - b * i) * r, (b * f - c * e) * r
    out[1, 0], out[1, 1], out[1, 2] = B * r, (a * i - c * g) * r, (c * d - a * f) * r
    out[2, 0], out[2, 1], out[2, 2] = C * r, (b * g - a * h) * r, (a * e - b * d) * r


@_jit
def _rot(x: float, y: float, z: float, out: np.ndarray) -> None:
    """``out = Exp([x, y, z])`` (3, 3), Rodrigues (as :func:`.passes.rot`)."""
    t2 = x * x + y * y + z * z
    if t2 < 1e-16:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    out[0, 0], out[0, 1], out[0, 2] = 1.0 - b * (y * y + z * z), b * x * y - a * z, \
        b * x * z + a * y
    out[1, 0], out[1, 1], out[1, 2] = b * x * y + a * z, 1.0 - b * (x * x + z * z), \
        b * y * z - a * x
    out[2, 0], out[2, 1], out[2, 2] = b * x * z - a * y, b * y * z + a * x, \
        1.0 - b * (x * x + y * y)


@_jit
def _mm3(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """``out = A B`` of (3, 3) matrices (``out`` not ``A`` or ``B``)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@_jit
def _predict(A: np.ndarray, P: np.ndarray, QT: np.ndarray, AP: np.ndarray,
             PA: np.ndarray) -> None:
    """``P = Phi P Phi^T + QT`` in place, ``Phi = [A; 0 I]`` (A: (6, n)), taking rows and
    columns as numpy's ``(Phi P) Phi^T`` does (P is symmetric only to round-off between
    symmetrisations); ``AP`` (6, n) and ``PA`` (n, 6) work."""
    n = P.shape[0]
    for i in range(6):
        for k in range(n):
            acc = 0.0
            for m in range(n):
                acc += A[i, m] * P[m, k]
            AP[i, k] = acc
    for i in range(6, n):
        for k in range(6):
            acc = 0.0
            for m in range(n):
                acc += P[i, m] * A[k, m]
            PA[i, k] = acc
    for i in range(6):
        for k in range(6):
            acc = 0.0
            for m in range(n):
                acc += AP[i, m] * A[k, m]
            P[i, k] = acc
        for k in range(6, n):
            P[i, k] = AP[i, k]
            P[k, i] = PA[k, i]
    for i in range(n):
        for k in range(n):
            P[i, k] += QT[i, k]


@_jit
def _update(P: np.ndarray, x: np.ndarray, resid: np.ndarray, R: np.ndarray, S: np.ndarray,
            Si: np.ndarray, G: np.ndarray, K: np.ndarray) -> float:
    """Zero-velocity update in place, as numpy's ``P_:v (S^-1 [P_v: | resid])``:
    ``S = P_vv + R``, ``P -= P_:v S^-1 P_v:``, ``x -= P_:v S^-1 resid`` (``resid = x_v - v_j``,
    (3,)); S, Si (3, 3), G (3, n + 1), K (n, 3) work. Returns the normalised innovation
    squared ``resid^T S^-1 resid``."""
    n = P.shape[0]
    for a in range(3):
        for b in range(3):
            S[a, b] = P[3 + a, 3 + b] + R[a, b]
    _inv3(S, Si)
    for a in range(3):
        for k in range(n):
            G[a, k] = Si[a, 0] * P[3, k] + Si[a, 1] * P[4, k] + Si[a, 2] * P[5, k]
        G[a, n] = Si[a, 0] * resid[0] + Si[a, 1] * resid[1] + Si[a, 2] * resid[2]
    for i in range(n):
        for b in range(3):
            K[i, b] = P[i, 3 + b]
    for i in range(n):
        k0, k1, k2 = K[i, 0], K[i, 1], K[i, 2]
        for k in range(n):
            P[i, k] -= k0 * G[0, k] + k1 * G[1, k] + k2 * G[2, k]
        x[i] -= k0 * G[0, n] + k1 * G[1, n] + k2 * G[2, n]
    return resid[0] * G[0, n] + resid[1] * G[1, n] + resid[2] * G[2, n]


@_jit
def _symmetrise(P: np.ndarray) -> None:
    """``P = (P + P^T) / 2`` in place."""
    n = P.shape[0]
    for i in range(n):
        for k in range(i + 1, n):
            m = 0.5 * (P[i, k] + P[k, i])
            P[i, k] = m
            P[k, i] = m


@_jit
def _steps(T: float, w_ie: np.ndarray, Om: np.ndarray, Qc: np.ndarray, E_T: np.ndarray,
           A_pp: np.ndarray, A_vv: np.ndarray, QT: np.ndarray) -> None:
    """The interval-length matrices of :class:`.passes._Steps` for length ``T`` [s]."""
    _rot(-w_ie[0] * T, -w_ie[1] * T, -w_ie[2] * T, E_T)
    for i in range(3):
        for k in range(3):
            e = 1.0 if i == k else 0.0
            A_pp[i, k] = e - Om[i, k] * T
            A_vv[i, k] = e - 2.0 * Om[i, k] * T
    _process_noise(Qc, T, QT)


@_jit
def _process_noise(Qc: np.ndarray, T: float, QT: np.ndarray) -> None:
    """``QT = Qc T`` (n, n): the process noise of an interval of length ``T`` [s]."""
    n = Qc.shape[0]
    for i in range(n):
        for k in range(n):
            QT[i, k] = Qc[i, k] * T


@_jit
def _update_work(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The work arrays ``S, Si`` (3, 3), ``G`` (3, n + 1), ``K`` (n, 3) of :func:`_update`."""
    return np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, n + 1)), np.zeros((n, 3))


@_jit
def _closed_rows(CX: np.ndarray, Cu: np.ndarray, A_pp: np.ndarray, A_vv: np.ndarray,
                 A: np.ndarray) -> None:
    """The closed loop's ``Phi[:6]`` into ``A`` (6, n): ``[A_pp 0 -C M 0 ..]`` and
    ``[[C u]x A_vv C X_j[:, 6:n]]`` (:func:`.passes._per_interval`)."""
    n = A.shape[1]
    for a in range(6):
        for k in range(n):
            A[a, k] = 0.0
    for a in range(3):
        for k in range(3):
            A[a, k] = A_pp[a, k]
            A[a, 6 + k] = CX[a, n + 2 + k]
            A[3 + a, 3 + k] = A_vv[a, k]
        for k in range(6, n):
            A[3 + a, k] = CX[a, k]
    A[3, 1], A[3, 2] = -Cu[2], Cu[1]
    A[4, 0], A[4, 2] = Cu[2], -Cu[0]
    A[5, 0], A[5, 1] = -Cu[1], Cu[0]


@_jit
def closed_loop(X: np.ndarray, Mm: np.ndarray, C_end: np.ndarray, T: np.ndarray,
                C: np.ndarray, P: np.ndarray, s: np.ndarray, w_ie: np.ndarray, Om: np.ndarray,
                Qc: np.ndarray, R: np.ndarray, g: np.ndarray, j0: int, rec_every: int,
                sym_every: int, rec_jl: np.ndarray, rec_C: np.ndarray, rec_P: np.ndarray,
                rec_s: np.ndarray, nis: np.ndarray) -> int:
    """The closed-loop intervals of one chunk (:func:`.passes._per_interval`), in place on
    ``C`` (3, 3), ``P`` (n, n) and ``s`` (n + 5); the records (every ``rec_every``-th global
    interval) into ``rec_*`` (preallocated), each update's NIS into ``nis`` (J,); returns how
    many were recorded."""
    n = P.shape[0]
    J = T.shape[0]
    E_T, A_pp, A_vv = np.eye(3), np.eye(3), np.eye(3)
    QT = np.zeros((n, n))
    A = np.zeros((6, n))
    AP, PA = np.zeros((6, n)), np.zeros((n, 6))
    CX = np.zeros((3, n + 5))
    Cu, v, xh, resid, y = np.zeros(3), np.zeros(3), np.zeros(n), np.zeros(3), np.zeros(3)
    R3, T1, T2 = np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3))
    S, Si, G, K = _update_work(n)
    T_prev = math.nan
    nrec = 0
    for jl in range(J):
        Tj = T[jl]
        if Tj != T_prev:
            _steps(Tj, w_ie, Om, Qc, E_T, A_pp, A_vv, QT)
            T_prev = Tj
        Xj = X[jl]
        for a in range(3):
            for k in range(n + 5):
                CX[a, k] = C[a, 0] * Xj[0, k] + C[a, 1] * Xj[1, k] + C[a, 2] * Xj[2, k]
        for a in range(3):
            acc = 0.0
            for k in range(n + 5):
                acc += CX[a, k] * s[k]
            Cu[a] = acc
        for a in range(3):
            v[a] = (A_vv[a, 0] * s[3] + A_vv[a, 1] * s[4] + A_vv[a, 2] * s[5]) + (
                Cu[a] - (Om[a, 0] * CX[0, n] + Om[a, 1] * CX[1, n] + Om[a, 2] * CX[2, n])
            ) + g[a] * Tj
        # C = E_T C Exp(M s_eps) C_end
        for a in range(3):
            y[a] = Mm[jl, a, 0] * s[6] + Mm[jl, a, 1] * s[7] + Mm[jl, a, 2] * s[8]
        _rot(y[0], y[1], y[2], R3)
        _mm3(E_T, C, T1)
        _mm3(T1, R3, T2)
        _mm3(T2, C_end[jl], C)
        _closed_rows(CX, Cu, A_pp, A_vv, A)
        _predict(A, P, QT, AP, PA)
        for k in range(n):
            xh[k] = 0.0               # x = 0 before the update (fed back)
        for a in range(3):
            resid[a] = -v[a]
        nis[jl] = _update(P, xh, resid, R, S, Si, G, K)
        if jl % sym_every == 0:
            _symmetrise(P)
        _rot(xh[0], xh[1], xh[2], R3)
        _mm3(R3, C, T1)
        for a in range(3):
            for k in range(3):
                C[a, k] = T1[a, k]
        for a in range(3):
            s[3 + a] = v[a]
        for k in range(n):
            s[k] -= xh[k]
        if (j0 + jl + 1) % rec_every == 0:
            rec_jl[nrec] = jl
            for a in range(3):
                for k in range(3):
                    rec_C[nrec, a, k] = C[a, k]
            for a in range(n):
                for k in range(n):
                    rec_P[nrec, a, k] = 0.5 * (P[a, k] + P[k, a])
            for k in range(s.shape[0]):
                rec_s[nrec, k] = s[k]
            nrec += 1
    return nrec


@_jit
def open_loop(A6: np.ndarray, v_nom: np.ndarray, T: np.ndarray, M: np.ndarray,
              Qc: np.ndarray, R: np.ndarray, j0: int, rec_every: int, sym_every: int,
              rec_jl: np.ndarray, rec_M: np.ndarray, nis: np.ndarray) -> int:
    """The open-loop intervals of one chunk (:func:`.passes.open_loop_pass`'s inner loop) in
    place on ``M = [P | x]`` (n, n + 1), with ``A6 = Phi_j[:6]`` (J, 6, n) and the nominal
    velocities ``v_nom`` (J, 3); the records into ``rec_jl``, ``rec_M`` (symmetrised), each
    update's NIS into ``nis`` (J,); returns how many were recorded."""
    n = M.shape[0]
    J = T.shape[0]
    P = M[:, :n]
    x = M[:, n]
    QT = np.zeros((n, n))
    AP, PA = np.zeros((6, n)), np.zeros((n, 6))
    x6, resid = np.zeros(6), np.zeros(3)
    S, Si, G, K = _update_work(n)
    T_prev = math.nan
    nrec = 0
    for jl in range(J):
        Tj = T[jl]
        if Tj != T_prev:
            _process_noise(Qc, Tj, QT)
            T_prev = Tj
        A = A6[jl]
        for i in range(6):
            acc = 0.0
            for m in range(n):
                acc += A[i, m] * x[m]
            x6[i] = acc
        for i in range(6):
            x[i] = x6[i]
        _predict(A, P, QT, AP, PA)
        for a in range(3):
            resid[a] = x[3 + a] - v_nom[jl, a]
        nis[jl] = _update(P, x, resid, R, S, Si, G, K)
        rec = (j0 + jl + 1) % rec_every == 0
        if jl % sym_every == 0 or rec:
            _symmetrise(P)
        if rec:
            rec_jl[nrec] = jl
            for a in range(n):
                for k in range(n + 1):
                    rec_M[nrec, a, k] = M[a, k]
            nrec += 1
    return nrec


def warm(n_states: tuple[int, ...] = (15, 19)) -> None:
    """Load (or compile) both kernels for ``n_states`` filter sizes by calling them on no
    intervals, with the argument types the passes use (so the same compiled versions)."""
    for n in n_states:
        i0 = np.zeros(0, dtype=np.int64)
        open_loop(np.zeros((0, 6, n)), np.zeros((0, 3)), np.zeros(0), np.zeros((n, n + 1)),
                  np.zeros((n, n)), np.eye(3), 0, 1, 1, i0, np.zeros((0, n, n + 1)),
                  np.zeros(0))
        closed_loop(np.zeros((0, 3, n + 5)), np.zeros((0, 3, 3)), np.zeros((0, 3, 3)),
                    np.zeros(0), np.eye(3), np.eye(n), np.zeros(n + 5), np.zeros(3), np.eye(3),
                    np.zeros((n, n)), np.eye(3), np.zeros(3), 0, 1, 1, i0, np.zeros((0, 3, 3)),
                    np.zeros((0, n, n)), np.zeros((0, n + 5)), np.zeros(0))


__all__ = ["closed_loop", "open_loop", "warm"]
