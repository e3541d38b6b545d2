"""A simulation scenario: site, base attitude ``C_nt``, table profile, accelerometer arms, errors.

``C_nb(t) = C_nt C_tb(t)`` with ``C_nt = Rz(-heading) Rx(pitch) Ry(roll)`` and
``C_tb = Rx(eps cos(theta + phi)) Ry(eps sin(theta + phi)) Rz(theta)`` (axis wobble ``eps``);
with an :class:`sim.installation.Installation` also the base tilt drift and the IMU mount enter
this chain, and :class:`sim.sensor_errors.SensorErrors` adds the sensors' instrument errors
(both off by default; see docs/instrument-model.md).
Accelerometer ``a`` sits at ``rho_a_b`` from the point where the table axis meets the IMU xy plane;
the paper's inner arms are ``r1 = rho_x_b[x] - rho_y_b[x]`` and ``r2 = rho_y_b[y] - rho_x_b[y]``,
the outer arm ``d = (rho_y_b[x], rho_x_b[y])`` (see conventions).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from northfinder.factors.attitude import C_nt_from_euler
from northfinder.factors.earth import check_latitude
from northfinder.factors.imu_noise import FLICKER_FLOOR
from northfinder.sim.imu_model import ImuErrors
from northfinder.sim.installation import Installation
from northfinder.sim.profiles import Profile
from northfinder.sim.sensor_errors import SensorErrors

#: longest accepted arm (distance of a proof mass from the table axis point) [m]
MAX_ARM_M: float = 1.0
#: default absolute time of the first sample [ns] (2026-01-01T00:00:00Z)
DEFAULT_T0_NS: int = 1_767_225_600 * 1_000_000_000


@dataclass(frozen=True)
class EncoderModel:
    """Table encoder: ``theta`` quantised to ``resolution_rad`` after white noise ``noise_rad``.

    Parameters
    ----------
    resolution_rad : float
        Quantisation step [rad] (0: none). Default 1 arcsec.
    noise_rad : float
        White noise 1-sigma [rad] added before quantisation. Default 1 arcsec.
    rate_hz : float or None
        Encoder sample rate [Hz]; None: one reading at every IMU stamp.
    """

    resolution_rad: float = math.radians(1.0 / 3600.0)
    noise_rad: float = math.radians(1.0 / 3600.0)
    rate_hz: float | None = None

    @classmethod
    def from_counts(cls, counts_per_rev: int, *, noise_arcsec: float = 1.0,
                    rate_hz: float | None = None) -> "EncoderModel":
        """An encoder of ``counts_per_rev`` counts per revolution (step ``2 pi / counts``), white
        noise ``noise_arcsec`` [arcsec] 1-sigma, sample rate ``rate_hz`` [Hz] (None: IMU stamps)."""
        if isinstance(counts_per_rev, bool) or not isinstance(counts_per_rev, int) \
                or counts_per_rev < 1:
            raise ValueError(f"counts_per_rev must be a whole number >= 1, got {counts_per_rev!r}")
        return cls(2.0 * math.pi / counts_per_rev, math.radians(noise_arcsec / 3600.0), rate_hz)

    def __post_init__(self) -> None:
        for name in ("resolution_rad", "noise_rad"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"encoder {name} must be finite and >= 0, got {v!r}")
        if self.rate_hz is not None and (not math.isfinite(self.rate_hz) or self.rate_hz <= 0):
            raise ValueError(f"encoder rate_hz must be > 0 or None, got {self.rate_hz!r}")


def _vec3(name: str, v: Any) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers [m], got {v!r}")
    if float(np.linalg.norm(a)) > MAX_ARM_M:
        raise ValueError(f"{name} = {np.linalg.norm(a):.4g} m is over {MAX_ARM_M:g} m "
                         "(arms are in metres)")
    return float(a[0]), float(a[1]), float(a[2])


@dataclass(frozen=True)
class Scenario:
    """Everything the simulator needs; SI units and radians.

    Parameters
    ----------
    latitude_rad, height_m : float
        Site (longitude 0).
    heading_rad, pitch_rad, roll_rad : float
        Base attitude (conventions: heading of the base's y axis, clockwise from north).
    profile : Profile
        Table motion ``theta(t)``.
    imu : ImuErrors
        Truth sensor errors.
    rate_hz : float
        IMU sample rate [Hz].
    rho_x_b, rho_y_b, rho_z_b : array_like, shape (3,)
        Proof-mass positions of the x, y, z accelerometers [m].
    wobble_rad, wobble_phase_rad : float
        Table axis wobble amplitude and phase [rad].
    encoder : EncoderModel or None
        Encoder channel; None: no encoder in the log.
    seed : int
        Seed of the noise streams.
    imu_name : str or None
        IMU model name for the metadata; None: ``imu.name``.
    gravity_gradient : bool
        Add the point-mass gravity gradient ``(g/R)(3 u u^T - I)`` at each proof mass.
    t0_ns : int
        Absolute time of the first sample [ns].
    quad_nodes : int
        Gauss-Legendre nodes per sample interval (or per sub-interval when fast motion needs it).
    sensor : SensorErrors
        Scale / misalignment / asymmetry / K2 / g-sensitivity, bias instability, quantisation
        (:mod:`sim.sensor_errors`); all off by default.
    installation : Installation
        Mount rotation, base tilt drift, encoder harmonics and latency
        (:mod:`sim.installation`); all off by default.
    """

    latitude_rad: float
    height_m: float
    heading_rad: float
    pitch_rad: float
    roll_rad: float
    profile: Profile
    imu: ImuErrors = field(default_factory=ImuErrors)
    rate_hz: float = 200.0
    rho_x_b: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rho_y_b: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rho_z_b: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wobble_rad: float = 0.0
    wobble_phase_rad: float = 0.0
    encoder: EncoderModel | None = EncoderModel()
    seed: int = 0
    imu_name: str | None = None
    gravity_gradient: bool = False
    t0_ns: int = DEFAULT_T0_NS
    quad_nodes: int = 8
    sensor: SensorErrors = field(default_factory=SensorErrors)
    installation: Installation = field(default_factory=Installation)

    def __post_init__(self) -> None:
        for name in ("latitude_rad", "height_m", "heading_rad", "pitch_rad", "roll_rad",
                     "rate_hz", "wobble_rad", "wobble_phase_rad"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{name} must be a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        check_latitude(self.latitude_rad)
        if not -1000.0 <= self.height_m <= 20000.0:
            raise ValueError(f"height {self.height_m:g} m is outside [-1000, 20000] m")
        for name in ("pitch_rad", "roll_rad"):
            if abs(getattr(self, name)) >= math.pi / 2:
                raise ValueError(f"{name} must be within +-90 deg")
        if self.rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0, got {self.rate_hz:g}")
        if not isinstance(self.profile, Profile):
            raise ValueError(f"profile must be a sim.profiles.Profile, got "
                             f"{type(self.profile).__name__}")
        if not isinstance(self.imu, ImuErrors):
            raise ValueError(f"imu must be a sim.imu_model.ImuErrors, got {type(self.imu).__name__}")
        if self.encoder is not None and not isinstance(self.encoder, EncoderModel):
            raise ValueError("encoder must be an EncoderModel or None")
        if not isinstance(self.sensor, SensorErrors):
            raise ValueError(f"sensor must be a sim.sensor_errors.SensorErrors, got "
                             f"{type(self.sensor).__name__}")
        if not isinstance(self.installation, Installation):
            raise ValueError(f"installation must be a sim.installation.Installation, got "
                             f"{type(self.installation).__name__}")
        for name in ("rho_x_b", "rho_y_b", "rho_z_b"):
            object.__setattr__(self, name, _vec3(name, getattr(self, name)))
        if abs(self.wobble_rad) > 0.1:
            raise ValueError(f"wobble {math.degrees(self.wobble_rad):g} deg is not small (<= 5.7 deg)")
        if not isinstance(self.quad_nodes, int) or not 2 <= self.quad_nodes <= 64:
            raise ValueError(f"quad_nodes must be an integer in [2, 64], got {self.quad_nodes!r}")
        if self.n_samples < 2:
            raise ValueError("the scenario gives fewer than 2 IMU samples: raise duration or rate")

    # ----------------------------------------------------------------------------------------
    @classmethod
    def with_arms(cls, latitude_rad: float, height_m: float, heading_rad: float,
                  pitch_rad: float, roll_rad: float, profile: Profile, imu: ImuErrors,
                  r1_m: float, r2_m: float, outer_arm_m: tuple[float, float] = (0.0, 0.0),
                  z_offsets_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
                  **kw: Any) -> "Scenario":
        """Build from the paper's inner arms and the outer arm (conventions).

        ``rho_x_b = [r1 + dx, dy, zx]``, ``rho_y_b = [dx, r2 + dy, zy]``, ``rho_z_b = [dx, dy, zz]``
        with ``(dx, dy) = outer_arm_m`` and ``(zx, zy, zz) = z_offsets_m`` [m].
        """
        dx, dy = (float(v) for v in outer_arm_m)
        zx, zy, zz = (float(v) for v in z_offsets_m)
        return cls(latitude_rad, height_m, heading_rad, pitch_rad, roll_rad, profile, imu,
                   rho_x_b=(r1_m + dx, dy, zx), rho_y_b=(dx, r2_m + dy, zy),
                   rho_z_b=(dx, dy, zz), **kw)

    @property
    def duration_s(self) -> float:
        """Profile duration [s]."""
        return self.profile.duration_s

    @property
    def n_samples(self) -> int:
        """IMU samples: stamps ``k / rate_hz`` for ``k = 0 .. floor(duration * rate) `` (inclusive)."""
        return int(math.floor(self.profile.duration_s * self.rate_hz + 1e-9)) + 1

    @property
    def rho_b(self) -> np.ndarray:
        """Proof-mass positions, shape (3, 3) [m]: row ``a`` is ``rho_a_b``."""
        return np.array([self.rho_x_b, self.rho_y_b, self.rho_z_b])

    @property
    def r1_m(self) -> float:
        """Inner arm of the x accelerometer [m]."""
        return self.rho_x_b[0] - self.rho_y_b[0]

    @property
    def r2_m(self) -> float:
        """Inner arm of the y accelerometer [m]."""
        return self.rho_y_b[1] - self.rho_x_b[1]

    @property
    def outer_arm_m(self) -> tuple[float, float]:
        """Outer arm ``(d_x, d_y)`` [m]: the point where the x and y sensitive axes cross."""
        return self.rho_y_b[0], self.rho_x_b[1]

    @property
    def C_nt(self) -> np.ndarray:
        """Base attitude, shape (3, 3)."""
        return C_nt_from_euler(self.heading_rad, self.pitch_rad, self.roll_rad)

    @property
    def model_name(self) -> str:
        """IMU model name written to the metadata."""
        return self.imu_name if self.imu_name is not None else self.imu.name

    def truth_dict(self) -> dict[str, Any]:
        """JSON-able truth (metadata ``northfinder.truth``); degrees at this edge.

        With any instrument term on, key ``instrument`` holds every such term in SI units
        (``sensor``: :meth:`SensorErrors.truth_dict`, ``installation``:
        :meth:`Installation.truth_dict` plus the rotor wobble); absent when all are off, so the
        truth of an all-off scenario is unchanged.
        """
        tr = self._base_truth()
        if not (self.sensor.is_off and self.installation.is_off):
            inst = self.installation.truth_dict()
            inst.update(rotor_wobble_rad=self.wobble_rad,
                        rotor_wobble_phase_rad=self.wobble_phase_rad)
            tr["instrument"] = {"sensor": self.sensor.truth_dict(), "installation": inst}
        return tr

    def _base_truth(self) -> dict[str, Any]:
        return {
            "heading_deg": math.degrees(self.heading_rad) % 360.0,
            "pitch_deg": math.degrees(self.pitch_rad),
            "roll_deg": math.degrees(self.roll_rad),
            "latitude_deg": math.degrees(self.latitude_rad),
            "height_m": self.height_m,
            "r1_m": self.r1_m,
            "r2_m": self.r2_m,
            "outer_arm_m": list(self.outer_arm_m),
            "rho_x_b_m": list(self.rho_x_b),
            "rho_y_b_m": list(self.rho_y_b),
            "rho_z_b_m": list(self.rho_z_b),
            "gyro_bias_radps": list(self.imu.gyro_bias_radps),
            "accel_bias_mps2": list(self.imu.accel_bias_mps2),
            "gyro_z_scale": self.imu.gyro_z_scale,
            "gyro_bias_random_walk": self.imu.gyro_rw_density,
            "accel_bias_random_walk": self.imu.accel_rw_density,
            "wobble_deg": math.degrees(self.wobble_rad),
            "profile": self.profile.description,
            "seed": int(self.seed),
            "rate_hz": self.rate_hz,
            "duration_s": self.duration_s,
            "imu": self.model_name,
            "encoder": None if self.encoder is None else {
                "resolution_rad": self.encoder.resolution_rad,
                "noise_rad": self.encoder.noise_rad,
                "rate_hz": self.encoder.rate_hz,
            },
        }

    def site_dict(self) -> dict[str, Any]:
        """Site metadata (``northfinder.site``): latitude, height, IMU model and Kalibr noise keys,
        with the sensors' bias instability (their datasheet's Allan floor) as ``B``."""
        noise = self.imu.site_noise
        gb = float(np.max(np.abs(self.sensor.gyro_bias_instability))) / FLICKER_FLOOR
        ab = float(np.max(np.abs(self.sensor.accel_bias_instability))) / FLICKER_FLOOR
        noise = replace(noise,
                        gyroscope_bias_instability=max(noise.gyroscope_bias_instability, gb),
                        accelerometer_bias_instability=max(noise.accelerometer_bias_instability,
                                                           ab))
        imu = {"model": self.model_name}
        imu.update({k: v for k, v in noise.to_dict().items() if k != "name"})
        return {
            "latitude_deg": math.degrees(self.latitude_rad),
            "height_m": self.height_m,
            "imu": imu,
        }
