"""Single-axis (stationary base) factor: the IMU turns about its z axis only, so its z axis stays
the table axis fixed in the base::

    e = [e_x, e_y]^T C_nt^T C_nb e_z      (2-dim, ~ the tilt of b relative to t),

noise ``sigma_tilt`` (axis wobble / mounting tolerance). It carries the information that the body
has no horizontal angular rate relative to the earth, which is what separates heading from the
horizontal gyro biases under rotation. With the extended instrument model the table axis in the
case frame is ``C_rb(m)^T e_z`` (factors.mount), the mount tilt a third key::

    e = [e_x, e_y]^T C_nt^T C_nb C_rb(m)^T e_z.
"""
from __future__ import annotations

import gtsam
import numpy as np

from northfinder.factors.mount import mount_jacobian, mount_rotation
from northfinder.factors.so3 import skew

_EZ = np.array([0.0, 0.0, 1.0])
_SKEW_EZ = skew(_EZ)


def axis_error(T: np.ndarray, R: np.ndarray, jacobians: bool = False):
    """Residual [rad], shape (..., 2), of base ``T = C_nt`` (3, 3) and IMU ``R = C_nb``
    (..., 3, 3) attitudes (one or N at once), with optional Jacobians ``(D_err_T (..., 2, 3),
    D_err_R (..., 2, 3))``."""
    TR = T.T @ R
    v = TR[..., :, 2]
    e = v[..., :2].copy()
    if not jacobians:
        return e
    return e, skew(v)[..., :2, :], -(TR @ _SKEW_EZ)[..., :2, :]


def mounted_axis_error(T: np.ndarray, R: np.ndarray, mount_tilt: np.ndarray,
                       jacobians: bool = False):
    """Residual [rad], shape (..., 2), with the table axis ``C_rb(m)^T e_z`` in the case frame
    (mount tilt (2,)); optional Jacobians ``(D_err_T (..., 2, 3), D_err_R (..., 2, 3),
    D_err_m (..., 2, 2))``."""
    u = mount_rotation(mount_tilt).T @ _EZ
    TR = T.T @ R
    v = TR @ u
    e = v[..., :2].copy()
    if not jacobians:
        return e
    Su = skew(u)
    return (e, skew(v)[..., :2, :], -(TR @ Su)[..., :2, :],
            (TR @ (Su @ mount_jacobian(mount_tilt)))[..., :2, :])


def axis_callback(keys: tuple[int, ...]):
    """The ``CustomFactor`` callback ``f(this, values, H)``; a third key is the mount tilt."""
    kT, kR = keys[:2]
    if len(keys) == 3:
        kM = keys[2]

        def fm(this: gtsam.CustomFactor, v: gtsam.Values, H: list | None) -> np.ndarray:
            T, R, m = v.atRot3(kT).matrix(), v.atRot3(kR).matrix(), v.atVector(kM)
            if H is None:
                return mounted_axis_error(T, R, m)
            e, H[0], H[1], H[2] = mounted_axis_error(T, R, m, jacobians=True)
            return e

        return fm

    def f(this: gtsam.CustomFactor, v: gtsam.Values, H: list | None) -> np.ndarray:
        T, R = v.atRot3(kT).matrix(), v.atRot3(kR).matrix()
        if H is None:
            return axis_error(T, R)
        e, H[0], H[1] = axis_error(T, R, jacobians=True)
        return e

    return f


def make_axis_factor(keys: tuple[int, ...], sigma_tilt: float) -> gtsam.CustomFactor:
    """GTSAM factor on (C_nt: Rot3, C_nb: Rot3[, mount tilt: Vector2])."""
    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(2, float(sigma_tilt)),
                              list(keys), axis_callback(keys))
