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


def rate_fields(s_lin: float, x_lin: np.ndarray | None, omega: np.ndarray, alpha: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """``d omega / d theta_j = f_j d_j`` and ``d alpha / d theta_j = g_j d_j`` of the corrected
    rate and angular acceleration (:func:`.preintegration.extended_rates`; the basic model:
    ``x_lin`` None, ``theta = [s]``) at the linearisation point, from the corrected ``omega``,
    ``alpha`` (K, M, 3): ``f_j = F a_j`` and ``g_j = G b_j`` on a few per-sample fields shared by
    every ``j``, the z rate and angular acceleration split by the z rate's sign (the asymmetry's
    scale depends on it).

    Returns
    -------
    F : ndarray, shape (K, M, nF)
        Rate fields [rad/s]: ``w_z`` (basic), or ``w_z`` where ``w_z > 0`` and where ``< 0``.
    G : ndarray, shape (K, M, nG)
        Angular-acceleration fields [rad/s^2]: ``alpha_z``, or split by ``sgn w_z`` (+, -, 0).
    dirs : list of (d (3,), a (nF,), b (nG,))
        Per parameter ``j`` its constant direction ``d_j`` and coefficients.
    """
    wz, az = omega[..., 2], alpha[..., 2]
    if x_lin is None:
        c = 1.0 / (1.0 + s_lin)
        return (wz[..., None], az[..., None],
                [(np.array([0.0, 0.0, 1.0]), np.array([-c]), np.array([-c]))])
    m_x, m_y, a = np.asarray(x_lin, dtype=float).reshape(3)
    pos, neg = wz > 0, wz < 0
    F = np.stack([np.where(pos, wz, 0.0), np.where(neg, wz, 0.0)], axis=-1)
    G = np.stack([np.where(pos, az, 0.0), np.where(neg, az, 0.0),
                  np.where(pos | neg, 0.0, az)], axis=-1)
    cp, cn, c0 = 1.0 / (1.0 + s_lin + 0.5 * a), 1.0 / (1.0 + s_lin - 0.5 * a), 1.0 / (1.0 + s_lin)
    u = np.array([-m_x, -m_y, 1.0])          # d omega / d omega_z of the x / y rows
    one = -np.ones(3)
    return F, G, [(u, np.array([-cp, -cn]), np.array([-cp, -cn, -c0])),            # s
                  (np.eye(3)[0], one[:2], one), (np.eye(3)[1], one[:2], one),      # m_x, m_y
                  (u, np.array([-0.5 * cp, 0.5 * cn]), np.array([-0.5 * cp, 0.5 * cn, 0.0]))]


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
    ``dK_j = g_j [d_j]x + f_j (d_j omega^T + omega d_j^T - 2 (omega . d_j) I)`` (the ``dt^2/12``
    term of ``K`` left out: ~1e-6 of it at 200 Hz) is linear in the fields of
    :func:`rate_fields` times ``omega``, so one product of each row's design with those few
    columns, ``Y_r[k] = H_r^T w F omega_k`` and ``Z_r = H_r^T w G``, gives every
    ``B_j[r, c] = H_r^T w dK_j[r, c] = d_r Y_r[c] + d_c Y_r[r] - 2 delta_rc Y_r d + [d]x_rc Z_r``
    (``Y``, ``Z`` combined by ``a_j``, ``b_j``). Only the rows' own entries of ``dK`` meet
    ``H_w``: the columns are ``r1: B00``, ``r2: B11``, ``d_x: B00 + B10 + B20``, ``d_y: B01 +
    B11 + B21`` and the offsets' ``z_x B02 + z_y B12 + e_x B20 + e_y B21 + z_z B22``
    (:func:`.lever_arm.arm_jacobian`; the offsets as :func:`.accel_factor.block_design` moves
    them into ``y``).
    """
    F, G, dirs = rate_fields(s_lin, x_lin, omega, alpha)
    Kb, Mb, _, n = H_w.shape
    nF, nG = F.shape[-1], G.shape[-1]
    rhs = np.empty((Kb, Mb, 3 * nF + nG))
    np.multiply((F * wgt[..., None])[..., :, None], omega[..., None, :],
                out=rhs[..., :3 * nF].reshape(Kb, Mb, nF, 3))
    np.multiply(G, wgt[..., None], out=rhs[..., 3 * nF:])
    mom = np.matmul(np.swapaxes(H_w.reshape(Kb, Mb, 3 * n), 1, 2), rhs).reshape(Kb, 3, n, -1)
    YF = mom[..., :3 * nF].reshape(Kb, 3, n, nF, 3)      # (block, row r, n, field, k)
    ZG = mom[..., 3 * nF:]                               # (block, row r, n, field)
    eye = np.eye(3)
    ex, ey, zz = rho_z_offset_b
    B = np.empty((Kb, n, len(dirs), COLS_PER_PARAM))
    for j, (d, a_j, b_j) in enumerate(dirs):
        Y = np.einsum("brniq,i->brqn", YF, a_j)          # (block, r, k, n)
        Z = np.einsum("brni,i->brn", ZG, b_j)
        Yd = np.einsum("brqn,q->brn", Y, d)
        Yrr = Y[:, np.arange(3), np.arange(3)]           # Y_r[r]
        Brc = (d[None, :, None, None] * Y + d[None, None, :, None] * Yrr[:, :, None, :]
               - 2.0 * eye[None, :, :, None] * Yd[:, :, None, :]
               + _skew(d)[None, :, :, None] * Z[:, :, None, :])  # (block, r, c, n)
        B[:, :, j, 0] = Brc[:, 0, 0]
        B[:, :, j, 1] = Brc[:, 1, 1]
        B[:, :, j, 2] = Brc[:, 0, 0] + Brc[:, 1, 0] + Brc[:, 2, 0]
        B[:, :, j, 3] = Brc[:, 0, 1] + Brc[:, 1, 1] + Brc[:, 2, 1]
        B[:, :, j, 4] = (z_x * Brc[:, 0, 2] + z_y * Brc[:, 1, 2] + ex * Brc[:, 2, 0]
                         + ey * Brc[:, 2, 1] + zz * Brc[:, 2, 2])
    return B.reshape(Kb, n, len(dirs) * COLS_PER_PARAM)


def _skew(d: np.ndarray) -> np.ndarray:
    """``[d]x`` (3, 3)."""
    return np.array([[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [-d[1], d[0], 0.0]])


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


__all__ = ["BASIC_PARAMS", "EXTENDED_PARAMS", "COLS_PER_PARAM", "rate_fields",
           "shift_moments", "shift_vector", "row_space_solve",
           "compressed_shift"]
