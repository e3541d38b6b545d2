"""``northfinder report LOG -o DIR``: estimate, then write plots and an index page to DIR.

Runs the factor-graph smoother with ``smooth``'s options (batch by default, ``--window S`` for the
sliding window and its time series), then :func:`graph.report.write_report`: heading, arms and
biases with sigmas, whitened residuals and their histogram, table motion, and errors against the
truth when the log is a simulation. The folder is written beside DIR and swapped in whole: an
interrupted report leaves the previous one intact.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from northfinder.graph.analysis.instrument_table import instrument_summary
from northfinder.graph.cli import options
from northfinder.graph.results import estimate_document


def register(subparsers: Any) -> None:
    """Add the ``report`` sub-command."""
    p = options.add_smoother_command(subparsers, "report", description=__doc__,
                                     help="estimate and write a report (PNG plots + index)")
    p.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="report folder (new, empty or a previous report: replaced as a whole)")
    options.add_window_argument(p)
    p.set_defaults(func=run)


def _estimate(args: argparse.Namespace, log: Any, noise: Any, lat: float, opts: Any
              ) -> tuple[Any, Any, Any, Any]:
    """The estimate as ``smooth`` makes it (:func:`options.smooth_log`), its time series
    (window), whitened residuals (batch) and the noise model solved with."""
    from northfinder.graph.analysis.report import whitened_residuals

    if args.window is None and options.show_progress(args):
        sys.stderr.write("northfinder: solving the batch graph...\n")
    est, series, sol, noise, _ = options.smooth_log(args, log, noise, lat, opts)
    return est, series, None if sol is None else whitened_residuals(sol, log), noise


def run(args: argparse.Namespace) -> int:
    """Estimate and write the report; returns the exit code."""
    from northfinder.graph.analysis.report import write_report
    from northfinder.graph.batch import check_duration
    from northfinder.graph.io.atomic import atomic_dir, write_json

    options.guard_outputs(args, {"-o": args.output, "--json": args.json}, dir_outputs=("-o",))
    options.check_model_arguments(args)
    options.check_window(args)
    out, src = Path(args.output), Path(args.log)
    log, noise, lat, opts = options.model_inputs(args)
    check_duration(log, opts)
    est, series, residuals, noise = _estimate(args, log, noise, lat, opts)
    truth = options.usable_truth(args, log)
    with options.stage(args, "report", "plot", 7) as step, atomic_dir(out) as tmp:
        rep = write_report(log, est, series, tmp, truth, residuals=residuals,
                           title=f"northfinder report: {src.name}", progress=step)
    if args.json:
        write_json(args.json, estimate_document(est, noise, args.log, series))
    if not args.quiet:
        sys.stdout.write(est.summary(truth) + "\n")
        sys.stdout.write(instrument_summary(est.extra))
        print(f"wrote report {out / 'index.html'} ({len(rep.files)} files)")
    return 0
