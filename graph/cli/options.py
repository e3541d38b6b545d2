"""Options shared by several commands, each defined once: the argument definitions, reading and
validating the log, the output guard, warnings and progress bars. The rules behind the options
(IMU noise precedence, latitude, model options) are the library's, :mod:`graph.inputs`, so that
the Python API applies the same ones; the functions here only hand them the parsed values.

**IMU noise precedence** (:func:`model_inputs`, used by every command that estimates):
``--imu`` (a preset name or a Kalibr imu.yaml) > the log's ``northfinder.site`` metadata (its
noise densities, else its preset name) > the ``navgrade`` preset
(:func:`graph.inputs.resolve_noise`).

**Outputs** are checked by :func:`guard_outputs` before any work (see
:mod:`northfinder.graph.io.atomic`): never an input, never another output, never a special file
but a character device, the folder must exist.
"""
from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

from northfinder.factors.imu_log import ImuLog
from northfinder.factors.imu_noise import PRESETS, ImuNoise
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.inputs import (
    ARM_PRIOR_MM_RANGE,
    AT_REST_TILT_ARCSEC,
    DEFAULT_ARM_PRIOR_MM,
    DEFAULT_INSTRUMENT_MODEL,
    DEFAULT_KEYFRAME_S,
    DEFAULT_PRESET,
    DEFAULT_ROBUST_K,
    DEFAULT_TILT_ARCSEC,
    KEYFRAME_S_RANGE,
    MAX_ABS_LATITUDE_DEG,
    ROBUST_K_MAX,
    TILT_ARCSEC_RANGE,
    check_model_values,
    latitude_rad,
    model_options,
)
from northfinder.graph.inputs import resolve_noise as _resolve_noise
from northfinder.graph.io.topics import (
    DEFAULT_ENCODER_TOPIC,
    DEFAULT_IMU_TOPIC,
    TABLE_JOINT,
)

#: most deeply nested structure accepted in an --imu / --calib file
MAX_NESTING = 20
#: truth metadata keys the summaries compare against: key -> vector length (0: scalar)
TRUTH_KEYS = {"heading_deg": 0, "pitch_deg": 0, "roll_deg": 0, "r1_m": 0, "r2_m": 0,
              "gyro_z_scale": 0, "outer_arm_m": 2, "gyro_bias_radps": 3, "accel_bias_mps2": 3}


# --------------------------------------------------------------------------------------------
# argument definitions
# --------------------------------------------------------------------------------------------
def add_topic_arguments(p: argparse.ArgumentParser, *, encoder: bool = True) -> None:
    """``--imu-topic``, ``--encoder-topic`` and ``--joint``."""
    p.add_argument("--imu-topic", default=DEFAULT_IMU_TOPIC, metavar="T",
                   help=f"sensor_msgs/msg/Imu topic ({DEFAULT_IMU_TOPIC})")
    if encoder:
        p.add_argument("--encoder-topic", default=DEFAULT_ENCODER_TOPIC, metavar="T",
                       help=f"sensor_msgs/msg/JointState topic ({DEFAULT_ENCODER_TOPIC})")
        p.add_argument("--joint", default=None, metavar="NAME",
                       help=f"JointState joint that is the table ({TABLE_JOINT}; a message with "
                            "a single joint is used whatever its name)")


def add_quiet_argument(p: argparse.ArgumentParser) -> None:
    """``--quiet``: no progress, no summary, no warnings; errors only."""
    p.add_argument("--quiet", action="store_true",
                   help="print nothing but errors (no progress, summary or warnings)")


def add_imu_argument(p: argparse.ArgumentParser) -> None:
    """``--imu`` of the estimators (see the module docstring for the precedence)."""
    p.add_argument("--imu", metavar="{ideal,navgrade,tactical,FILE}",
                   help="IMU noise model or Kalibr imu.yaml (default: the log's site metadata, "
                        f"else {DEFAULT_PRESET})")


def add_lat_argument(p: argparse.ArgumentParser) -> None:
    """``--lat`` of the estimators."""
    p.add_argument("--lat", type=float, metavar="DEG",
                   help=f"site latitude [deg], |lat| <= {MAX_ABS_LATITUDE_DEG:g} "
                        "(default: the log's site metadata)")


def add_log_arguments(p: argparse.ArgumentParser) -> None:
    """LOG and the options every estimator command accepts."""
    p.add_argument("log", metavar="LOG", help="input .mcap log (never modified)")
    add_imu_argument(p)
    add_lat_argument(p)
    add_topic_arguments(p)
    p.add_argument("--no-encoder", action="store_true", help="ignore the encoder channel")
    p.add_argument("--instantaneous", action="store_true",
                   help="samples are instantaneous rates, not interval means")
    p.add_argument("--json", metavar="OUT", help="write the result as JSON (atomically)")
    add_quiet_argument(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def add_smoother_command(subparsers: Any, name: str, help: str, description: str | None
                         ) -> argparse.ArgumentParser:
    """A factor-graph command's parser with LOG and the log and model options."""
    p = subparsers.add_parser(name, help=help, description=description)
    add_log_arguments(p)
    add_model_arguments(p)
    return p


def add_model_arguments(p: argparse.ArgumentParser) -> None:
    """Factor-graph model options."""
    lo, hi = KEYFRAME_S_RANGE
    p.add_argument("--keyframe-s", type=float, default=DEFAULT_KEYFRAME_S, metavar="S",
                   help=f"keyframe spacing [s] ({DEFAULT_KEYFRAME_S:g}; {lo:g}-{hi:g})")
    p.add_argument("--calib", metavar="FILE",
                   help="arm calibration (YAML/JSON from `northfinder calibrate`) used as a prior")
    p.add_argument("--arm-prior-mm", type=float, default=DEFAULT_ARM_PRIOR_MM, metavar="MM",
                   help=f"prior 1-sigma of each arm about 0 without --calib [mm] "
                        f"({DEFAULT_ARM_PRIOR_MM:g}; "
                        f"{ARM_PRIOR_MM_RANGE[0]:g}-{ARM_PRIOR_MM_RANGE[1]:g})")
    p.add_argument("--tilt-arcsec", type=float, default=None, metavar="AS",
                   help=f"IMU axis wobble tolerance per keyframe [arcsec] "
                        f"({DEFAULT_TILT_ARCSEC:g}: rigid table; {AT_REST_TILT_ARCSEC:g} on a "
                        f"table at rest: the base tilt free; "
                        f"{TILT_ARCSEC_RANGE[0]:g}-{TILT_ARCSEC_RANGE[1]:g})")
    p.add_argument("--bias-segment-s", type=float, default=None, metavar="S",
                   help="biases as a random walk, one value per segment of S seconds "
                        "(default: constant biases)")
    p.add_argument("--robust", type=float, default=DEFAULT_ROBUST_K, metavar="K",
                   help=f"Huber loss on accelerometer blocks and encoder readings, threshold K "
                        f"x the residual norm of a fitting block ({DEFAULT_ROBUST_K:g}; 0: plain "
                        "Gaussian; "
                        f"0-{ROBUST_K_MAX:g})")
    p.add_argument("--moving-base", action="store_true",
                   help="let the base tilt slowly over the log (a spline with knots every 60 s "
                        "and the noise file's base_tilt_random_walk, else 1500 arcsec/sqrt(h)); "
                        "default: the base attitude held fixed")
    p.add_argument("--fixed-base", action="store_true", help=argparse.SUPPRESS)
    add_instrument_model_argument(p)


def add_instrument_model_argument(p: argparse.ArgumentParser) -> None:
    """``--model basic|extended`` (default: chosen from the log, :func:`model_options_from_args`)
    and ``--extended-model``, an alias of ``--model extended``."""
    p.add_argument("--model", choices=("basic", "extended"), default=None,
                   dest="instrument_model",
                   help="instrument model: 'extended' (default; 'basic' on a table that does "
                        "not move, where the extended terms are not seen) also estimates the "
                        "installation (mount tilt of the IMU on the rotor, x/y gyro z-rate "
                        "sensitivity, z-scale asymmetry, encoder harmonics and latency, each "
                        "with a prior: 5 arcmin, 60 arcsec, 100 ppm, 30 arcsec, 5 ms); 'basic' "
                        "takes the IMU z axis as the table axis and the gyros perfect but for "
                        "bias and z scale")
    p.add_argument("--extended-model", action="store_true", help=argparse.SUPPRESS)


def instrument_model_from_args(args: argparse.Namespace) -> str:
    """The instrument model the command line asks for (``--model``, default
    :data:`DEFAULT_INSTRUMENT_MODEL`; ``--extended-model`` is the extended model's alias and
    cannot be combined with ``--model basic``)."""
    return requested_instrument_model(args) or DEFAULT_INSTRUMENT_MODEL


def requested_instrument_model(args: argparse.Namespace) -> str | None:
    """The instrument model named on the command line, or None when none is named."""
    model = getattr(args, "instrument_model", None)
    if getattr(args, "extended_model", False):
        if model == "basic":
            raise NorthfinderError("--extended-model and --model basic contradict each other: "
                                   "give one of them")
        return "extended"
    return None if model is None else str(model)


def add_window_argument(p: argparse.ArgumentParser) -> None:
    """``--window S`` (smooth, report)."""
    p.add_argument("--window", type=float, metavar="S",
                   help="sliding-window smoother with this lag [s] (default: batch)")


def check_window(args: argparse.Namespace) -> None:
    """``--window`` must be a positive finite lag (the smoother checks its minimum)."""
    w = getattr(args, "window", None)
    if w is not None and not (w > 0 and w < float("inf")):
        raise NorthfinderError(f"--window must be a positive number of seconds, got {w:g}")


# --------------------------------------------------------------------------------------------
# messages, progress
# --------------------------------------------------------------------------------------------
def warn(args: argparse.Namespace | None, message: str) -> None:
    """One ``northfinder: warning: ...`` line on stderr unless ``--quiet``."""
    if args is not None and getattr(args, "quiet", False):
        return
    first = str(message).strip().splitlines()
    sys.stderr.write(f"northfinder: warning: {first[0] if first else message}\n")


def show_progress(args: argparse.Namespace) -> bool:
    """Progress bars only on a terminal, and not with --quiet or --no-progress."""
    if getattr(args, "quiet", False) or getattr(args, "no_progress", False):
        return False
    return bool(getattr(sys.stderr, "isatty", lambda: False)())


@contextlib.contextmanager
def stage(args: argparse.Namespace, desc: str, unit: str, total: int | None = None
          ) -> Iterator[Callable[[str], None]]:
    """A library call with a progress bar (:func:`show_progress`): yields ``step(name)``, which
    advances the bar by one and shows ``name``; a ValueError inside is the one-line error."""
    bar = None
    if show_progress(args):
        from tqdm import tqdm

        bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False)

    def step(name: str) -> None:
        if bar is not None:
            bar.set_postfix_str(name)
            bar.update(1)

    try:
        yield step
    except ValueError as e:
        raise NorthfinderError(str(e).splitlines()[0]) from None
    finally:
        if bar is not None:
            bar.close()


# --------------------------------------------------------------------------------------------
# inputs and outputs
# --------------------------------------------------------------------------------------------
def _spec_file(spec: str | None) -> str | None:
    """The path of an ``--imu`` that names a file (not a preset)."""
    return None if spec is None or spec in PRESETS else spec


def guard_outputs(args: argparse.Namespace, outputs: Mapping[str, str | None], *,
                  inputs: Mapping[str, str | None] | None = None,
                  dir_outputs: tuple[str, ...] = ()) -> None:
    """Check every output against every input and each other, before any work.

    The inputs are LOG (``args.log``, which must be a regular file), ``--imu FILE`` and
    ``--calib`` when the command has them, plus ``inputs``.
    """
    from northfinder.graph.io.atomic import check_input_file, check_outputs

    ins: dict[str, str | None] = {}
    if getattr(args, "log", None) is not None:
        ins["LOG"] = str(check_input_file("LOG", args.log, bag_dir=True))
    ins["--imu"] = _spec_file(getattr(args, "imu", None))
    ins["--calib"] = getattr(args, "calib", None)
    ins["--config"] = getattr(args, "config", None)
    ins.update(inputs or {})
    check_outputs(ins, outputs, dir_outputs=dir_outputs)


def log_reading_options(args: argparse.Namespace, use_encoder: bool | None = None
                        ) -> dict[str, Any]:
    """:func:`northfinder.api.read_log`'s keywords from the topic options a command has."""
    enc = not getattr(args, "no_encoder", False) if use_encoder is None else use_encoder
    return {"imu_topic": args.imu_topic, "encoder_topic": getattr(args, "encoder_topic", None),
            "instantaneous": bool(getattr(args, "instantaneous", False)),
            "use_encoder": enc, "joint": getattr(args, "joint", None)}


def read_args_log(args: argparse.Namespace, *, use_encoder: bool | None = None) -> ImuLog:
    """Read ``args.log`` with the topic options (no validation: see :func:`load_log`)."""
    from northfinder.api import read_log

    return read_log(args.log, progress=show_progress(args),
                    **log_reading_options(args, use_encoder))


def stream_args_log(args: argparse.Namespace, *, use_encoder: bool | None = None) -> Any:
    """``args.log`` as :func:`northfinder.api.stream_log` pieces with the topic options of
    :func:`read_args_log`: every piece validated as the batch validates a whole log, the
    warnings in the stream's ``.warnings`` once it is read; memory one piece."""
    from northfinder.api import stream_log

    kw = log_reading_options(args, use_encoder)
    return stream_log(args.log, use_encoder=kw.pop("use_encoder"), **kw)


def load_log(args: argparse.Namespace, *, use_encoder: bool | None = None) -> ImuLog:
    """Read and validate (:func:`graph.io.validate.check_log`) the log named by ``args.log``;
    its findings are warnings (silenced by --quiet); what cannot be repaired is an error."""
    from northfinder.graph.io.validate import check_log

    log, msgs = check_log(read_args_log(args, use_encoder=use_encoder))
    for m in msgs:
        warn(args, m)
    return log


def usable_truth(args: argparse.Namespace, log: ImuLog) -> dict[str, Any] | None:
    """The log's simulator truth for the summaries, or None (with a warning) when the values
    the summaries compare against are not numbers."""
    truth = log.truth
    if not isinstance(truth, dict):
        return None
    for key, n in TRUTH_KEYS.items():
        if key not in truth or truth[key] is None:
            continue
        v = truth[key]
        vals = v if n and isinstance(v, (list, tuple)) and len(v) == n else [v] if not n else None
        if vals is None or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                   for x in vals):
            warn(args, f"the log's truth metadata {key}={v!r} is not "
                       f"{'a number' if not n else f'{n} numbers'}: the truth is ignored")
            return None
    return truth


# --------------------------------------------------------------------------------------------
# IMU noise
# --------------------------------------------------------------------------------------------
def _depth(x: Any, limit: int = MAX_NESTING) -> int:
    """Nesting depth of lists/dicts, stopping at ``limit + 1``."""
    if limit < 0 or not isinstance(x, (list, dict)):
        return 0
    items = x.values() if isinstance(x, dict) else x
    return 1 + max((_depth(v, limit - 1) for v in items), default=0)


def load_structured(flag: str, path: str) -> Any:
    """Parse a YAML/JSON file; one-line errors, including for absurdly deep nesting."""
    import json

    import yaml

    p = Path(path)
    try:
        text = p.read_text()
        d = json.loads(text) if p.suffix.lower() == ".json" else yaml.safe_load(text)
    except OSError as e:
        raise NorthfinderError(f"{flag} {path}: cannot read: {e.strerror or e}") from None
    except RecursionError:
        raise NorthfinderError(f"{flag} {path}: nested too deeply to be a northfinder file") from None
    except (ValueError, yaml.YAMLError) as e:
        raise NorthfinderError(f"{flag} {path}: not valid YAML/JSON: "
                               f"{str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    if _depth(d) > MAX_NESTING:
        raise NorthfinderError(f"{flag} {path}: nested more than {MAX_NESTING} levels deep; "
                               "not a northfinder file")
    return d


def _key_of(d: Any, value: str, prefix: str = "") -> str | None:
    """Dotted key of the first leaf of ``d`` equal to the string ``value``."""
    items = d.items() if isinstance(d, dict) else enumerate(d) if isinstance(d, list) else ()
    for k, v in items:
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, str) and v == value:
            return key
        found = _key_of(v, value, key) if isinstance(v, (dict, list)) else None
        if found:
            return found
    return None


def load_calibration_arg(flag: str, path: str) -> Any:
    """:func:`graph.io.calibfile.load_calibration` with one-line errors that name the bad key."""
    import re

    from northfinder.graph.io.atomic import check_input_file
    from northfinder.graph.io.calibfile import load_calibration

    check_input_file(f"{flag} calibration file", path)
    d = load_structured(flag, path)             # depth and syntax, one-line errors
    try:
        return load_calibration(path)
    except NorthfinderError as e:
        m = re.search(r"could not convert string to float: '(.*)'", str(e))
        word = m.group(1) if m else None
        key = _key_of(d, word) if word is not None else None
        if key is None:
            raise
        raise NorthfinderError(f"{flag} {path}: {key} = {word!r} is not a number; "
                               "write it in SI units (metres, ratio)") from None


def resolve_noise(spec: str | None, site: Any) -> tuple[ImuNoise, str, str | None]:
    """:func:`graph.inputs.resolve_noise` with ``--imu FILE`` read by :func:`load_structured`."""
    return _resolve_noise(spec, site, read=load_structured)


def fixed_choices(args: argparse.Namespace) -> dict[str, bool]:
    """What the user fixed, which graph.noise_fit then keeps: the noise model (``--imu``) and
    the base (``--fixed-base``)."""
    return {"noise_fixed": args.imu is not None, "base_fixed": getattr(args, "fixed_base", False)}


def smooth_log(args: argparse.Namespace, log: ImuLog, noise: ImuNoise, lat: float, opts: Any
               ) -> tuple[Any, Any, Any, ImuNoise, Any]:
    """``smooth``'s estimate of a log in memory, the batch or ``--window`` (graph.noise_fit's
    choices: the noise levels, the base model, the bias walk): the estimate, its series (the
    window's), the batch's solution (None for the window), and the noise model and options
    solved with."""
    from northfinder.graph.noise_fit import smooth_adaptive, window_of_log

    if args.window is not None:
        res, noise = window_of_log(log, noise, opts, window_s=args.window, lat_rad=lat,
                                   progress=show_progress(args), **fixed_choices(args))
        return res.estimate, res.series, None, noise, opts
    fit = smooth_adaptive(log, noise, opts, lat_rad=lat,
                          segment_fixed=getattr(args, "bias_segment_s", None) is not None,
                          **fixed_choices(args))
    return fit.estimate, None, fit.solution, fit.noise, fit.opts


def model_inputs(args: argparse.Namespace) -> tuple[ImuLog, ImuNoise, float, Any]:
    """The checked log, its IMU noise (see the module docstring; a problem warns), latitude
    [rad] (:func:`graph.inputs.latitude_rad`) and model options of a smoother command."""
    check_model_arguments(args)
    log = load_log(args)
    noise, _, problem = resolve_noise(getattr(args, "imu", None), log.site)
    if problem:
        warn(args, problem)
    return log, noise, latitude_rad(args.lat, log.site), model_options_from_args(args, log)


# --------------------------------------------------------------------------------------------
# model options
# --------------------------------------------------------------------------------------------
def check_model_arguments(args: argparse.Namespace) -> None:
    """Range checks of :func:`add_model_arguments` (before any work)."""
    check_model_values(keyframe_s=args.keyframe_s, arm_prior_mm=args.arm_prior_mm,
                       tilt_arcsec=args.tilt_arcsec, robust=args.robust,
                       bias_segment_s=getattr(args, "bias_segment_s", None))


def model_options_from_args(args: argparse.Namespace, log: ImuLog, whole_log: bool = True) -> Any:
    """:class:`graph.model.ModelOptions` from the command line (:func:`graph.inputs.model_options`).
    Without ``--model`` the whole log's motion chooses the instrument model; when ``log`` is only
    the first piece of a stream (``whole_log=False``) the extended model is used."""
    check_model_arguments(args)
    calib = load_calibration_arg("--calib", args.calib) if getattr(args, "calib", None) else None
    return model_options(keyframe_s=args.keyframe_s, use_encoder=not args.no_encoder,
                         arm_prior_mm=args.arm_prior_mm, tilt_arcsec=args.tilt_arcsec,
                         robust=args.robust, bias_segment_s=getattr(args, "bias_segment_s", None),
                         instrument_model=requested_instrument_model(args),
                         moving_base=getattr(args, "moving_base", False),
                         motion_log=log if whole_log else None, tilt_log=log, calib=calib,
                         rate_hz=getattr(log, "rate_hz", None))


# --------------------------------------------------------------------------------------------
# --config FILE.toml
# --------------------------------------------------------------------------------------------
#: attribute of the parsed arguments holding the effective option values (echoed as "config")
EFFECTIVE_CONFIG = "effective_config"


def add_config_argument(p: argparse.ArgumentParser) -> None:
    """``--config FILE.toml``: option values from a TOML file (:func:`parse_args_with_config`)."""
    p.add_argument("--config", metavar="TOML",
                   help="read option values from a TOML file: the option names as keys (dashes "
                        "or underscores, no leading --); the command line overrides the file")


def _subparser(parser: argparse.ArgumentParser, argv: list[str]
               ) -> argparse.ArgumentParser | None:
    """The sub-command's parser named in ``argv``, when it has a ``--config`` option."""
    name = next((a for a in argv if not a.startswith("-")), None)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            sub = action.choices.get(name) if name is not None else None
            if sub is not None and any(a.dest == "config" for a in sub._actions):
                return sub
    return None


def _config_options(sub: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    """File key (the long option name without ``--``) -> action, for every option but
    ``--help`` and ``--config``."""
    out = {}
    for a in sub._actions:
        longs = [s for s in a.option_strings if s.startswith("--")]
        if longs and a.dest not in ("help", "config"):
            out[longs[0][2:]] = a
    return out


def _config_value(key: str, value: Any, action: argparse.Action, where: str) -> Any:
    """A TOML value checked against the option's kind: a flag takes true/false, a number
    option a number (or a string argparse converts), a text option a string."""
    flag = isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction))
    if flag:
        if not isinstance(value, bool):
            raise NorthfinderError(f"{where}: {key} must be true or false, got {value!r}")
        return value if isinstance(action, argparse._StoreTrueAction) else not value
    if action.type in (float, int) and isinstance(value, (int, float)) \
            and not isinstance(value, bool):
        if action.type is int and value != int(value):
            raise NorthfinderError(f"{where}: {key} must be an integer, got {value!r}")
        value = action.type(value)
    elif not isinstance(value, str):
        kind = "a number" if action.type in (float, int) else "a string"
        raise NorthfinderError(f"{where}: {key} must be {kind}, got {value!r}")
    elif callable(action.type):
        try:                          # what argparse would do, with the file named
            value = action.type(value)
        except (TypeError, ValueError, argparse.ArgumentTypeError):
            kind = {float: "a number", int: "an integer"}.get(action.type, "a valid value")
            raise NorthfinderError(f"{where}: {key} must be {kind}, got {value!r}") from None
    if action.choices is not None and value not in action.choices:
        raise NorthfinderError(f"{where}: {key} must be one of "
                               f"{', '.join(map(str, action.choices))}, got {value!r}")
    return value


#: most deeply nested TOML value accepted in a --config file (tables and arrays)
MAX_CONFIG_NESTING = 50


def _read_toml(path: str) -> dict[str, Any]:
    """The TOML file's table; every failure one :class:`NorthfinderError` naming the file.

    A UTF-8 byte-order mark is accepted (editors on Windows write one); bytes that are not
    UTF-8 and arrays nested deeper than :data:`MAX_CONFIG_NESTING` are refused before the
    parser sees them (a deep nest would exhaust Python's recursion limit).
    """
    import tomllib

    from northfinder.graph.io.atomic import check_input_file

    check_input_file("--config", path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as e:
        raise NorthfinderError(f"--config {path}: cannot read it ({e.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise NorthfinderError(f"--config {path}: not a UTF-8 text file (byte {e.start}); a "
                               "config is TOML text: `key = value` lines") from None
    depth = 0
    for ch in text:                 # brackets, strings included: an upper bound of the depth
        depth = depth + 1 if ch in "[{" else max(depth - 1, 0) if ch in "]}" else depth
        if depth > MAX_CONFIG_NESTING:
            raise NorthfinderError(f"--config {path}: nested more than {MAX_CONFIG_NESTING} "
                                   "levels deep; a config is flat `key = value` lines")
    try:
        return tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as e:
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise NorthfinderError(f"--config {path}: not TOML ({first})") from None


def _load_config(sub: argparse.ArgumentParser, path: str) -> dict[str, Any]:
    """The TOML file as ``{dest: value}``; unknown keys and wrong kinds are refused."""
    data = _read_toml(path)
    options = _config_options(sub)
    out: dict[str, Any] = {}
    for raw_key, value in data.items():
        key = raw_key.replace("_", "-")
        if key not in options:
            raise NorthfinderError(f"--config {path}: unknown key {raw_key!r} for "
                                   f"'{sub.prog}' (valid: {', '.join(sorted(options))})")
        action = options[key]
        if action.dest in out:
            raise NorthfinderError(f"--config {path}: {key} is given twice")
        out[action.dest] = _config_value(key, value, action, f"--config {path}")
    return out


def parse_args_with_config(parser: argparse.ArgumentParser, argv: list[str] | None
                           ) -> argparse.Namespace:
    """Parse ``argv``; for a command with ``--config FILE``, the file's values are defaults
    that the command line overrides.

    The file is TOML, flat, its keys the command's long option names without ``--``, with
    dashes or underscores (``keyframe-s = 2.0``, ``no_encoder = true``). An unknown key, a
    value of the wrong kind or an unreadable file ends in one ``northfinder: error:`` line
    (exit 2). The parsed namespace carries :data:`EFFECTIVE_CONFIG`: every option's final
    value by its file key (what the JSON echoes as ``"config"``).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    sub = _subparser(parser, argv)
    if sub is None:
        return parser.parse_args(argv)
    pre = type(sub)(add_help=False, prog=sub.prog)      # its errors are the CLI's one line
    pre.add_argument("--config")
    path = pre.parse_known_args(argv)[0].config
    if path is not None:
        try:
            values = _load_config(sub, path)
        except NorthfinderError as e:
            sub.error(str(e))
        options = _config_options(sub)
        for action in options.values():
            if action.dest in values:
                action.required = False       # a required option may come from the file
        sub.set_defaults(**values)
    args = parser.parse_args(argv)
    setattr(args, EFFECTIVE_CONFIG, {key: getattr(args, a.dest, None)
                                     for key, a in sorted(_config_options(sub).items())}
            | {"config": path})
    return args


def effective_config(args: argparse.Namespace) -> dict[str, Any]:
    """The option values a command ran with (see :func:`parse_args_with_config`); ``{}`` when
    the arguments were not parsed by it."""
    return dict(getattr(args, EFFECTIVE_CONFIG, None) or {})
