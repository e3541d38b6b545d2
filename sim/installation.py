"""Installation errors of the IMU on the turntable: the rigid-body chain and the encoder.

The chain from the earth to the IMU case (each factor a rigid rotation, see conventions)::

    C_eb(t) = C_en C_nt0 D(t) W(theta) Rz(theta) C_rb

- ``C_nt0``: the base attitude at ``t = 0`` (heading, pitch, roll of the scenario).
- ``D(t) = Rx(dx(t)) Ry(dy(t))``: slow tilt drift of the base (building, pier), about the base x
  and y axes, ``d(t) = rate t + amplitude sin(2 pi t / period) + settle (1 - exp(-t / tau_s))``
  per axis [rad]; right-handed signs. The settling term is a pier or table that creeps towards
  its rest after set-up (0.1-0.5 deg over tens of minutes on real benches), the sinusoid a
  thermal cycle; with an onset ``t_0`` the settling starts then (``t - t_0`` for ``t`` and
  nothing before: a bump, a load put on the bench mid-run). Its exact rates and accelerations go into the rigid-body chain, so the
  accelerometers see the tilt and the gyros its rate, from the same motion.
- ``W(theta) = Rx(eps cos(theta + phi)) Ry(eps sin(theta + phi))``: the rotor axis wobble
  (bearing runout, first harmonic: the axis cones once per table turn); set by the scenario's
  ``wobble_rad`` / ``wobble_phase_rad``.
- ``Rz(theta)``: the table angle.
- ``C_rb = Rz(azimuth) Rx(tilt_x) Ry(tilt_y)``: the IMU's mounting on the rotor. The tilt puts the
  case z axis off the rotation axis (a stationary tilt ``tilt_x`` reads ``f_y = g sin(tilt_x)``);
  the azimuth turns the case about the rotor axis, so the IMU's heading is
  ``heading - theta - azimuth``. The case origin (from which ``rho_a_b`` is measured) stays on the
  table axis.

The encoder reads the rotor angle, not the case: a reading stamped ``t`` is::

    theta_enc(t) = theta(t - latency) + sum_k A_k sin(k theta(t - latency) + phi_k),  k = 1, 2

then the encoder's white noise and its quantisation (counts per revolution) of
:class:`sim.scenario.EncoderModel`. A positive latency means the encoder stamps its angle late.
All terms are off by default.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from northfinder.factors.attitude import Rx, Ry, Rz
from northfinder.factors.units import ARCSEC, DEG

#: arcsec/h -> rad/s
ARCSEC_PER_H: float = ARCSEC / 3600.0
#: millisecond -> s
MS: float = 1e-3
#: largest accepted mount tilt or base tilt excursion [rad] (the models are for small errors)
MAX_TILT_RAD: float = 1.0 * DEG
#: largest accepted encoder latency [s]
MAX_LATENCY_S: float = 1.0


def _pair(name: str, v: Any) -> tuple[float, float]:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 2 finite numbers, got {v!r}")
    return float(a[0]), float(a[1])


def _finite(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class Installation:
    """Mounting, base drift and encoder errors (SI units, radians).

    Parameters
    ----------
    mount_tilt_rad : (float, float)
        Tilts of the case on the rotor about rotor x, then y [rad].
    mount_azimuth_rad : float
        Rotation of the case about the rotor axis [rad].
    encoder_harmonics_rad : (float, float)
        Amplitudes ``A_1, A_2`` of the encoder's 1st and 2nd harmonic error [rad].
    encoder_harmonic_phases_rad : (float, float)
        Phases ``phi_1, phi_2`` [rad].
    encoder_latency_s : float
        Delay of the encoder's angle behind its stamp [s] (negative: ahead).
    base_tilt_rate_radps : (float, float)
        Linear base tilt rates about base x, y [rad/s].
    base_tilt_amplitude_rad : (float, float)
        Sinusoidal base tilt amplitudes about base x, y [rad].
    base_tilt_period_s : float
        Period of the sinusoidal tilt [s].
    base_settle_rad : (float, float)
        Final tilt of the exponential settling about base x, y [rad].
    base_settle_time_s : float
        Settling time constant ``tau_s`` [s], > 0.
    base_settle_start_s : float
        Onset ``t_0`` of the settling [s], >= 0 (0: from the start of the log).
    """

    mount_tilt_rad: tuple[float, float] = (0.0, 0.0)
    mount_azimuth_rad: float = 0.0
    encoder_harmonics_rad: tuple[float, float] = (0.0, 0.0)
    encoder_harmonic_phases_rad: tuple[float, float] = (0.0, 0.0)
    encoder_latency_s: float = 0.0
    base_tilt_rate_radps: tuple[float, float] = (0.0, 0.0)
    base_tilt_amplitude_rad: tuple[float, float] = (0.0, 0.0)
    base_tilt_period_s: float = 86400.0
    base_settle_rad: tuple[float, float] = (0.0, 0.0)
    base_settle_time_s: float = 1200.0
    base_settle_start_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("mount_tilt_rad", "encoder_harmonics_rad", "encoder_harmonic_phases_rad",
                     "base_tilt_rate_radps", "base_tilt_amplitude_rad", "base_settle_rad"):
            object.__setattr__(self, name, _pair(name, getattr(self, name)))
        for name in ("mount_azimuth_rad", "encoder_latency_s", "base_tilt_period_s",
                     "base_settle_time_s", "base_settle_start_s"):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))
        for name in ("mount_tilt_rad", "base_tilt_amplitude_rad", "base_settle_rad"):
            if max(abs(x) for x in getattr(self, name)) > MAX_TILT_RAD:
                raise ValueError(f"{name} {getattr(self, name)!r} is over {MAX_TILT_RAD:.4g} rad "
                                 "(1 deg): give radians (from_datasheet takes arcsec)")
        if max(abs(x) for x in self.encoder_harmonics_rad) > MAX_TILT_RAD:
            raise ValueError("encoder_harmonics_rad is over 1 deg: give radians")
        if abs(self.encoder_latency_s) > MAX_LATENCY_S:
            raise ValueError(f"encoder_latency_s {self.encoder_latency_s:g} s is over "
                             f"{MAX_LATENCY_S:g} s: give seconds")
        if self.base_tilt_period_s <= 0:
            raise ValueError(f"base_tilt_period_s must be > 0, got {self.base_tilt_period_s:g}")
        if self.base_settle_time_s <= 0:
            raise ValueError(f"base_settle_time_s must be > 0, got {self.base_settle_time_s:g}")
        if self.base_settle_start_s < 0:
            raise ValueError(f"base_settle_start_s must be >= 0, got {self.base_settle_start_s:g}")

    @classmethod
    def from_datasheet(cls, *, mount_tilt_arcsec: Any = (0.0, 0.0),
                       mount_azimuth_deg: float = 0.0, encoder_harmonics_arcsec: Any = (0.0, 0.0),
                       encoder_harmonic_phases_deg: Any = (0.0, 0.0),
                       encoder_latency_ms: float = 0.0,
                       base_tilt_rate_arcsec_per_h: Any = (0.0, 0.0),
                       base_tilt_amplitude_arcsec: Any = (0.0, 0.0),
                       base_tilt_period_h: float = 24.0, base_settle_arcsec: Any = (0.0, 0.0),
                       base_settle_time_min: float = 20.0,
                       base_settle_start_min: float = 0.0) -> "Installation":
        """Build from installation-sheet units: arcsec, deg, ms, arcsec/h, h, min."""
        return cls(
            mount_tilt_rad=tuple(np.array(_pair("mount_tilt_arcsec", mount_tilt_arcsec)) * ARCSEC),
            mount_azimuth_rad=_finite("mount_azimuth_deg", mount_azimuth_deg) * DEG,
            encoder_harmonics_rad=tuple(np.array(_pair("encoder_harmonics_arcsec",
                                                       encoder_harmonics_arcsec)) * ARCSEC),
            encoder_harmonic_phases_rad=tuple(np.array(_pair("encoder_harmonic_phases_deg",
                                                             encoder_harmonic_phases_deg)) * DEG),
            encoder_latency_s=_finite("encoder_latency_ms", encoder_latency_ms) * MS,
            base_tilt_rate_radps=tuple(np.array(_pair("base_tilt_rate_arcsec_per_h",
                                                      base_tilt_rate_arcsec_per_h))
                                       * ARCSEC_PER_H),
            base_tilt_amplitude_rad=tuple(np.array(_pair("base_tilt_amplitude_arcsec",
                                                         base_tilt_amplitude_arcsec)) * ARCSEC),
            base_tilt_period_s=_finite("base_tilt_period_h", base_tilt_period_h) * 3600.0,
            base_settle_rad=tuple(np.array(_pair("base_settle_arcsec", base_settle_arcsec))
                                  * ARCSEC),
            base_settle_time_s=_finite("base_settle_time_min", base_settle_time_min) * 60.0,
            base_settle_start_s=_finite("base_settle_start_min", base_settle_start_min) * 60.0)

    # ----------------------------------------------------------------------------------------
    @property
    def has_mount(self) -> bool:
        """True when the case is not exactly the rotor frame."""
        return self.mount_tilt_rad != (0.0, 0.0) or self.mount_azimuth_rad != 0.0

    @property
    def has_base_drift(self) -> bool:
        """True when the base tilts during the log."""
        return (self.base_tilt_rate_radps != (0.0, 0.0)
                or self.base_tilt_amplitude_rad != (0.0, 0.0) or self.base_settle_rad != (0.0, 0.0))

    @property
    def has_encoder_errors(self) -> bool:
        """True when the encoder reading has harmonic errors or latency."""
        return self.encoder_harmonics_rad != (0.0, 0.0) or self.encoder_latency_s != 0.0

    @property
    def is_off(self) -> bool:
        """True when the installation is perfect."""
        return not (self.has_mount or self.has_base_drift or self.has_encoder_errors)

    @property
    def C_rb(self) -> np.ndarray:
        """Mounting rotation case -> rotor, shape (3, 3)."""
        tx, ty = self.mount_tilt_rad
        return Rz(self.mount_azimuth_rad) @ Rx(tx) @ Ry(ty)

    def base_tilt(self, t: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]:
        """Base tilt angles about x and y with their first two time derivatives.

        Parameters
        ----------
        t : ndarray
            Times [s].

        Returns
        -------
        ((d_x, dd_x, ddd_x), (d_y, dd_y, ddd_y)) : ndarrays of the shape of ``t``
            Angle [rad], rate [rad/s], acceleration [rad/s^2] about each base axis.
        """
        W = 2.0 * math.pi / self.base_tilt_period_s
        s, c = np.sin(W * t), np.cos(W * t)
        ts = self.base_settle_time_s
        since = np.asarray(t, float) - self.base_settle_start_s
        on = since >= 0.0
        e = np.where(on, np.exp(-np.maximum(since, 0.0) / ts), 0.0)
        settled = np.where(on, 1.0 - e, 0.0)
        out = []
        for r, A, S in zip(self.base_tilt_rate_radps, self.base_tilt_amplitude_rad,
                           self.base_settle_rad, strict=True):
            out.append((r * t + A * s + S * settled, r + A * W * c + (S / ts) * e,
                        -A * W * W * s - (S / ts**2) * e))
        return tuple(out)

    def encoder_reading(self, theta_of_t: Any, t: np.ndarray) -> np.ndarray:
        """Encoder angle before noise and quantisation at stamps ``t`` [s], shape of ``t`` [rad].

        ``theta_of_t`` maps times [s] to the true rotor angle [rad].
        """
        th = theta_of_t(t - self.encoder_latency_s)
        out = th
        for k, (A, ph) in enumerate(zip(self.encoder_harmonics_rad,
                                        self.encoder_harmonic_phases_rad), start=1):
            if A != 0.0:
                out = out + A * np.sin(k * th + ph)
        return out

    def truth_dict(self) -> dict[str, Any]:
        """JSON-able truth, SI units (keys name the unit)."""
        return {
            "mount_tilt_rad": list(self.mount_tilt_rad),
            "mount_azimuth_rad": self.mount_azimuth_rad,
            "encoder_harmonics_rad": list(self.encoder_harmonics_rad),
            "encoder_harmonic_phases_rad": list(self.encoder_harmonic_phases_rad),
            "encoder_latency_s": self.encoder_latency_s,
            "base_tilt_rate_radps": list(self.base_tilt_rate_radps),
            "base_tilt_amplitude_rad": list(self.base_tilt_amplitude_rad),
            "base_tilt_period_s": self.base_tilt_period_s,
            "base_settle_rad": list(self.base_settle_rad),
            "base_settle_time_s": self.base_settle_time_s,
            "base_settle_start_s": self.base_settle_start_s,
        }
