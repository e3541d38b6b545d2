"""IMU noise model with Kalibr's names (continuous-time root PSDs), plus optional bias priors.

A white rate noise of density ``N`` [rad/s/sqrt(Hz)] averaged over a sample of length ``dt`` has
standard deviation ``N / sqrt(dt)``; a bias random walk of density ``K`` grows as ``K sqrt(T)``.

Bias instability ``B`` (``gyroscope_bias_instability`` [rad/s], ``accelerometer_bias_instability``
[m/s^2]; IEEE Std 952's flicker coefficient, as ``northfinder allan`` writes it): the Allan
deviation's flat floor is ``sigma_min = 0.664 B`` (:data:`FLICKER_FLOOR`). By the definition of
the Allan variance the means of two adjacent stretches of length ``T`` on that floor differ by
``sqrt(2) sigma_min`` (rms), so the random-walk factor between two bias segments of length ``T``
(``--bias-segment-s``) has (:meth:`ImuNoise.bias_segment_sigmas`)::

    sigma_step^2 = K^2 T + 2 (0.664 B)^2.

A flicker floor changes the bias over one segment by about ``B`` whatever ``T``; over many
segments a random walk of that step lets it wander further than a flicker process does, so the
segment model errs on the cautious side there. The bias of a run also sits about ``B`` away
from its turn-on value, so the bias prior (of the first segment, or of the constant bias) is
``sqrt(sigma_bias^2 + B^2)`` (:meth:`ImuNoise.bias_prior_sigmas`). Datasheets quote the floor
itself ("bias instability 0.5 deg/h", the minimum of the Allan curve):
:meth:`ImuNoise.from_datasheet` takes that figure and divides by 0.664.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from northfinder.factors.units import ARCSEC_PER_SQRT_H, DPH, DPSH, PPM, UG, UGPSHZ

#: deg/h/sqrt(h) -> rad/s^2/sqrt(Hz)  (gyro bias random walk)
DPHPSH: float = DPH / 60.0
#: ug/sqrt(h) -> m/s^3/sqrt(Hz)  (accelerometer bias random walk)
UGPSH: float = UG / 60.0
#: sigma_min / B of flicker (bias-instability) noise: sqrt(2 ln 2 / pi) (IEEE Std 952)
FLICKER_FLOOR: float = math.sqrt(2.0 * math.log(2.0) / math.pi)
#: the noise file's bias-instability keys (optional)
INSTABILITY_KEYS = ("gyroscope_bias_instability", "accelerometer_bias_instability")
#: the installation's base tilt random walk in the noise file: SI [rad/sqrt(s)], or the
#: datasheet-unit edge [arcsec/sqrt(h)] (optional; absent: the model's lab-pier default)
BASE_TILT_KEY = "base_tilt_random_walk"
BASE_TILT_DATASHEET_KEY = "base_tilt_random_walk_arcsec_per_sqrt_h"

KALIBR_KEYS = (
    "gyroscope_noise_density",
    "accelerometer_noise_density",
    "gyroscope_random_walk",
    "accelerometer_random_walk",
)


@dataclass(frozen=True)
class ImuNoise:
    """Noise densities and bias priors of an IMU, SI units.

    Parameters
    ----------
    gyroscope_noise_density : float
        Angle random walk [rad/s/sqrt(Hz)].
    accelerometer_noise_density : float
        Velocity random walk [m/s^2/sqrt(Hz)].
    gyroscope_random_walk : float
        Gyro bias random walk [rad/s^2/sqrt(Hz)] (0: constant bias).
    accelerometer_random_walk : float
        Accelerometer bias random walk [m/s^3/sqrt(Hz)] (0: constant bias).
    gyroscope_bias_sigma : float
        Prior 1-sigma of the constant gyro bias [rad/s].
    accelerometer_bias_sigma : float
        Prior 1-sigma of the constant accelerometer bias [m/s^2].
    gyro_z_scale_sigma : float
        Prior 1-sigma of the z-gyro scale factor error [ratio].
    name : str
        Model name for reports.
    gyroscope_bias_instability : float
        Gyro bias instability ``B`` [rad/s] (flicker coefficient; Allan floor ``0.664 B``;
        0: none given).
    accelerometer_bias_instability : float
        Accelerometer bias instability ``B`` [m/s^2] (as the gyro's).
    base_tilt_random_walk : float
        Random-walk density of the base's tilt [rad/sqrt(s)] (the installation's, for the
        moving-base model, factors.base_motion; 0: none given, the model's default).
    accelerometer_sample_excess : float
        The accelerometer's noise at the sample rate over ``accelerometer_noise_density``
        [ratio], > 0: what a keyframe's block compression sets aside (the part of the samples
        no state can explain) is whitened with the density times this. 1 for white noise;
        larger where output counts or a dither put power above the keyframe scale that the
        keyframes' own rows (which carry the estimate) do not see (graph.noise_fit).
    """

    gyroscope_noise_density: float
    accelerometer_noise_density: float
    gyroscope_random_walk: float = 0.0
    accelerometer_random_walk: float = 0.0
    gyroscope_bias_sigma: float = 1.0 * DPH
    accelerometer_bias_sigma: float = 1000.0 * UG
    gyro_z_scale_sigma: float = 1000.0 * PPM
    name: str = "custom"
    gyroscope_bias_instability: float = 0.0
    accelerometer_bias_instability: float = 0.0
    base_tilt_random_walk: float = 0.0
    accelerometer_sample_excess: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "name":
                continue
            v = getattr(self, f.name)
            if (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
                    or v < 0):
                raise ValueError(f"{f.name} must be a finite number >= 0, got {v!r}")
        if self.gyroscope_noise_density <= 0 or self.accelerometer_noise_density <= 0:
            raise ValueError("noise densities must be > 0 (use a tiny value for an ideal IMU)")
        if self.accelerometer_sample_excess <= 0:
            raise ValueError("accelerometer_sample_excess must be > 0 (1: white noise), got "
                             f"{self.accelerometer_sample_excess!r}")

    @classmethod
    def from_datasheet(cls, arw_dpsh: float, vrw_ugpshz: float, *,
                       gyro_bias_rw_dphpsh: float = 0.0, accel_bias_rw_ugpsh: float = 0.0,
                       gyro_bias_dph: float = 1.0, accel_bias_ug: float = 1000.0,
                       gyro_z_scale_ppm: float = 1000.0, name: str = "custom",
                       gyro_bias_instability_dph: float = 0.0,
                       accel_bias_instability_ug: float = 0.0) -> ImuNoise:
        """Build from datasheet units: ARW [deg/sqrt(h)], VRW [ug/sqrt(Hz)], bias RW
        [deg/h/sqrt(h)], [ug/sqrt(h)], bias priors [deg/h], [ug], scale prior [ppm], and the
        datasheet's bias instability [deg/h], [ug]: the Allan floor, stored as ``B = floor /
        0.664`` (module docstring)."""
        return cls(arw_dpsh * DPSH, vrw_ugpshz * UGPSHZ, gyro_bias_rw_dphpsh * DPHPSH,
                   accel_bias_rw_ugpsh * UGPSH, gyro_bias_dph * DPH, accel_bias_ug * UG,
                   gyro_z_scale_ppm * PPM, name,
                   gyro_bias_instability_dph * DPH / FLICKER_FLOOR,
                   accel_bias_instability_ug * UG / FLICKER_FLOOR)

    def bias_prior_sigmas(self) -> tuple[float, float]:
        """Prior 1-sigma of the gyro [rad/s] and accelerometer [m/s^2] bias of a run (its first
        bias segment): the turn-on spread ``*_bias_sigma`` and the bias instability ``B``
        root-sum-squared (module docstring)."""
        return (math.hypot(self.gyroscope_bias_sigma, self.gyroscope_bias_instability),
                math.hypot(self.accelerometer_bias_sigma, self.accelerometer_bias_instability))

    def bias_segment_sigmas(self, segment_s: float) -> tuple[float, float]:
        """1-sigma change of the gyro [rad/s] and accelerometer [m/s^2] bias from one bias
        segment of ``segment_s`` [s] to the next: ``sqrt(K^2 T + 2 (0.664 B)^2)`` (module
        docstring)."""
        T = float(segment_s)
        return (math.sqrt(self.gyroscope_random_walk ** 2 * T
                          + 2.0 * (FLICKER_FLOOR * self.gyroscope_bias_instability) ** 2),
                math.sqrt(self.accelerometer_random_walk ** 2 * T
                          + 2.0 * (FLICKER_FLOOR * self.accelerometer_bias_instability) ** 2))

    def scaled(self, *, gyro: float = 1.0, accel: float = 1.0, gyro_walk: float = 1.0,
               accel_walk: float = 1.0) -> ImuNoise:
        """This model with the white noise densities times ``gyro``, ``accel`` and each
        sensor's bias random walk and instability times ``gyro_walk``, ``accel_walk``
        (positive ratios; the bias priors unchanged)."""
        for n, f in (("gyro", gyro), ("accel", accel), ("gyro_walk", gyro_walk),
                     ("accel_walk", accel_walk)):
            if not (math.isfinite(f) and f > 0):
                raise ValueError(f"scale {n} must be a positive finite ratio, got {f!r}")
        return replace(self, gyroscope_noise_density=self.gyroscope_noise_density * gyro,
                       accelerometer_noise_density=self.accelerometer_noise_density * accel,
                       gyroscope_random_walk=self.gyroscope_random_walk * gyro_walk,
                       gyroscope_bias_instability=self.gyroscope_bias_instability * gyro_walk,
                       accelerometer_random_walk=self.accelerometer_random_walk * accel_walk,
                       accelerometer_bias_instability=(self.accelerometer_bias_instability
                                                       * accel_walk))

    def gyro_sigma(self, dt: float) -> float:
        """Standard deviation [rad/s] of one interval-mean gyro sample of length ``dt`` [s]."""
        return self.gyroscope_noise_density / math.sqrt(dt)

    def accel_sigma(self, dt: float) -> float:
        """Standard deviation [m/s^2] of one interval-mean accelerometer sample."""
        return self.accelerometer_noise_density / math.sqrt(dt)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (SI), Kalibr keys first."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, name: str | None = None) -> ImuNoise:
        """Build from a dict with Kalibr keys (extra keys ignored); missing densities are an
        error."""
        missing = [k for k in KALIBR_KEYS[:2] if k not in d]
        if missing:
            raise ValueError(f"IMU noise file lacks {', '.join(missing)}")
        kw: dict[str, Any] = {}
        for f in fields(cls):
            if f.name in d and d[f.name] is not None:
                v = d[f.name]
                if f.name == "name":
                    kw[f.name] = str(v)
                    continue
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise ValueError(f"{f.name} must be a number in SI units, got {v!r}")
                kw[f.name] = float(v)
        if BASE_TILT_DATASHEET_KEY in d and d[BASE_TILT_DATASHEET_KEY] is not None:
            v = d[BASE_TILT_DATASHEET_KEY]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"{BASE_TILT_DATASHEET_KEY} must be a number, got {v!r}")
            if BASE_TILT_KEY in kw:
                raise ValueError(f"give {BASE_TILT_KEY} or {BASE_TILT_DATASHEET_KEY}, not both")
            kw[BASE_TILT_KEY] = float(v) * ARCSEC_PER_SQRT_H
        if name is not None:
            kw["name"] = name
        return cls(**kw)

    @classmethod
    def from_yaml(cls, path: str | Path) -> ImuNoise:
        """Read a Kalibr-style imu.yaml (noise keys at the top level)."""
        import yaml

        p = Path(path)
        try:
            d = yaml.safe_load(p.read_text())
        except (OSError, yaml.YAMLError) as e:
            raise ValueError(f"cannot read IMU file {p}: {e}".splitlines()[0]) from None
        if not isinstance(d, dict):
            raise ValueError(f"IMU file {p} is not a YAML mapping")
        return cls.from_dict(d, name=d.get("name", p.stem))


#: Ring-laser navigation grade: ARW 0.002 deg/sqrt(h), gyro bias 0.01 deg/h, VRW 10 ug/sqrt(Hz),
#: accelerometer bias 50 ug.
NAVGRADE = ImuNoise.from_datasheet(0.002, 10.0, gyro_bias_rw_dphpsh=0.0005,
                                   accel_bias_rw_ugpsh=1.0, gyro_bias_dph=0.01,
                                   accel_bias_ug=50.0, gyro_z_scale_ppm=10.0, name="navgrade")
#: High-end MEMS north-finder: ARW 0.01 deg/sqrt(h), gyro bias 0.1 deg/h, VRW 30 ug/sqrt(Hz),
#: accelerometer bias 200 ug.
TACTICAL = ImuNoise.from_datasheet(0.01, 30.0, gyro_bias_rw_dphpsh=0.005,
                                   accel_bias_rw_ugpsh=5.0, gyro_bias_dph=0.1,
                                   accel_bias_ug=200.0, gyro_z_scale_ppm=50.0, name="tactical")
#: Error-free IMU for exactness tests; densities are tiny but positive so factors stay weighted
#: as a navgrade unit would be (the estimator uses NAVGRADE's sigmas for such logs).
IDEAL = ImuNoise.from_datasheet(0.002, 10.0, gyro_bias_dph=0.01, accel_bias_ug=50.0,
                                gyro_z_scale_ppm=10.0, name="ideal")

PRESETS: dict[str, ImuNoise] = {"navgrade": NAVGRADE, "tactical": TACTICAL, "ideal": IDEAL}


def imu_noise_from_spec(spec: str) -> ImuNoise:
    """``navgrade`` / ``tactical`` / ``ideal`` or the path of a Kalibr-style imu.yaml."""
    if spec in PRESETS:
        return PRESETS[spec]
    p = Path(spec)
    if not p.is_file():
        raise ValueError(f"unknown IMU {spec!r}: use navgrade, tactical, ideal or a YAML file")
    return ImuNoise.from_yaml(p)
