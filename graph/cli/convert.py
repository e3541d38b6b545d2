"""``northfinder convert IN -o OUT.mcap --format F``: a Kalibr / PSINS / CSV IMU file as a log.

Formats and their units are in docs/formats.md. The output is a ROS 2 MCAP log in our
conventions with the site (``--lat``, ``--height``) in its ``northfinder.site`` metadata,
written atomically; the input is never modified or overwritten.
"""
from __future__ import annotations

import argparse
import sys
from typing import Any

from northfinder.graph.io import convert as io_convert


def register(subparsers: Any) -> None:
    """Add the ``convert`` sub-command."""
    p = subparsers.add_parser("convert", help="convert a Kalibr / PSINS / CSV IMU file to MCAP",
                              description=__doc__)
    p.add_argument("input", metavar="IN", help="input file (never modified)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.mcap", help="output log")
    p.add_argument("--format", required=True, choices=io_convert.FORMATS, dest="fmt",
                   help="input format (docs/formats.md)")
    p.add_argument("--rate", type=float, metavar="HZ",
                   help="sample rate of increment data: interval 1/HZ for every row "
                        "(default: time-column differences, first row dropped)")
    p.add_argument("--lat", type=float, metavar="DEG", help="site latitude [deg]")
    p.add_argument("--height", type=float, metavar="M", help="site height [m]")
    p.add_argument("--encoder-column", metavar="NAME",
                   help="CSV column with the table angle theta (needs --encoder-unit)")
    p.add_argument("--encoder-unit", choices=tuple(io_convert.ENCODER_UNITS),
                   help="unit of that column")
    p.add_argument("--columns", metavar="MAP",
                   help="csv: t=COL,gx=COL,gy=COL,gz=COL,ax=COL,ay=COL,az=COL (header names)")
    p.add_argument("--time-unit", choices=tuple(io_convert.TIME_UNITS),
                   help="csv: time column unit")
    p.add_argument("--gyro-unit", choices=tuple(io_convert.GYRO_UNITS),
                   help="csv: gyro columns, rates (rad/s, deg/s) or increments (rad, deg)")
    p.add_argument("--accel-unit", choices=tuple(io_convert.ACCEL_UNITS),
                   help="csv: accelerometer columns, rates (m/s^2, g) or increments (m/s)")
    p.add_argument("--samples", choices=io_convert.SAMPLE_KINDS,
                   help="csv with rate columns: interval means or instantaneous values")
    p.add_argument("--bin-dtype", choices=("float64", "float32"), default="float64",
                   help="psins-bin element type (float64)")
    p.add_argument("--quiet", action="store_true", help="no summary line")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Convert; print one summary line."""
    from northfinder.graph.cli.options import guard_outputs

    guard_outputs(args, {"-o": args.output}, inputs={"IN": args.input})
    opts = io_convert.ConvertOptions(
        fmt=args.fmt, rate_hz=args.rate, lat_deg=args.lat, height_m=args.height,
        encoder_column=args.encoder_column, encoder_unit=args.encoder_unit,
        columns=io_convert.parse_column_map(args.columns) if args.columns else {},
        time_unit=args.time_unit, gyro_unit=args.gyro_unit, accel_unit=args.accel_unit,
        samples=args.samples, bin_dtype=args.bin_dtype)
    log = io_convert.convert_file(args.input, args.output, opts)
    if not args.quiet:
        kind = "interval means" if log.interval_mean else "instantaneous samples"
        enc = f", encoder {len(log.t_encoder)} samples" if log.t_encoder is not None else ""
        sys.stdout.write(f"wrote {args.output}: {log.n} IMU samples, {log.duration_s:.3f} s at "
                         f"{log.rate_hz:.6g} Hz, {kind}{enc}\n")
        if "latitude_deg" not in log.site:
            sys.stderr.write("northfinder: warning: no --lat: the estimators will need --lat\n")
    return 0
