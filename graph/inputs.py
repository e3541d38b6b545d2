"""The rules that turn a user's inputs into an estimator's inputs, one definition each, for the
command line and the Python API alike::

    noise  = --imu (preset or Kalibr file)  >  the log's site IMU  >  navgrade
    lat    = --lat  >  the log's site latitude_deg,   |lat| <= 89 deg
    opts   = ModelOptions(keyframe_s, arms prior, wobble, Huber k, bias segments, model)

The functions take plain values (numbers, strings, the site metadata dict), never parsed
command-line arguments, so that ``northfinder.smooth(...)`` and ``northfinder smooth`` reach the
same :class:`~northfinder.factors.imu_noise.ImuNoise`, latitude and
:class:`~northfinder.graph.model.ModelOptions` by default. Messages name the command-line option
(``--lat``, ``--imu``, ...) whose value was refused; the Python keyword has the same name.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from northfinder.factors.imu_noise import PRESETS, ImuNoise
from northfinder.factors.units import ARCSEC, DEG, MM
from northfinder.graph.errors import NorthfinderError

if TYPE_CHECKING:        # graph.model imports GTSAM, which the KF and info never need
    from northfinder.factors.imu_log import ImuLog
    from northfinder.graph.calibration import ArmCalibration
    from northfinder.graph.model import ModelOptions

#: the IMU model without --imu and without site metadata
DEFAULT_PRESET = "navgrade"
#: north is undefined this close to a pole: |latitude| above this [deg] is refused everywhere
MAX_ABS_LATITUDE_DEG = 89.0
#: accepted keyframe spacing [s] (graph.model.ModelOptions refuses outside the same range)
KEYFRAME_S_RANGE = (0.05, 60.0)
#: fewest IMU samples per keyframe: 3 edge samples + 7 that fill a block's 20 accelerometer
#: rows (fewer fail inside the factor graph with "NoiseModel has dimension 20 instead of 18")
MIN_SAMPLES_PER_KEYFRAME = 10
#: accepted prior 1-sigma of an arm [mm] (a 10 m "lever arm" is a unit mistake)
ARM_PRIOR_MM_RANGE = (1e-3, 1e4)
#: accepted axis wobble tolerance per keyframe [arcsec] (below 1e-6 the factor is singular)
TILT_ARCSEC_RANGE = (1e-6, 3600.0)
#: accepted Huber threshold (0: plain Gaussian)
ROBUST_K_MAX = 1e3
#: default keyframe spacing [s], arm prior [mm] and wobble tolerance [arcsec]
DEFAULT_KEYFRAME_S, DEFAULT_ARM_PRIOR_MM, DEFAULT_TILT_ARCSEC = 1.0, 100.0, 0.01
#: axis wobble tolerance [arcsec] on a table at rest when none is given: the base's tilt is free
#: at each keyframe and the accelerometers give it, as an inertial-frame alignment assumes
AT_REST_TILT_ARCSEC = 3600.0
#: why :data:`AT_REST_TILT_ARCSEC` serves a log whose table does not move
AT_REST_TILT_CHOICE = ("the table does not move: the base's tilt is left free at each keyframe "
                       f"(--tilt-arcsec {AT_REST_TILT_ARCSEC:g}) and read from the "
                       "accelerometers, so a base that tilts or sways does not bend the heading")
#: default Huber threshold k of the command line and the Python API (a bare ``ModelOptions()``
#: is Gaussian, ``robust_k=None``: :func:`model_options` is the way to the users' defaults)
DEFAULT_ROBUST_K = 1.5
#: largest plausible value of each noise key (SI); beyond it the numbers overflow the solver
NOISE_LIMITS = {
    "gyroscope_noise_density": 1.0, "accelerometer_noise_density": 10.0,
    "gyroscope_random_walk": 1.0, "accelerometer_random_walk": 10.0,
    "gyroscope_bias_sigma": 1.0, "accelerometer_bias_sigma": 10.0, "gyro_z_scale_sigma": 0.5,
    "gyroscope_bias_instability": 1.0, "accelerometer_bias_instability": 10.0,
}

#: reads a YAML/JSON noise file: ``(flag, path) -> parsed structure`` (the CLI's
#: ``load_structured``, with its one-line errors)
FileReader = Callable[[str, str], Any]


# --------------------------------------------------------------------------------------------
# IMU noise
# --------------------------------------------------------------------------------------------
def noise_from_dict(d: Any, where: str, name: str | None = None) -> ImuNoise:
    """An :class:`ImuNoise` from Kalibr keys, each checked to be a plausible number.

    Parameters
    ----------
    d : mapping
        Kalibr noise keys in SI units (``gyroscope_noise_density`` [rad/s/sqrt(Hz)], ...).
    where : str
        What the keys came from, for the messages (``--imu FILE``, ``the log's site IMU``).
    name : str, optional
        The model's name.

    Raises
    ------
    NorthfinderError
        Naming ``where`` and the offending key.
    """
    if not isinstance(d, dict):
        raise NorthfinderError(f"{where}: not a mapping of Kalibr noise keys")
    for key, limit in NOISE_LIMITS.items():
        if key not in d or d[key] is None:
            continue
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise NorthfinderError(f"{where}: {key} must be a number (SI units), got {v!r}")
        if not (math.isfinite(v) and 0 <= v <= limit):
            raise NorthfinderError(f"{where}: {key} = {v:g} is outside 0-{limit:g} (SI units): "
                                   "check the units")
    try:
        return ImuNoise.from_dict(d, name=name)
    except (TypeError, ValueError) as e:
        raise NorthfinderError(f"{where}: {e}") from None


def _noise_file(spec: str, read: FileReader | None) -> ImuNoise:
    """The noise model of a Kalibr imu.yaml / JSON file named by ``--imu``."""
    if not Path(spec).is_file():
        raise NorthfinderError(f"--imu {spec!r}: unknown IMU; use "
                               f"{', '.join(PRESETS)} or a Kalibr imu.yaml file")
    if read is None:
        raise NorthfinderError(f"--imu {spec}: no reader for noise files was given")
    d = read("--imu", spec)
    name = d.get("name", Path(spec).stem) if isinstance(d, dict) else None
    return noise_from_dict(d, f"--imu {spec}", name=str(name))


def resolve_noise(imu: str | ImuNoise | Mapping[str, Any] | None, site: Any, *,
                  read: FileReader | None = None) -> tuple[ImuNoise, str, str | None]:
    """The IMU noise model, where it came from, and a warning (or None).

    Precedence: ``imu`` (``--imu``: a preset name, a Kalibr file, or from Python an
    :class:`ImuNoise` or a mapping of Kalibr keys) > the site metadata's ``imu`` entry (its
    noise densities, else its preset name) > :data:`DEFAULT_PRESET`. A site model that cannot
    be used gives the default and a warning; a bad ``imu`` is an error.

    Parameters
    ----------
    imu : str, ImuNoise, mapping or None
        The user's choice; None: let the log decide.
    site : dict or None
        The log's ``northfinder.site`` metadata (``ImuLog.site``).
    read : callable, optional
        ``(flag, path) -> structure`` reading a YAML/JSON file; needed when ``imu`` is a path.

    Returns
    -------
    noise : ImuNoise
    source : str
        ``--imu ...``, ``log metadata`` or ``default navgrade ...``.
    warning : str or None
        Why the site's model was not used.

    Raises
    ------
    NorthfinderError
        An ``imu`` that is neither a preset, a readable noise file nor valid keys.
    """
    if isinstance(imu, ImuNoise):
        return imu, "given", None
    if isinstance(imu, Mapping):
        return noise_from_dict(dict(imu), "imu", name=str(imu.get("name", "given"))), "given", None
    if imu is not None:
        spec = str(imu)
        if spec in PRESETS:
            return PRESETS[spec], f"--imu {spec}", None
        return _noise_file(spec, read), f"--imu {spec}", None
    site_imu = site.get("imu") if isinstance(site, dict) else None
    default = PRESETS[DEFAULT_PRESET]
    if isinstance(site_imu, dict):
        label = str(site_imu.get("model", site_imu.get("name", "site")))
        if "gyroscope_noise_density" in site_imu or "accelerometer_noise_density" in site_imu:
            try:
                return (noise_from_dict(site_imu, "the log's site IMU", name=label),
                        "log metadata", None)
            except NorthfinderError as e:
                return default, f"default {DEFAULT_PRESET}", f"{e}; using {DEFAULT_PRESET}"
        if label in PRESETS:
            return PRESETS[label], "log metadata", None
    elif isinstance(site_imu, str) and site_imu in PRESETS:
        return PRESETS[site_imu], "log metadata", None
    return default, f"default {DEFAULT_PRESET} (the log names no IMU)", None


# --------------------------------------------------------------------------------------------
# latitude
# --------------------------------------------------------------------------------------------
def is_error_free(site: Any) -> bool:
    """The site metadata says the IMU is an error-free simulation (``imu.model == "ideal"``):
    its residuals are then the model's own approximation, not noise."""
    imu = site.get("imu") if isinstance(site, dict) else None
    return isinstance(imu, dict) and str(imu.get("model", "")).lower() == "ideal"


def check_latitude_deg(lat_deg: Any, what: str = "--lat") -> float:
    """The latitude [deg] as a float; refused when not a number or beyond
    :data:`MAX_ABS_LATITUDE_DEG` (the one latitude check of every command).

    Raises
    ------
    NorthfinderError
        Naming ``what``.
    """
    if isinstance(lat_deg, bool) or not isinstance(lat_deg, (int, float)):
        raise NorthfinderError(f"{what} {lat_deg!r} is not a number of degrees: pass --lat DEG")
    lat = float(lat_deg)
    if not math.isfinite(lat) or abs(lat) > 90.0:
        raise NorthfinderError(f"{what} {lat:g} deg is outside [-90, 90]")
    if abs(lat) > MAX_ABS_LATITUDE_DEG:
        raise NorthfinderError(f"{what} {lat:g} deg: north is undefined this close to a pole "
                               f"(|lat| <= {MAX_ABS_LATITUDE_DEG:g})")
    return lat


def latitude_deg(lat_deg: float | None, site: Any) -> float:
    """The site latitude [deg]: ``lat_deg`` when given, else the site metadata's
    ``latitude_deg``; both checked by :func:`check_latitude_deg`.

    Raises
    ------
    NorthfinderError
        Neither is given, or the value is not a usable latitude.
    """
    if lat_deg is not None:
        return check_latitude_deg(lat_deg)
    site = site if isinstance(site, dict) else {}
    if "latitude_deg" not in site:
        raise NorthfinderError("the log has no site latitude: pass --lat DEG")
    return check_latitude_deg(site["latitude_deg"], "the log's site latitude_deg")


def latitude_rad(lat_deg: float | None, site: Any) -> float:
    """:func:`latitude_deg` in radians."""
    return latitude_deg(lat_deg, site) * DEG


# --------------------------------------------------------------------------------------------
# model options
# --------------------------------------------------------------------------------------------
def check_range(flag: str, value: float | None, lo: float, hi: float) -> None:
    """Refuse a number that is not finite or outside ``[lo, hi]``; None passes."""
    if value is None:
        return
    if not (math.isfinite(value) and lo <= value <= hi):
        raise NorthfinderError(f"{flag} must be a number in {lo:g}-{hi:g}, got {value:g}")


def check_model_values(*, keyframe_s: float = DEFAULT_KEYFRAME_S,
                       arm_prior_mm: float = DEFAULT_ARM_PRIOR_MM,
                       tilt_arcsec: float | None = None,
                       robust: float = DEFAULT_ROBUST_K,
                       bias_segment_s: float | None = None) -> None:
    """Range checks of the model options (before any work).

    Raises
    ------
    NorthfinderError
        Naming the option and its accepted range.
    """
    check_range("--keyframe-s", keyframe_s, *KEYFRAME_S_RANGE)
    check_range("--arm-prior-mm", arm_prior_mm, *ARM_PRIOR_MM_RANGE)
    if tilt_arcsec is not None:
        check_range("--tilt-arcsec", tilt_arcsec, *TILT_ARCSEC_RANGE)
    check_range("--robust", robust, 0.0, ROBUST_K_MAX)
    b = bias_segment_s
    if b is not None and not (math.isfinite(b) and b > 0):
        raise NorthfinderError(f"--bias-segment-s must be a positive number of seconds, got {b:g}")


#: the instrument model when none is named and no whole log chooses it
DEFAULT_INSTRUMENT_MODEL = "extended"


def model_options(*, keyframe_s: float = DEFAULT_KEYFRAME_S, use_encoder: bool = True,
                  arm_prior_mm: float = DEFAULT_ARM_PRIOR_MM,
                  tilt_arcsec: float | None = None, robust: float = DEFAULT_ROBUST_K,
                  bias_segment_s: float | None = None, extended_model: bool = False,
                  instrument_model: str | None = None, motion_log: ImuLog | None = None,
                  tilt_log: ImuLog | None = None,
                  moving_base: bool = False,
                  calib: ArmCalibration | None = None,
                  rate_hz: float | None = None) -> ModelOptions:
    """The :class:`ModelOptions` of the estimators from the user's values, checked.

    Parameters
    ----------
    keyframe_s : float
        Keyframe spacing [s] (:data:`KEYFRAME_S_RANGE`).
    use_encoder : bool
        Use the log's encoder channel.
    arm_prior_mm : float
        Prior 1-sigma of each arm about 0 without ``calib`` [mm].
    tilt_arcsec : float, optional
        Axis wobble tolerance per keyframe [arcsec]. None: :data:`AT_REST_TILT_ARCSEC` where
        ``tilt_log``'s table does not move (said in ``tilt_choice``), else
        :data:`DEFAULT_TILT_ARCSEC` (a rigid table).
    robust : float
        Huber threshold k (0: plain Gaussian).
    bias_segment_s : float, optional
        Biases as a random walk, one per segment of this length [s]; None: constant.
    extended_model : bool
        The extended model's alias (``--extended-model``); contradicts ``instrument_model="basic"``.
    instrument_model : {"basic", "extended"}, optional
        The instrument model named by the user. None: chosen from ``motion_log``'s motion
        (graph.model.instrument_model_for: extended, basic on a table that does not move, the
        choice said in ``model_choice``), or extended without a log (a stream's first piece).
    motion_log : ImuLog, optional
        The whole log whose motion chooses the model when none is named.
    tilt_log : ImuLog, optional
        The log whose motion chooses the wobble tolerance when none is given (a stream's first
        piece); default ``motion_log``.
    moving_base : bool
        Let the base tilt slowly (``ModelOptions.base_motion = BaseMotion()``); default fixed.
    calib : ArmCalibration, optional
        Calibrated arms used as a prior.
    rate_hz : float, optional
        The log's IMU rate [Hz]: a keyframe must hold :data:`MIN_SAMPLES_PER_KEYFRAME` samples.

    Raises
    ------
    NorthfinderError
        A value out of range, or too few samples per keyframe.
    """
    check_model_values(keyframe_s=keyframe_s, arm_prior_mm=arm_prior_mm,
                       tilt_arcsec=tilt_arcsec, robust=robust, bias_segment_s=bias_segment_s)
    rate = float(rate_hz or 0.0)
    if math.isfinite(rate) and rate > 0 and keyframe_s * rate < MIN_SAMPLES_PER_KEYFRAME:
        raise NorthfinderError(f"--keyframe-s {keyframe_s:g} s holds "
                               f"{keyframe_s * rate:.3g} samples at {rate:.4g} Hz; a keyframe "
                               f"needs at least {MIN_SAMPLES_PER_KEYFRAME} (--keyframe-s >= "
                               f"{MIN_SAMPLES_PER_KEYFRAME / rate:.3g})")
    from northfinder.factors.base_motion import BaseMotion
    from northfinder.graph.model import ModelOptions, instrument_model_for
    from northfinder.graph.verdict import Motion

    if extended_model:
        if instrument_model == "basic":
            raise NorthfinderError("--extended-model and --model basic contradict each other: "
                                   "give one of them")
        instrument_model = "extended"
    choice = None
    if instrument_model is None:
        instrument_model, choice = (instrument_model_for(motion_log) if motion_log is not None
                                    else (DEFAULT_INSTRUMENT_MODEL, None))
    tilt_choice = None
    if tilt_arcsec is None:
        tilt_log = motion_log if tilt_log is None else tilt_log
        at_rest = tilt_log is not None and not Motion.of(tilt_log).moves
        tilt_arcsec = AT_REST_TILT_ARCSEC if at_rest else DEFAULT_TILT_ARCSEC
        tilt_choice = AT_REST_TILT_CHOICE if at_rest else None
    try:
        return ModelOptions(keyframe_s=keyframe_s, use_encoder=use_encoder,
                            arm_prior_sigma_m=arm_prior_mm * MM, tilt_choice=tilt_choice,
                            tilt_sigma_rad=tilt_arcsec * ARCSEC, calib=calib,
                            robust_k=robust if robust > 0 else None,
                            bias_segment_s=bias_segment_s,
                            instrument_model=instrument_model, model_choice=choice,
                            base_motion=BaseMotion() if moving_base else None)
    except ValueError as e:
        raise NorthfinderError(str(e)) from None


__all__ = [
    "is_error_free",
    "DEFAULT_PRESET", "MAX_ABS_LATITUDE_DEG", "KEYFRAME_S_RANGE", "MIN_SAMPLES_PER_KEYFRAME",
    "ARM_PRIOR_MM_RANGE", "TILT_ARCSEC_RANGE", "ROBUST_K_MAX", "NOISE_LIMITS",
    "DEFAULT_KEYFRAME_S", "DEFAULT_ARM_PRIOR_MM", "DEFAULT_TILT_ARCSEC", "DEFAULT_ROBUST_K",
    "DEFAULT_INSTRUMENT_MODEL", "AT_REST_TILT_ARCSEC", "AT_REST_TILT_CHOICE",
    "FileReader",
    "noise_from_dict", "resolve_noise", "check_latitude_deg", "latitude_deg", "latitude_rad",
    "check_range", "check_model_values", "model_options",
]
