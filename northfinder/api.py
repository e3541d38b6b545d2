"""The Python API's verbs: a path or a log in, an estimate out, with the command line's rules.

Each verb takes a log file's path (read and checked as the ``northfinder`` command reads it) or an
:class:`~northfinder.factors.imu_log.ImuLog` (checked the same way), applies the same policies as
the command line (:mod:`northfinder.graph.inputs`: IMU noise ``imu`` > the log's site metadata >
``navgrade``; latitude ``lat_deg`` > the site's; model options with the command line's defaults)
and calls the one library function the command calls, so that ``northfinder.smooth("run.mcap")``
and ``northfinder smooth run.mcap --json`` report the same numbers. What the log checks find is
issued as :class:`~northfinder.graph.io.LogWarning` (``warnings``); what cannot be used raises
:class:`~northfinder.graph.errors.NorthfinderError` with the command line's one-line message.
"""
from __future__ import annotations

import itertools
import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeGuard

from northfinder.graph.errors import NorthfinderError
from northfinder.graph.inputs import (
    DEFAULT_ARM_PRIOR_MM,
    DEFAULT_KEYFRAME_S,
    DEFAULT_ROBUST_K,
    latitude_deg,
    latitude_rad,
    model_options,
    resolve_noise,
)

if TYPE_CHECKING:
    from northfinder.factors.imu_log import ImuLog
    from northfinder.factors.imu_noise import ImuNoise
    from northfinder.graph.analysis.allan import AllanResult
    from northfinder.graph.analysis.plan import Plan
    from northfinder.graph.calibration import ArmCalibration
    from northfinder.graph.model import ModelOptions
    from northfinder.graph.results import Estimate
    from northfinder.sim.scenario import Scenario

#: length [s] of the pieces a log file is streamed in (the window, the KF, allan)
PIECE_S = 60.0


@dataclass(frozen=True)
class Run:
    """A streaming estimator's result with what the command line prints and writes beside it.

    Attributes
    ----------
    estimate : Estimate
        The result.
    noise : ImuNoise
        The IMU noise model it used.
    noise_source : str
        Where that model came from (``--imu ...``, ``log metadata``, ``default navgrade ...``).
    head : ImuLog
        The log's first piece (its site, truth and first stamp ``t0_ns``).
    series : dict or None
        The window's time series (one row per update); None for the KF (its series is in the
        estimate).
    """

    estimate: Estimate
    noise: ImuNoise
    noise_source: str
    head: ImuLog
    series: dict[str, Any] | None = None


def _warn_all(messages: list[str]) -> None:
    from northfinder.graph.io import LogWarning

    for m in messages:
        warnings.warn(m, LogWarning, stacklevel=3)


def _is_path(source: Any) -> TypeGuard[str | os.PathLike[str]]:
    """A log given by its file's path (else a log already read)."""
    return isinstance(source, (str, os.PathLike))


def _read_options(imu_topic: str | None, encoder_topic: str | None, joint: str | None,
                  use_encoder: bool, instantaneous: bool) -> dict[str, Any]:
    """The reader's keywords, with the command line's defaults for None."""
    from northfinder.graph.io import DEFAULT_ENCODER_TOPIC, DEFAULT_IMU_TOPIC

    return {"imu_topic": imu_topic or DEFAULT_IMU_TOPIC,
            "encoder_topic": encoder_topic or DEFAULT_ENCODER_TOPIC,
            "instantaneous": True if instantaneous else None, "use_encoder": use_encoder,
            "joint_name": joint}


def read_log(path: str | os.PathLike[str], *, imu_topic: str | None = None,
             encoder_topic: str | None = None, joint: str | None = None,
             use_encoder: bool = True, instantaneous: bool = False,
             progress: bool = False) -> ImuLog:
    """Read a log file as it is (no checks: see :func:`check_log`).

    Parameters
    ----------
    path : str or path
        A ROS 2 MCAP file (``sensor_msgs/msg/Imu`` + optional ``JointState`` encoder), a ROS 1
        bag or a rosbag2 folder (docs/formats.md); never modified.
    imu_topic, encoder_topic : str, optional
        Topic names (default ``/imu/data_raw`` and ``/turntable/joint_states``).
    joint : str, optional
        The JointState joint that is the table.
    use_encoder : bool
        Read the encoder channel.
    instantaneous : bool
        The samples are instantaneous rates, not interval means.
    progress : bool
        A progress bar on stderr.

    Returns
    -------
    ImuLog
        Stamps ``t`` [s] from the first sample, ``omega_ib_b`` [rad/s], ``f_ib_b`` [m/s^2],
        the encoder angle [rad] and the site / truth metadata.

    Raises
    ------
    NorthfinderError
        A file that is not a readable log (one line naming the file).
    """
    from northfinder.graph.io import read_log as _read
    from northfinder.graph.io.atomic import check_input_file

    check_input_file("LOG", str(path), bag_dir=True)
    return _read(path, progress=progress,
                 **_read_options(imu_topic, encoder_topic, joint, use_encoder, instantaneous))


def check_log(source: str | os.PathLike[str] | ImuLog, *,
              nominal_rate_hz: float | None = None, **read: Any) -> tuple[ImuLog, list[str]]:
    """Read (for a path) and check a log as every command does before it estimates.

    Parameters
    ----------
    source : str, path or ImuLog
        The log file (read with :func:`read_log`'s keywords ``read``) or a log.
    nominal_rate_hz : float, optional
        The IMU's rate [Hz]; default the site metadata's claim.

    Returns
    -------
    ImuLog
        Finite, strictly increasing stamps from 0 (damage repaired where it can be).
    list of str
        What was wrong with it, in words (empty for a clean log).

    Raises
    ------
    NorthfinderError
        What cannot be repaired (NaN runs, scrambled stamps, wrong units, dead channels).
    """
    from northfinder.graph.io.validate import check_log as _check

    log = read_log(source, **read) if isinstance(source, (str, os.PathLike)) else source
    return _check(log, nominal_rate_hz=nominal_rate_hz)


def _checked(source: Any, *, use_encoder: bool = True, **read: Any) -> ImuLog:
    """A checked log from a path or a log; the checks' findings as warnings."""
    log, msgs = check_log(source, use_encoder=use_encoder, **read) if _is_path(source) \
        else check_log(source)
    _warn_all(msgs)
    return log


def stream_log(path: str | os.PathLike[str], *, use_encoder: bool = True,
               **read: Any) -> Any:
    """The log file as checked pieces of :data:`PIECE_S`, as the streaming commands read it.

    Parameters
    ----------
    path : str or path
        The log file.
    use_encoder : bool
        Read the encoder channel.
    **read
        :func:`read_log`'s topic keywords.

    Returns
    -------
    graph.io.CheckedStream
        Iterates over the pieces, each checked as :func:`check_log` checks a whole log; its
        ``warnings`` once it is exhausted. Memory: one piece.
    """
    from northfinder.graph.io import iter_checked_log, iter_log
    from northfinder.graph.io.atomic import check_input_file

    check_input_file("LOG", str(path), bag_dir=True)
    opts = _read_options(read.get("imu_topic"), read.get("encoder_topic"), read.get("joint"),
                         use_encoder, bool(read.get("instantaneous", False)))
    return iter_checked_log(iter_log(path, chunk_s=PIECE_S, **opts))


def first_piece(path: Any, stream: Any) -> tuple[ImuLog, Iterator[ImuLog]]:
    """The first piece of a :func:`stream_log` stream and an iterator over the rest.

    Raises
    ------
    NorthfinderError
        The log has no IMU samples.
    """
    pieces = iter(stream)
    first = next(pieces, None)
    if first is None:
        raise NorthfinderError(f"{path}: no IMU samples")
    return first, pieces


def _pieces(source: Any, use_encoder: bool, read: dict[str, Any]
            ) -> tuple[Any, ImuLog, Any]:
    """A streaming estimator's input: (the checked stream or None, the first piece, the data):
    a file streamed as its command streams it, a log checked whole."""
    if _is_path(source):
        checked = stream_log(source, use_encoder=use_encoder, **read)
        first, rest = first_piece(source, checked)
        return checked, first, itertools.chain([first], rest)
    log = _checked(source)
    return None, log, log


def _noise_of(imu: Any, site: Any) -> tuple[ImuNoise, str]:
    """The noise precedence (:func:`graph.inputs.resolve_noise`) and where the model came
    from; a site model that cannot be used is a warning."""
    from northfinder.graph.cli.options import load_structured

    spec = str(imu) if isinstance(imu, os.PathLike) else imu
    noise, source, problem = resolve_noise(spec, site, read=load_structured)
    if problem:
        warnings.warn(problem, UserWarning, stacklevel=4)
    return noise, source


def _noise(imu: Any, site: Any) -> ImuNoise:
    """:func:`_noise_of`'s model."""
    return _noise_of(imu, site)[0]


def _calibration(calib: Any) -> ArmCalibration | None:
    """A calibration from a path (``northfinder calibrate``'s file) or as given."""
    if calib is None or not _is_path(calib):
        return calib
    from northfinder.graph.cli.options import load_calibration_arg

    return load_calibration_arg("--calib", str(calib))


def _options(log: ImuLog, opts: ModelOptions | None, use_encoder: bool,
             model: dict[str, Any], whole_log: bool = True) -> ModelOptions:
    """``opts`` as given, else :func:`graph.inputs.model_options` of the keywords (the
    instrument model, when none is named, chosen from the motion of a whole ``log``)."""
    if opts is not None:
        return opts
    return model_options(use_encoder=use_encoder, rate_hz=getattr(log, "rate_hz", None),
                         calib=_calibration(model.pop("calib", None)),
                         motion_log=log if whole_log else None, tilt_log=log, **model)


def smooth(source: str | os.PathLike[str] | ImuLog, *, window_s: float | None = None,
           imu: Any = None, lat_deg: float | None = None, use_encoder: bool = True,
           keyframe_s: float = DEFAULT_KEYFRAME_S, arm_prior_mm: float = DEFAULT_ARM_PRIOR_MM,
           tilt_arcsec: float | None = None, robust: float = DEFAULT_ROBUST_K,
           bias_segment_s: float | None = None, extended_model: bool = False,
           instrument_model: str | None = None, moving_base: bool | None = None,
           calib: Any = None, opts: ModelOptions | None = None,
           update_s: float | None = None, progress: bool = False, **read: Any) -> Estimate:
    """Heading, biases, arms and z-gyro scale with sigmas: ``northfinder smooth``.

    The batch, as the command runs it: without ``imu`` the noise levels are estimated from the
    log where the default model does not fit, and the bias random walk is turned on where the
    residuals drift (graph.noise_fit; the estimate's notes and ``extra["noise"]`` say so).

    Parameters
    ----------
    source : str, path or ImuLog
        The log file or a log.
    window_s : float, optional
        Run the fixed-lag sliding-window smoother with this lag [s] (``--window``); default the
        batch over the whole log. A file is then streamed in pieces, as the command does.
    imu : str, path, ImuNoise or mapping, optional
        The IMU noise model (``--imu``): a preset (``ideal``, ``navgrade``, ``tactical``), a
        Kalibr imu.yaml, an :class:`ImuNoise` or Kalibr keys; default the log's site metadata,
        else ``navgrade``.
    lat_deg : float, optional
        Site latitude [deg] (``--lat``); default the log's site metadata.
    use_encoder : bool
        Use the encoder channel (``--no-encoder`` is False).
    keyframe_s, arm_prior_mm, tilt_arcsec, robust, bias_segment_s, extended_model
        The model options, with the command line's defaults and ranges
        (:func:`graph.inputs.model_options`): keyframe spacing [s], arm prior [mm], axis wobble
        [arcsec], Huber threshold (0: Gaussian), bias segments [s], extended model (alias).
    instrument_model : {"basic", "extended"}, optional
        The instrument model (``--model``); default chosen from the log's motion (extended,
        basic on a table that does not move), extended for a streamed window.
    moving_base : bool, optional
        True: let the base tilt slowly over the log (``--moving-base``); False: a fixed base
        (``--fixed-base``); None (default): fixed, unless on a turning table the accelerometer
        residuals drift and a tilting base explains them (graph.noise_fit; said in a note).
    calib : str, path or ArmCalibration, optional
        Arm calibration used as a prior (``--calib``).
    opts : ModelOptions, optional
        Model options in full; overrides the keywords above.
    update_s : float, optional
        The window's update length [s] (default: growing to the lag).
    progress : bool
        Progress bars on stderr.
    **read
        :func:`read_log`'s topic keywords (``imu_topic``, ``encoder_topic``, ``joint``,
        ``instantaneous``).

    Returns
    -------
    Estimate
        Values, sigmas, covariance, verdict; ``series`` for the window.

    Raises
    ------
    NorthfinderError
        Bad input, with the command line's message.

    Examples
    --------
    >>> import northfinder as nf
    >>> est = nf.smooth("run.mcap")                       # doctest: +SKIP
    >>> print(est.summary())                              # doctest: +SKIP
    >>> est.to_dataframe()                                # doctest: +SKIP
    """
    model = {"keyframe_s": keyframe_s, "arm_prior_mm": arm_prior_mm, "tilt_arcsec": tilt_arcsec,
             "robust": robust, "bias_segment_s": bias_segment_s,
             "extended_model": extended_model, "instrument_model": instrument_model,
             "moving_base": bool(moving_base), "calib": calib}
    if window_s is not None:   # the base model's three states (None: tried) as they are
        return window_run(source, window_s=window_s, imu=imu, lat_deg=lat_deg,
                          use_encoder=use_encoder, opts=opts, update_s=update_s,
                          progress=progress, **{**model, "moving_base": moving_base},
                          **read).estimate
    from northfinder.graph.noise_fit import smooth_adaptive

    log = _checked(source, use_encoder=use_encoder, progress=progress, **read)
    noise = _noise(imu, log.site)
    lat = latitude_rad(lat_deg, log.site)
    o = _options(log, opts, use_encoder, model)
    # as the command: noise levels from the log unless an IMU model is given, the bias walk
    # turned on where the residuals drift unless segments are given (graph.noise_fit)
    return smooth_adaptive(log, noise, o, lat_rad=lat, noise_fixed=imu is not None,
                           segment_fixed=o.bias_segment_s is not None,
                           base_fixed=moving_base is False).estimate


def window_run(source: str | os.PathLike[str] | ImuLog, *, window_s: float, imu: Any = None,
               lat_deg: float | None = None, use_encoder: bool = True,
               keyframe_s: float = DEFAULT_KEYFRAME_S,
               arm_prior_mm: float = DEFAULT_ARM_PRIOR_MM,
               tilt_arcsec: float | None = None, robust: float = DEFAULT_ROBUST_K,
               bias_segment_s: float | None = None, extended_model: bool = False,
               instrument_model: str | None = None, moving_base: bool | None = None,
               calib: Any = None, opts: ModelOptions | None = None,
               update_s: float | None = None, progress: bool = False, **read: Any) -> Run:
    """:func:`smooth` with ``window_s`` (what ``smooth --window`` runs), as a :class:`Run`:
    a file is streamed in checked pieces, a log is checked whole."""
    if not (window_s > 0 and window_s < float("inf")):
        raise NorthfinderError(f"--window must be a positive number of seconds, got {window_s:g}")
    model = {"keyframe_s": keyframe_s, "arm_prior_mm": arm_prior_mm, "tilt_arcsec": tilt_arcsec,
             "robust": robust, "bias_segment_s": bias_segment_s,
             "extended_model": extended_model, "instrument_model": instrument_model,
             "moving_base": bool(moving_base), "calib": calib}
    from northfinder.graph.noise_fit import head_of, window_adaptive, window_of_log

    checked, first, data = _pieces(source, use_encoder, read)
    noise, noise_source = _noise_of(imu, first.site)
    lat = latitude_rad(lat_deg, first.site)
    o = _options(first, opts, use_encoder, model, whole_log=checked is None)
    # as the batch: noise levels from the log where the model misfits (not a noise file's),
    # and the moving base tried on a turning table, on the head
    fixed = {"base_fixed": moving_base is False or opts is not None, "noise_fixed": imu is not None}
    if checked is None:   # a log in memory
        res, noise = window_of_log(data, noise, o, window_s=window_s, lat_rad=lat,
                                   update_s=update_s, progress=progress, **fixed)
    else:
        head, data = head_of(data)
        res, noise = window_adaptive(data, head, noise, o, window_s=window_s, lat_rad=lat,
                                     update_s=update_s, progress=progress, prefetch=True,
                                     replay=lambda: _pieces(source, use_encoder, read)[2],
                                     **fixed)
        _warn_all(checked.warnings)
    return Run(res.estimate, noise, noise_source, first, res.series)


def calibrate(source: str | os.PathLike[str] | ImuLog, *, imu: Any = None,
              lat_deg: float | None = None, use_encoder: bool = True,
              keyframe_s: float = DEFAULT_KEYFRAME_S, arm_prior_mm: float = DEFAULT_ARM_PRIOR_MM,
              tilt_arcsec: float | None = None, robust: float = DEFAULT_ROBUST_K,
              bias_segment_s: float | None = None, extended_model: bool = False,
              instrument_model: str | None = None, moving_base: bool | None = None,
              opts: ModelOptions | None = None,
              **read: Any) -> tuple[ArmCalibration, Estimate]:
    """Arm self-calibration: ``northfinder calibrate``.

    Parameters are those of :func:`smooth` (batch only).

    Returns
    -------
    ArmCalibration
        r1, r2, outer arm and z-gyro scale with their covariance; ``.to_dict()`` is the file
        ``northfinder calibrate`` writes, which ``smooth(..., calib=FILE)`` reads.
    Estimate
        The batch estimate it comes from (method ``fg-calibrate``).

    Raises
    ------
    NorthfinderError
        Bad input, or neither inner arm is observable from the log.
    """
    from northfinder.graph.calibration import calibrate as _calibrate

    log = _checked(source, use_encoder=use_encoder, **read)
    noise = _noise(imu, log.site)
    lat = latitude_rad(lat_deg, log.site)
    model = {"keyframe_s": keyframe_s, "arm_prior_mm": arm_prior_mm, "tilt_arcsec": tilt_arcsec,
             "robust": robust, "bias_segment_s": bias_segment_s,
             "extended_model": extended_model, "instrument_model": instrument_model,
             "moving_base": bool(moving_base)}
    return _calibrate(log, noise, _options(log, opts, use_encoder, model), lat_rad=lat,
                      source=str(source) if _is_path(source) else "",
                      noise_fixed=imu is not None, base_fixed=moving_base is False)


def _kf_arms(arms: Any) -> Any:
    """``"none"``, a calibration (or its file), ``(r1, r2[, d_x, d_y])`` [m]."""
    if _is_path(arms) and str(arms).strip().lower() != "none":
        from northfinder.graph.cli.options import load_calibration_arg

        if not Path(arms).is_file():
            raise NorthfinderError(f"arms {str(arms)!r}: no such calibration file (use 'none', "
                                   "a file, an ArmCalibration or (r1, r2[, d_x, d_y]) in metres)")
        return load_calibration_arg("--arms", str(arms))
    return "none" if _is_path(arms) else arms


def kf(source: str | os.PathLike[str] | ImuLog, *, imu: Any = None,
       lat_deg: float | None = None, arms: Any = "none", augment: bool = False,
       kf_rate_hz: float = 10.0, use_encoder: bool = True, **read: Any) -> Estimate:
    """The paper's baseline, coarse + fine-alignment Kalman filter: ``northfinder kf``.

    Parameters
    ----------
    source : str, path or ImuLog
        The log file (streamed in pieces, as the command reads it) or a log.
    imu, lat_deg
        As for :func:`smooth`.
    arms : 'none', str, path, ArmCalibration or tuple
        Arms to compensate: none, a calibration (or its file), or ``(r1, r2[, d_x, d_y])``
        [m]; with ``augment`` the prior mean.
    augment : bool
        Carry the arms as filter states (``--augment``).
    kf_rate_hz : float
        Zero-velocity update rate [Hz] (``--kf-rate``).
    use_encoder : bool
        Use the encoder (without it: the IMU's heading at the first sample).
    **read
        :func:`read_log`'s topic keywords.

    Returns
    -------
    Estimate
        With the filter's convergence ``series``.
    """
    return kf_run(source, imu=imu, lat_deg=lat_deg, arms=arms, augment=augment,
                  kf_rate_hz=kf_rate_hz, use_encoder=use_encoder, **read).estimate


def kf_run(source: str | os.PathLike[str] | ImuLog, *, imu: Any = None,
           lat_deg: float | None = None, arms: Any = "none", augment: bool = False,
           kf_rate_hz: float = 10.0, use_encoder: bool = True, **read: Any) -> Run:
    """:func:`kf` as a :class:`Run` (what ``northfinder kf`` runs)."""
    from northfinder.graph.kf import run_kf

    if not (kf_rate_hz > 0 and kf_rate_hz < float("inf")):
        raise NorthfinderError(f"--kf-rate must be a positive number of Hz, got {kf_rate_hz}")
    arm_spec = _kf_arms(arms)
    checked, first, data = _pieces(source, use_encoder, read)
    reread = None
    if _is_path(source):
        path = source

        def reread() -> Any:
            return stream_log(path, use_encoder=use_encoder, **read)
    noise, noise_source = _noise_of(imu, first.site)
    lat = latitude_deg(lat_deg, first.site)
    try:
        est = run_kf(data, noise, arm_spec, augment=augment, kf_rate_hz=kf_rate_hz,
                     latitude_deg=lat, reread=reread)
    except ValueError as e:
        raise NorthfinderError(str(e).splitlines()[0]) from None
    if checked is not None:
        _warn_all(checked.warnings)
    return Run(est, noise, noise_source, first)


def plan(scenario: Scenario, *, imu: Any = None, keyframe_s: float = DEFAULT_KEYFRAME_S,
         extended_model: bool = False, instrument_model: str | None = None,
         opts: ModelOptions | None = None) -> Plan:
    """Predicted sigmas of a planned experiment, without a log: ``northfinder plan``.

    Parameters
    ----------
    scenario : Scenario
        The planned run (profile, duration, rate, IMU, arms, site).
    imu : str, path, ImuNoise or mapping, optional
        The estimator's noise model; default the scenario IMU's.
    keyframe_s : float
        Keyframe spacing [s].
    extended_model : bool
        Plan for the extended model (alias of ``instrument_model="extended"``).
    instrument_model : {"basic", "extended"}, optional
        The instrument model planned for; default extended.
    opts : ModelOptions, optional
        Model options in full; overrides the keywords.

    Returns
    -------
    Plan
        ``.estimate`` holds the predicted sigmas; ``.to_json_dict()`` is ``plan --json``.
    """
    from northfinder.graph.analysis.plan import plan_experiment
    from northfinder.graph.model import ModelOptions

    noise = None if imu is None else _noise(imu, None)
    if opts is None:            # as ``northfinder plan`` builds them (a Gaussian loss)
        try:
            opts = ModelOptions(keyframe_s=keyframe_s, instrument_model="extended"
                                if extended_model or instrument_model is None
                                else instrument_model)
        except ValueError as e:
            raise NorthfinderError(f"--keyframe-s: {e}") from None
    try:
        return plan_experiment(scenario, noise=noise, opts=opts)
    except ValueError as e:
        raise NorthfinderError(str(e).splitlines()[0]) from None


def allan(source: str | os.PathLike[str] | ImuLog, *, per_decade: int = 10, decimate: int = 1,
          **read: Any) -> AllanResult:
    """Overlapping Allan deviation and noise fits of every channel: ``northfinder allan``.

    Parameters
    ----------
    source : str, path or ImuLog
        A static log (file streamed in pieces) or a log.
    per_decade : int
        Averaging times per decade (1-100).
    decimate : int
        Average this many consecutive samples first (>= 1).

    Returns
    -------
    AllanResult
        Per channel: tau, ADEV and the fitted densities; ``kalibr_yaml_text`` of it is
        ``allan -o``.
    """
    from northfinder.graph.analysis.allan import allan_of_pieces

    if not 1 <= per_decade <= 100:
        raise NorthfinderError(f"--per-decade must be 1-100, got {per_decade}")
    if decimate < 1:
        raise NorthfinderError(f"--decimate must be >= 1, got {decimate}")
    if _is_path(source):
        checked = stream_log(source, **read)
        pieces: Any = checked
    else:
        checked, pieces = None, [_checked(source)]
    try:
        res = allan_of_pieces(pieces, per_decade, decimate)
    except ValueError as e:
        raise NorthfinderError(str(e).splitlines()[0]) from None
    if checked is not None:
        _warn_all(checked.warnings)
    return res


def simulate(scenario: Scenario, path: str | os.PathLike[str] | None = None) -> ImuLog:
    """Simulate a scenario's readings from the rigid-body motion of every proof mass.

    Parameters
    ----------
    scenario : Scenario
        Profile, duration, rate, IMU errors, arms, site and truth.
    path : str or path, optional
        Also write the log there as a ROS 2 MCAP file (atomically), as ``northfinder
        simulate -o`` does: the site and truth in its metadata.

    Returns
    -------
    ImuLog
        The simulated log (its ``truth`` holds what the estimators should find); with
        ``path``, the file read back, as an estimator would read it.
    """
    if path is None:
        from northfinder.sim.simulator import simulate as _simulate

        return _simulate(scenario)
    from northfinder.graph.cli.simulate import write_scenario_log
    from northfinder.graph.io.atomic import atomic_path

    with atomic_path(Path(path), suffix=".mcap") as tmp:
        write_scenario_log(scenario, tmp, False)
    return read_log(path)


__all__ = ["read_log", "check_log", "smooth", "calibrate", "kf", "plan", "allan", "simulate",
           "stream_log", "first_piece", "window_run", "kf_run", "Run", "PIECE_S"]
