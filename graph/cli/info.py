"""``northfinder info LOG``: what is in a log: topics, samples, duration, rate, gaps, site, truth.

Every log ``read_log`` reads is accepted (``format`` names the container; a bag's topic counts
are those of its index). The means are plain averages over the finite IMU samples (SI); ``gaps``
are dropouts longer than the bridgeable ones, ``[t_start, t_end]`` [s]; ``warnings`` are the
findings of :func:`graph.io.validate.inspect_log`, the estimators' checks. A log they would
refuse is still summarised, with the reason under ``problem``, and ``info`` then exits 2 with it.
"""
from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from northfinder.graph.cli import options
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.io.topics import DEFAULT_ENCODER_TOPIC, DEFAULT_IMU_TOPIC


def register(subparsers: Any) -> None:
    """Add the ``info`` sub-command."""
    p = subparsers.add_parser(
        "info", help="summarise a log: topics, samples, rate, gaps, site, truth",
        description="Print what an IMU log holds (MCAP, .mcap.zstd, ROS 1 bag, rosbag2 folder); "
                    "--json writes the same as JSON.")
    p.add_argument("log", metavar="LOG", help="input log: .mcap, .mcap.zstd, .bag, a rosbag2 "
                                              "folder or a folder of .bag files (not modified)")
    p.add_argument("--json", metavar="OUT", help="also write the summary as JSON (atomically)")
    options.add_topic_arguments(p)
    options.add_quiet_argument(p)
    p.set_defaults(func=run)


def summarize(path: str | Path, imu_topic: str = DEFAULT_IMU_TOPIC,
              encoder_topic: str = DEFAULT_ENCODER_TOPIC, joint_name: str | None = None
              ) -> dict[str, Any]:
    """The ``info`` dictionary of a log (JSON-ready: lists, floats, strings).

    Raises
    ------
    graph.io.LogReadError
        When the file is not a readable IMU log.
    """
    from northfinder.graph.io import LogWarning, read_log_scan
    from northfinder.graph.io.foreign import describe_format
    from northfinder.graph.io.validate import find_gaps, inspect_log, unusable_rows

    p = Path(path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", LogWarning)
        log, scan = read_log_scan(p, imu_topic, encoder_topic, joint_name=joint_name)
    read_warnings = [str(w.message) for w in caught if issubclass(w.category, LogWarning)]

    finite = ~unusable_rows(log.omega_ib_b, log.f_ib_b)
    mean_w = log.omega_ib_b[finite].mean(axis=0) if finite.any() else np.full(3, np.nan)
    mean_f = log.f_ib_b[finite].mean(axis=0) if finite.any() else np.full(3, np.nan)
    problem = None
    check_warnings: list[str] = []
    try:
        chk = inspect_log(log)
        gaps, rate, bridged = chk.gaps, chk.rate_hz, chk.bridged
        check_warnings = chk.warnings
    except NorthfinderError as e:
        problem = str(e)
        ordered = np.all(np.diff(log.t) > 0)
        gaps = find_gaps(log) if ordered else []
        step = float(np.median(np.diff(log.t))) if log.n > 1 else 0.0
        rate, bridged = (1.0 / step if step > 0 else 0.0), 0   # all stamps equal: no rate
    out: dict[str, Any] = {
        "file": str(p),
        "size_bytes": _size_bytes(p),
        "format": describe_format(p),
        "profile": scan.profile,
        "topics": [{"topic": t.topic, "type": t.type, "count": t.count} for t in scan.topics],
        "imu_topic": imu_topic,
        "encoder_topic": encoder_topic if log.t_encoder is not None else None,
        "samples": log.n,
        "encoder_samples": 0 if log.t_encoder is None else int(len(log.t_encoder)),
        "duration_s": log.duration_s,
        "rate_hz": float(rate),
        "interval_mean": log.interval_mean,
        "t0_ns": int(log.t0_ns),
        "gaps": [[float(a), float(b)] for a, b in gaps],
        "bridged_dropouts": int(bridged),
        "site": log.site,
        "mean_gyro_radps": [float(x) for x in mean_w],
        "mean_accel_mps2": [float(x) for x in mean_f],
        "output_counts": _counts(log, finite),
        "warnings": read_warnings + check_warnings,
    }
    if log.truth is not None:
        out["truth"] = log.truth
    if problem is not None:
        out["problem"] = problem
    return out


def _counts(log: Any, finite: np.ndarray) -> dict[str, list[float | None]]:
    """Each axis's output quantum (factors.output_counts; None: not quantised): gyro [rad],
    accelerometer [m/s]."""
    from northfinder.factors.output_counts import MAX_SAMPLES, log_quanta

    head = np.flatnonzero(finite)[:MAX_SAMPLES]     # the rows examined: no copy of a long log
    if len(head) < 2:
        return {"gyro_rad": [None] * 3, "accel_mps": [None] * 3}
    g, a = log_quanta(log.t[head], log.omega_ib_b[head], log.f_ib_b[head])
    return {"gyro_rad": g, "accel_mps": a}


def _size_bytes(p: Path) -> int:
    """Size of a file, or of all files under a folder (a bag folder) [bytes]."""
    if p.is_dir():
        return sum(f.stat().st_size for f in p.rglob("*") if f.is_file())
    return p.stat().st_size


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.10g}"
    if isinstance(v, (dict, list)):
        return json.dumps(v, sort_keys=True, default=str)
    return str(v)


def _counts_text(counts: dict[str, list[float | None]]) -> str:
    """``gyro 0.1 arcsec, accel 1.22 mm/s`` (per axis where the axes differ; ``-``: not
    quantised)."""
    from northfinder.factors.units import ARCSEC, MM

    def one(qs: list[float | None], unit: float) -> str:
        shown = ["-" if q is None else f"{q / unit:.4g}" for q in qs]
        return shown[0] if len(set(shown)) == 1 else " / ".join(shown)

    g, a = one(counts["gyro_rad"], ARCSEC), one(counts["accel_mps"], MM)
    if g == "-" and a == "-":
        return "none (the rates are not whole increment counts)"
    return f"gyro {g} arcsec, accel {a} mm/s per count"


def render(info: dict[str, Any]) -> str:
    """Human-readable text of a :func:`summarize` dictionary."""
    lines = [f"file             {info['file']} ({info['size_bytes'] / 1e6:.3g} MB, "
             f"{info['format']}, profile {info['profile'] or '-'})"]
    w = max((len(t["topic"]) for t in info["topics"]), default=0)
    wt = max((len(t["type"]) for t in info["topics"]), default=0)
    for i, t in enumerate(info["topics"]):
        head = "topics" if i == 0 else ""
        lines.append(f"{head:16s} {t['topic']:{w}s}  {t['type']:{wt}s}  {t['count']}")
    lines += [
        f"samples          {info['samples']} (encoder {info['encoder_samples']})",
        f"duration_s       {info['duration_s']:.6g}",
        f"rate_hz          {info['rate_hz']:.6g}",
        f"interval_mean    {info['interval_mean']}",
    ]
    gaps = info["gaps"]
    lines.append("gaps             " + ("none" if not gaps else
                                        f"{len(gaps)}: " + ", ".join(
                                            f"[{a:.3f}, {b:.3f}]" for a, b in gaps[:10])
                                        + (" ..." if len(gaps) > 10 else "")))
    if info["bridged_dropouts"]:
        lines.append(f"bridged          {info['bridged_dropouts']} short dropout(s)")
    site = info["site"] or {}
    lines.append("site             " + (", ".join(f"{k}={_fmt(v)}" for k, v in site.items())
                                       or "(none)"))
    if "truth" in info:
        lines.append("truth            " + ", ".join(f"{k}={_fmt(v)}"
                                                      for k, v in info["truth"].items()))
    lines.append("mean_gyro_radps  " + "  ".join(f"{x:+.6e}" for x in info["mean_gyro_radps"]))
    lines.append("mean_accel_mps2  " + "  ".join(f"{x:+.6f}" for x in info["mean_accel_mps2"]))
    lines.append("output counts    " + _counts_text(info["output_counts"]))
    for i, msg in enumerate(info["warnings"]):
        lines.append(f"{'warnings' if i == 0 else '':16s} {msg}")
    if "problem" in info:
        lines.append(f"problem          {info['problem']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Print the summary (and write --json); returns the exit code."""
    from northfinder.graph.io.atomic import write_json

    options.guard_outputs(args, {"--json": args.json})
    info = summarize(args.log, args.imu_topic, args.encoder_topic, args.joint)
    if not args.quiet:
        print(render(info))
    if args.json:
        from northfinder.graph.schema import VERSIONS

        write_json(args.json, {"schema_version": VERSIONS["info"], **info})
    if "problem" in info:
        raise NorthfinderError(f"{args.log}: the estimators refuse this log: {info['problem']}")
    return 0
