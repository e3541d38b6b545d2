"""``northfinder kf LOG``: the paper's method as a baseline, SINS coarse + fine-alignment KF.

Inertial-frame coarse alignment, then a 12-state zero-velocity KF (``graph.kf``); the
accelerometers are optionally compensated with given arms, ``a0 = ap - w x (w x r) - dw/dt x r``
(paper eq. 20 plus the tangential term), or the arms are carried as filter states (``--augment``).
The log is read once while its KF-interval integrals fit 128 MB (about 9 h at 10 Hz), else
three times (summary, two filter passes), so memory stops growing with its length there.
Prints a summary and writes the estimators' common JSON (plus a convergence ``series``)
atomically.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from northfinder.graph.cli import options
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.results import estimate_document


def register(subparsers: Any) -> None:
    """Add the ``kf`` sub-command."""
    p = subparsers.add_parser(
        "kf", help="baseline: coarse + fine-alignment Kalman filter (paper's method)",
        description="North-finding with the classic SINS alignment: inertial-frame coarse "
                    "alignment, then a 12-state zero-velocity Kalman filter (PSINS alignvn). "
                    "Accelerometer arms: ignored (none), compensated (FILE or "
                    "R1_MM,R2_MM[,DX_MM,DY_MM]) or estimated (--augment).")
    p.add_argument("log", metavar="LOG", help="ROS 2 MCAP log (never modified)")
    p.add_argument("--arms", default="none", metavar="none|FILE|R1_MM,R2_MM[,DX_MM,DY_MM]",
                   help="arms to compensate: none (default), a calibration file from "
                        "'northfinder calibrate', or inner arms in mm (outer arm 0); with "
                        "--augment they are the prior")
    p.add_argument("--augment", action="store_true",
                   help="carry r1, r2 and the outer arm as filter states")
    options.add_imu_argument(p)
    options.add_lat_argument(p)
    options.add_topic_arguments(p)
    p.add_argument("--no-encoder", action="store_true",
                   help="ignore the encoder: report the IMU heading at the first sample")
    p.add_argument("--kf-rate", type=float, default=10.0, metavar="HZ",
                   help="zero-velocity update rate [Hz] (10)")
    p.add_argument("--json", metavar="OUT", help="write the result as JSON (atomically)")
    options.add_quiet_argument(p)
    options.add_config_argument(p)
    p.set_defaults(func=run)


def _arms(text: str) -> Any:
    """``none``, a calibration file or ``R1_MM,R2_MM[,DX_MM,DY_MM]``."""
    from northfinder.graph.kf import parse_arms_mm

    if text.strip().lower() == "none":
        return "none"
    if Path(text).is_file():
        return options.load_calibration_arg("--arms", text)
    if "," not in text:
        raise NorthfinderError(f"--arms {text!r}: no such calibration file "
                               "(use none, FILE or R1_MM,R2_MM[,DX_MM,DY_MM])")
    try:
        return parse_arms_mm(text)
    except ValueError as e:
        raise NorthfinderError(str(e)) from None


def _arms_file(text: str) -> str | None:
    """The calibration file named by ``--arms`` (an input), or None."""
    return text if text.strip().lower() != "none" and Path(text).is_file() else None


def run(args: argparse.Namespace) -> int:
    """Run the KF baseline on one log (:func:`northfinder.api.kf_run`); returns the exit code."""
    from northfinder.api import kf_run
    from northfinder.graph.io.atomic import write_json

    options.guard_outputs(args, {"--json": args.json}, inputs={"--arms": _arms_file(args.arms)})
    if not (args.kf_rate > 0 and args.kf_rate < float("inf")):
        raise NorthfinderError(f"--kf-rate must be a positive number of Hz, got {args.kf_rate}")
    res = kf_run(args.log, imu=args.imu, lat_deg=args.lat, arms=_arms(args.arms),
                 augment=args.augment, kf_rate_hz=args.kf_rate, **options.log_reading_options(args))
    if args.json:
        write_json(args.json, estimate_document(res.estimate, res.noise, args.log,
                                                config=options.effective_config(args)))
    if not args.quiet:
        print(f"{Path(args.log).name}: IMU noise {res.noise.name} ({res.noise_source})")
        truth = options.usable_truth(args, res.head)
        print(res.estimate.summary(truth))
        if truth is not None:
            print("truth: from the log's simulator metadata (the filter did not read it)")
        if args.json:
            print(f"wrote {args.json}")
    return 0
