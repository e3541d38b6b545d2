"""THE table of estimated parameters: name (JSON / ``observable`` key), place in the parameter
vector, SI unit, display unit with its conversion constant, and a human label.

Every estimator reports the same 14-vector, in this order::

    x = [heading, pitch, roll,  gyro_bias_x..z,  accel_bias_x..z,  r1, r2, outer_arm_x, outer_arm_y,
         gyro_z_scale]

Inside an estimator the three attitude entries are the tangent ``delta`` of the reported attitude
(``C Exp(delta)``, conventions); :func:`reported_covariance` maps them to heading, pitch and roll.
Every covariance or information matrix of the core is (14, 14) in this order.

The factor graph's extended instrument model (``ModelOptions(instrument_model="extended")``)
estimates ten more, appended in this order (:data:`EXTENDED_PARAMETERS`, 24 entries)::

    x_ext = [x,  mount_tilt_x, mount_tilt_y,  gyro_xy_z_sensitivity_x, _y,  gyro_z_scale_asymmetry,
             encoder_harmonic_cos1, _sin1, _cos2, _sin2,  encoder_latency]

(definitions: factors.mount, factors.preintegration, factors.encoder_factor); the batch reports
the ten under ``extra["instrument"]``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from northfinder.factors.units import ARCSEC, DPH, MM, MS, PPM, UG


@dataclass(frozen=True)
class Parameter:
    """One estimated parameter.

    Attributes
    ----------
    name : str
        Key in ``observable`` and in the covariance's ``names``.
    index : int
        Position in the parameter vector.
    si_unit : str
        Unit inside the code.
    display_unit : str
        Unit in tables and plots.
    per_display : float
        SI value of one display unit (a factors.units constant): ``display = si / per_display``.
    label : str
        Human label for tables.
    group : str
        Quantity it belongs to (``attitude``, ``gyro_bias``, ``accel_bias``, ``arms``,
        ``gyro_z_scale``; extended model: ``mount_tilt``, ``gyro_z_sensitivity``,
        ``gyro_z_asymmetry``, ``encoder_harmonics``, ``encoder_latency``).
    """

    name: str
    index: int
    si_unit: str
    display_unit: str
    per_display: float
    label: str
    group: str

    def to_display(self, value_si: float) -> float:
        """``value_si`` in :attr:`display_unit`."""
        return float(value_si) / self.per_display


_ROWS: tuple[tuple[str, str, str, float, str, str], ...] = (
    ("heading", "rad", "arcsec", ARCSEC, "heading", "attitude"),
    ("pitch", "rad", "arcsec", ARCSEC, "pitch", "attitude"),
    ("roll", "rad", "arcsec", ARCSEC, "roll", "attitude"),
    ("gyro_bias_x", "rad/s", "deg/h", DPH, "gyro bias x", "gyro_bias"),
    ("gyro_bias_y", "rad/s", "deg/h", DPH, "gyro bias y", "gyro_bias"),
    ("gyro_bias_z", "rad/s", "deg/h", DPH, "gyro bias z", "gyro_bias"),
    ("accel_bias_x", "m/s^2", "ug", UG, "accel bias x", "accel_bias"),
    ("accel_bias_y", "m/s^2", "ug", UG, "accel bias y", "accel_bias"),
    ("accel_bias_z", "m/s^2", "ug", UG, "accel bias z", "accel_bias"),
    ("r1", "m", "mm", MM, "r1", "arms"),
    ("r2", "m", "mm", MM, "r2", "arms"),
    ("outer_arm_x", "m", "mm", MM, "outer arm dx", "arms"),
    ("outer_arm_y", "m", "mm", MM, "outer arm dy", "arms"),
    ("gyro_z_scale", "1", "ppm", PPM, "z-gyro scale", "gyro_z_scale"),
)

_INSTRUMENT_ROWS: tuple[tuple[str, str, str, float, str, str], ...] = (
    ("mount_tilt_x", "rad", "arcsec", ARCSEC, "mount tilt x", "mount_tilt"),
    ("mount_tilt_y", "rad", "arcsec", ARCSEC, "mount tilt y", "mount_tilt"),
    ("gyro_xy_z_sensitivity_x", "1", "arcsec", ARCSEC, "x gyro z-sensitivity",
     "gyro_z_sensitivity"),
    ("gyro_xy_z_sensitivity_y", "1", "arcsec", ARCSEC, "y gyro z-sensitivity",
     "gyro_z_sensitivity"),
    ("gyro_z_scale_asymmetry", "1", "ppm", PPM, "z-gyro scale asymmetry", "gyro_z_asymmetry"),
    ("encoder_harmonic_cos1", "rad", "arcsec", ARCSEC, "encoder 1st harmonic cos",
     "encoder_harmonics"),
    ("encoder_harmonic_sin1", "rad", "arcsec", ARCSEC, "encoder 1st harmonic sin",
     "encoder_harmonics"),
    ("encoder_harmonic_cos2", "rad", "arcsec", ARCSEC, "encoder 2nd harmonic cos",
     "encoder_harmonics"),
    ("encoder_harmonic_sin2", "rad", "arcsec", ARCSEC, "encoder 2nd harmonic sin",
     "encoder_harmonics"),
    ("encoder_latency", "s", "ms", MS, "encoder latency", "encoder_latency"),
)

#: every parameter, in vector order
PARAMETERS: tuple[Parameter, ...] = tuple(Parameter(n, i, si, disp, per, label, group)
                                          for i, (n, si, disp, per, label, group)
                                          in enumerate(_ROWS))
#: the extended instrument model's parameters (indices 14..18 of the extended vector)
INSTRUMENT_PARAMETERS: tuple[Parameter, ...] = tuple(
    Parameter(n, len(_ROWS) + i, si, disp, per, label, group)
    for i, (n, si, disp, per, label, group) in enumerate(_INSTRUMENT_ROWS))
#: the extended vector's parameters, in order
EXTENDED_PARAMETERS: tuple[Parameter, ...] = PARAMETERS + INSTRUMENT_PARAMETERS
#: parameter names in vector order
NAMES: tuple[str, ...] = tuple(p.name for p in PARAMETERS)
#: length of the parameter vector
N_PARAMS: int = len(PARAMETERS)
BY_NAME: dict[str, Parameter] = {p.name: p for p in PARAMETERS}
#: names of the extended model's extra parameters
INSTRUMENT_NAMES: tuple[str, ...] = tuple(p.name for p in INSTRUMENT_PARAMETERS)
#: length of the extended vector
N_EXTENDED: int = len(EXTENDED_PARAMETERS)
EXTENDED_BY_NAME: dict[str, Parameter] = {p.name: p for p in EXTENDED_PARAMETERS}

#: slices of the parameter vector
ATTITUDE = slice(0, 3)
GYRO_BIAS = slice(3, 6)
ACCEL_BIAS = slice(6, 9)
ARMS = slice(9, 13)           #: [r1, r2, d_x, d_y]
GYRO_Z_SCALE = slice(13, 14)
#: the calibrated subset ``[r1, r2, d_x, d_y, s_z]`` (a calibration file's vector)
CALIBRATED = slice(9, 14)
CALIBRATED_NAMES: tuple[str, ...] = NAMES[CALIBRATED]
ARM_NAMES: tuple[str, ...] = NAMES[ARMS]
#: slices of the extended vector's extra entries
MOUNT_TILT = slice(14, 16)
GYRO_XY_Z_SENSITIVITY = slice(16, 18)
GYRO_Z_SCALE_ASYMMETRY = slice(18, 19)
#: the extended gyro terms ``[m_x, m_y, a]`` (one graph key, graph.keys.X)
GYRO_EXTRA = slice(16, 19)
#: the encoder errors ``[c1, s1, c2, s2, tau]`` (one graph key, graph.keys.E)
ENCODER_ERRORS = slice(19, 24)
INSTRUMENT = slice(14, 24)


def table(n: int) -> tuple[Parameter, ...]:
    """The parameters of a vector of length ``n``: 14 (basic) or 24 (extended model)."""
    if n == N_PARAMS:
        return PARAMETERS
    if n == N_EXTENDED:
        return EXTENDED_PARAMETERS
    raise ValueError(f"a parameter vector has {N_PARAMS} or {N_EXTENDED} entries, not {n}")

#: the quantities and their slices, in vector order
GROUPS: dict[str, slice] = {"attitude": ATTITUDE, "gyro_bias": GYRO_BIAS,
                            "accel_bias": ACCEL_BIAS, "arms": ARMS, "gyro_z_scale": GYRO_Z_SCALE}


def index(name: str) -> int:
    """Position of parameter ``name`` in the vector; KeyError names the known ones."""
    try:
        return BY_NAME[name].index
    except KeyError:
        raise KeyError(f"unknown parameter {name!r}; known: {', '.join(NAMES)}") from None


def reported_covariance(euler_jacobian: np.ndarray, P_state: np.ndarray) -> np.ndarray:
    """Covariance (n, n) of the reported vector from the state covariance (n, n) whose
    attitude block is the tangent ``delta``: ``J P J^T`` with ``J = diag(d(hpr)/d delta, I)``.

    Parameters
    ----------
    euler_jacobian : ndarray, shape (3, 3)
        ``d(heading, pitch, roll) / d delta`` [rad/rad].
    P_state : ndarray, shape (n, n)
        Covariance in the table's order (n = 14, or 24 extended), attitude as the tangent [SI].
    """
    J = np.eye(len(P_state))
    J[ATTITUDE, ATTITUDE] = euler_jacobian
    P = J @ P_state @ J.T
    return 0.5 * (P + P.T)


__all__ = [
    "ACCEL_BIAS",
    "ARMS",
    "ARM_NAMES",
    "ATTITUDE",
    "BY_NAME",
    "ENCODER_ERRORS",
    "EXTENDED_BY_NAME",
    "EXTENDED_PARAMETERS",
    "GYRO_EXTRA",
    "GYRO_XY_Z_SENSITIVITY",
    "GYRO_Z_SCALE_ASYMMETRY",
    "INSTRUMENT",
    "INSTRUMENT_NAMES",
    "INSTRUMENT_PARAMETERS",
    "MOUNT_TILT",
    "N_EXTENDED",
    "table",
    "CALIBRATED",
    "CALIBRATED_NAMES",
    "GROUPS",
    "GYRO_BIAS",
    "GYRO_Z_SCALE",
    "NAMES",
    "N_PARAMS",
    "PARAMETERS",
    "Parameter",
    "index",
    "reported_covariance",
]
