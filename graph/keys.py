"""GTSAM keys of the north-finder graph."""
from __future__ import annotations

import gtsam


def R(k: int) -> int:
    """IMU attitude ``C_nb`` at keyframe ``k`` (Rot3)."""
    return gtsam.symbol("r", k)


T = gtsam.symbol("t", 0)   #: base attitude C_nt (Rot3), when an encoder exists


def gyro_bias_segment(j: int) -> int:
    """Gyro bias of bias segment ``j`` [rad/s] (3); segment 0 is :data:`G`."""
    return gtsam.symbol("g", j)


def accel_bias_segment(j: int) -> int:
    """Accelerometer bias of bias segment ``j`` [m/s^2] (3); segment 0 is :data:`A`."""
    return gtsam.symbol("a", j)


def tilt_coefficient(i: int) -> int:
    """Moving base: tilt-spline coefficient ``i`` (factors.base_motion) [rad] (2, or 3 with
    yaw)."""
    return gtsam.symbol("d", i)


G = gtsam.symbol("g", 0)   #: gyro bias [rad/s] (3)
S = gtsam.symbol("s", 0)   #: z-gyro scale factor (1)
A = gtsam.symbol("a", 0)   #: accelerometer bias [m/s^2] (3)
P = gtsam.symbol("p", 0)   #: arms [r1, r2, d_x, d_y] [m] (4)
M = gtsam.symbol("m", 0)   #: extended model: mount tilt [tilt_x, tilt_y] [rad] (2)
X = gtsam.symbol("x", 0)   #: extended model: x/y gyro z-sensitivity, z asymmetry [m_x, m_y, a] (3)
E = gtsam.symbol("e", 0)   #: extended model: encoder errors [c1, s1, c2, s2, tau] [rad x4, s] (5)
C = gtsam.symbol("c", 0)   #: bulk linear systems (graph.linearize): every constant in one variable
