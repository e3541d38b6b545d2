"""``northfinder demo``: simulate a default 10-minute navigation-grade log, estimate, compare.

The log (reciprocating table, 3 cm inner arms, (10, -8) mm outer arm, encoder) is written to a
temporary MCAP file and read back, so the demo runs the same path as a lab log.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

from northfinder.graph.cli import options
from northfinder.graph.errors import NorthfinderError


def register(subparsers: Any) -> None:
    """Add the ``demo`` sub-command."""
    p = subparsers.add_parser("demo", help="simulate a 10-min navgrade log, estimate, compare",
                              description=__doc__)
    p.add_argument("--duration", type=float, default=600.0, metavar="S", help="log length [s]")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="random seed")
    p.add_argument("--imu", default="navgrade", metavar="{ideal,navgrade,tactical,FILE}")
    p.add_argument("--keep", metavar="LOG", help="keep the simulated log at this path")
    p.add_argument("--window", type=float, default=None, metavar="S",
                   help="also run the sliding-window smoother with this lag")
    p.add_argument("--kf", action="store_true", help="also run the Kalman-filter baselines")
    p.add_argument("--json", metavar="OUT", help="write all results as JSON")
    options.add_quiet_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Simulate, write, read back, smooth, print against the truth."""
    from northfinder.factors.imu_noise import PRESETS
    from northfinder.graph.cli import simulate as cmd_simulate

    if not (args.duration > 0):
        raise NorthfinderError("--duration must be > 0")
    options.check_window(args)
    options.guard_outputs(args, {"--keep": args.keep, "--json": args.json},
                          inputs={"--imu": None if args.imu in PRESETS else args.imu})
    with tempfile.TemporaryDirectory(prefix="northfinder-demo-") as tmp:
        path = Path(args.keep) if args.keep else Path(tmp) / "demo.mcap"
        sim_argv = ["simulate", "-o", str(path), "--duration", str(args.duration), "--seed",
                    str(args.seed), "--imu", args.imu] + (["--quiet"] if args.quiet else [])
        from northfinder.graph.cli.main import build_parser

        parser = build_parser()
        code = cmd_simulate.run(parser.parse_args(sim_argv))
        if code:
            return code
        estimates = _estimate_all(args, parser, path, Path(tmp))
        if args.json:
            from northfinder.graph.io import read_metadata
            from northfinder.graph.io.atomic import write_json
            from northfinder.graph.schema import VERSIONS

            write_json(args.json, {"schema_version": VERSIONS["demo"],
                                   "log": str(path) if args.keep else None,
                                   "truth": read_metadata(path).get("northfinder.truth", {}),
                                   "estimates": estimates})
    return 0


def _estimate_all(args: argparse.Namespace, parser: argparse.ArgumentParser, path: Path,
                  tmp: Path) -> dict[str, Any]:
    """Run smooth (and ``--window`` / ``--kf``) on the demo log, each printing its summary;
    their estimates as JSON, by method."""
    import json

    from northfinder.graph.cli.kf import run as run_kf
    from northfinder.graph.cli.smooth import run as run_smooth

    quiet = ["--quiet"] if args.quiet else []      # errors only, as every command
    runs: list[tuple[str, Any, list[str]]] = [("fg-batch", run_smooth, ["smooth", *quiet])]
    if args.window is not None:
        runs.append(("fg-window", run_smooth, ["smooth", "--window", str(args.window), *quiet]))
    if args.kf:
        from northfinder.graph.io import read_metadata

        tr = read_metadata(path).get("northfinder.truth", {})
        dx, dy = tr["outer_arm_m"]
        arms = f"{tr['r1_m'] * 1e3},{tr['r2_m'] * 1e3},{dx * 1e3},{dy * 1e3}"
        runs += [("kf (none)", run_kf, ["kf", *quiet]),
                 ("kf (truth)", run_kf, ["kf", "--arms", arms, *quiet])]
    estimates: dict[str, Any] = {}
    for i, (name, run_cmd, argv) in enumerate(runs):
        if not args.quiet:
            sys.stdout.write(f"\n== {name} ==\n")
        json_path = tmp / f"estimate-{i}.json"
        run_cmd(parser.parse_args([argv[0], str(path), *argv[1:], "--json", str(json_path)]))
        estimates[name] = json.loads(json_path.read_text())
    return estimates
