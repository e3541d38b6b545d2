"""The batch's lever shift: the accelerometer blocks' lever terms moved to the current gyro
estimate without re-linearising (factors.lever_shift)::

    R_u^T (c(d) - c_0) = -B [d_j (p, 1)]_j,   d = theta - theta_lin,

``theta = [s]`` (basic) or ``[s, m_x, m_y, a]`` (extended), ``p`` the current arms. The lever
terms ``K rho`` use the linearisation point's rates, so a z scale off by ``ds`` there shifts the
arms by about ``2 ds rho``; the shift corrects that without a new preintegration and
compression of the whole log.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from northfinder.factors.lever_shift import BASIC_PARAMS, EXTENDED_PARAMS, compressed_shift
from northfinder.graph.factor_rows import FactorStack

#: z scale (and z-scale asymmetry) change [1] above which the blocks' lever terms are shifted
#: again (keeps r1 within 1e-3 sigma of the fixed point)
SHIFT_SCALE = 3e-7
#: x / y gyro z-sensitivity change [rad] above which they are shifted again (1e-3 sigma of
#: accel_bias_z)
SHIFT_MISALIGN = 7e-7
#: most shifts per linearisation: one may follow every accepted LM step (a cheap forward
#: substitution); the cap only stops a shift that never settles
MAX_SHIFTS = 50


class LeverShift:
    """The lever shift of one built stack ``stack0`` (its ``acc.B`` moments and data ``c_0``)."""

    def __init__(self, stack: FactorStack) -> None:
        if stack.acc.B is None:
            raise ValueError("the stack was built without lever moments")
        self.stack0 = stack
        self.extended = stack.extended
        self.applied = np.zeros(len(EXTENDED_PARAMS if stack.extended else BASIC_PARAMS))
        self.count = 0   #: shifts applied

    def delta(self, s_z: float, x: np.ndarray | None) -> np.ndarray:
        """``d = theta - theta_lin`` (J,) of the estimate's z scale ``s_z`` (and, extended,
        ``x = [m_x, m_y, a]``)."""
        ds = float(s_z) - self.stack0.s_lin
        if not self.extended:
            return np.array([ds])
        x_lin = self.stack0.x_lin if self.stack0.x_lin is not None else np.zeros(3)
        return np.concatenate([[ds], np.asarray(x, dtype=float) - x_lin])

    def due(self, d: np.ndarray) -> bool:
        """The lever terms lag ``d`` by more than :data:`SHIFT_SCALE` /
        :data:`SHIFT_MISALIGN`."""
        lag = np.abs(np.asarray(d, dtype=float) - self.applied)
        if float(lag[0]) > SHIFT_SCALE:
            return True
        return bool(self.extended and (float(max(lag[1], lag[2])) > SHIFT_MISALIGN
                                       or float(lag[3]) > SHIFT_SCALE))

    def shifted(self, d: np.ndarray, p: np.ndarray) -> FactorStack:
        """The stack with its blocks' lever terms at ``theta_lin + d`` and the arms ``p``
        (4,) [m]; remembers ``d`` as applied."""
        acc0 = self.stack0.acc
        assert acc0.B is not None       # checked in __init__
        dc = compressed_shift(acc0.B, acc0.R_u, d, p)
        self.applied = np.asarray(d, dtype=float).copy()
        self.count += 1
        acc = dataclasses.replace(acc0, c=acc0.c + dc)
        return dataclasses.replace(self.stack0, acc=acc)


__all__ = ["LeverShift", "SHIFT_SCALE", "SHIFT_MISALIGN", "MAX_SHIFTS"]
