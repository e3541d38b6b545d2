"""Accelerometer block factor of a stationary base with inner and outer arms, compressed exactly.

Each accelerometer ``a`` reads, averaged over its sample interval (conventions)::

    f_a = e_a . ( M C_bn(t_m) (-g_n) + K rho_a_b ) + b_a + n_a,
    C_bn(t_m) = Q^T C_nb(t_k)^T Exp(omega_ie_n tau),   K = [alpha]x + mean([omega]x^2),
    M = I + dt^2/24 [omega]x^2 (interval mean of the rotating gravity vector),

with the keyframe attitude ``R = C_nb(t_k)``, the gyro-propagated mid-sample attitude ``Q``
(preintegration), ``omega = omega_ib_b`` bias- and scale-corrected (earth rate included, so the
proof-mass Coriolis term is part of ``K``), and the proof-mass positions (conventions)::

    rho_x_b = [r1 + d_x, d_y, z_x],  rho_y_b = [d_x, r2 + d_y, z_y],
    rho_z_b = [d_x + e_x, d_y + e_y, z_z].

Given ``R``, the model is linear in
``z = [vec(R) (9), b_g - b_g_ (3), s - s_ (1), b_a (3), p (4)]`` with ``p = [r1, r2, d_x, d_y]``
(the gyro bias and scale enter through ``Q`` to first order; the arm columns are
:func:`northfinder.factors.lever_arm.arm_jacobian` of ``K``). A block of ``M`` samples, whitened,
``|| W (H z - y) ||^2``, is therefore compressed *exactly* by one QR, ``W H = Q_h R_u``, into the
20-dimensional residual ``e = R_u z - Q_h^T W y`` (up to a constant).
At the truth ``e ~ N(0, I_20)``. With the extended gyro model (``SampleAttitudes.Jx``) three
columns for ``x - x_ = [m_x, m_y, a] - x_`` follow (:data:`N_Z_EXTENDED` = 23).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import gtsam
import numpy as np

from northfinder.factors.blas import one_blas_thread
from northfinder.factors.lever_arm import arm_jacobian, lever_matrix
from northfinder.factors.lever_shift import shift_moments
from northfinder.factors.preintegration import SampleAttitudes
from northfinder.factors.so3 import skew

N_Z = 20  #: dimension of the compressed block residual
N_Z_EXTENDED = 23  #: ... with the extended gyro model's three columns
SL_X = slice(20, 23)
SL_R, SL_BG, SL_S, SL_BA, SL_P = (slice(0, 9), slice(9, 12), slice(12, 13), slice(13, 16),
                                  slice(16, 20))


@dataclass(frozen=True)
class ArmGeometry:
    """Proof-mass coordinates held fixed (not observable from rotation about z) [m].

    Parameters
    ----------
    z_x, z_y : float
        Heights ``rho_x_b[z]``, ``rho_y_b[z]`` of the x and y proof masses above the xy plane.
    rho_z_offset_b : tuple of 3 floats
        ``rho_z_b - [d_x, d_y, 0]``: the z proof mass relative to the axis crossing point O.
    """

    z_x: float = 0.0
    z_y: float = 0.0
    rho_z_offset_b: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        vals = [self.z_x, self.z_y, *self.rho_z_offset_b]
        if len(self.rho_z_offset_b) != 3 or not np.all(np.isfinite(vals)):
            raise ValueError("ArmGeometry needs finite z_x, z_y and a 3-vector rho_z_offset_b")
        if max(abs(v) for v in vals) > 1.0:
            raise ValueError("fixed proof-mass offsets over 1 m are not plausible")


def arms_to_rho(p: np.ndarray, geom: ArmGeometry = ArmGeometry()) -> tuple[np.ndarray, ...]:
    """Proof-mass positions ``(rho_x_b, rho_y_b, rho_z_b)`` [m] from ``p = [r1, r2, d_x, d_y]``."""
    r1, r2, dx, dy = np.asarray(p, dtype=float)
    ex, ey, zz = geom.rho_z_offset_b
    return (np.array([r1 + dx, dy, geom.z_x]), np.array([dx, r2 + dy, geom.z_y]),
            np.array([dx + ex, dy + ey, zz]))


def rho_to_arms(rho_x_b: np.ndarray, rho_y_b: np.ndarray) -> np.ndarray:
    """``[r1, r2, d_x, d_y]`` [m] from the x and y proof-mass positions (conventions)."""
    return np.array([rho_x_b[0] - rho_y_b[0], rho_y_b[1] - rho_x_b[1], rho_y_b[0], rho_x_b[1]])


def _rotate_small(tau: np.ndarray, w: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``Exp(tau w) v`` (..., 3) for times ``tau`` (...) [s], one rate ``w`` (3,) and one
    vector ``v`` (3,): the Rodrigues formula of so3.exp on the vector."""
    th2 = tau * tau * float(w @ w)
    th = np.sqrt(th2)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ths)) / (ths * ths))
    wv = np.cross(w, v)
    wwv = np.cross(w, wv)
    return v + (a * tau)[..., None] * wv + (b * tau * tau)[..., None] * wwv


def block_design(sa: SampleAttitudes, f_ib_b: np.ndarray, R_hat: np.ndarray,
                 omega_ie_n: np.ndarray, g_n: np.ndarray, geom: ArmGeometry,
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Unwhitened design and data of a set of blocks as one array ``Hy`` (K, M, 3, n + 1):
    ``H`` (n = 20 or 23 columns) and ``y`` (the last column), and ``y`` (K, M, 3) (a view).

    ``f_ib_b`` (K, M, 3) [m/s^2] are the accelerometer samples; ``R_hat`` (K, 3, 3) the current
    keyframe attitudes (used only for the small gyro-bias / scale columns). ``M = I + c [w]x^2``
    (``c = dt^2 / 24``) is applied as ``(1 - c |w|^2) X + c w (w^T X)``.
    """
    Kb, Mb = sa.tau.shape
    gam = _rotate_small(sa.tau, np.asarray(omega_ie_n, float), -np.asarray(g_n, float))
    w = sa.omega
    c = sa.dt ** 2 / 24.0
    c1 = 1.0 - c * np.einsum("kmi,kmi->km", w, w)
    Qt = np.swapaxes(sa.Q, -1, -2)
    Qw = np.einsum("kmij,kmj->kmi", sa.Q, w)                                # (Q w)
    B = c1[..., None, None] * Qt + (c[..., None, None] * w[..., :, None]) * Qw[..., None, :]
    n_z = N_Z if sa.Jx is None else N_Z_EXTENDED
    Hy = np.empty((Kb, Mb, 3, n_z + 1))
    np.multiply(gam[..., None, :, None], B[..., :, None, :],
                out=Hy[..., :9].reshape(Kb, Mb, 3, 3, 3))
    c_hat = np.einsum("kmji,kmj->kmi", sa.Q, gam @ R_hat)      # Q^T R^T gam (matmul: 30x)
    # M [c]x = c1 [c]x + c w (w^T [c]x),  w^T [c]x = (w x c)^T
    Cx = c1[..., None, None] * skew(c_hat) + (c[..., None, None] * w[..., :, None]) * \
        np.cross(w, c_hat)[..., None, :]
    Hy[..., SL_BG] = Cx @ sa.Jg
    Hy[..., 12] = np.einsum("kmij,kmj->kmi", Cx, sa.Js)
    if sa.Jx is not None:
        Hy[..., SL_X] = Cx @ sa.Jx
    Hy[..., SL_BA] = np.eye(3)
    K = lever_matrix(sa.omega, sa.alpha, sa.dt)
    Hy[..., SL_P] = arm_jacobian(K)
    ex, ey, zz = geom.rho_z_offset_b
    y = Hy[..., n_z]
    y[..., 0] = f_ib_b[..., 0] - K[..., 0, 2] * geom.z_x
    y[..., 1] = f_ib_b[..., 1] - K[..., 1, 2] * geom.z_y
    y[..., 2] = f_ib_b[..., 2] - (K[..., 2, 0] * ex + K[..., 2, 1] * ey + K[..., 2, 2] * zz)
    return Hy, y


@dataclass(frozen=True)
class AccelBlocks:
    """Compressed accelerometer blocks.

    Attributes
    ----------
    R_u : ndarray, shape (K, n, n)
        Upper-triangular whitened design (n = 20, or 23 with the extended gyro model).
    c : ndarray, shape (K, n)
        Compressed whitened data.
    rest_chi2 : ndarray, shape (K,)
        Residual sum of squares the compression leaves out (at the block's own best fit).
    rest_dof : ndarray, shape (K,)
        Its degrees of freedom (rows minus rank).
    b_g_lin, s_lin
        Linearisation point of the gyro bias [rad/s] and scale factor.
    B : ndarray, shape (K, n, 5 J), optional
        The lever terms' moments of :mod:`.lever_shift` (J = 1, or 4 extended), when asked for.
    """

    R_u: np.ndarray
    c: np.ndarray
    rest_chi2: np.ndarray
    rest_dof: np.ndarray
    b_g_lin: np.ndarray
    s_lin: float
    B: np.ndarray | None = None


def compress_blocks(sa: SampleAttitudes, f_ib_b: np.ndarray, mask: np.ndarray, R_hat: np.ndarray,
                    omega_ie_n: np.ndarray, g_n: np.ndarray, accel_noise_density: float,
                    geom: ArmGeometry, b_g_lin: np.ndarray, s_lin: float,
                    lever_moments: bool = False, x_lin: np.ndarray | None = None
                    ) -> AccelBlocks:
    """Whiten and QR-compress a set of blocks (see module docstring).

    Parameters
    ----------
    sa : SampleAttitudes
        Per-sample attitudes of the blocks, (K, M, ...).
    f_ib_b : ndarray, shape (K, M, 3)
        Accelerometer samples [m/s^2].
    mask : ndarray, shape (K, M)
        Real (True) or padding samples.
    R_hat : ndarray, shape (K, 3, 3)
        Keyframe attitude estimates ``C_nb(t_k)``.
    omega_ie_n, g_n : ndarray, shape (3,)
        Earth rate [rad/s] and gravity [m/s^2] in n.
    accel_noise_density : float
        [m/s^2/sqrt(Hz)].
    geom : ArmGeometry
        Fixed proof-mass coordinates.
    b_g_lin, s_lin
        Linearisation point used by the preintegration.
    lever_moments : bool
        Also take the moments ``B`` of :mod:`.lever_shift` (the lever terms' first-order
        dependence on the z scale and, extended, on ``x = [m_x, m_y, a]``).
    x_lin : ndarray, shape (3,), optional
        The extended model's linearisation point of ``x`` (with ``lever_moments``).
    """
    Hy, _ = block_design(sa, f_ib_b, R_hat, omega_ie_n, g_n, geom)
    n_z = Hy.shape[-1] - 1
    wgt = np.where(mask, np.sqrt(np.maximum(sa.dt, 1e-300)) / accel_noise_density, 0.0)
    Kb, Mb = mask.shape
    Hy *= wgt[..., None, None]
    aug = Hy.reshape(Kb, Mb * 3, n_z + 1)
    B = None
    if lever_moments:
        B = shift_moments(sa.omega, sa.alpha, s_lin, x_lin if sa.Jx is not None else None,
                          Hy[..., :n_z], wgt, geom.z_x, geom.z_y, geom.rho_z_offset_b)
    # QR of [W H | W y]: R_aug = [[R_u, Q^T W y], [0, rho]], rho^2 the left-out residual; the
    # triangle alone is computed (no Q), one LAPACK call per block on one thread (many small
    # problems: BLAS threads only contend)
    with one_blas_thread():
        # mode "r" returns the triangle alone (numpy's stubs type it as the (Q, R) pair)
        R_aug = cast(np.ndarray, np.linalg.qr(aug, mode="r"))
    R_u = np.ascontiguousarray(R_aug[:, :n_z, :n_z])
    c = np.ascontiguousarray(R_aug[:, :n_z, n_z])
    rest = R_aug[:, n_z, n_z] ** 2 if R_aug.shape[1] > n_z else np.zeros(Kb)
    rank = np.sum(np.abs(np.diagonal(R_u, axis1=-2, axis2=-1)) > 1e-9 * np.abs(R_u).max(), axis=-1)
    dof = 3 * mask.sum(axis=1) - rank
    return AccelBlocks(R_u, c, np.maximum(rest, 0.0), dof, np.asarray(b_g_lin, float), float(s_lin),
                       B)


_SKEW_E = np.array([[[0.0, 0, 0], [0, 0, -1], [0, 1, 0]], [[0, 0, 1], [0, 0, 0], [-1, 0, 0]],
                    [[0, -1, 0], [1, 0, 0], [0, 0, 0]]])


def _vec_R_jacobian(R: np.ndarray) -> np.ndarray:
    """d vec_row(R Exp(xi)) / d xi at xi = 0, shape (..., 9, 3): columns ``vec(R [e_i]x)``."""
    lead = R.shape[:-2]
    return np.swapaxes((R[..., None, :, :] @ _SKEW_E).reshape(lead + (3, 9)), -1, -2)


def accel_block_error(R_u: np.ndarray, c: np.ndarray, R: np.ndarray, b_g: np.ndarray, s_z,
                      b_a: np.ndarray, p: np.ndarray, b_g_lin: np.ndarray, s_lin: float,
                      jacobians: bool = False, x: np.ndarray | None = None,
                      x_lin: np.ndarray | None = None):
    """Whitened compressed residual ``e = R_u z - c``, shape (..., n), and optional Jacobians,
    for one block or N at once (a leading batch shape ``...``; the states broadcast).

    Parameters
    ----------
    R_u, c : ndarray, shapes (..., n, n), (..., n)
        Compressed blocks (n = 20, or 23 extended).
    R : ndarray, shape (..., 3, 3)
        Keyframe attitudes ``C_nb``.
    b_g : (..., 3) [rad/s]; s_z : float or (...); b_a : (..., 3) [m/s^2];
    p : (..., 4) ``[r1, r2, d_x, d_y]`` [m].
    x, x_lin : (..., 3), (3,), optional
        Extended gyro model ``[m_x, m_y, a]`` and its linearisation point (``n = 23``).

    Returns
    -------
    e or (e, D_err_R (..., n, 3), D_err_b_g (..., n, 3), D_err_s (..., n, 1),
    D_err_b_a (..., n, 3), D_err_p (..., n, 4)), plus D_err_x (..., n, 3) last with the
    extended model
    """
    lead = R.shape[:-2]
    parts = [R.reshape(lead + (9,)), np.asarray(b_g) - b_g_lin,
             (np.asarray(s_z, dtype=float) - s_lin)[..., None], b_a, p]
    if x is not None:
        parts.append(np.asarray(x) - np.asarray(x_lin))
    z = np.concatenate([np.broadcast_to(q, lead + (np.shape(q)[-1],)) for q in parts], axis=-1)
    e = np.einsum("...ij,...j->...i", R_u, z) - c
    if not jacobians:
        return e
    out = (e, R_u[..., :, SL_R] @ _vec_R_jacobian(R), R_u[..., :, SL_BG], R_u[..., :, SL_S],
           R_u[..., :, SL_BA], R_u[..., :, SL_P])
    return out if x is None else (*out, R_u[..., :, SL_X])


def accel_callback(keys: tuple[int, ...], R_u: np.ndarray, c: np.ndarray,
                   b_g_lin: np.ndarray, s_lin: float, x_lin: np.ndarray | None = None):
    """The ``CustomFactor`` callback ``f(this, values, H)`` of one block; with ``x_lin`` the keys
    end with the extended gyro terms ``x`` (Vector3) and the block has 23 rows."""
    kR, kg, ks, ka, kp = keys[:5]
    R_u = np.ascontiguousarray(R_u)
    c = np.ascontiguousarray(c)
    b_g_lin = np.asarray(b_g_lin, float).copy()
    if x_lin is not None:
        kx, x_lin = keys[5], np.asarray(x_lin, float).copy()

        def fx(this: gtsam.CustomFactor, v: gtsam.Values, H: list | None) -> np.ndarray:
            args = (R_u, c, v.atRot3(kR).matrix(), v.atVector(kg), float(v.atVector(ks)[0]),
                    v.atVector(ka), v.atVector(kp), b_g_lin, s_lin)
            x = v.atVector(kx)
            if H is None:
                return accel_block_error(*args, x=x, x_lin=x_lin)
            e, H[0], H[1], H[2], H[3], H[4], H[5] = accel_block_error(*args, jacobians=True,
                                                                       x=x, x_lin=x_lin)
            return e

        return fx

    def f(this: gtsam.CustomFactor, v: gtsam.Values, H: list | None) -> np.ndarray:
        R = v.atRot3(kR).matrix()
        args = (R_u, c, R, v.atVector(kg), float(v.atVector(ks)[0]), v.atVector(ka),
                v.atVector(kp), b_g_lin, s_lin)
        if H is None:
            return accel_block_error(*args)
        e, H[0], H[1], H[2], H[3], H[4] = accel_block_error(*args, jacobians=True)
        return e

    return f


def make_accel_factor(keys: tuple[int, ...], R_u: np.ndarray, c: np.ndarray,
                      b_g_lin: np.ndarray, s_lin: float,
                      robust: gtsam.noiseModel.Base | None = None,
                      x_lin: np.ndarray | None = None) -> gtsam.CustomFactor:
    """GTSAM factor on (R_k: Rot3, b_g: Vector3, s: Vector1, b_a: Vector3, p: Vector4
    [, x: Vector3])."""
    f = accel_callback(keys, R_u, c, b_g_lin, s_lin, x_lin)
    noise = robust if robust is not None else gtsam.noiseModel.Unit.Create(len(c))
    return gtsam.CustomFactor(noise, list(keys), f)
