"""Gyro rotation factor between keyframes of a stationary base, earth rate exact::

    e = Log( (Exp(-omega_ie_n dt) R_i DeltaR(b_g, s))^T R_j ),
    DeltaR(b_g, s) = DeltaR_ Exp(J_g (b_g - b_g_) + J_s (s - s_)),

with ``R = C_nb`` at the keyframes (n is the earth-fixed ENU frame, which turns by
``omega_ie_n dt`` in inertial space over the interval) and the preintegrated ``DeltaR_``.
Noise: isotropic ``N^2 dt``. The extended instrument model adds ``J_x (x - x_)`` to the
correction, ``x = [m_x, m_y, a]`` (preintegration), as a fifth key.
"""
from __future__ import annotations

import gtsam
import numpy as np

from northfinder.factors import so3


def rotation_error(R_i: np.ndarray, R_j: np.ndarray, b_g: np.ndarray, s_z, dR: np.ndarray,
                   J_g: np.ndarray, J_s: np.ndarray, E_ie: np.ndarray, b_g_lin: np.ndarray,
                   s_lin: float, jacobians: bool = False, J_x: np.ndarray | None = None,
                   x: np.ndarray | None = None, x_lin: np.ndarray | None = None):
    """Rotation residual [rad], shape (..., 3), unwhitened, and optional Jacobians, for one
    interval or N at once (a leading batch shape ``...`` on every per-interval argument; the
    states and linearisation points broadcast).

    Parameters
    ----------
    R_i, R_j : ndarray, shape (..., 3, 3)
        ``C_nb`` at the two keyframes.
    b_g : ndarray, shape (..., 3)
        Gyro bias [rad/s].
    s_z : float or ndarray, shape (...)
        z-gyro scale factor.
    dR, J_g, J_s : ndarray, shapes (..., 3, 3), (..., 3, 3), (..., 3)
        Preintegrated rotation and its bias / scale Jacobians.
    E_ie : ndarray, shape (..., 3, 3)
        ``Exp(-omega_ie_n dt)``.
    b_g_lin, s_lin
        Linearisation point of the preintegration.
    J_x, x, x_lin : ndarray, shapes (..., 3, 3), (..., 3), (3,), optional
        Extended gyro model: Jacobian, value and linearisation point of ``[m_x, m_y, a]``.

    Returns
    -------
    e or (e, D_err_R_i (..., 3, 3), D_err_R_j (..., 3, 3), D_err_b_g (..., 3, 3),
    D_err_s (..., 3, 1)), plus D_err_x (..., 3, 3) last with the extended model
    """
    ds = np.asarray(s_z, dtype=float) - s_lin
    delta = (np.einsum("...ij,...j->...i", J_g, np.asarray(b_g) - b_g_lin)
             + J_s * ds[..., None])
    if J_x is not None:
        delta = delta + np.einsum("...ij,...j->...i", J_x, np.asarray(x) - np.asarray(x_lin))
    dRc = dR @ so3.exp(delta)
    A = so3.T(dRc) @ so3.T(R_i) @ so3.T(E_ie) @ R_j
    e = so3.log(A)
    if not jacobians:
        return e
    Jinv = so3.right_jacobian_inv(e)
    D_Rj = Jinv
    D_Ri = -Jinv @ (so3.T(R_j) @ E_ie @ R_i)
    D_delta = -Jinv @ so3.T(A) @ so3.right_jacobian(delta)
    out = (e, D_Ri, D_Rj, D_delta @ J_g, D_delta @ J_s[..., None])
    return out if J_x is None else (*out, D_delta @ J_x)


def rotation_callback(keys: tuple[int, ...], dR: np.ndarray, J_g: np.ndarray,
                      J_s: np.ndarray, E_ie: np.ndarray, b_g_lin: np.ndarray, s_lin: float,
                      J_x: np.ndarray | None = None, x_lin: np.ndarray | None = None):
    """The ``CustomFactor`` callback ``f(this, values, H)`` of one interval; with ``J_x`` the
    keys end with the extended gyro terms ``x`` (Vector3)."""
    ki, kj, kg, ks = keys[:4]
    consts = (np.array(dR), np.array(J_g), np.array(J_s), np.array(E_ie),
              np.asarray(b_g_lin, float).copy(), float(s_lin))
    if J_x is not None:
        kx, J_x, x_lin = keys[4], np.array(J_x), np.asarray(x_lin, float).copy()

        def fx(this: gtsam.CustomFactor, v: gtsam.Values, H: list | None) -> np.ndarray:
            args = (v.atRot3(ki).matrix(), v.atRot3(kj).matrix(), v.atVector(kg),
                    float(v.atVector(ks)[0]), *consts)
            x = v.atVector(kx)
            if H is None:
                return rotation_error(*args, J_x=J_x, x=x, x_lin=x_lin)
            e, H[0], H[1], H[2], H[3], H[4] = rotation_error(*args, jacobians=True, J_x=J_x,
                                                             x=x, x_lin=x_lin)
            return e

        return fx

    def f(this: gtsam.CustomFactor, v: gtsam.Values, H: list | None) -> np.ndarray:
        args = (v.atRot3(ki).matrix(), v.atRot3(kj).matrix(), v.atVector(kg),
                float(v.atVector(ks)[0]), *consts)
        if H is None:
            return rotation_error(*args)
        e, H[0], H[1], H[2], H[3] = rotation_error(*args, jacobians=True)
        return e

    return f


def make_rotation_factor(keys: tuple[int, ...], dR: np.ndarray, J_g: np.ndarray,
                         J_s: np.ndarray, E_ie: np.ndarray, sigma: float, b_g_lin: np.ndarray,
                         s_lin: float, J_x: np.ndarray | None = None,
                         x_lin: np.ndarray | None = None) -> gtsam.CustomFactor:
    """GTSAM factor on (R_i: Rot3, R_j: Rot3, b_g: Vector3, s: Vector1[, x: Vector3])."""
    f = rotation_callback(keys, dR, J_g, J_s, E_ie, b_g_lin, s_lin, J_x, x_lin)
    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(3, float(sigma)), list(keys), f)
