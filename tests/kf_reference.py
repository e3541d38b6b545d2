"""The KF's per-interval recursion written plainly (one loop, every matrix built per interval,
the Joseph form): the reference the fast passes of graph/kf/passes.py are tested against."""
from __future__ import annotations

import math
from collections.abc import Iterable, Iterator

import numpy as np

from northfinder.factors.so3 import exp1 as _rot
from northfinder.factors.so3 import skew
from northfinder.factors.so3 import skew1 as _skew3
from northfinder.graph.kf.innovation import NisSums
from northfinder.graph.kf.mechanisation import IntervalIntegrals
from northfinder.graph.kf.passes import ARM, DV, EPS, NAB, PHI, XI, PassOut, _Recorder
from northfinder.graph.kf.stream import Chunk


def _filter_pass(chunks: Iterable[Chunk], C_nb0: np.ndarray, P0: np.ndarray, Qc: np.ndarray,
                 R: np.ndarray, w_ie: np.ndarray, g: np.ndarray, rec_every: int, *,
                 closed_loop: bool = True, nominal: tuple[np.ndarray, ...] | None = None,
                 x0: np.ndarray | None = None) -> PassOut:
    """One pass over all KF intervals, chunk by chunk (the only per-interval Python loop);
    records every ``rec_every``-th interval and the last.

    Closed loop (default): the estimates are fed back into the mechanisation after every update.
    Open loop: the mechanisation runs with the fixed ``nominal = (eps, nabla, dp)`` from
    ``C_nb0`` and the filter estimates the deviation of the truth from that nominal trajectory
    (a linearised KF about it: second-order terms stay at the size of the nominal's errors),
    starting from the prior mean ``x0`` expressed relative to the nominal.
    """
    n = P0.shape[0]
    aug = n > 15
    I_n = np.eye(n)
    Om = skew(w_ie)
    C = np.array(C_nb0, dtype=float)
    v = np.zeros(3)
    if nominal is None:
        eps, nab, dp = np.zeros(3), np.zeros(3), np.zeros(4)
    else:
        eps, nab, dp = (np.array(a, dtype=float) for a in nominal)
    xi = np.zeros(3)
    xh = np.zeros(n) if x0 is None else np.array(x0, dtype=float)
    P = P0.copy()
    T_prev = -1.0
    E_T = np.eye(3)
    rec = _Recorder()
    Phi = I_n.copy()
    j, t_j, k_end = -1, math.nan, -1
    for j, ii, jl, t_j in _intervals(chunks):
        k_end = int(ii.k_end[jl])
        T = float(ii.T[jl])
        if T != T_prev:
            E_T = _rot(-w_ie * T)
            A_pp = np.eye(3) - Om * T
            A_vv = np.eye(3) - 2.0 * Om * T
            QT = Qc * T
            T_prev = T
        Cj = C
        M = ii.M[jl]
        u = ii.U[jl] - M @ nab + ii.Q[jl] @ eps
        if aug:
            assert ii.N is not None, "an augmented pass needs the arm regressor integrals"
            u = u - ii.N[jl] @ dp
        v = v + Cj @ u - Om @ (Cj @ ii.W[jl]) + g * T - 2.0 * T * (Om @ v)
        C = E_T @ Cj @ _rot(-(M @ eps)) @ ii.C_end[jl]
        CM = Cj @ M
        Phi[PHI, PHI] = A_pp
        Phi[PHI, EPS] = -CM
        Phi[DV, PHI] = _skew3(Cj @ u)
        Phi[DV, DV] = A_vv
        Phi[DV, EPS] = -(Cj @ ii.Q[jl])
        Phi[DV, NAB] = CM
        if aug:
            assert ii.N is not None
            Phi[DV, ARM] = Cj @ ii.N[jl]
        if not closed_loop:
            xh = Phi @ xh
        P = Phi @ P @ Phi.T + QT
        # zero-velocity update: z = v_computed = dv + n, H = [0 I 0 ...]
        K = P[:, DV] @ np.linalg.inv(P[DV, DV] + R)
        xh = xh + K @ (v - xh[DV])
        IKH = I_n.copy()
        IKH[:, DV] -= K
        P = IKH @ P @ IKH.T + K @ R @ K.T
        P = 0.5 * (P + P.T)
        if closed_loop:
            C = _rot(xh[PHI]) @ C
            v = v - xh[DV]
            eps = eps + xh[EPS]
            nab = nab + xh[NAB]
            xi = xi + xh[XI]
            if aug:
                dp = dp + xh[ARM]
            xh[:] = 0.0
        if (j + 1) % rec_every == 0:
            rec.append(j, t_j, C, P, xh, (eps, nab, dp, xi), aug)
    if j < 0:
        raise ValueError("log gives no KF interval")
    if not rec.j or rec.j[-1] != j:
        rec.append(j, t_j, C, P, xh, (eps, nab, dp, xi), aug)
    return rec.out(P, j + 1, k_end + 1, NisSums())


def _intervals(chunks: Iterable[Chunk]) -> Iterator[tuple[int, IntervalIntegrals, int, float]]:
    """``(global interval index, its chunk's integrals, index in the chunk, end time [s])``."""
    for c in chunks:
        for jl in range(len(c.t_end)):
            yield c.j0 + jl, c.ii, jl, float(c.t_end[jl])
