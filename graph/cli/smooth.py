"""``northfinder smooth LOG``: factor-graph estimate of heading, biases and arms with sigmas.

Batch over the whole log by default; ``--window S`` runs the fixed-lag sliding-window smoother.
``--tolerances FILE`` adds a "model" uncertainty beside the statistical sigma: the instrument
terms the model does not estimate, at their datasheet limits, through the sensitivities of the
log's own motion (graph.analysis.budget; batch only).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from northfinder.graph.analysis.instrument_table import instrument_summary
from northfinder.graph.cli import options
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.io.atomic import atomic_dir, write_json
from northfinder.graph.results import estimate_document


def register(subparsers: Any) -> None:
    """Add the ``smooth`` sub-command."""
    p = options.add_smoother_command(subparsers, "smooth", description=__doc__,
                                     help="factor-graph heading, biases and arms with sigmas")
    options.add_window_argument(p)
    options.add_config_argument(p)
    p.add_argument("--report", metavar="DIR",
                   help="also write plots and an index page to DIR (replaced as a whole)")
    p.add_argument("--mcap-out", metavar="FILE",
                   help="also write the estimates over time as JSON-message MCAP channels "
                        "(Foxglove / PlotJuggler; see docs/formats.md), atomically")
    p.add_argument("--tolerances", metavar="FILE",
                   help="YAML/TOML datasheet limits of the terms the model does not estimate "
                        "(gyro_scale_ppm, accel_misalignment_arcsec, ...): adds a model "
                        "uncertainty beside the statistical sigma (batch only)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the smoother; print a summary; write JSON."""
    options.guard_outputs(args, {"--json": args.json, "--report": args.report,
                                 "--mcap-out": args.mcap_out}, dir_outputs=("--report",),
                          inputs={"--tolerances": args.tolerances})
    options.check_model_arguments(args)
    options.check_window(args)
    tolerances = _read_tolerances(args)
    if args.window is not None and not args.report:
        return _run_window_streaming(args)
    log, noise, lat, opts = options.model_inputs(args)
    # with --window here (--report): the log in memory, the streamed run's choices
    est, series, sol, noise, opts = options.smooth_log(args, log, noise, lat, opts)
    if tolerances is not None:
        est = _with_model_uncertainty(args, est, log, noise, opts, lat, tolerances)
    truth = options.usable_truth(args, log)
    if args.json:
        write_json(args.json, _result(args, est, noise, series))
    if args.mcap_out:
        _write_mcap_out(args, _result(args, est, noise, None), log, series, sol)
    if args.report:
        from northfinder.graph.analysis.report import whitened_residuals, write_report

        res = whitened_residuals(sol, log) if args.window is None else None
        with atomic_dir(args.report) as tmp:
            write_report(log, est, series, tmp, truth, residuals=res)
    if not args.quiet:
        sys.stdout.write(est.summary(truth) + "\n")
        sys.stdout.write(instrument_summary(est.extra))
        if "model_uncertainty" in est.extra:
            from northfinder.graph.analysis.budget import format_model_uncertainty

            sys.stdout.write(format_model_uncertainty(est.extra["model_uncertainty"],
                                                      est.extra["model_uncertainty_budget"])
                             + "\n")
        _say_written(args)
    return 0


def _say_written(args: argparse.Namespace) -> None:
    """One "wrote ..." line per output file, as every command prints them."""
    for out in (args.json, getattr(args, "mcap_out", None)):
        if out:
            sys.stdout.write(f"wrote {out}\n")
    if getattr(args, "report", None):
        sys.stdout.write(f"wrote report {Path(args.report) / 'index.html'}\n")


def _read_tolerances(args: argparse.Namespace) -> dict[str, Any] | None:
    """``--tolerances FILE`` read and checked before any work (None without it)."""
    if args.tolerances is None:
        return None
    from northfinder.graph.analysis.budget import read_tolerances, term_limits
    from northfinder.graph.io.atomic import check_input_file

    if args.window is not None:
        raise NorthfinderError("--tolerances needs the batch smoother (the budget re-simulates "
                               "the whole log): drop --window")
    check_input_file("--tolerances", args.tolerances)
    try:
        tol = read_tolerances(args.tolerances)
        term_limits(tol)
    except ValueError as e:
        raise NorthfinderError(f"--tolerances {args.tolerances}: {e}") from None
    return tol


def _with_model_uncertainty(args: argparse.Namespace, est: Any, log: Any, noise: Any,
                            opts: Any, lat: float, tolerances: dict[str, Any]) -> Any:
    """``est`` with ``extra["model_uncertainty"]`` (statistical sigmas unchanged)."""
    from dataclasses import replace

    from northfinder.graph.analysis.budget import log_model_uncertainty

    try:
        part = log_model_uncertainty(log, est, noise, opts, lat, tolerances)
    except ValueError as e:
        raise NorthfinderError(f"--tolerances: {str(e).splitlines()[0]}") from None
    part["model_uncertainty_budget"]["tolerances"] = str(args.tolerances)
    return replace(est, extra={**est.extra, **part})


def _run_window_streaming(args: argparse.Namespace) -> int:
    """``--window``: :func:`northfinder.api.window_run` streams the file slice by slice, every
    piece checked as the batch checks the whole log (memory bounded by the lag, not the log)."""
    from northfinder.api import window_run

    res = window_run(args.log, window_s=args.window, imu=args.imu, lat_deg=args.lat,
                     keyframe_s=args.keyframe_s, arm_prior_mm=args.arm_prior_mm,
                     tilt_arcsec=args.tilt_arcsec, robust=args.robust,
                     bias_segment_s=args.bias_segment_s,
                     instrument_model=options.requested_instrument_model(args),
                     moving_base=True if args.moving_base else (False if args.fixed_base else None),
                     calib=args.calib, progress=options.show_progress(args),
                     **options.log_reading_options(args))
    est = res.estimate
    if args.json:
        write_json(args.json, _result(args, est, res.noise, res.series))
    if args.mcap_out:
        _write_mcap_out(args, _result(args, est, res.noise, None), res.head, res.series, None)
    if not args.quiet:
        sys.stdout.write(est.summary(options.usable_truth(args, res.head)) + "\n")
        sys.stdout.write(instrument_summary(est.extra))
        _say_written(args)
    if est.extra.get("interrupted"):
        sys.stderr.write("northfinder: interrupted: wrote the estimate from the data so far\n")
        return 130
    return 0


def _write_mcap_out(args: argparse.Namespace, est_json: dict[str, Any], log: Any, series: Any,
                    sol: Any) -> None:
    """``--mcap-out``: the window's series, or the batch's keyframes and whitened residuals
    (graph/io/estimate_mcap.py), with the final estimate as metadata."""
    from northfinder.graph.io.estimate_mcap import keyframe_attitudes, write_estimate_mcap

    keyframes = residuals = None
    if sol is not None:
        from northfinder.graph.analysis.report import whitened_residuals

        keyframes, residuals = keyframe_attitudes(sol, log), whitened_residuals(sol, log)
    write_estimate_mcap(args.mcap_out, est_json, t0_ns=log.t0_ns, series=series,
                        keyframes=keyframes, residuals=residuals)


def _result(args: argparse.Namespace, est: Any, noise: Any, series: Any) -> dict[str, Any]:
    """The JSON of the estimate with the options it was made with (``"config"``)."""
    return estimate_document(est, noise, args.log, series, config=options.effective_config(args))
