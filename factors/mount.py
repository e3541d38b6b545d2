"""The IMU case mounted on the turntable's rotor: a small constant tilt of the case z axis off the
rotation axis (sim.installation's convention, mount azimuth 0)::

    C_rb(m) = Rx(m_x) Ry(m_y),   m = [m_x, m_y] = mount_tilt [rad],

so the IMU attitude is ``C_nb = C_nt Rz(theta) C_rb`` and the table axis in the case frame is
``C_rb^T e_z``. A mount azimuth (a turn of the case about the rotor axis) is not modelled: it is
one with the base heading.

A rotor wobble that turns with the rotor (bearing runout, first harmonic; sim.installation's
``W(theta) = Rx(eps cos(theta + phi)) Ry(eps sin(theta + phi))`` in ``C_tb = W Rz(theta) C_rb``)
is the same rotation. With ``a = eps cos(theta + phi)``, ``b = eps sin(theta + phi)``,
``Rx(a) Ry(b) = Exp([a, b, a b / 2]) + O(eps^3)``, and ``Exp(w) Rz(theta) = Rz(theta)
Exp(Rz(theta)^T w)`` exactly, so::

    W Rz(theta) = Rz(theta + delta(theta)) Exp(eps [cos phi, sin phi, 0]) + O(eps^3),
    delta(theta) = eps^2 sin(2 (theta + phi)) / 4:

a constant tilt ``eps [cos phi, sin phi]`` of the case on the rotor, and a z rotation that is an
encoder 2nd harmonic (``c2 = -eps^2 sin(2 phi) / 4``, ``s2 = -eps^2 cos(2 phi) / 4``; 0.0098 arcsec
amplitude at eps = 90 arcsec) (:func:`wobble_equivalent`). No turntable motion separates such a
wobble from the mount tilt: the estimated mount tilt includes it.
"""
from __future__ import annotations

import math

import numpy as np

from northfinder.factors.attitude import Rx, Ry

E_X = np.array([1.0, 0.0, 0.0])


def mount_rotation(mount_tilt: np.ndarray) -> np.ndarray:
    """``C_rb`` (3, 3) of ``mount_tilt = [m_x, m_y]`` [rad]."""
    m_x, m_y = np.asarray(mount_tilt, dtype=float).reshape(2)
    return Rx(m_x) @ Ry(m_y)


def wobble_equivalent(wobble_rad: float, wobble_phase_rad: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """What a co-rotating rotor wobble of amplitude ``wobble_rad`` [rad] and phase
    ``wobble_phase_rad`` [rad] is, through second order (module docstring).

    Returns
    -------
    mount_tilt : ndarray, shape (2,)
        The equal mount tilt ``[m_x, m_y]`` [rad].
    harmonic2 : ndarray, shape (2,)
        The equal encoder 2nd harmonic ``[c2, s2]`` [rad] (factors.encoder_factor's convention).
    """
    eps, phi = float(wobble_rad), float(wobble_phase_rad)
    q = eps * eps / 4.0
    return (np.array([eps * math.cos(phi), eps * math.sin(phi)]),
            np.array([-q * math.sin(2.0 * phi), -q * math.cos(2.0 * phi)]))


def mount_jacobian(mount_tilt: np.ndarray) -> np.ndarray:
    """``J`` (3, 2) with ``C_rb(m + dm) = C_rb(m) Exp(J dm)`` to first order [rad/rad]."""
    m_y = float(np.asarray(mount_tilt, dtype=float).reshape(2)[1])
    return np.column_stack([Ry(m_y).T @ E_X, [0.0, 1.0, 0.0]])
