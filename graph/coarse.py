"""Coarse alignment in the inertial frame, valid while the table turns (and sways)::

    C_n0b0  argmin  sum_k | V_n0(t_k) - C_n0b0 V_b0(t_k) |^2,
    V_b0(t) = int_0^t C_b0b f_ib_b dt   (gyro-propagated, inertially frozen body frame b0),
    V_n0(t) = int_0^t Exp(omega_ie_n tau) (-g_n) dtau   (n frozen at t0),

solved as Wahba's problem by SVD. The earth's rotation turns gravity in inertial space by
``omega_ie cos(lat) t``, which fixes the heading. Lever-arm accelerations are bounded oscillations
of ``V_b0`` or rotate with the table and average out.
"""
from __future__ import annotations

import numpy as np

from northfinder.factors import so3
from northfinder.factors.attitude import wahba
from northfinder.factors.earth import g_n, omega_ie_n
from northfinder.factors.imu_log import ImuLog
from northfinder.factors.preintegration import (
    BlockIndex,
    angular_acceleration,
    block_rotations,
    keyframe_indices,
)

#: keyframe blocks preintegrated per numpy batch
CHUNK_BLOCKS = 128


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
        Integration block length [s].
    """
    lat = log.latitude_rad if lat_rad is None else lat_rad
    w_ie = omega_ie_n(lat)
    gn = g_n(lat, log.height_m)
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
    dt = log.t[kf[1:]] - log.t[kf[:-1]]
    C = np.empty((K + 1, 3, 3))
    C[0] = np.eye(3)
    for k in range(K):                      # one step per block, not per sample
        C[k + 1] = C[k] @ dR[k]
    V_b = np.cumsum(np.einsum("kij,kj->ki", C[:-1], u), axis=0)
    tk = log.t[kf]
    tmid = 0.5 * (tk[:-1] + tk[1:]) - tk[0]
    V_n = np.cumsum(so3.exp(tmid[:, None] * w_ie) @ (-gn) * dt[:, None], axis=0)
    return wahba(V_n, V_b)
