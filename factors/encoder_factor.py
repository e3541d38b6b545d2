"""Encoder factor: the IMU attitude is the base attitude turned by the table angle::

    e = Log( (C_nt Rz(theta))^T C_nb ),  noise diag(sigma_tilt, sigma_tilt, sigma_theta),

``sigma_theta`` from encoder noise and resolution (``res / sqrt(12)``), ``sigma_tilt`` the
mounting / axis-wobble tolerance of the IMU on the table. With the extended instrument model the
case sits on the rotor with a mount tilt ``m`` (factors.mount), a third key::

    e = Log( (C_nt Rz(theta) C_rb(m))^T C_nb ),

and, with the encoder's own errors as a fourth key ``c = [c1, s1, c2, s2, tau]`` (sim.installation's
encoder: harmonics of the rotor angle and a latency ``tau`` of its stamp), the rotor angle at the
stamp is, to first order in the harmonics and second order in the latency::

    theta = theta_enc - (c1 cos th + s1 sin th + c2 cos 2th + s2 sin 2th) + tau w + tau^2 alpha / 2,

``th`` the encoder reading, ``w`` the table rate at the stamp as the encoder sees it (its own
differences: the rate ``tau`` earlier, which is what the Taylor series from the delayed angle
needs), ``alpha`` the table's angular acceleration (from the gyro).
"""
from __future__ import annotations

import math

import gtsam
import numpy as np

from northfinder.factors import so3
from northfinder.factors.attitude import Rz_batch
from northfinder.factors.mount import mount_jacobian, mount_rotation


def encoder_error(T: np.ndarray, R: np.ndarray, theta, jacobians: bool = False):
    """Residual [rad], shape (..., 3), of base attitude ``T = C_nt`` (3, 3), IMU attitudes
    ``R = C_nb`` (..., 3, 3) and encoder angles ``theta`` (...) [rad] (one reading or N at
    once); optional Jacobians ``(D_err_T, D_err_R)``, each (..., 3, 3)."""
    Z = Rz_batch(theta)
    A = so3.T(Z) @ so3.T(T) @ R
    e = so3.log(A)
    if not jacobians:
        return e
    Jinv = so3.right_jacobian_inv(e)
    return e, -Jinv @ so3.T(A) @ so3.T(Z), Jinv


def mounted_encoder_error(T: np.ndarray, R: np.ndarray, theta, mount_tilt: np.ndarray,
                          jacobians: bool = False):
    """Residual [rad], shape (..., 3), of ``C_nt = T`` (3, 3), ``C_nb = R`` (..., 3, 3),
    encoder angles ``theta`` (...) [rad] and mount tilt (2,) [rad]; optional Jacobians
    ``(D_err_T (..., 3, 3), D_err_R (..., 3, 3), D_err_m (..., 3, 2))``."""
    M = mount_rotation(mount_tilt).T @ so3.T(Rz_batch(theta))        # C_rb^T Rz^T
    A = M @ T.T @ R
    e = so3.log(A)
    if not jacobians:
        return e
    Jinv = so3.right_jacobian_inv(e)
    return e, -Jinv @ so3.T(A) @ M, Jinv, -Jinv @ so3.T(A) @ mount_jacobian(mount_tilt)


def encoder_angle(theta_enc, rate, accel, enc_errors: np.ndarray):
    """Rotor angle [rad], shape (...), of readings ``theta_enc`` (...) [rad] at table rate
    ``rate`` [rad/s] and angular acceleration ``accel`` [rad/s^2] (both (...)) under encoder
    errors ``[c1, s1, c2, s2, tau]`` [rad x4, s] (module docstring), and its gradient (..., 5)
    in them."""
    th = np.asarray(theta_enc, dtype=float)
    c = np.asarray(enc_errors, dtype=float)
    tau = float(c[4])
    harm = np.stack([np.cos(th), np.sin(th), np.cos(2 * th), np.sin(2 * th)], axis=-1)
    w, a = np.asarray(rate, dtype=float), np.asarray(accel, dtype=float)
    value = th - harm @ c[:4] + tau * w + 0.5 * tau * tau * a
    return value, np.concatenate([-harm, (w + tau * a)[..., None]], axis=-1)


def encoder_model_error(T: np.ndarray, R: np.ndarray, theta_enc, rate, accel,
                        mount_tilt: np.ndarray, enc_errors: np.ndarray,
                        jacobians: bool = False):
    """Residual [rad], shape (..., 3), of the mounted encoder factor whose angle carries the
    encoder's harmonics and latency (module docstring; readings, rates and accelerations of
    shape (...)); optional Jacobians ``(D_err_T (..., 3, 3), D_err_R (..., 3, 3),
    D_err_m (..., 3, 2), D_err_c (..., 3, 5))``."""
    theta, grad = encoder_angle(theta_enc, rate, accel, enc_errors)
    if not jacobians:
        return mounted_encoder_error(T, R, theta, mount_tilt)
    e, D_T, D_R, D_m = mounted_encoder_error(T, R, theta, mount_tilt, jacobians=True)
    Cm = mount_rotation(mount_tilt).T
    u = Cm[:, 2]                                                 # table axis in the case frame
    A = Cm @ so3.T(Rz_batch(theta)) @ T.T @ R
    D_theta = -so3.right_jacobian_inv(e) @ so3.T(A) @ u
    return e, D_T, D_R, D_m, D_theta[..., :, None] * grad[..., None, :]


def encoder_sigmas(noise_rad: float, resolution_rad: float, tilt_rad: float) -> np.ndarray:
    """Per-axis 1-sigma [rad], shape (3,): (tilt, tilt, sqrt(noise^2 + res^2/12))."""
    s_theta = math.sqrt(noise_rad**2 + resolution_rad**2 / 12.0)
    return np.array([tilt_rad, tilt_rad, max(s_theta, 1e-9)])


def encoder_callback(keys: tuple[int, ...], theta: float, rate: float | None = None,
                     accel: float = 0.0):
    """The ``CustomFactor`` callback ``f(this, values, H)`` of one reading; a third key is the
    mount tilt (Vector2), a fourth the encoder errors (Vector5, needs the table ``rate``
    [rad/s] and angular acceleration ``accel`` [rad/s^2])."""
    kT, kR = keys[:2]
    theta = float(theta)
    if len(keys) == 4:
        kM, kE = keys[2], keys[3]
        w, a = float(rate), float(accel)  # type: ignore[arg-type]

        def fe(this: gtsam.CustomFactor, v: gtsam.Values, H: list | None) -> np.ndarray:
            args = (v.atRot3(kT).matrix(), v.atRot3(kR).matrix(), theta, w, a, v.atVector(kM),
                    v.atVector(kE))
            if H is None:
                return encoder_model_error(*args)
            e, H[0], H[1], H[2], H[3] = encoder_model_error(*args, jacobians=True)
            return e

        return fe
    if len(keys) == 3:
        kM = keys[2]

        def fm(this: gtsam.CustomFactor, v: gtsam.Values, H: list | None) -> np.ndarray:
            T, R, m = v.atRot3(kT).matrix(), v.atRot3(kR).matrix(), v.atVector(kM)
            if H is None:
                return mounted_encoder_error(T, R, theta, m)
            e, H[0], H[1], H[2] = mounted_encoder_error(T, R, theta, m, jacobians=True)
            return e

        return fm

    def f(this: gtsam.CustomFactor, v: gtsam.Values, H: list | None) -> np.ndarray:
        T, R = v.atRot3(kT).matrix(), v.atRot3(kR).matrix()
        if H is None:
            return encoder_error(T, R, theta)
        e, H[0], H[1] = encoder_error(T, R, theta, jacobians=True)
        return e

    return f


def make_encoder_factor(keys: tuple[int, ...], theta: float, sigmas: np.ndarray,
                        robust: gtsam.noiseModel.Base | None = None,
                        rate: float | None = None, accel: float = 0.0) -> gtsam.CustomFactor:
    """GTSAM factor on (C_nt: Rot3, C_nb: Rot3[, mount tilt: Vector2[, encoder errors:
    Vector5]]) for one reading (``rate`` [rad/s], ``accel`` [rad/s^2] with the encoder
    errors)."""
    f = encoder_callback(keys, theta, rate, accel)
    noise = robust if robust is not None else gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigmas))
    return gtsam.CustomFactor(noise, list(keys), f)
