"""``northfinder simulate -o LOG``: write a simulated turntable IMU log (ROS 2 MCAP) with truth.

Builds a :class:`sim.scenario.Scenario` from flags (degrees, mm, deg/s at this edge; SI inside),
optionally from a TOML/YAML scenario file with the same keys (underscores), flags overriding the
file; then streams :func:`sim.simulator.simulate_chunks` into :class:`northfinder.graph.io.LogWriter`
(atomic: a failed or interrupted run leaves no partial file).
"""
from __future__ import annotations

import argparse
import csv
import math
import signal
import sys
from pathlib import Path
from typing import Any

from northfinder.factors.units import DEG, MM
from northfinder.graph.cli import options
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.inputs import check_latitude_deg
from northfinder.graph.io.topics import DEFAULT_ENCODER_TOPIC, DEFAULT_IMU_TOPIC

PROFILES = ("dwell", "continuous", "reciprocate", "indexed", "oscillate", "custom")
MIN_RATE_HZ, MAX_RATE_HZ = 100.0, 2000.0
#: longest log the simulator writes [s] (a week; found by fuzzing: 1e13 s exhausted memory)
MAX_DURATION_S = 7 * 86400.0

#: built-in defaults of the options that a scenario file may also set (key = option dest)
DEFAULTS: dict[str, Any] = {
    "profile": "reciprocate", "duration": 600.0, "rate": 200.0, "lat": 45.0, "height": 50.0,
    "heading": 30.0, "pitch": 0.5, "roll": -0.3, "r1_mm": 30.0, "r2_mm": 30.0,
    "outer_arm_mm": [10.0, -8.0], "imu": "navgrade", "seed": 0, "table_rate_dps": 30.0,
    "turns": 1.0, "period_s": None, "amplitude_deg": None, "freq_hz": None, "step_deg": 90.0,
    "move_s": None, "dwell_s": None, "ramp_s": None, "pattern": "updown",
    "vibration_deg": None, "vibration_hz": None, "table": None, "no_encoder": False,
    "encoder_hz": None, "wobble_deg": 0.0, "instrument": None,
}
#: profile parameter defaults that depend on the profile
OSC_AMPLITUDE_DEG, OSC_PERIOD_S = 45.0, 20.0
INDEX_MOVE_S, INDEX_DWELL_S = 3.0, 10.0
RAMP_S = 2.0
VIB_DEG, VIB_HZ = 0.1, 50.0


def register(subparsers: Any) -> None:
    """Add the ``simulate`` sub-command."""
    p = subparsers.add_parser(
        "simulate", help="write a simulated IMU + encoder log with truth metadata",
        description="Simulate a strapdown IMU on a single-axis turntable and write a ROS 2 MCAP "
                    "log (interval-mean samples, truth in metadata northfinder.truth).")
    p.add_argument("-o", "--output", required=True, metavar="LOG", help="output .mcap file")
    add_scenario_arguments(p)
    options.add_quiet_argument(p)
    p.add_argument("--json", metavar="OUT",
                   help="also write what was simulated (site, truth, samples) as JSON")
    p.set_defaults(func=run)


def add_scenario_arguments(p: argparse.ArgumentParser, *, multi_profile: bool = False) -> None:
    """Add the scenario options (site, IMU, table motion; ``--scenario FILE``) to ``p``.

    Shared by ``simulate`` and ``plan``; with ``multi_profile`` the ``--profile`` option may be
    repeated (``args.profile`` is then a list or None).
    """
    p.add_argument("--scenario", metavar="FILE",
                   help="TOML or YAML file with the same keys as the flags (underscores); "
                        "flags override it")
    g = p.add_argument_group("site and base")
    g.add_argument("--lat", type=float, metavar="DEG", help="latitude [deg] (45)")
    g.add_argument("--height", type=float, metavar="M", help="height [m] (50)")
    g.add_argument("--heading", type=float, metavar="DEG", help="true heading of the base [deg] (30)")
    g.add_argument("--pitch", type=float, metavar="DEG", help="base pitch [deg] (0.5)")
    g.add_argument("--roll", type=float, metavar="DEG", help="base roll [deg] (-0.3)")
    g = p.add_argument_group("IMU")
    g.add_argument("--imu", metavar="{ideal,navgrade,tactical,FILE}",
                   help="error preset or Kalibr-style imu.yaml (navgrade)")
    g.add_argument("--instrument", metavar="NAME",
                   help="instrument class with its full error model, replacing --imu: nav-fog, "
                        "rlg-dithered, tactical-mems, or NAME-installed with real installation "
                        "errors (see docs/instrument-model.md)")
    g.add_argument("--rate", type=float, metavar="HZ", help="sample rate [Hz] (200)")
    g.add_argument("--seed", type=int, metavar="N", help="random seed (0)")
    g.add_argument("--r1-mm", type=float, metavar="MM", help="inner arm r1 [mm] (30)")
    g.add_argument("--r2-mm", type=float, metavar="MM", help="inner arm r2 [mm] (30)")
    g.add_argument("--outer-arm-mm", type=float, nargs=2, metavar=("DX", "DY"),
                   help="outer arm [mm] (10 -8)")
    g.add_argument("--wobble-deg", type=float, metavar="DEG", help="table axis wobble [deg] (0)")
    g.add_argument("--no-encoder", action="store_true", default=None,
                   help="do not write the encoder topic")
    g.add_argument("--encoder-hz", type=float, metavar="HZ",
                   help="encoder rate [Hz] (default: at every IMU stamp)")
    g = p.add_argument_group("table motion")
    if multi_profile:
        g.add_argument("--profile", metavar="{" + ",".join(PROFILES) + "}", action="append",
                       help="table motion (reciprocate); repeat to compare several")
    else:
        g.add_argument("--profile", metavar="{" + ",".join(PROFILES) + "}",
                       help="table motion (reciprocate)")
    g.add_argument("--duration", type=float, metavar="S", help="log length [s] (600)")
    g.add_argument("--table-rate-dps", type=float, metavar="DPS",
                   help="table rate for continuous/reciprocate [deg/s] (30)")
    g.add_argument("--turns", type=float, metavar="N", help="turns per reciprocating leg (1)")
    g.add_argument("--ramp-s", type=float, metavar="S", help="rate ramp time [s] (2)")
    g.add_argument("--amplitude-deg", type=float, metavar="DEG",
                   help="oscillation amplitude [deg] (45)")
    g.add_argument("--period-s", type=float, metavar="S", help="oscillation period [s] (20)")
    g.add_argument("--freq-hz", type=float, metavar="HZ",
                   help="oscillation frequency [Hz] (instead of --period-s)")
    g.add_argument("--step-deg", type=float, metavar="DEG", help="indexing step [deg] (90)")
    g.add_argument("--pattern", choices=("updown", "forward", "halfturn"),
                   help="indexing pattern (updown)")
    g.add_argument("--move-s", type=float, metavar="S", help="indexing move time [s] (3)")
    g.add_argument("--dwell-s", type=float, metavar="S",
                   help="dwell per index position [s] (10) or between reciprocating legs (0)")
    g.add_argument("--vibration-deg", type=float, metavar="DEG",
                   help="superimposed angular vibration amplitude [deg] (0.1 if --vibration-hz)")
    g.add_argument("--vibration-hz", type=float, metavar="HZ",
                   help="vibration frequency [Hz] (50 if --vibration-deg)")
    g.add_argument("--table", metavar="FILE", help="custom profile: CSV time_s,angle_deg")


# --------------------------------------------------------------------------------------------
def _load_scenario_file(path: str) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise NorthfinderError(f"scenario file {path} not found")
    text = p.read_bytes()
    d: Any = None
    errs = []
    kinds = ["yaml"] if p.suffix.lower() in (".yaml", ".yml") else ["toml", "yaml"]
    for kind in kinds:
        try:
            if kind == "toml":
                import tomllib

                d = tomllib.loads(text.decode())
            else:
                import yaml

                d = yaml.safe_load(text)
            break
        except Exception as e:  # noqa: BLE001 - any parse error becomes one line
            errs.append(str(e).splitlines()[0] if str(e) else type(e).__name__)
    if d is None and errs:
        raise NorthfinderError(f"bad scenario file {path}: {errs[-1]}")
    if not isinstance(d, dict):
        raise NorthfinderError(f"bad scenario file {path}: not a table of keys")
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = str(k).replace("-", "_")
        if key not in DEFAULTS:
            raise NorthfinderError(f"bad scenario file {path}: unknown key {k!r}")
        out[key] = v
    return out


def _settings(args: argparse.Namespace) -> dict[str, Any]:
    s = dict(DEFAULTS)
    if args.scenario:
        s.update(_load_scenario_file(args.scenario))
    for k in DEFAULTS:
        v = getattr(args, k, None)
        if v is not None:
            s[k] = v
    return s


def _num(s: dict[str, Any], key: str, *, positive: bool = False, allow_none: bool = False
         ) -> float | None:
    v = s[key]
    if v is None and allow_none:
        return None
    flag = "--" + key.replace("_", "-")
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise NorthfinderError(f"{flag} must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise NorthfinderError(f"{flag} must be finite, got {v!r}")
    if positive and v <= 0:
        raise NorthfinderError(f"{flag} must be > 0, got {v:g}")
    return v


def _read_table(path: str) -> tuple[list[float], list[float]]:
    p = Path(path)
    try:
        rows = list(csv.reader(p.read_text().splitlines()))
    except OSError as e:
        raise NorthfinderError(f"cannot read table {path}: {e.strerror or e}") from None
    t: list[float] = []
    a: list[float] = []
    for i, row in enumerate(rows, 1):
        cells = [c.strip() for c in row]
        if not cells or not any(cells) or cells[0].startswith("#"):
            continue
        if len(cells) < 2:
            raise NorthfinderError(f"table {path} line {i}: need time_s,angle_deg")
        try:
            t.append(float(cells[0]))
            a.append(float(cells[1]))
        except ValueError:
            if not t:  # a header line
                continue
            raise NorthfinderError(f"table {path} line {i}: not numbers: {row!r}") from None
    return t, a


def build_profile(s: dict[str, Any]) -> Any:
    """The table profile described by the settings ``s`` (degrees at the edge)."""
    from northfinder.sim import profiles as P

    name = s["profile"]
    if name not in PROFILES:
        raise NorthfinderError(f"unknown profile {name!r}: use {', '.join(PROFILES)}")
    D = _num(s, "duration", positive=True)
    if D > MAX_DURATION_S:
        raise NorthfinderError(f"--duration {D:g} s is over {MAX_DURATION_S:g} s (one week)")
    ramp = _num(s, "ramp_s", positive=True, allow_none=True) or RAMP_S
    if name == "dwell":
        prof = P.dwell(D)
    elif name == "continuous":
        prof = P.constant_rate(_num(s, "table_rate_dps") * DEG, D, ramp_s=ramp)
    elif name == "reciprocate":
        dw = _num(s, "dwell_s", allow_none=True)
        prof = P.reciprocate(_num(s, "table_rate_dps") * DEG, _num(s, "turns", positive=True), D,
                             ramp_s=ramp, dwell_s=0.0 if dw is None else dw)
    elif name == "indexed":
        mv = _num(s, "move_s", positive=True, allow_none=True) or INDEX_MOVE_S
        dw = _num(s, "dwell_s", positive=True, allow_none=True) or INDEX_DWELL_S
        prof = P.indexed(_num(s, "step_deg") * DEG, mv, dw, D, pattern=str(s["pattern"]))
    elif name == "oscillate":
        amp = _num(s, "amplitude_deg", allow_none=True)
        f = _num(s, "freq_hz", positive=True, allow_none=True)
        per = _num(s, "period_s", positive=True, allow_none=True)
        if f is not None and per is not None:
            raise NorthfinderError("give --freq-hz or --period-s, not both")
        if f is None:
            f = 1.0 / (per if per is not None else OSC_PERIOD_S)
        prof = P.oscillate((OSC_AMPLITUDE_DEG if amp is None else amp) * DEG, f, D)
    else:  # custom
        if not s["table"]:
            raise NorthfinderError("--profile custom needs --table FILE (CSV time_s,angle_deg)")
        t, a = _read_table(str(s["table"]))
        try:
            prof = P.custom_table(t, [x * DEG for x in a])
        except ValueError as e:
            raise NorthfinderError(f"table {s['table']}: {e}") from None
        if s.get("_duration_given"):
            if D > prof.duration_s + 1e-9:
                raise NorthfinderError(f"--duration {D:g} s is longer than the table "
                                       f"({prof.duration_s:g} s)")
            prof = P.Profile(prof.pieces, D, prof.theta0_rad, description=prof.description)
    vd = _num(s, "vibration_deg", allow_none=True)
    vh = _num(s, "vibration_hz", positive=True, allow_none=True)
    if vd is not None or vh is not None:
        nyquist = 0.5 * (_num(s, "rate", positive=True) or 0.0)   # never None: not allow_none
        if (VIB_HZ if vh is None else vh) >= nyquist:
            raise NorthfinderError(f"--vibration-hz {VIB_HZ if vh is None else vh:g} Hz is at or "
                                   f"above the Nyquist frequency {nyquist:g} Hz of --rate: the "
                                   "samples could not represent it (raise --rate or lower it)")
        prof = P.with_vibration(prof, (VIB_DEG if vd is None else vd) * DEG,
                                VIB_HZ if vh is None else vh)
    return prof


def build_scenario(s: dict[str, Any]) -> Any:
    """The :class:`sim.scenario.Scenario` described by the settings ``s``."""
    from northfinder.sim.imu_model import ImuErrors
    from northfinder.sim.instruments import with_instrument
    from northfinder.sim.scenario import MAX_ARM_M, EncoderModel, Scenario

    rate = _num(s, "rate", positive=True)
    if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        raise NorthfinderError(f"--rate {rate:g} Hz is outside {MIN_RATE_HZ:g}-{MAX_RATE_HZ:g} Hz")
    lat = check_latitude_deg(_num(s, "lat"))
    seed = s["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise NorthfinderError(f"--seed must be an integer >= 0, got {seed!r}")
    r1, r2 = _num(s, "r1_mm") * MM, _num(s, "r2_mm") * MM
    oa = s["outer_arm_mm"]
    if not isinstance(oa, (list, tuple)) or len(oa) != 2 or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
            for x in oa):
        raise NorthfinderError(f"--outer-arm-mm needs two numbers DX DY, got {oa!r}")
    dx, dy = float(oa[0]) * MM, float(oa[1]) * MM
    for name, v in (("--r1-mm", r1), ("--r2-mm", r2), ("--outer-arm-mm", math.hypot(dx, dy)),
                    ("arm r1 + outer arm", math.hypot(r1 + dx, dy)),
                    ("arm r2 + outer arm", math.hypot(dx, r2 + dy))):
        if abs(v) > MAX_ARM_M:
            raise NorthfinderError(f"{name}: an arm of {abs(v) / MM:g} mm is over "
                                   f"{MAX_ARM_M / MM:g} mm")
    try:
        imu = ImuErrors.from_spec(str(s["imu"]), seed)
    except ValueError as e:
        raise NorthfinderError(str(e)) from None
    enc_hz = _num(s, "encoder_hz", positive=True, allow_none=True)
    if enc_hz is not None and rate is not None and enc_hz > rate:
        raise NorthfinderError(f"--encoder-hz {enc_hz:g} Hz is above the IMU rate {rate:g} Hz "
                               "(the encoder is sampled at IMU stamps at most)")
    encoder = None if s["no_encoder"] else EncoderModel(rate_hz=enc_hz)
    prof = build_profile(s)
    try:
        return with_instrument(Scenario.with_arms(
            lat * DEG, _num(s, "height"), _num(s, "heading") * DEG, _num(s, "pitch") * DEG,
            _num(s, "roll") * DEG, prof, imu, r1_m=r1, r2_m=r2, outer_arm_m=(dx, dy),
            rate_hz=rate, wobble_rad=_num(s, "wobble_deg") * DEG, encoder=encoder, seed=seed),
            s["instrument"])
    except ValueError as e:
        raise NorthfinderError(str(e)) from None


def scenario_from_args(args: argparse.Namespace, **overrides: Any) -> Any:
    """The :class:`sim.scenario.Scenario` of parsed scenario options (see
    :func:`add_scenario_arguments`); ``overrides`` replace settings by key (e.g. ``profile=``)."""
    s = _settings(args)
    s["_duration_given"] = args.duration is not None or (
        args.scenario is not None and "duration" in _load_scenario_file(args.scenario))
    s.update(overrides)
    try:
        return build_scenario(s)
    except ValueError as e:  # a profile builder's message
        raise NorthfinderError(str(e)) from None


def scenario_inputs(args: argparse.Namespace) -> dict[str, str | None]:
    """The files the scenario options read (for the output guard)."""
    imu = getattr(args, "imu", None)
    from northfinder.factors.imu_noise import PRESETS

    return {"--scenario": args.scenario, "--table": args.table,
            "--imu": None if imu is None or imu in PRESETS else imu}


def write_scenario_log(sc: Any, path: Path, progress: bool) -> tuple[int, int]:
    """Stream the simulation into ``path``; returns the samples written if interrupted (else 0)
    and the exit code of the interruption (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP)."""
    from northfinder.graph.io import LogWriter
    from northfinder.sim.simulator import simulate_chunks

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=sc.n_samples, unit="sample", unit_scale=True, file=sys.stderr,
                   desc="simulate", leave=False)
    interrupted, signum = 0, signal.SIGINT
    try:
        with LogWriter(path, site=sc.site_dict(), truth=sc.truth_dict(),
                       imu_topic=DEFAULT_IMU_TOPIC, encoder_topic=DEFAULT_ENCODER_TOPIC,
                       t0_ns=sc.t0_ns, interval_mean=True) as w:
            written = 0
            try:
                for ch in simulate_chunks(sc):
                    w.write_imu(ch.t, ch.omega_ib_b, ch.f_ib_b)
                    if ch.t_encoder is not None:
                        w.write_encoder(ch.t_encoder, ch.theta_encoder)
                    written += len(ch.t)
                    if bar is not None:
                        bar.update(len(ch.t))
            except KeyboardInterrupt as e:
                if written == 0:
                    raise
                interrupted = written   # close the log normally: the minutes simulated so far
                signum = getattr(e, "signum", signal.SIGINT)
    finally:
        if bar is not None:
            bar.close()
    return interrupted, 128 + int(signum)


def run(args: argparse.Namespace) -> int:
    """Simulate and write the log; returns the exit code."""
    from northfinder.graph.io.atomic import atomic_path, write_json

    options.guard_outputs(args, {"-o": args.output, "--json": args.json},
                          inputs=scenario_inputs(args))
    sc = scenario_from_args(args)
    out = Path(args.output)
    with atomic_path(out, suffix=".mcap") as tmp:
        interrupted, code = write_scenario_log(sc, tmp, options.show_progress(args))
    if interrupted:
        sys.stderr.write(f"northfinder: interrupted: wrote the first {interrupted} samples "
                         f"({interrupted / sc.rate_hz:g} s) to {out}\n")
        return code
    if not args.quiet:
        tr = sc.truth_dict()
        print(f"wrote {out}: {sc.n_samples} samples at {sc.rate_hz:g} Hz ({sc.duration_s:g} s), "
              f"{tr['profile']}, IMU {tr['imu']}, heading {tr['heading_deg']:.4f} deg, "
              f"r1 {tr['r1_m'] / MM:g} mm, r2 {tr['r2_m'] / MM:g} mm")
    if getattr(args, "json", None):
        from northfinder.graph.schema import VERSIONS

        write_json(args.json, {"schema_version": VERSIONS["simulate"],
                               "log": str(out), "samples": sc.n_samples, "rate_hz": sc.rate_hz,
                               "duration_s": sc.duration_s, "site": sc.site_dict(),
                               "truth": sc.truth_dict()})
    return 0
