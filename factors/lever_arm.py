"""Accelerometer lever arms under rotation: acceleration of a proof mass off the rotation centre.

A point at ``rho_b`` [m] from the rotation centre of a rigid body turning at ``omega`` with angular
acceleration ``alpha`` feels, besides the centre's specific force, ``K rho_b`` with::

    K = [alpha]x + [omega]x^2        [1/s^2]

(``[omega]x^2 rho = omega x (omega x rho)``: centripetal; ``[alpha]x rho``: tangential). Each
accelerometer ``a`` reads the component of ``K rho_a_b`` along its own axis ``e_a``. With the
inner arms ``r1, r2`` and the outer arm ``d = (d_x, d_y)`` (docs/conventions.md)::

    rho_x_b = [r1 + d_x, d_y, .],  rho_y_b = [d_x, r2 + d_y, .],  rho_z_b = [d_x, d_y, .]

the in-plane part of the reading is linear in ``p = [r1, r2, d_x, d_y]``: ``f_arm = A p`` with::

    A = [[K00, 0,   K00, K01],
         [0,   K11, K10, K11],
         [0,   0,   K20, K21]]

The paper's compensation ``a0 = ap - omega x (omega x r)`` (eq. 20, docs/paper.md) is ``f - A p``
without the tangential term. This module is the one copy of ``K`` and ``A``: the factor graph's
accelerometer blocks and the Kalman filter's arm states both use it.
"""
from __future__ import annotations

import numpy as np

from northfinder.factors.so3 import skew

#: number of arm parameters ``p = [r1, r2, d_x, d_y]``
N_ARMS = 4


def lever_matrix(omega: np.ndarray, alpha: np.ndarray, dt: np.ndarray | None = None) -> np.ndarray:
    """``K = [alpha]x + mean([omega]x^2)``, shape (..., 3, 3) [1/s^2].

    Parameters
    ----------
    omega : ndarray, shape (..., 3)
        Angular rate of the body [rad/s].
    alpha : ndarray, shape (..., 3)
        Angular acceleration of the body [rad/s^2].
    dt : ndarray, shape (...), optional
        Sample intervals [s]. When given, ``K`` is the mean over an interval in which ``omega``
        changes linearly at ``alpha`` and ``omega`` is its mid value: the mean of ``[omega]x^2``
        adds the within-sample spread ``(alpha alpha^T - |alpha|^2 I) dt^2 / 12``.
    """
    w = np.asarray(omega, dtype=float)
    # [w]x^2 = w w^T - |w|^2 I
    K = skew(alpha) + w[..., :, None] * w[..., None, :] - \
        np.einsum("...i,...i->...", w, w)[..., None, None] * np.eye(3)
    if dt is not None:
        a = np.asarray(alpha, dtype=float)
        aa = a[..., :, None] * a[..., None, :]
        K = K + (aa - np.einsum("...i,...i->...", a, a)[..., None, None] * np.eye(3)) * (
            np.asarray(dt, dtype=float)[..., None, None] ** 2 / 12.0)
    return K


def arm_jacobian(K: np.ndarray) -> np.ndarray:
    """``A`` with ``f_arm = A p``, shape (..., 3, 4) [1/s^2], from ``K`` (..., 3, 3) of
    :func:`lever_matrix`; ``p = [r1, r2, d_x, d_y]`` [m]."""
    K = np.asarray(K, dtype=float)
    A = np.zeros(K.shape[:-2] + (3, N_ARMS))
    A[..., 0, 0] = K[..., 0, 0]
    A[..., 0, 2] = K[..., 0, 0]
    A[..., 0, 3] = K[..., 0, 1]
    A[..., 1, 1] = K[..., 1, 1]
    A[..., 1, 2] = K[..., 1, 0]
    A[..., 1, 3] = K[..., 1, 1]
    A[..., 2, 2] = K[..., 2, 0]
    A[..., 2, 3] = K[..., 2, 1]
    return A


def arm_regressor(omega_ib_b: np.ndarray, alpha_ib_b: np.ndarray) -> np.ndarray:
    """Per-sample ``A`` with ``f_arm = A p``, shape (N, 3, 4) [1/s^2], ``p = [r1, r2, d_x, d_y]``.

    Parameters
    ----------
    omega_ib_b : ndarray, shape (N, 3)
        Angular rate [rad/s].
    alpha_ib_b : ndarray, shape (N, 3)
        Angular acceleration [rad/s^2].
    """
    return arm_jacobian(lever_matrix(omega_ib_b, alpha_ib_b))
