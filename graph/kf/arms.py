"""Inner/outer lever arms of the accelerometers: paper eq. 20 with the tangential term.

Accelerometer ``a`` with sensitive axis ``u_a`` and proof mass at ``rho_a_b`` reads, besides the
specific force at the table-axis point,

    f_a += u_a . ( omega x (omega x rho_a) + domega/dt x rho_a ) = (K rho_a)_a,
    K = [omega]x^2 + [domega/dt]x,

the paper's compensation ``a0 = ap - omega x (omega x r)`` (eq. 20) with the ``domega/dt x r``
term for an outer arm. Arms per conventions::

    rho_x_b = [r1 + d_x, d_y, 0],  rho_y_b = [d_x, r2 + d_y, 0],  rho_z_b = [d_x, d_y, 0]

so the arm effect is linear in ``p = [r1, r2, d_x, d_y]``: ``f_arm = A(t) p`` with ``A`` (3 x 4)
from :func:`northfinder.factors.lever_arm.arm_regressor` (the factor graph's, the same math)::

    A = [[K00, 0,   K00, K01],
         [0,   K11, K10, K11],
         [0,   0,   K20, K21]]

``domega/dt`` is a zero-phase Savitzky-Golay derivative of the gyro.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from northfinder.factors.lever_arm import arm_regressor as arm_regressor  # re-exported
from northfinder.factors.units import MM


@dataclass(frozen=True)
class ArmSpec:
    """Arms given to the filter.

    Parameters
    ----------
    p_m : ndarray, shape (4,)
        ``[r1, r2, d_x, d_y]`` [m].
    sigma_m : ndarray, shape (4,)
        1-sigma of ``p_m`` [m] (used as the prior of the augmented filter).
    gyro_z_scale : float
        z-gyro scale factor error [ratio]; the gyro is divided by ``1 + s`` on z.
    source : str
        ``none``, ``mm`` or ``calibration``.
    """

    p_m: np.ndarray = field(default_factory=lambda: np.zeros(4))
    sigma_m: np.ndarray = field(default_factory=lambda: np.zeros(4))
    gyro_z_scale: float = 0.0
    source: str = "none"

    def __post_init__(self) -> None:
        p = np.asarray(self.p_m, dtype=float).reshape(-1)
        s = np.asarray(self.sigma_m, dtype=float).reshape(-1)
        if p.shape != (4,) or s.shape != (4,):
            raise ValueError("arms need 4 values [r1, r2, d_x, d_y] and 4 sigmas")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(s)) and np.all(s >= 0)):
            raise ValueError("arms and their sigmas must be finite (sigmas >= 0)")
        if np.max(np.abs(p)) > 1.0:
            raise ValueError(f"arms over 1 m are not plausible: {p.tolist()} m")
        if not math.isfinite(self.gyro_z_scale) or abs(self.gyro_z_scale) > 0.1:
            raise ValueError(f"gyro z scale error {self.gyro_z_scale!r} is not plausible")
        object.__setattr__(self, "p_m", p)
        object.__setattr__(self, "sigma_m", s)

    @property
    def is_zero(self) -> bool:
        """True when no arm is given."""
        return bool(np.all(self.p_m == 0.0))


@runtime_checkable
class _CalibrationLike(Protocol):
    """What :func:`parse_arms` reads from an ``ArmCalibration`` (duck-typed)."""

    r1_m: float
    r2_m: float
    outer_arm_m: np.ndarray


def parse_arms(arms: object) -> ArmSpec:
    """Turn the ``arms`` argument of :func:`run_kf` into an :class:`ArmSpec`.

    Accepts ``'none'``/None, an ``ArmCalibration`` (duck-typed: ``r1_m``, ``r2_m``,
    ``outer_arm_m``, ``gyro_z_scale``, ``sigmas``), a tuple ``(r1, r2)`` or ``(r1, r2, d_x, d_y)``
    in metres, or an :class:`ArmSpec`.
    """
    if arms is None or (isinstance(arms, str) and arms.lower() == "none"):
        return ArmSpec()
    if isinstance(arms, ArmSpec):
        return arms
    if isinstance(arms, str):
        raise ValueError(f"arms must be 'none', a calibration or a tuple of metres, got {arms!r}")
    if isinstance(arms, _CalibrationLike):
        d = np.asarray(arms.outer_arm_m, dtype=float).reshape(-1)
        sig = np.asarray(getattr(arms, "sigmas", np.zeros(5)), dtype=float).reshape(-1)
        return ArmSpec(np.array([arms.r1_m, arms.r2_m, d[0], d[1]]), sig[:4],
                       float(getattr(arms, "gyro_z_scale", 0.0)), "calibration")
    if not isinstance(arms, Iterable):
        raise ValueError(f"cannot read arms from {arms!r}")
    try:
        vals = [float(v) for v in arms]
    except (TypeError, ValueError):
        raise ValueError(f"cannot read arms from {arms!r}") from None
    if len(vals) == 2:
        vals += [0.0, 0.0]
    if len(vals) != 4:
        raise ValueError("arms tuple needs (r1, r2) or (r1, r2, d_x, d_y) in m, "
                         f"got {len(vals)} values")
    return ArmSpec(np.array(vals), np.zeros(4), 0.0, "tuple")


def parse_arms_mm(text: str) -> ArmSpec:
    """``"R1_MM,R2_MM"`` or ``"R1_MM,R2_MM,DX_MM,DY_MM"`` (millimetres; outer arm 0 when not
    given) -> :class:`ArmSpec`."""
    parts = [s.strip() for s in text.split(",")]
    if len(parts) not in (2, 4):
        raise ValueError("--arms expects none, a calibration file, R1_MM,R2_MM or "
                         f"R1_MM,R2_MM,DX_MM,DY_MM; got {text!r}")
    try:
        vals = [float(s) for s in parts]
    except ValueError:
        raise ValueError(f"--arms values must be numbers in mm, got {text!r}") from None
    if not all(np.isfinite(vals)) or max(abs(v) for v in vals) > 1000.0:
        raise ValueError(f"--arms values must be finite and at most 1000 mm, got {text!r}")
    vals += [0.0] * (4 - len(vals))
    return ArmSpec(np.array(vals) * MM, np.zeros(4), 0.0, "mm")


def angular_acceleration(t: np.ndarray, omega_ib_b: np.ndarray,
                         window_s: float = 0.05) -> np.ndarray:
    """Zero-phase low-pass derivative of the gyro, shape (N, 3) [rad/s^2].

    Savitzky-Golay (quadratic) over ``window_s``; for interval-mean samples it is the mean of
    ``domega/dt`` over each sample interval.
    """
    n = len(t)
    if n < 5:
        return np.zeros_like(omega_ib_b)
    dt = float(np.median(np.diff(t)))
    w = max(5, int(round(window_s / dt)) | 1)
    w = min(w, n if n % 2 else n - 1)
    return _savgol_derivative(np.asarray(omega_ib_b, dtype=float), w, dt)


def _savgol_derivative(x: np.ndarray, w: int, dt: float) -> np.ndarray:
    """``scipy.signal.savgol_filter(x, w, 2, deriv=1, delta=dt, axis=0, mode="interp")`` in
    numpy (the same numbers to round-off, without the slow ``import scipy.signal``).

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Samples (N >= w).
    w : int
        Odd window length [samples].
    dt : float
        Sample spacing [s].

    Returns
    -------
    ndarray, shape (N, 3)
        The derivative [unit of x / s]: inside, the quadratic least-squares fit's slope at the
        window centre (= the linear fit's slope, ``sum_i i x_i / sum_i i^2``); the first and
        last ``w // 2`` samples take the slope of a quadratic fitted to the first / last ``w``.
    """
    h = w // 2
    i = np.arange(-h, h + 1, dtype=float)
    c = i / (np.sum(i * i) * dt)
    out = np.empty_like(x)
    # sliding dot product with the (antisymmetric) weights, all axes at once
    win = np.lib.stride_tricks.sliding_window_view(x, w, axis=0)      # (N - w + 1, 3, w)
    out[h:len(x) - h] = win @ c
    pos = np.arange(w, dtype=float)
    for sl, k in ((slice(0, w), np.arange(h)), (slice(len(x) - w, len(x)), np.arange(h + 1, w))):
        a2, a1, _ = np.polyfit(pos, x[sl], 2)                          # each (3,)
        out[sl][k] = (2.0 * a2[None, :] * pos[k, None] + a1[None, :]) / dt
    return out
