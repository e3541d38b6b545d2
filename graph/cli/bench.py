"""``northfinder bench NAME [options]``: run one of the benchmark scripts (``benchmarks.NAME``).

Each benchmark writes a markdown table, a JSON file and PNG plots into ``--out DIR`` (default
``bench_out/NAME``) and prints the machine, the date and its settings; ``--quick`` is a small
run for CI. ``northfinder bench NAME --help`` lists a benchmark's own options.
"""
from __future__ import annotations

import argparse
import importlib
import os
from collections.abc import Sequence
from typing import Any

from northfinder.graph.errors import NorthfinderError

#: benchmark name -> module
BENCHMARKS: dict[str, str] = {
    "mc": "northfinder.benchmarks.mc",
    "crb": "northfinder.benchmarks.crb",
    "paper": "northfinder.benchmarks.paper",
    "convergence": "northfinder.benchmarks.convergence",
    "speed": "northfinder.benchmarks.speed",
    "io": "northfinder.benchmarks.bench_io",
    "real_instruments": "northfinder.benchmarks.real_instruments",
}

_HELP = {
    "mc": "Monte Carlo accuracy: factor graph vs the paper's KF per table profile",
    "crb": "Cramer-Rao bound of the simulator's model per profile",
    "paper": "the paper's eq. 18, eq. 9/13 and Fig. 5 claims reproduced",
    "convergence": "heading error +-3 sigma against time: window, batch prefixes, KF",
    "speed": "throughput of read / preintegrate / batch / window / KF vs gtsam's ImuFactor",
    "io": "MCAP write/read throughput",
    "real_instruments": "Monte Carlo on real-instrument logs: basic and extended factor graph, "
                        "KF variants, the extended model's CRB, the real-instrument criteria",
}


def register(subparsers: Any) -> None:
    """Add the ``bench`` sub-command."""
    p = subparsers.add_parser(
        "bench", help="run a benchmark (mc, crb, paper, convergence, speed, io, real_instruments)",
        description="Run a benchmark script; everything after NAME goes to the benchmark "
                    "(see 'northfinder bench NAME --help'). Benchmarks: "
                    + "; ".join(f"{k}: {v}" for k, v in _HELP.items()) + ".")
    p.add_argument("name", metavar="NAME", choices=sorted(BENCHMARKS),
                   help="one of " + ", ".join(BENCHMARKS))
    p.add_argument("args", nargs=argparse.REMAINDER, help="options of the benchmark")
    p.set_defaults(func=run)


#: benchmark options that name files the benchmark reads
INPUT_OPTIONS = ("--crb-from", "--summarise", "--log")


def _option_values(argv: Sequence[str], flag: str) -> list[str]:
    """Every value given to ``flag`` in ``argv`` (``--flag V``, ``--flag=V``, or several values
    up to the next option, as argparse's ``nargs='+'`` takes them)."""
    out: list[str] = []
    for i, a in enumerate(argv):
        if a.startswith(flag + "="):
            out.append(a.split("=", 1)[1])
        elif a == flag:
            for v in argv[i + 1:]:
                if v.startswith("--"):
                    break
                out.append(v)
    return out


def guard_bench_outputs(name: str, argv: Sequence[str]) -> None:
    """The output guard of ``bench``, before any work: ``--out DIR`` (default
    ``bench_out/NAME``) must not be a file, and no input the benchmark reads may lie inside it
    (the benchmark writes its tables and JSON there, so e.g. ``mc --crb-from
    bench_out/mc/mc.json`` would overwrite its own input)."""
    outs = _option_values(argv, "--out")
    out = os.path.realpath(outs[-1] if outs else os.path.join("bench_out", name))
    if os.path.exists(out) and not os.path.isdir(out):
        raise NorthfinderError(f"--out {out} exists and is not a folder")
    for flag in INPUT_OPTIONS:
        for value in _option_values(argv, flag):
            real = os.path.realpath(value)
            if real == out or real.startswith(out.rstrip(os.sep) + os.sep):
                raise NorthfinderError(f"{flag} {value} lies inside the output folder --out {out}: "
                                       "the benchmark would overwrite it; choose another --out")


def run(args: argparse.Namespace) -> int:
    """Import ``benchmarks.<name>`` and call its ``main(argv)`` after the output guard."""
    guard_bench_outputs(args.name, args.args)
    mod = importlib.import_module(BENCHMARKS[args.name])
    return int(mod.main(list(args.args)) or 0)
