"""Instrument errors of the IMU's sensors beyond bias, bias random walk, white noise and z scale.

Applied per sample to the true interval means (``omega`` [rad/s] in the case frame b; ``f_a`` the
specific force at accelerometer ``a``'s own proof mass, ``F_a`` its full vector there), on top of
:mod:`sim.imu_model`'s errors (PSINS ``Kg``/``Ka`` style, ``K = I + dK``)::

    gyro    = omega + dKg omega + (a_z / 2) |omega_z| e_z + G f_triad  + b_g + b_gm + ...
    accel_a = f_a + dKa[a, :] . F_a + K2_a f_a^2                     + b_a + b_am + ...

- ``dKg``, ``dKa`` (3x3, ratio and rad): diagonal = scale-factor errors, off-diagonal = axis
  misalignment / non-orthogonality; row ``i`` is sensor ``i``, column ``j`` its sensitivity to the
  true component ``j``. ``dKg[0, 2]``, ``dKg[1, 2]`` make the x, y gyros sense the body z rate.
- ``a_z`` z-gyro scale asymmetry [ratio]: the z scale is ``K (1 + a_z/2)`` for a positive and
  ``K (1 - a_z/2)`` for a negative true z rate (applied to the sample's mean rate).
- ``K2`` accelerometer quadratic term [s^2/m] (datasheet ug/g^2), on the sample mean.
- ``G`` gyro g-sensitivity (3x3) [rad/s per m/s^2] (datasheet deg/h/g), driven by the true
  accelerometer triad ``f_triad`` (each axis at its own proof mass).
- ``b_gm``, ``b_am``: bias instability, a Gauss-Markov sum with the Allan floor asked
  (:mod:`sim.bias_instability`), per axis.
- Warm-up: biases that settle after power-on, ``b_w(t) = A exp(-t / tau_w)`` per axis (gyro
  ``A_g`` [rad/s], accelerometer ``A_a`` [m/s^2]), added as their exact mean over each sample's
  interval ``A tau_w (exp(-t_{k-1}/tau_w) - exp(-t_k/tau_w)) / dt``.
- Dither residual of a mechanically dithered ring-laser gyro: what stripping the dither leaves is
  a small angle oscillation ``a_i sin(2 pi f_d t + phi_i)`` per gyro axis (``phi_i = 2 pi i / 3``),
  seen by the increments as ``a_i (sin(2 pi f_d t_k + phi_i) - sin(2 pi f_d t_{k-1} + phi_i))
  / dt``. At the output rate ``f_s`` it aliases to ``|f_d - round(f_d / f_s) f_s|``; a few Hz
  puts its Allan bump at 0.1-1 s.
- Quantisation of the increments: the running integrals ``sum_k y_k dt`` of the final outputs are
  rounded to the angle [rad] / velocity [m/s] quantum and the outputs are their differences / dt,
  so the quantisation error of any sum of samples stays below one quantum (a ring-laser gyro's
  pulse counter).

Every term is off by default.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from northfinder.factors.units import ARCSEC, DPH, G0, PPM, UG
from northfinder.sim.bias_instability import DEFAULT_BAND_S

Mat3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
ZERO3: tuple[float, float, float] = (0.0, 0.0, 0.0)
ZERO33: Mat3 = (ZERO3, ZERO3, ZERO3)
#: K2 datasheet unit ug/g^2 -> s^2/m
UG_PER_G2: float = UG / G0**2
#: g-sensitivity datasheet unit deg/h/g -> rad/s per m/s^2
DPH_PER_G: float = DPH / G0
#: largest accepted scale / misalignment entry [ratio, rad]
MAX_MATRIX_ERROR: float = 0.05
#: default warm-up time constant [s] (15 min) and dither frequency [Hz] (only used with an
#: amplitude)
DEFAULT_WARMUP_S: float = 900.0
DEFAULT_DITHER_HZ: float = 402.3


def _mat3(name: str, v: Any) -> Mat3:
    a = np.asarray(v, dtype=float)
    if a.shape != (3, 3) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite 3x3 matrix, got {v!r}")
    return tuple(tuple(float(x) for x in row) for row in a)  # type: ignore[return-value]


def _axes(name: str, v: Any) -> tuple[float, float, float]:
    """A per-axis value: one number for all three axes or three numbers."""
    a = np.broadcast_to(np.asarray(v, dtype=float), (3,)) if np.ndim(v) == 0 else np.asarray(
        v, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be one or three finite numbers, got {v!r}")
    return float(a[0]), float(a[1]), float(a[2])


def _nonneg(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    return float(v)


def _matrix_from_datasheet(scale_ppm: Any, misalignment_arcsec: Any, name: str) -> np.ndarray:
    mis = np.asarray(misalignment_arcsec, dtype=float)
    if mis.shape != (3, 3) or np.any(np.diag(mis) != 0):
        raise ValueError(f"{name}_misalignment_arcsec must be a 3x3 matrix with a zero diagonal "
                         f"(scale factors go in {name}_scale_ppm), got {misalignment_arcsec!r}")
    return np.diag(_axes(f"{name}_scale_ppm", scale_ppm)) * PPM + mis * ARCSEC


@dataclass(frozen=True)
class SensorErrors:
    """Scale, misalignment, asymmetry, K2, g-sensitivity, bias instability, quantisation (SI).

    Parameters
    ----------
    gyro_matrix_error : array_like, shape (3, 3)
        ``dKg`` [ratio on the diagonal, rad off it].
    gyro_z_asymmetry : float
        z-gyro scale asymmetry ``(K+ - K-) / K`` [ratio].
    accel_matrix_error : array_like, shape (3, 3)
        ``dKa`` [ratio on the diagonal, rad off it].
    accel_k2 : array_like, shape (3,)
        Quadratic coefficients [s^2/m].
    gyro_g_sensitivity : array_like, shape (3, 3)
        ``G`` [rad/s per m/s^2].
    gyro_bias_instability, accel_bias_instability : array_like, shape (3,)
        Allan-deviation floors [rad/s], [m/s^2] (0: none).
    bias_instability_band_s : (float, float)
        Averaging-time band [s] of the flat floor.
    angle_quantum_rad, velocity_quantum_mps : float
        Increment quanta [rad], [m/s] (0: none).
    gyro_warmup, accel_warmup : array_like, shape (3,)
        Warm-up bias amplitudes at power-on [rad/s], [m/s^2] (0: none).
    warmup_time_s : float
        Warm-up time constant ``tau_w`` [s], > 0.
    gyro_dither_amplitude_rad : array_like, shape (3,)
        Dither residual angle amplitude per gyro axis [rad] (0: none).
    dither_frequency_hz : float
        Dither frequency ``f_d`` [Hz], > 0.
    """

    gyro_matrix_error: Mat3 = ZERO33
    gyro_z_asymmetry: float = 0.0
    accel_matrix_error: Mat3 = ZERO33
    accel_k2: tuple[float, float, float] = ZERO3
    gyro_g_sensitivity: Mat3 = ZERO33
    gyro_bias_instability: tuple[float, float, float] = ZERO3
    accel_bias_instability: tuple[float, float, float] = ZERO3
    bias_instability_band_s: tuple[float, float] = DEFAULT_BAND_S
    angle_quantum_rad: float = 0.0
    velocity_quantum_mps: float = 0.0
    gyro_warmup: tuple[float, float, float] = ZERO3
    accel_warmup: tuple[float, float, float] = ZERO3
    warmup_time_s: float = DEFAULT_WARMUP_S
    gyro_dither_amplitude_rad: tuple[float, float, float] = ZERO3
    dither_frequency_hz: float = DEFAULT_DITHER_HZ

    def __post_init__(self) -> None:
        for name in ("gyro_matrix_error", "accel_matrix_error", "gyro_g_sensitivity"):
            m = _mat3(name, getattr(self, name))
            if name != "gyro_g_sensitivity" and max(abs(x) for row in m for x in row) > MAX_MATRIX_ERROR:
                raise ValueError(f"{name} has an entry over {MAX_MATRIX_ERROR:g}: give ratios and "
                                 "radians (use from_datasheet for ppm / arcsec)")
            object.__setattr__(self, name, m)
        for name in ("accel_k2", "gyro_bias_instability", "accel_bias_instability",
                     "gyro_warmup", "accel_warmup", "gyro_dither_amplitude_rad"):
            object.__setattr__(self, name, _axes(name, getattr(self, name)))
        for name in ("warmup_time_s", "dither_frequency_hz"):
            v = _nonneg(name, getattr(self, name))
            if v == 0.0:
                raise ValueError(f"{name} must be > 0, got {v!r}")
            object.__setattr__(self, name, v)
        if max(abs(x) for x in self.gyro_dither_amplitude_rad) > MAX_MATRIX_ERROR:
            raise ValueError("gyro_dither_amplitude_rad is over 0.05 rad: give radians "
                             "(from_datasheet takes arcsec)")
        for name in ("gyro_bias_instability", "accel_bias_instability"):
            if min(getattr(self, name)) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        a = float(self.gyro_z_asymmetry)
        if not math.isfinite(a) or abs(a) > MAX_MATRIX_ERROR:
            raise ValueError(f"gyro_z_asymmetry must be a small ratio (<= {MAX_MATRIX_ERROR:g}), "
                             f"got {self.gyro_z_asymmetry!r}")
        object.__setattr__(self, "gyro_z_asymmetry", a)
        band = tuple(float(x) for x in self.bias_instability_band_s)
        if len(band) != 2 or not 0 < band[0] < band[1] / 10 or not math.isfinite(band[1]):
            raise ValueError(f"bias_instability_band_s must be (lo, hi) with 0 < 10 lo <= hi [s], "
                             f"got {self.bias_instability_band_s!r}")
        object.__setattr__(self, "bias_instability_band_s", band)
        for name in ("angle_quantum_rad", "velocity_quantum_mps"):
            object.__setattr__(self, name, _nonneg(name, getattr(self, name)))

    @classmethod
    def from_datasheet(cls, *, gyro_scale_ppm: Any = 0.0,
                       gyro_misalignment_arcsec: Any = ZERO33, gyro_z_asymmetry_ppm: float = 0.0,
                       accel_scale_ppm: Any = 0.0, accel_misalignment_arcsec: Any = ZERO33,
                       accel_k2_ug_per_g2: Any = 0.0, gyro_g_sensitivity_dph_per_g: Any = 0.0,
                       gyro_bias_instability_dph: Any = 0.0,
                       accel_bias_instability_ug: Any = 0.0,
                       bias_instability_band_s: tuple[float, float] = DEFAULT_BAND_S,
                       angle_quantum_arcsec: float = 0.0, velocity_quantum_mps: float = 0.0,
                       gyro_warmup_dph: Any = 0.0, accel_warmup_ug: Any = 0.0,
                       warmup_time_min: float = DEFAULT_WARMUP_S / 60.0,
                       gyro_dither_arcsec: Any = 0.0,
                       gyro_dither_frequency_hz: float = DEFAULT_DITHER_HZ
                       ) -> "SensorErrors":
        """Build from datasheet units.

        Scale factors [ppm] per axis (one number or three); misalignments [arcsec] as a 3x3
        matrix with a zero diagonal (``[0][2]``, ``[1][2]``: x, y gyro sensing the z rate);
        asymmetry [ppm]; K2 [ug/g^2] per axis; g-sensitivity [deg/h/g] as one number (the
        diagonal), three (diagonal) or a 3x3 matrix; bias instability [deg/h], [ug] per axis;
        angle quantum [arcsec]; velocity quantum [m/s]; warm-up amplitudes [deg/h], [ug] per
        axis and time constant [min]; dither residual amplitude [arcsec] per axis and
        frequency [Hz].
        """
        g = np.asarray(gyro_g_sensitivity_dph_per_g, dtype=float)
        G = g if g.shape == (3, 3) else np.diag(_axes("gyro_g_sensitivity_dph_per_g", g))
        return cls(
            gyro_matrix_error=_matrix_from_datasheet(gyro_scale_ppm, gyro_misalignment_arcsec,
                                                     "gyro"),
            gyro_z_asymmetry=_finite("gyro_z_asymmetry_ppm", gyro_z_asymmetry_ppm) * PPM,
            accel_matrix_error=_matrix_from_datasheet(accel_scale_ppm, accel_misalignment_arcsec,
                                                      "accel"),
            accel_k2=np.array(_axes("accel_k2_ug_per_g2", accel_k2_ug_per_g2)) * UG_PER_G2,
            gyro_g_sensitivity=G * DPH_PER_G,
            gyro_bias_instability=np.array(_axes("gyro_bias_instability_dph",
                                                 gyro_bias_instability_dph)) * DPH,
            accel_bias_instability=np.array(_axes("accel_bias_instability_ug",
                                                  accel_bias_instability_ug)) * UG,
            bias_instability_band_s=bias_instability_band_s,
            angle_quantum_rad=_nonneg("angle_quantum_arcsec", angle_quantum_arcsec) * ARCSEC,
            velocity_quantum_mps=velocity_quantum_mps,
            gyro_warmup=np.array(_axes("gyro_warmup_dph", gyro_warmup_dph)) * DPH,
            accel_warmup=np.array(_axes("accel_warmup_ug", accel_warmup_ug)) * UG,
            warmup_time_s=_finite("warmup_time_min", warmup_time_min) * 60.0,
            gyro_dither_amplitude_rad=np.array(_axes("gyro_dither_arcsec",
                                                     gyro_dither_arcsec)) * ARCSEC,
            dither_frequency_hz=_finite("gyro_dither_frequency_hz", gyro_dither_frequency_hz))

    # ----------------------------------------------------------------------------------------
    @property
    def is_off(self) -> bool:
        """True when every term is zero (the simulator then skips this model entirely)."""
        return self == SensorErrors(bias_instability_band_s=self.bias_instability_band_s,
                                    warmup_time_s=self.warmup_time_s,
                                    dither_frequency_hz=self.dither_frequency_hz)

    @property
    def needs_full_specific_force(self) -> bool:
        """True when an accelerometer senses a cross component (off-diagonal ``dKa``)."""
        m = np.array(self.accel_matrix_error)
        return bool(np.any(m - np.diag(np.diag(m)) != 0))

    def truth_dict(self) -> dict[str, Any]:
        """JSON-able truth, SI units (keys name the unit)."""
        return {
            "gyro_matrix_error": [list(r) for r in self.gyro_matrix_error],
            "gyro_z_asymmetry": self.gyro_z_asymmetry,
            "accel_matrix_error": [list(r) for r in self.accel_matrix_error],
            "accel_k2_s2pm": list(self.accel_k2),
            "gyro_g_sensitivity_radps_per_mps2": [list(r) for r in self.gyro_g_sensitivity],
            "gyro_bias_instability_radps": list(self.gyro_bias_instability),
            "accel_bias_instability_mps2": list(self.accel_bias_instability),
            "bias_instability_band_s": list(self.bias_instability_band_s),
            "angle_quantum_rad": self.angle_quantum_rad,
            "velocity_quantum_mps": self.velocity_quantum_mps,
            "gyro_warmup_radps": list(self.gyro_warmup),
            "accel_warmup_mps2": list(self.accel_warmup),
            "warmup_time_s": self.warmup_time_s,
            "gyro_dither_amplitude_rad": list(self.gyro_dither_amplitude_rad),
            "dither_frequency_hz": self.dither_frequency_hz,
        }


def _finite(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {v!r}")
    return float(v)


# --------------------------------------------------------------------------------------------
# the error terms as pure functions of the true interval means
# --------------------------------------------------------------------------------------------
def gyro_error(se: SensorErrors, omega_ib_b: np.ndarray, f_triad: np.ndarray) -> np.ndarray:
    """Deterministic gyro error ``dKg omega + (a_z/2)|omega_z| e_z + G f_triad``.

    Parameters
    ----------
    se : SensorErrors
    omega_ib_b : ndarray, shape (n, 3)
        True interval-mean rates [rad/s].
    f_triad : ndarray, shape (n, 3)
        True accelerometer readings, each at its own proof mass [m/s^2].

    Returns
    -------
    ndarray, shape (n, 3)
        Error to add [rad/s].
    """
    err = omega_ib_b @ np.array(se.gyro_matrix_error).T + f_triad @ np.array(
        se.gyro_g_sensitivity).T
    err[:, 2] += 0.5 * se.gyro_z_asymmetry * np.abs(omega_ib_b[:, 2])
    return err


def accel_error(se: SensorErrors, f_triad: np.ndarray, f_full: np.ndarray | None) -> np.ndarray:
    """Deterministic accelerometer error ``dKa[a, :] . F_a + K2_a f_a^2``.

    Parameters
    ----------
    se : SensorErrors
    f_triad : ndarray, shape (n, 3)
        True readings ``f_a`` (axis ``a`` at proof mass ``a``) [m/s^2].
    f_full : ndarray, shape (n, 3, 3), or None
        ``f_full[:, a, j]``: component ``j`` of the specific force at proof mass ``a`` [m/s^2];
        needed only when ``dKa`` has off-diagonal entries (None: diagonal ``dKa``).

    Returns
    -------
    ndarray, shape (n, 3)
        Error to add [m/s^2].
    """
    K = np.array(se.accel_matrix_error)
    if f_full is None:
        if se.needs_full_specific_force:
            raise ValueError("accel_error: an off-diagonal dKa needs f_full")
        err = f_triad * np.diag(K)
    else:
        err = np.einsum("aj,naj->na", K, f_full)
    return err + np.array(se.accel_k2) * f_triad**2


def warmup_means(amplitude: Any, tau_s: float, t: np.ndarray, dt: float) -> np.ndarray:
    """Mean of ``A exp(-t / tau)`` over each interval ``(t_k - dt, t_k]``, shape (n, 3).

    Parameters
    ----------
    amplitude : array_like, shape (3,)
        ``A`` per axis (any unit u).
    tau_s : float
        Time constant [s].
    t : ndarray, shape (n,)
        Interval ends [s].
    dt : float
        Interval [s].
    """
    e = np.exp(-np.asarray(t, float) / tau_s)
    return np.outer(e * (math.exp(dt / tau_s) - 1.0) * tau_s / dt, np.asarray(amplitude, float))


def dither_means(amplitude_rad: Any, freq_hz: float, t: np.ndarray, dt: float) -> np.ndarray:
    """Mean rate over each interval ``(t_k - dt, t_k]`` of the angles ``a_i sin(2 pi f t +
    2 pi i / 3)`` [rad/s], shape (n, 3)."""
    ph = 2.0 * math.pi * np.arange(3) / 3.0
    w = 2.0 * math.pi * freq_hz
    tt = np.asarray(t, float)[:, None]
    return np.asarray(amplitude_rad, float) * (np.sin(w * tt + ph) - np.sin(w * (tt - dt) + ph)
                                                ) / dt
