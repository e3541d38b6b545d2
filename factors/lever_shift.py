"""The lever terms' dependence on the gyro model, carried by a compressed accelerometer block.

An accelerometer block (:mod:`.accel_factor`) evaluates ``K = [alpha]x + mean([omega]x^2)`` at
the linearisation point's corrected rates, so the gyro parameters ``theta`` that correct the
rates (the z scale ``s``; with the extended model also ``m_x, m_y`` and the asymmetry ``a``)
enter its lever term only through where the block was built. To first order in
``d = theta - theta_lin`` the data of every sample move by::

    dy = -sum_j d_j (A(dK_j) p + k(dK_j)),   dK_j = dK / dtheta_j
       = [dalpha_j]x + domega_j omega^T + omega domega_j^T - 2 (omega . domega_j) I,

with ``A`` the arm Jacobian (:func:`.lever_arm.arm_jacobian`) and ``k`` the fixed proof-mass
offsets' part of ``y`` (``K``'s within-sample ``dt^2 / 12`` term is left out of ``dK``: ~1e-6
of it at 200 Hz). Whitened and compressed, ``||R_u z - c||^2`` then becomes
``||R_u z - c - dc||^2`` with ``R_u^T dc = H_w^T w dy = -B v``: the moments
``B = H_w^T w [V_1 .. V_J]`` (n, 5 J) per block, ``V_j = [A(dK_j) | k(dK_j)]`` (3 rows per
sample), are taken once when the block is compressed, and ``v = [d_j (p, 1)]_j``. ``dc`` is
``R_u^T``'s forward substitution on ``-B v`` (``R_u`` is rank-deficient within one block; the
right-hand side lies in its row space). The blocks' cost is then the re-compressed one up to a
constant (the left-out residual's first-order change, ~1e-7 of it) and to second order in
``d`` (``(d omega)^2 rho``: 1e-10 m/s^2 at 1e-4 of rate) and in ``d (p - p_shift)``.
"""
from __future__ import annotations

import numpy as np

from northfinder.factors.lever_arm import N_ARMS

#: columns of ``V_j`` per gyro parameter: the four arms and the fixed offsets' term
COLS_PER_PARAM = N_ARMS + 1
#: the gyro parameters of the shift: the z scale, then (extended) ``m_x, m_y, a``
BASIC_PARAMS = ("s",)
EXTENDED_PARAMS = ("s", "m_x", "m_y", "a")


def rate_directions(s_lin: float, x_lin: np.ndarray | None, omega: np.ndarray,
                    alpha: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``d omega / d theta_j = f_j d_j`` and ``d alpha / d theta_j = g_j d_j`` of the corrected
    rate and angular acceleration (:func:`.preintegration.extended_rates`; the basic model:
    ``x_lin`` None, ``theta = [s]``) at the linearisation point: for each ``j`` the constant
    direction ``d_j`` (3,) and the per-sample factors ``f_j``, ``g_j`` (K, M), from the
    corrected ``omega``, ``alpha`` (K, M, 3)."""
    ext = np.zeros(3) if x_lin is None else np.asarray(x_lin, dtype=float).reshape(3)
    wz, az = omega[..., 2], alpha[..., 2]
    sgn = np.sign(wz)
    scale = 1.0 + s_lin + 0.5 * ext[2] * sgn
    u = np.array([-ext[0], -ext[1], 1.0])          # d omega / d omega_z of the x / y rows
    f_s, g_s = -wz / scale, -az / scale
    out = [(u, f_s, g_s)]
    if x_lin is not None:
        e_x, e_y = np.eye(3)[0], np.eye(3)[1]
        out += [(e_x, -wz, -az), (e_y, -wz, -az), (u, 0.5 * sgn * f_s, 0.5 * sgn * g_s)]
    return out


def _put_lever_derivative(out: np.ndarray, omega: np.ndarray, d: np.ndarray, f: np.ndarray,
                          g: np.ndarray) -> None:
    """Write ``dK`` (module docstring) of the direction ``(d_omega, d_alpha) = (f d, g d)`` at
    ``omega`` (K, M, 3), ``g [d]x + f (d omega^T + omega d^T - 2 (omega . d) I)``, into ``out``
    (K, 3 rows, M, 3 columns), entry by entry (the zero entries of an axis direction skipped).
    The ``dt^2 / 12`` term of ``K`` is left out: its derivative is ``|alpha| dt^2 / 12 /
    |omega|`` ~ 1e-6 of the rest at 200 Hz."""
    od = omega @ d
    for r in range(3):
        for c in range(3):
            coef = d[r] * omega[..., c] + omega[..., r] * d[c] if (d[r] or d[c]) else None
            if r == c:
                coef = -2.0 * od if coef is None else coef - 2.0 * od
            sk = _SKEW_SIGN[r][c] * d[_SKEW_AXIS[r][c]] if r != c else 0.0
            if coef is None:
                out[:, r, :, c] = sk * g if sk else 0.0
            elif sk:
                out[:, r, :, c] = f * coef + sk * g
            else:
                out[:, r, :, c] = f * coef


#: ``[d]x[r][c] = _SKEW_SIGN[r][c] * d[_SKEW_AXIS[r][c]]`` off the diagonal
_SKEW_SIGN = ((0.0, -1.0, 1.0), (1.0, 0.0, -1.0), (-1.0, 1.0, 0.0))
_SKEW_AXIS = ((0, 2, 1), (2, 0, 0), (1, 0, 0))


def shift_moments(omega: np.ndarray, alpha: np.ndarray, s_lin: float, x_lin: np.ndarray | None,
                  H_w: np.ndarray, wgt: np.ndarray, z_x: float, z_y: float,
                  rho_z_offset_b: tuple[float, float, float]) -> np.ndarray:
    """``B = H_w^T w [V_1 .. V_J]`` (K, n, 5 J) of the module docstring.

    Parameters
    ----------
    omega, alpha : ndarray, shape (K, M, 3)
        The blocks' corrected rates [rad/s] and angular accelerations [rad/s^2].
    s_lin, x_lin
        The linearisation point of the z scale and (extended, else None) ``[m_x, m_y, a]``.
    H_w : ndarray, shape (K, M, 3, n)
        The whitened design (its sample rows).
    wgt : ndarray, shape (K, M)
        The samples' whitening weights.
    z_x, z_y, rho_z_offset_b
        The fixed proof-mass offsets (factors.accel_factor.ArmGeometry).

    Notes
    -----
    Only the rows' own entries of ``dK`` meet ``H_w``: with ``Bx = H_x^T w dK[0, :]`` (the x
    rows), ``By``, ``Bz`` likewise, the columns are ``r1: Bx0``, ``r2: By1``, ``d_x: Bx0 + By0
    + Bz0``, ``d_y: Bx1 + By1 + Bz1`` and the offsets' ``z_x Bx2 + z_y By2 + e_x Bz0 + e_y Bz1
    + z_z Bz2`` (:func:`.lever_arm.arm_jacobian`; the offsets as
    :func:`.accel_factor.block_design` moves them into ``y``).
    """
    dirs = rate_directions(s_lin, x_lin, omega, alpha)
    Kb, Mb = wgt.shape
    J = len(dirs)
    dK = np.empty((Kb, 3, Mb, 3 * J))                # (block, row, sample, 3 j + column)
    for j, (d, f, g) in enumerate(dirs):
        _put_lever_derivative(dK[..., 3 * j:3 * j + 3], omega, d, f * wgt, g * wgt)
    Bm = np.matmul(np.ascontiguousarray(np.moveaxis(H_w, 1, -1)), dK)   # (K, 3, n, 3 J)
    Bm = Bm.reshape(Bm.shape[:3] + (J, 3))
    Bx, By, Bz = Bm[:, 0], Bm[:, 1], Bm[:, 2]                           # (K, n, J, 3)
    ex, ey, zz = rho_z_offset_b
    B = np.empty(Bx.shape[:2] + (J, COLS_PER_PARAM))
    B[..., 0] = Bx[..., 0]
    B[..., 1] = By[..., 1]
    B[..., 2] = Bx[..., 0] + By[..., 0] + Bz[..., 0]
    B[..., 3] = Bx[..., 1] + By[..., 1] + Bz[..., 1]
    B[..., 4] = (z_x * Bx[..., 2] + z_y * By[..., 2] + ex * Bz[..., 0] + ey * Bz[..., 1]
                 + zz * Bz[..., 2])
    return B.reshape(Bx.shape[:2] + (J * COLS_PER_PARAM,))


def shift_vector(d: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``v = [d_j (p, 1)]_j`` (5 J,) of the parameter change ``d`` (J,) and the arms ``p`` (4,)
    [m]."""
    return (np.asarray(d, dtype=float)[:, None]
            * np.append(np.asarray(p, dtype=float), 1.0)[None, :]).ravel()


def row_space_solve(R_u: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``dc`` (K, n) with ``R_u^T dc = b`` for ``b`` (K, n) in the row space of the blocks'
    triangles ``R_u`` (K, n, n): forward substitution, a component set to zero where its pivot
    is below 1e-12 of the block's largest (a rank-deficient block's free direction: ``b`` has
    nothing there)."""
    n = R_u.shape[-1]
    diag = np.diagonal(R_u, axis1=-2, axis2=-1)
    tiny = np.abs(diag) <= 1e-12 * np.abs(R_u).max(axis=(-2, -1))[:, None]
    piv = np.where(tiny, 1.0, diag)
    dc = np.zeros(b.shape)
    for i in range(n):
        acc = b[:, i] - np.einsum("kj,kj->k", R_u[:, :i, i], dc[:, :i])
        dc[:, i] = np.where(tiny[:, i], 0.0, acc / piv[:, i])
    return dc


def compressed_shift(B: np.ndarray, R_u: np.ndarray, d: np.ndarray, p: np.ndarray
                     ) -> np.ndarray:
    """``dc`` (K, n) of the module docstring: the blocks' compressed data change for the gyro
    parameter change ``d`` (J,) with the arms at ``p`` (4,) [m]; ``B`` (K, n, 5 J) from
    :func:`shift_moments`, ``R_u`` the blocks' triangles."""
    return row_space_solve(R_u, -(B @ shift_vector(d, p)))


__all__ = ["BASIC_PARAMS", "EXTENDED_PARAMS", "COLS_PER_PARAM", "rate_directions",
           "shift_moments", "shift_vector", "row_space_solve",
           "compressed_shift"]
