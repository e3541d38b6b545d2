"""``northfinder calibrate LOG -o arms.yaml``: arm self-calibration for later runs.

Estimates r1, r2, the outer arm and the z-gyro scale factor with their covariance and an
observability verdict; writes a YAML file (Kalibr noise keys on top, a ``northfinder:`` section)
and optionally its JSON twin. ``smooth --calib arms.yaml`` then uses it as a prior.
"""
from __future__ import annotations

import argparse
import sys
from typing import Any

from northfinder.factors.units import MM, PPM
from northfinder.graph.cli import options
from northfinder.graph.io.calibfile import save_calibration


def register(subparsers: Any) -> None:
    """Add the ``calibrate`` sub-command."""
    p = options.add_smoother_command(subparsers, "calibrate", description=__doc__,
                                     help="arm self-calibration -> arms.yaml")
    p.add_argument("-o", "--output", required=True, metavar="YAML",
                   help="calibration file to write (atomically)")
    options.add_config_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Calibrate and write the files."""
    from northfinder.graph.calibration import calibrate

    options.guard_outputs(args, {"-o": args.output, "--json": args.json})
    log, noise, lat, opts = options.model_inputs(args)
    cal, est = calibrate(log, noise, opts, lat_rad=lat, source=str(args.log),
                         **options.fixed_choices(args))
    config = options.effective_config(args)
    save_calibration(cal, args.output, args.json, config=config, rostopic=args.imu_topic,
                     update_rate_hz=log.rate_hz)
    if not args.quiet:
        s = cal.sigmas
        lines = [f"wrote {args.output}" + (f" and {args.json}" if args.json else ""),
                 f"r1 = {cal.r1_m / MM:.4f} +- {s[0] / MM:.4f} mm",
                 f"r2 = {cal.r2_m / MM:.4f} +- {s[1] / MM:.4f} mm",
                 f"outer arm = ({cal.outer_arm_m[0] / MM:.4f}, {cal.outer_arm_m[1] / MM:.4f}) "
                 f"+- ({s[2] / MM:.4f}, {s[3] / MM:.4f}) mm",
                 f"z-gyro scale = {cal.gyro_z_scale / PPM:.3f} +- {s[4] / PPM:.3f} ppm"]
        for k, v in cal.observable.items():
            if not v:
                lines.append(f"{k}: not observable from this log, kept at its prior")
        lines.extend(f"note: {n}" for n in est.notes)
        sys.stdout.write("\n".join(lines) + "\n")
    return 0
