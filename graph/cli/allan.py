"""``northfinder allan LOG``: overlapping Allan deviation per axis and a Kalibr-style imu.yaml.

The IEEE Std 952 terms (quantisation Q, white noise N, bias instability B, rate random walk K,
rate ramp R) fitted per axis by weighted least squares with 95 % intervals, sinusoidal bumps left
out (:mod:`graph.analysis.allan`, :mod:`graph.analysis.ieee952`); the YAML is what
``smooth --imu FILE`` reads. A log whose table turns gets a warning, and no noise file: its
Allan deviation holds the motion, not the noise.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from northfinder.graph.cli import options
from northfinder.graph.errors import NorthfinderError


def register(subparsers: Any) -> None:
    """Add the ``allan`` sub-command."""
    p = subparsers.add_parser(
        "allan", help="Allan deviation of a (static) log -> Kalibr-style imu.yaml",
        description="Overlapping Allan deviation of every gyro and accelerometer axis of a log "
                    "(best a static one): white noise density at tau = 1 s, bias instability, "
                    "bias random walk; writes a Kalibr-style imu.yaml for 'smooth --imu'.")
    p.add_argument("log", metavar="LOG", help="ROS 2 MCAP log (never modified)")
    p.add_argument("-o", "--output", metavar="YAML", help="write the noise model (imu.yaml)")
    p.add_argument("--json", metavar="OUT", help="write curves and fits as JSON")
    p.add_argument("--plot", metavar="PNG", help="write a log-log plot")
    options.add_topic_arguments(p)
    p.add_argument("--per-decade", type=int, default=10, metavar="N",
                   help="averaging times per decade (10)")
    p.add_argument("--decimate", type=int, default=1, metavar="N",
                   help="average N samples first (1): shortest tau N/rate, less memory")
    options.add_quiet_argument(p)
    p.set_defaults(func=run)


def _term(t: Any, scale: float) -> str:
    """``value [lo, hi]`` in display units, ``<= hi`` when not resolved."""
    if not t.resolved:
        return f"<={t.hi / scale:.3g}"
    return f"{t.value / scale:.3g} [{t.lo / scale:.3g}, {t.hi / scale:.3g}]"


def _table(res: Any) -> str:
    from northfinder.factors.imu_noise import DPHPSH, UGPSH
    from northfinder.factors.units import ARCSEC, DPH, DPSH, UG, UGPSHZ

    lines = [f"Allan deviation of {res.duration_s:.0f} s at {res.rate_hz:g} Hz "
             f"({len(res.tau)} taus, {res.tau[0]:.3g}-{res.tau[-1]:.3g} s); IEEE Std 952 terms, "
             "95 % intervals"]
    MMPS = 1e-3
    for name, fits, units in (
            ("gyro", res.gyro_fits, (("Q", ARCSEC, "arcsec"), ("N", DPSH, "deg/rt(h)"),
                                     ("B", DPH, "deg/h"), ("K", DPHPSH, "deg/h/rt(h)"),
                                     ("R", DPH / 3600.0, "deg/h^2"))),
            ("accel", res.accel_fits, (("Q", MMPS, "mm/s"), ("N", UGPSHZ, "ug/rt(Hz)"),
                                       ("B", UG, "ug"), ("K", UGPSH, "ug/rt(h)"),
                                       ("R", UG / 3600.0, "ug/h")))):
        lines.append(f"{name:<9}" + "".join(f"{sym + ' [' + u + ']':<26}" for sym, _, u in units)
                     + "chi2/dof")
        for i, f in enumerate(fits):
            cells = [_term(f.fit.terms[t], sc) for t, (_, sc, _) in zip(
                ("quantisation", "random_walk", "bias_instability", "rate_random_walk",
                 "rate_ramp"), units, strict=True)]
            lines.append(f"{name + ' ' + 'xyz'[i]:<9}" + "".join(f"{c:<26}" for c in cells)
                         + f"{f.fit.chi2_dof:.3g}")
    k = res.kalibr()
    lines.append("noise file (SI, axis means; white = the per-sample scatter, "
                 "sqrt(tau0 AVAR(tau0))): " + ", ".join(
        f"{n} = {k[n]:.4g}" for n in ("gyroscope_noise_density", "accelerometer_noise_density",
                                      "gyroscope_random_walk", "accelerometer_random_walk")))
    for sensor in ("gyroscope", "accelerometer"):
        if k[f"{sensor}_random_walk_is_upper_bound"]:
            lines.append(f"{sensor}_random_walk is an UPPER BOUND (flag "
                         f"{sensor}_random_walk_is_upper_bound: true in the YAML / JSON)")
    lines.extend(f"note: {n}" for n in res.notes if not n.startswith(_TURNS))
    return "\n".join(lines)


#: start of the note :mod:`graph.analysis.allan` gives a log whose table turns
_TURNS = "the table turns"


def run(args: argparse.Namespace) -> int:
    """Compute the Allan deviation of one log; returns the exit code."""
    from northfinder.graph.analysis.allan import allan_of_pieces, kalibr_yaml_text, plot_allan
    from northfinder.graph.io.atomic import atomic_open, write_json

    src = Path(args.log)
    options.guard_outputs(args, {"-o": args.output, "--json": args.json, "--plot": args.plot})
    if args.per_decade < 1 or args.per_decade > 100:
        raise NorthfinderError(f"--per-decade must be 1-100, got {args.per_decade}")
    if args.decimate < 1:
        raise NorthfinderError(f"--decimate must be >= 1, got {args.decimate}")
    # streamed one minute at a time, each piece checked as the batch checks a whole log: memory
    # is one piece plus the (decimated) block means
    pieces = options.stream_args_log(args, use_encoder=True)
    with options.stage(args, "allan", "tau") as step:
        res = allan_of_pieces(pieces, args.per_decade, args.decimate,
                              progress=lambda i: step(""))
    for m in pieces.warnings:
        options.warn(args, m)
    if not res.static:
        if args.output:
            raise NorthfinderError(f"{src}: the table turns during this log, so its Allan "
                                   "deviation holds the motion, not the noise; no noise file "
                                   "written: record a static log (the table at rest) for -o")
        options.warn(args, f"{src}: the table turns during this log: the Allan deviation holds "
                           "the motion, not the noise; record a static log for noise densities")
    if args.output:
        text = kalibr_yaml_text(res, name=f"allan {src.stem}", imu_topic=args.imu_topic,
                                source=src.name)
        with atomic_open(args.output, "w") as fh:
            fh.write(text)
    if args.json:
        d = res.to_json_dict()
        d["log"] = str(src)
        write_json(args.json, d)
    if args.plot:
        plot_allan(res, args.plot, title=f"overlapping Allan deviation of {src.name} "
                                         f"({res.duration_s:.0f} s at {res.rate_hz:g} Hz)"
                                         + ("" if res.static else " - the table turns"))
    if not args.quiet:
        print(_table(res))
        for what, out in (("noise model", args.output), ("JSON", args.json),
                          ("plot", args.plot)):
            if out:
                print(f"wrote {what} {out}")
    return 0
