"""Strapdown mechanisation on a stationary base, ENU, split into data-only integrals per KF
interval.

Attitude (n = ENU, earth-fixed; b0 = the body frame at the first sample, frozen in inertial space)::

    C_nb(t_k) = Exp(-omega_ie_n dt_k) C_nb(t_{k-1}) Exp(phi_k),
    phi_k = dtheta_k + (dtheta_{k-1} x dtheta_k) / 12          (two-sample coning)

and the velocity increment of sample ``k`` resolved in ``b(k-1)`` (rotation compensation +
sculling)::

    dv'_k = dv_k + (dtheta_k x dv_k) / 2 + (dtheta_{k-1} x dv_k + dv_{k-1} x dtheta_k) / 12

with ``dtheta_k = omega_k dt_k`` and ``dv_k = f_k dt_k`` for interval-mean samples (conventions).
Over a KF interval ``j`` from ``t_j`` to ``t_{j+1}`` everything that depends only on the data is
pre-integrated, vectorised over all samples (the raw body rotation ``R_k = C_b0b(t_k)`` is one
Hillis-Steele quaternion prefix scan)::

    U_j = sum_k C_bjb(k-1) dv'_k                        velocity increment in b_j          [m/s]
    M_j = sum_k C_bjb(k-1) (I + [dtheta_k]x / 2) dt_k   ~ int C_bjb dt (bias -> angle/vel) [s]
    Q_j = sum_k [C_bjb(k-1) dv'_k]x (M_j(k-1) + G_k/2)  ~ int [f_bj]x M_j(t) dt            [m s/s]
    W_j = sum_k C_bjb(k-1) dv'_k (t_mid,k - t_j)        first moment (earth-rate term)     [m]
    N_j = sum_k G_k A_k                                  arm regressor (optional)       [s^3 ...]

so that, with bias estimates ``eps`` (gyro) and ``nabla`` (accelerometer) and arm parameters ``p``
the filter applies at run time, to first order in the (tiny) corrections::

    C_nb(t_{j+1}) = Exp(-omega_ie_n T_j) C_nb(t_j) Exp(-M_j eps) C_bjb(end)
    v(t_{j+1})    = v + C_nb(t_j) (U_j - M_j nabla - N_j p + Q_j eps)
                    - [omega_ie_n]x C_nb(t_j) W_j + g_n T_j - 2 omega_ie_n x v T_j
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from northfinder.factors.so3 import quat_exp, quat_mul, quat_prefix_product, quat_to_matrix, skew


# ----------------------------------------------------------------------------- increments
def interval_means(t: np.ndarray, x: np.ndarray, interval_mean: bool) -> np.ndarray:
    """Samples as interval means over ``(t_{k-1}, t_k]``, shape (N, 3).

    Instantaneous samples are converted with the trapezoid rule (sample 0 is kept as is).
    """
    if interval_mean:
        return np.asarray(x, dtype=float)
    x = np.asarray(x, dtype=float)
    out = x.copy()
    out[1:] = 0.5 * (x[1:] + x[:-1])
    return out


@dataclass(frozen=True)
class BodyIncrements:
    """Raw body rotation and compensated velocity increments of every sample.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sample stamps [s].
    dt : ndarray, shape (N,)
        ``t_k - t_{k-1}`` [s]; ``dt[0] = 0`` (sample 0 lies before the start).
    dtheta : ndarray, shape (N, 3)
        Angle increments [rad]; ``dtheta[0] = 0``.
    R : ndarray, shape (N, 3, 3)
        Raw body rotation ``C_b0b(t_k)`` from the gyro (coning-corrected), ``R[0] = I``.
    G : ndarray, shape (N, 3, 3)
        ``C_b0b(k-1) (I + [dtheta_k]x / 2) dt_k`` ~ ``int C_b0b dt`` over sample ``k`` [s].
    u : ndarray, shape (N, 3)
        ``C_b0b(k-1) dv'_k``: sculling-compensated velocity increments in b0 [m/s].
    """

    t: np.ndarray
    dt: np.ndarray
    dtheta: np.ndarray
    R: np.ndarray
    G: np.ndarray
    u: np.ndarray


def body_increments(t: np.ndarray, omega_ib_b: np.ndarray, f_ib_b: np.ndarray) -> BodyIncrements:
    """Integrate interval-mean gyro/accelerometer samples into b0-frame increments.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Stamps [s], strictly increasing.
    omega_ib_b : ndarray, shape (N, 3)
        Interval-mean angular rate [rad/s] (already bias/scale corrected as wanted).
    f_ib_b : ndarray, shape (N, 3)
        Interval-mean specific force [m/s^2] (already arm-compensated as wanted).
    """
    t = np.asarray(t, dtype=float)
    n = len(t)
    dt = np.zeros(n)
    dt[1:] = np.diff(t)
    dth = omega_ib_b * dt[:, None]
    dv = f_ib_b * dt[:, None]
    dth[0] = 0.0
    dv[0] = 0.0
    dth_prev = np.zeros_like(dth)
    dv_prev = np.zeros_like(dv)
    dth_prev[2:] = dth[1:-1]
    dv_prev[2:] = dv[1:-1]
    phi = dth + np.cross(dth_prev, dth) / 12.0
    dv_c = (dv + 0.5 * np.cross(dth, dv)
            + (np.cross(dth_prev, dv) + np.cross(dv_prev, dth)) / 12.0)
    q = quat_exp(phi)
    q[0] = (1.0, 0.0, 0.0, 0.0)
    R = quat_to_matrix(quat_scan(q))
    R_prev = np.empty_like(R)
    R_prev[0] = np.eye(3)
    R_prev[1:] = R[:-1]
    G = (R_prev + 0.5 * R_prev @ skew(dth)) * dt[:, None, None]
    u = np.einsum("kij,kj->ki", R_prev, dv_c)
    return BodyIncrements(t, dt, dth, R, G, u)


def quat_scan(q: np.ndarray, block: int = 16) -> np.ndarray:
    """Inclusive prefix products ``q_0 * q_1 * ... * q_k`` of unit quaternions (N, 4).

    A sequential product inside blocks of ``block`` quaternions (vectorised over the blocks),
    a renormalised Hillis-Steele scan (``factors.so3.quat_prefix_product``) over the block
    totals, and one product to join them: the scan over all N's rotations to round-off, with
    fewer renormalisations.
    """
    n = len(q)
    nb = -(-n // block)
    flat = np.empty((nb * block, 4))
    flat[:n] = q
    flat[n:] = (1.0, 0.0, 0.0, 0.0)
    qq = flat.reshape(nb, block, 4)
    for i in range(1, block):
        qq[:, i] = quat_mul(qq[:, i - 1], qq[:, i])
    tot = quat_prefix_product(qq[:, -1, :], renormalise=True)
    excl = np.empty((nb, 1, 4))
    excl[0, 0] = (1.0, 0.0, 0.0, 0.0)
    excl[1:, 0] = tot[:-1]
    return quat_mul(excl, qq).reshape(nb * block, 4)[:n]


@dataclass(frozen=True)
class IntervalIntegrals:
    """Pre-integrated quantities of each KF interval ``j`` (see module docstring).

    Attributes
    ----------
    k_end : ndarray of int, shape (J,)
        Index of the last sample of interval ``j`` (its end stamp is ``t[k_end]``).
    k_start : ndarray of int, shape (J,)
        Index of the sample at the interval's start stamp.
    T : ndarray, shape (J,)
        Interval lengths [s].
    U, W : ndarray, shape (J, 3)
        Velocity increment [m/s] and its time moment [m] in ``b_j``.
    M, Q : ndarray, shape (J, 3, 3)
        Bias-to-angle map [s] and bias-to-velocity (through attitude) map [m/s * s] in ``b_j``.
    C_end : ndarray, shape (J, 3, 3)
        Raw body rotation over the interval ``C_bj b(j+1)``.
    N : ndarray, shape (J, 3, P) or None
        Arm regressor ``sum G_k A_k`` in ``b_j`` [s * 1/s^2 = 1/s].
    """

    k_start: np.ndarray
    k_end: np.ndarray
    T: np.ndarray
    U: np.ndarray
    W: np.ndarray
    M: np.ndarray
    Q: np.ndarray
    C_end: np.ndarray
    N: np.ndarray | None


def interval_integrals(inc: BodyIncrements, step: int,
                       A: np.ndarray | None = None, first: int = 0) -> IntervalIntegrals:
    """Group samples ``first+1..N-1`` into KF intervals of ``step`` samples and pre-integrate
    them (``first``: the sample at the first interval's start; samples before it only give
    its increment and the coning / sculling terms, as in the whole log).

    Parameters
    ----------
    inc : BodyIncrements
        Output of :func:`body_increments`.
    step : int
        Samples per KF interval (>= 1). A trailing partial interval is dropped.
    A : ndarray, shape (N, 3, P), optional
        Per-sample arm regressor (specific force per unit arm parameter) [1/s^2].
    """
    n = len(inc.t)
    J = (n - 1 - first) // step
    if J < 1:
        raise ValueError(f"log too short: {n} samples give no KF interval of {step} samples")
    starts = np.arange(J) * step             # reduceat offsets into the sample slice (0-based)
    ks = first + starts                      # start sample of each interval
    ke = ks + step                           # end sample
    sl = slice(first + 1, first + 1 + J * step)
    grp = np.repeat(np.arange(J), step)      # interval of samples first+1..first+J*step

    def gsum(x: np.ndarray) -> np.ndarray:
        return np.add.reduceat(x[sl], starts, axis=0)

    Rt = np.transpose(inc.R[ks], (0, 2, 1))  # C_bj b0
    G, u = inc.G, inc.u
    Gc = np.cumsum(G, axis=0)                # int_0^{t_k} C_b0b dt
    # local (within interval) cumulative of G up to sample k-1, b0 frame
    Gc_prev = np.zeros_like(Gc)
    Gc_prev[1:] = Gc[:-1]
    local_prev = Gc_prev[sl] - Gc[ks][grp]
    Y = local_prev + 0.5 * G[sl]
    Qs = np.add.reduceat(skew(u[sl]) @ Y, starts, axis=0)
    tmid = inc.t[sl] - 0.5 * inc.dt[sl] - inc.t[ks][grp]
    Ws = np.add.reduceat(u[sl] * tmid[:, None], starts, axis=0)
    U = np.einsum("jab,jb->ja", Rt, gsum(u))
    W = np.einsum("jab,jb->ja", Rt, Ws)
    M = Rt @ gsum(G)
    Q = Rt @ Qs
    C_end = Rt @ inc.R[ke]
    N = None
    if A is not None:
        N = Rt @ np.add.reduceat(G[sl] @ A[sl], starts, axis=0)
    return IntervalIntegrals(ks, ke, inc.t[ke] - inc.t[ks], U, W, M, Q, C_end, N)
