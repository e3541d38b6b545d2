"""Coarse alignment in the inertial frame, valid while the table turns (and sways)::

    C_n0b0  argmin  sum_m | V_n0(t_m) - C_n0b0 V_b0(t_m) |^2,
    V_b0(t) = int_0^t C_b0b f_ib_b dt   (gyro-propagated, inertially frozen body frame b0),
    V_n0(t) = int_0^t Exp([omega_ie_n]x s) (-g_n) ds   (n frozen at t0; Rodrigues integrated)

solved as Wahba's problem by SVD; ``C_nb(t0) = C_n0b0``. The earth's rotation of gravity in
inertial space fixes the heading; rotation averages the horizontal accelerometer biases and
lever-arm accelerations out of ``V_b0``, and a tilting base is attitude the gyros integrate.

:func:`inertial_attitude` is the alignment itself; :func:`inertial_alignment` feeds it from a
log (per-block preintegration), the KF (:mod:`.kf.stream`) from its compensated increments.
"""
from __future__ import annotations

import numpy as np

from northfinder.factors.attitude import wahba
from northfinder.factors.earth import g_n as gravity_n
from northfinder.factors.earth import omega_ie_n as earth_rate_n
from northfinder.factors.imu_log import ImuLog
from northfinder.factors.preintegration import (
    BlockIndex,
    angular_acceleration,
    block_rotations,
    keyframe_indices,
)

#: keyframe blocks preintegrated per numpy batch
CHUNK_BLOCKS = 128


def integrated_gravity_n0(t: np.ndarray, omega_ie_n: np.ndarray, g_n: np.ndarray) -> np.ndarray:
    """``V_n0(t) = int_0^t Exp([omega_ie_n]x s)(-g_n) ds`` in n0, shape (M, 3) [m/s].

    Parameters
    ----------
    t : ndarray, shape (M,)
        Times from the alignment's start [s].
    omega_ie_n, g_n : ndarray, shape (3,)
        Earth rate [rad/s] and gravity [m/s^2] at the site, ENU.
    """
    t = np.asarray(t, dtype=float)[:, None]
    w = float(np.linalg.norm(omega_ie_n))
    x = -np.asarray(g_n, dtype=float)
    if w == 0.0:
        return t * x
    k = omega_ie_n / w
    kx = np.cross(k, x)
    kk = k * float(k @ x)
    wt = w * t
    # int_0^t [x cos ws + (k x x) sin ws + k (k.x)(1 - cos ws)] ds
    return (x * (np.sin(wt) / w) + kx * ((1.0 - np.cos(wt)) / w)
            + kk * (t - np.sin(wt) / w))


def inertial_attitude(t: np.ndarray, V_b0: np.ndarray, omega_ie_n: np.ndarray,
                      g_n: np.ndarray) -> np.ndarray:
    """IMU attitude ``C_nb(t0)``, shape (3, 3), from the integrated specific force.

    Parameters
    ----------
    t : ndarray, shape (M,)
        Epochs from the start [s].
    V_b0 : ndarray, shape (M, 3)
        ``int_0^t C_b0b f_ib_b dt`` at those epochs [m/s].
    omega_ie_n, g_n : ndarray, shape (3,)
        Earth rate [rad/s] and gravity [m/s^2] at the site, ENU.
    """
    return wahba(integrated_gravity_n0(t, omega_ie_n, g_n), V_b0)


def inertial_alignment(log: ImuLog, *, lat_rad: float | None = None, block_s: float = 1.0,
                       ) -> np.ndarray:
    """IMU attitude ``C_nb`` at the first sample, shape (3, 3), from the whole log.

    Parameters
    ----------
    log : ImuLog
        Interval-mean (or instantaneous) samples of a stationary base.
    lat_rad : float, optional
        Site latitude [rad]; from ``log.site`` when omitted.
    block_s : float
        Integration block length [s]; ``V_b0`` enters at every block end.
    """
    lat = log.latitude_rad if lat_rad is None else lat_rad
    kf = keyframe_indices(log.t, min(block_s, max(log.duration_s / 4.0, 1e-3)))
    alpha = angular_acceleration(log.t, log.omega_ib_b, log.interval_mean)
    K = len(kf) - 1
    u, dR = np.empty((K, 3)), np.empty((K, 3, 3))
    for c0 in range(0, K, CHUNK_BLOCKS):    # chunks stay in cache; blocks are independent
        c1 = min(c0 + CHUNK_BLOCKS, K)
        blocks = BlockIndex.from_keyframes(kf[c0:c1 + 1])
        dR[c0:c1], Q, dt_s = block_rotations(log.t, log.omega_ib_b, blocks, alpha,
                                              log.interval_mean)
        f = np.where(blocks.mask[..., None], log.f_ib_b[blocks.idx], 0.0)
        u[c0:c1] = np.einsum("kmij,kmj->ki", Q, f * dt_s[..., None])   # per block, in b_k
    C = np.empty((K + 1, 3, 3))
    C[0] = np.eye(3)
    for k in range(K):                      # one step per block, not per sample
        C[k + 1] = C[k] @ dR[k]
    V_b = np.cumsum(np.einsum("kij,kj->ki", C[:-1], u), axis=0)
    tk = log.t[kf]
    return inertial_attitude(tk[1:] - tk[0], V_b, earth_rate_n(lat),
                             gravity_n(lat, log.height_m))


def increments_alignment(t: np.ndarray, u_b0: np.ndarray, omega_ie_n: np.ndarray,
                         g_n: np.ndarray, duration_s: float, epochs: int = 24) -> np.ndarray:
    """``C_nb(t0)``, shape (3, 3), from per-sample velocity increments over the first
    ``duration_s`` seconds, ``V_b0`` taken at ``epochs`` evenly spaced epochs.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample stamps from the first sample [s].
    u_b0 : ndarray, shape (N, 3)
        Velocity increments of each sample resolved in b0 [m/s] (``u_b0[0] = 0``).
    omega_ie_n, g_n : ndarray, shape (3,)
        Earth rate [rad/s] and gravity [m/s^2] at the site, ENU.
    duration_s : float
        Length of the window [s] (clipped to the samples).
    epochs : int
        Number of epochs entering Wahba's problem.
    """
    t_end = min(float(duration_s), float(t[-1]))
    if t_end <= 0.0:
        raise ValueError("coarse alignment needs a log longer than one sample")
    V_b0 = np.cumsum(u_b0, axis=0)
    t_m = np.linspace(t_end / epochs, t_end, epochs)
    k = np.clip(np.searchsorted(t, t_m), 1, len(t) - 1)
    return inertial_attitude(t[k], V_b0[k], omega_ie_n, g_n)


__all__ = ["inertial_alignment", "inertial_attitude", "increments_alignment",
           "integrated_gravity_n0"]
