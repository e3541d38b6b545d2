"""Named instruments: an IMU class (noise, biases, sensor errors) plus, optionally, installation.

``Instrument`` bundles what ``northfinder simulate --instrument NAME`` (or a scenario file's
``instrument`` key) sets: the noise model and bias priors (:class:`factors.imu_noise.ImuNoise`,
constant biases drawn per seed as for the ``--imu`` presets), the fixed sensor errors
(:class:`sim.sensor_errors.SensorErrors`), the z-gyro scale factor (kept in
``ImuErrors.gyro_z_scale``, truth key ``gyro_z_scale``) and the installation
(:class:`sim.installation.Installation`).

Presets (decision: the bare class name is the sensor alone on a perfect table; ``NAME-installed``
adds the installation errors found on real turntables, so a Monte Carlo can separate the two):

``tactical-mems`` -- Sensonor/Safran STIM300 (datasheet TS1524 rev. 9 as transcribed in NavToolkit's
    ``stim300_model``; verified figures): gyro bias instability 0.5 deg/h, ARW 0.15 deg/sqrt(h),
    gyro scale-factor accuracy 500 ppm, misalignment 1 mrad, bias g-sensitivity 1 deg/h/g (with
    g-compensation); accelerometer (10 g) bias instability 0.05 mg, VRW 0.06 m/s/sqrt(h)
    (= 102 ug/sqrt(Hz)), scale factor 300 ppm, misalignment 1 mrad, non-linearity 100 ppm (taken
    here as K2 = 10 ug/g^2 over the 1 g range used on a table: an assumption). Bias instability is
    Sensonor's "lowest point of the Allan curve" (Sensonor FAQ, IEEE Std 952). Rate random walks
    are not on the datasheet: typical values, assumed.
``nav-fog`` -- navigation-grade fibre-optic gyro IMU, TYPICAL figures of the class (the order of
    published Exail/iXblue and Northrop navigation-grade FOG IMUs; not verified against one
    datasheet here): ARW 0.0015 deg/sqrt(h), bias instability 0.002 deg/h, scale factor 10 ppm,
    misalignment 10 arcsec; servo (quartz-flexure) accelerometers: VRW 10 ug/sqrt(Hz), bias
    instability 5 ug, scale factor 30 ppm, K2 10 ug/g^2, misalignment 10 arcsec.
``rlg-dithered`` -- mechanically dithered ring-laser gyro IMU, TYPICAL figures of the class of the
    Honeywell GG1320AN (values as commonly quoted for it, 0.0035 deg/h bias stability and
    0.0035 deg/sqrt(h) random walk, not verified here): scale factor 5 ppm, no g-sensitivity
    (optical), angle quantum 1 arcsec per pulse and velocity quantum 50 um/s (typical pulse
    weights, assumed); accelerometers as ``nav-fog``.

``rlg-lab`` -- ``rlg-dithered``'s noise as a laboratory SINS delivers it (TYPICAL, assumed
    figures shaped on the public PSINS static recording of a dithered RLG SINS): output counts of
    0.1 arcsec and 125 ug*s (1.2 mm/s) on the running integrals, a dither residual of 0.5 arcsec
    at 402.3 Hz (aliased to 2.3 Hz at 100 or 200 Hz: an Allan bump near 0.15 s), bias warm-up of
    0.02 / 0.015 / 0.01 deg/h and 20 / 15 / 10 ug decaying with 15 min. ``rlg-lab-installed``
    also puts it on a base that settles by 720 / 290 arcsec (0.2 / 0.08 deg) about x / y with
    15 min and breathes thermally by 20 / 10 arcsec with a 1 h period (the recording's pitch
    crept 0.2 deg in 30 min).

``-installed`` adds (a realistic installation): IMU mount tilt 1.5 arcmin (72, -54
arcsec), x / y gyros sensing the z rate by 25 / -18 arcsec, z-gyro scale factor 40 ppm (or the
class's own figure when larger; also the prior sigma written to the site metadata) with an
asymmetry of 30 ppm, encoder harmonics 10 arcsec (1st) and 6 arcsec (2nd), encoder latency 1 ms,
and a building tilt drift of 1 arcsec/h about the base x axis (typical of a floor, assumed).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from northfinder.factors.imu_noise import ImuNoise
from northfinder.factors.units import PPM
from northfinder.sim.imu_model import ImuErrors
from northfinder.sim.installation import Installation
from northfinder.sim.scenario import Scenario
from northfinder.sim.sensor_errors import SensorErrors

#: rlg-lab's output counts: 0.1 arcsec per gyro count, 125 ug*s (1.2 mm/s) per accelerometer
#: count, as in the public PSINS static recording (tests/real_data.py)
LAB_ANGLE_COUNT_ARCSEC: float = 0.1
LAB_VELOCITY_COUNT_MPS: float = 125e-6 * 9.780327
#: 1 mrad in arcsec (datasheet misalignments are often in mrad)
MRAD_ARCSEC: float = 1e-3 * 180.0 / np.pi * 3600.0


def _misalignment(arcsec: float) -> list[list[float]]:
    """A fixed misalignment pattern of size ``arcsec`` (signs alternate, diagonal zero)."""
    m = arcsec
    return [[0.0, m, -m], [-m, 0.0, m], [m, -m, 0.0]]


@dataclass(frozen=True)
class Instrument:
    """An instrument class: noise model, fixed z scale, sensor errors and installation.

    Parameters
    ----------
    name : str
        Preset name (written as the IMU model in the log).
    noise : ImuNoise
        Densities and bias priors (constant biases are drawn per seed from the priors).
    gyro_z_scale : float
        z-gyro scale factor error [ratio] (``ImuErrors.gyro_z_scale``).
    sensor : SensorErrors
    installation : Installation
    """

    name: str
    noise: ImuNoise
    gyro_z_scale: float = 0.0
    sensor: SensorErrors = field(default_factory=SensorErrors)
    installation: Installation = field(default_factory=Installation)

    def imu_errors(self, seed: int = 0) -> ImuErrors:
        """The :class:`ImuErrors` of this instrument, constant biases drawn with ``seed``."""
        bg, ba, _ = ImuErrors._draw(self.noise, seed)
        return ImuErrors(self.noise, tuple(bg), tuple(ba), self.gyro_z_scale, name=self.name)

    def scenario_kwargs(self, seed: int = 0) -> dict[str, Any]:
        """Keyword arguments for :class:`sim.scenario.Scenario`: ``imu``, ``sensor``,
        ``installation``."""
        return {"imu": self.imu_errors(seed), "sensor": self.sensor,
                "installation": self.installation}


# --------------------------------------------------------------------------------------------
# presets, in datasheet units (the dicts are the scenario-file keys)
# --------------------------------------------------------------------------------------------
_NOISE: dict[str, dict[str, float]] = {
    "tactical-mems": {"arw_dpsh": 0.15, "vrw_ugpshz": 102.0, "gyro_bias_rw_dphpsh": 0.05,
                      "accel_bias_rw_ugpsh": 10.0, "gyro_bias_dph": 4.0, "accel_bias_ug": 750.0,
                      "gyro_z_scale_prior_ppm": 500.0},
    "nav-fog": {"arw_dpsh": 0.0015, "vrw_ugpshz": 10.0, "gyro_bias_rw_dphpsh": 0.0002,
                "accel_bias_rw_ugpsh": 0.5, "gyro_bias_dph": 0.005, "accel_bias_ug": 30.0,
                "gyro_z_scale_prior_ppm": 10.0},
    "rlg-dithered": {"arw_dpsh": 0.0035, "vrw_ugpshz": 10.0, "gyro_bias_rw_dphpsh": 0.0003,
                     "accel_bias_rw_ugpsh": 0.5, "gyro_bias_dph": 0.005, "accel_bias_ug": 30.0,
                     "gyro_z_scale_prior_ppm": 5.0},
    "rlg-lab": {"arw_dpsh": 0.0035, "vrw_ugpshz": 10.0, "gyro_bias_rw_dphpsh": 0.0003,
                "accel_bias_rw_ugpsh": 0.5, "gyro_bias_dph": 0.005, "accel_bias_ug": 30.0,
                "gyro_z_scale_prior_ppm": 5.0},
}
_SENSOR: dict[str, dict[str, Any]] = {
    "tactical-mems": {"gyro_scale_ppm": [500.0, -500.0, 0.0],
                      "gyro_misalignment_arcsec": _misalignment(MRAD_ARCSEC),
                      "accel_scale_ppm": [300.0, -300.0, 300.0],
                      "accel_misalignment_arcsec": _misalignment(MRAD_ARCSEC),
                      "accel_k2_ug_per_g2": 10.0, "gyro_g_sensitivity_dph_per_g": 1.0,
                      "gyro_bias_instability_dph": 0.5, "accel_bias_instability_ug": 50.0},
    "nav-fog": {"gyro_scale_ppm": [10.0, -10.0, 0.0],
                "gyro_misalignment_arcsec": _misalignment(10.0),
                "accel_scale_ppm": [30.0, -30.0, 30.0],
                "accel_misalignment_arcsec": _misalignment(10.0), "accel_k2_ug_per_g2": 10.0,
                "gyro_bias_instability_dph": 0.002, "accel_bias_instability_ug": 5.0},
    "rlg-dithered": {"gyro_scale_ppm": [5.0, -5.0, 0.0],
                     "gyro_misalignment_arcsec": _misalignment(10.0),
                     "accel_scale_ppm": [30.0, -30.0, 30.0],
                     "accel_misalignment_arcsec": _misalignment(10.0),
                     "accel_k2_ug_per_g2": 10.0, "gyro_bias_instability_dph": 0.0035,
                     "accel_bias_instability_ug": 5.0, "angle_quantum_arcsec": 1.0,
                     "velocity_quantum_mps": 50e-6},
    "rlg-lab": {"gyro_scale_ppm": [5.0, -5.0, 0.0],
                "gyro_misalignment_arcsec": _misalignment(10.0),
                "accel_scale_ppm": [30.0, -30.0, 30.0],
                "accel_misalignment_arcsec": _misalignment(10.0),
                "accel_k2_ug_per_g2": 10.0, "gyro_bias_instability_dph": 0.0035,
                "accel_bias_instability_ug": 5.0, "angle_quantum_arcsec": LAB_ANGLE_COUNT_ARCSEC,
                "velocity_quantum_mps": LAB_VELOCITY_COUNT_MPS, "gyro_dither_arcsec": 0.5,
                "gyro_dither_frequency_hz": 402.3, "gyro_warmup_dph": [0.02, -0.015, 0.01],
                "accel_warmup_ug": [20.0, -15.0, 10.0], "warmup_time_min": 15.0},
}
#: true z-gyro scale factor of each class [ppm] (ImuErrors.gyro_z_scale)
_Z_SCALE_PPM: dict[str, float] = {"tactical-mems": 500.0, "nav-fog": 10.0, "rlg-dithered": 5.0,
                                   "rlg-lab": 5.0}
#: rlg-lab's installation adds a base that settles and breathes (see the module docstring)
_INSTALLED_BASE: dict[str, dict[str, Any]] = {
    "rlg-lab": {"base_settle_arcsec": (720.0, 290.0), "base_settle_time_min": 15.0,
                "base_tilt_amplitude_arcsec": (20.0, 10.0), "base_tilt_period_h": 1.0}}
#: the installation errors of the ``-installed`` presets (see the module docstring)
INSTALLED_Z_SCALE_PPM: float = 40.0
INSTALLED_SENSOR: dict[str, Any] = {"gyro_z_sensitivity_arcsec": (25.0, -18.0),
                                    "gyro_z_asymmetry_ppm": 30.0}
INSTALLED: dict[str, Any] = {"mount_tilt_arcsec": (72.0, -54.0),
                             "encoder_harmonics_arcsec": (10.0, 6.0),
                             "encoder_harmonic_phases_deg": (30.0, -60.0),
                             "encoder_latency_ms": 1.0,
                             "base_tilt_rate_arcsec_per_h": (1.0, 0.0)}
#: preset names accepted by :func:`instrument_from_spec`
PRESET_NAMES: tuple[str, ...] = tuple(n for b in _NOISE for n in (b, b + "-installed"))


def _sensor_from_keys(keys: dict[str, Any]) -> SensorErrors:
    """SensorErrors from datasheet keys, ``gyro_z_sensitivity_arcsec`` filling ``[0][2]``,
    ``[1][2]`` of the gyro misalignment."""
    keys = dict(keys)
    zs = keys.pop("gyro_z_sensitivity_arcsec", None)
    if zs is not None:
        mis = np.array(keys.get("gyro_misalignment_arcsec", np.zeros((3, 3))), dtype=float)
        zs = np.asarray(zs, dtype=float).reshape(-1)
        if zs.shape != (2,):
            raise ValueError(f"gyro_z_sensitivity_arcsec must be 2 numbers (x, y), got {zs!r}")
        mis[0, 2], mis[1, 2] = zs
        keys["gyro_misalignment_arcsec"] = mis
    return SensorErrors.from_datasheet(**keys)


def preset_keys(name: str) -> dict[str, Any]:
    """The datasheet keys of preset ``name`` (a copy: a scenario file may override any)."""
    base = name.removesuffix("-installed")
    if base not in _NOISE or (name != base and not name.endswith("-installed")):
        raise ValueError(f"unknown instrument {name!r}: use {', '.join(PRESET_NAMES)}")
    keys: dict[str, Any] = {"name": name, **_NOISE[base], **_SENSOR[base],
                            "gyro_z_scale_ppm": _Z_SCALE_PPM[base]}
    if name != base:
        z = max(_Z_SCALE_PPM[base], INSTALLED_Z_SCALE_PPM)
        keys.update(INSTALLED_SENSOR, **INSTALLED, gyro_z_scale_ppm=z, gyro_z_scale_prior_ppm=z)
        keys.update(_INSTALLED_BASE.get(base, {}))
    return keys


_NOISE_KEYS = ("arw_dpsh", "vrw_ugpshz", "gyro_bias_rw_dphpsh", "accel_bias_rw_ugpsh",
               "gyro_bias_dph", "accel_bias_ug")
#: prior 1-sigma of the z scale factor written to the site metadata [ppm]
DEFAULT_Z_SCALE_PRIOR_PPM: float = 1000.0
_INSTALL_KEYS = ("mount_tilt_arcsec", "mount_azimuth_deg", "encoder_harmonics_arcsec",
                 "encoder_harmonic_phases_deg", "encoder_latency_ms",
                 "base_tilt_rate_arcsec_per_h", "base_tilt_amplitude_arcsec", "base_tilt_period_h",
                 "base_settle_arcsec", "base_settle_time_min", "base_settle_start_min")
_SENSOR_KEYS = ("gyro_scale_ppm", "gyro_misalignment_arcsec", "gyro_z_sensitivity_arcsec",
                "gyro_z_asymmetry_ppm", "accel_scale_ppm", "accel_misalignment_arcsec",
                "accel_k2_ug_per_g2", "gyro_g_sensitivity_dph_per_g",
                "gyro_bias_instability_dph", "accel_bias_instability_ug",
                "bias_instability_band_s", "angle_quantum_arcsec", "velocity_quantum_mps",
                "gyro_warmup_dph", "accel_warmup_ug", "warmup_time_min", "gyro_dither_arcsec",
                "gyro_dither_frequency_hz")
#: every key an instrument table may hold
INSTRUMENT_KEYS: tuple[str, ...] = (("preset", "name", "gyro_z_scale_ppm",
                                     "gyro_z_scale_prior_ppm") + _NOISE_KEYS
                                    + _SENSOR_KEYS + _INSTALL_KEYS)


def instrument_from_keys(keys: dict[str, Any]) -> Instrument:
    """Build an :class:`Instrument` from datasheet keys (:data:`INSTRUMENT_KEYS`).

    ``preset`` (optional) names the preset to start from; the other keys override it. Without
    a preset, ``arw_dpsh`` and ``vrw_ugpshz`` are required; every other term defaults to off.
    """
    unknown = sorted(set(keys) - set(INSTRUMENT_KEYS))
    if unknown:
        raise ValueError(f"unknown instrument key(s) {', '.join(unknown)}: use "
                         f"{', '.join(INSTRUMENT_KEYS)}")
    d: dict[str, Any] = {}
    if keys.get("preset") is not None:
        d = preset_keys(str(keys["preset"]))
    d.update({k: v for k, v in keys.items() if k != "preset"})
    missing = [k for k in ("arw_dpsh", "vrw_ugpshz") if k not in d]
    if missing:
        raise ValueError(f"instrument needs {' and '.join(missing)} (or a preset)")
    name = str(d.get("name", "custom-instrument"))
    noise = ImuNoise.from_datasheet(**{k: d[k] for k in _NOISE_KEYS if k in d},
                                    gyro_z_scale_ppm=d.get("gyro_z_scale_prior_ppm",
                                                           DEFAULT_Z_SCALE_PRIOR_PPM),
                                    name=name)
    sensor = _sensor_from_keys({k: d[k] for k in _SENSOR_KEYS if k in d})
    installation = Installation.from_datasheet(**{k: d[k] for k in _INSTALL_KEYS if k in d})
    return Instrument(name, noise, float(d.get("gyro_z_scale_ppm", 0.0)) * PPM, sensor,
                      installation)


def instrument_from_spec(spec: Any) -> Instrument:
    """A preset name (:data:`PRESET_NAMES`) or a table of datasheet keys (a scenario file's
    ``instrument`` value, see :func:`instrument_from_keys`)."""
    if isinstance(spec, str):
        return instrument_from_keys({"preset": spec})
    if isinstance(spec, dict):
        try:
            return instrument_from_keys({str(k).replace("-", "_"): v for k, v in spec.items()})
        except TypeError as e:  # a value of the wrong kind (e.g. a table where a number goes)
            raise ValueError(f"bad instrument table: {e}") from None
    raise ValueError(f"instrument must be a preset name or a table of keys, got {spec!r}")




def with_instrument(sc: Scenario, spec: Any) -> Scenario:
    """``sc`` with the instrument ``spec`` (preset name or key table; None: ``sc`` unchanged):
    its IMU errors (biases drawn with ``sc.seed``), sensor errors and installation replace the
    scenario's."""
    if spec is None:
        return sc
    inst = instrument_from_spec(spec)
    return replace(sc, **inst.scenario_kwargs(sc.seed))
