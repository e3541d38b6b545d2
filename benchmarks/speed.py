"""Speed against the floor: every stage and every command as a ratio to reading the log.

For a navgrade reciprocating log (200 Hz, with encoder) of each size it measures, in one run:

* **stages, in process**: ``read`` (``graph.io.read_log`` of the MCAP file: the floor),
  ``validate`` (``graph.io.validate.check_log``), then the batch (``smooth_batch``), the window
  (``smooth_window``, 60 s) and the KF (``run_kf``, arms ignored as ``northfinder kf``) on the
  read log, each split into the stages it reports in ``Estimate.extra["timing_s"]``
  (preintegrate, build, solve, covariances; the KF's integrate, pass1, pass2, results) and
  ``write`` (its JSON document written to a file); a stage an estimator does not report is
  "-". Every number is a ratio to ``read`` of the same log in the same run.
* **end to end**: ``northfinder info``, ``smooth``, ``smooth --window 60`` (also with
  ``--bias-segment-s 300``), each of them again with ``--no-encoder``, and ``kf`` as
  subprocesses (wall time from fork to exit, the peak RSS of that process from ``os.wait4``), the
  minimum over ``--repeat`` runs, as ratios to ``info`` (targets: the batch and the KF 3x, the
  window 4x).
* **linearity**: seconds per hour of log at each size, worst / best, and the fit
  ``wall = fixed + marginal x hours`` with its largest deviation: each command end to end and
  each estimator's call in process (without the interpreter's fixed start).

``--memory`` instead runs ``smooth --window 60`` on a 24 h log and ``smooth`` on a 4 h log
and prints their peak RSS against the memory targets (300 MB, 2 GB). ``--gtsam`` adds the
cross-check with gtsam's C++ ImuFactor chain (:mod:`.gtsam_chain`; off by default: it feeds
the samples one Python call each).

Run: ``python -m northfinder.benchmarks.speed [--quick] [--sizes 10,60,240] [--repeat N]
[--rate-hz 200]`` (sizes in minutes; quick: 0.3 and 0.6 min).
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from northfinder.benchmarks import common as C
from northfinder.factors.units import ARCSEC

#: the stage columns, in pipeline order (an estimator's other timing keys are listed after)
STAGES = ("validate", "preintegrate", "build", "solve", "covariances", "integrate", "pass1",
          "pass2", "results", "write", "total")
#: end-to-end commands: label -> arguments after ``northfinder``
COMMANDS: dict[str, list[str]] = {
    "info": ["info"], "smooth": ["smooth"], "smooth --window 60": ["smooth", "--window", "60"],
    "smooth --window 60 --bias-segment-s 300": ["smooth", "--window", "60", "--bias-segment-s",
                                                "300"],
    "smooth --no-encoder": ["smooth", "--no-encoder"],
    "smooth --window 60 --no-encoder": ["smooth", "--window", "60", "--no-encoder"],
    "smooth --window 60 --bias-segment-s 300 --no-encoder": [
        "smooth", "--window", "60", "--bias-segment-s", "300", "--no-encoder"],
    "kf": ["kf"]}
#: the speed targets, end to end on the 1 h log (ratio to info): the batch 3x, the window 4x,
#: with and without the encoder
TARGETS = {c: (3.0 if c.split(" --no")[0] in ("smooth", "kf") else 4.0)
           for c in COMMANDS if c != "info"}
#: the memory targets [MB]: the window on 24 h, the batch on 4 h
MEMORY_TARGETS_MB = {"smooth --window 60": (1440.0, 300.0), "smooth": (240.0, 2000.0)}


def write_log(minutes: float, tmpdir: Path, seed: int = 7,
              rate_hz: float = C.RATE_HZ) -> tuple[Path, Any, float]:
    """Simulate and write the benchmark log (``rate_hz`` [Hz]); (path, scenario, seconds it
    took)."""
    from northfinder.graph.io import LogWriter
    from northfinder.sim import simulate_chunks

    sc = C.make_scenario("reciprocating", seed, minutes * 60.0, rate_hz=rate_hz)
    path = tmpdir / f"speed_{minutes:g}min.mcap"
    t0 = time.perf_counter()
    with LogWriter(path, site=sc.site_dict(), truth=sc.truth_dict()) as wr:
        for ch in simulate_chunks(sc, 60.0):
            wr.write_imu(ch.t, ch.omega_ib_b, ch.f_ib_b)
            wr.write_encoder(ch.t_encoder, ch.theta_encoder)
    return path, sc, time.perf_counter() - t0


def _timed(fn: Callable[[], Any]) -> tuple[Any, float, str | None]:
    t0 = time.perf_counter()
    r, err = C.safe_call(fn)
    return r, time.perf_counter() - t0, err


def _estimators(noise: Any) -> dict[str, Callable[[Any], Any]]:
    """name -> function of the read log returning an Estimate."""
    def batch(log: Any) -> Any:
        from northfinder.graph.batch import smooth_batch
        return smooth_batch(log, noise)

    def window(log: Any) -> Any:
        from northfinder.graph.model import ModelOptions
        from northfinder.graph.window import smooth_window
        return smooth_window(log, noise, ModelOptions(), window_s=60.0).estimate

    def kf(log: Any) -> Any:
        from northfinder.graph.kf import run_kf
        return run_kf(log, noise)

    return {"batch": batch, "window (60 s)": window, "kf": kf}


def stage_rows(path: Path, minutes: float, truth_rad: float, tmpdir: Path,
               names: Sequence[str], repeat: int = 1) -> list[dict[str, Any]]:
    """Read, validate and run each estimator of ``names`` in this process: one row each, the
    stages in seconds (NaN: not reported) and as ratios to the read; each estimator runs
    ``repeat`` times and its fastest run is reported (the first call of a process also pays
    lazy imports and thread start-up, which a per-hour comparison should not charge to the
    shortest log)."""
    from northfinder.graph.io import read_log
    from northfinder.graph.io.atomic import write_json
    from northfinder.graph.io.validate import check_log

    log, t_read, err = _timed(lambda: read_log(path))
    if log is None:
        raise ValueError(f"cannot read the benchmark log {path}: {err}")
    checked, t_val, err = _timed(lambda: check_log(log))
    log = checked[0] if checked is not None else log
    rows = [{"minutes": minutes, "estimator": "read", "read_s": t_read,
             "stages_s": {"validate": t_val}, "other": "", "error": err,
             "heading_err_arcsec": math.nan, "heading_sigma_arcsec": math.nan}]
    noise = C.noise_model("navgrade")
    for name, fn in _estimators(noise).items():
        if name not in names:
            continue
        est, wall, err = _timed(lambda fn=fn: fn(log))
        for _ in range(repeat - 1):
            again = _timed(lambda fn=fn: fn(log))
            if again[0] is not None and again[1] < wall:
                est, wall, err = again
        stages: dict[str, float] = {}
        other = ""
        if est is not None:
            t = dict(est.extra.get("timing_s", {}))
            stages = {k: float(v) for k, v in t.items() if k in STAGES and k != "read"}
            other = ", ".join(f"{k} {float(v):.3g} s" for k, v in t.items()
                              if k not in STAGES and k != "read")
            _, t_write, _ = _timed(lambda est=est: write_json(tmpdir / "est.json",
                                                              est.to_json_dict()))
            stages["write"] = t_write
        stages["total"] = wall
        e = math.nan if est is None else \
            ((est.heading - truth_rad + math.pi) % (2 * math.pi) - math.pi) / ARCSEC
        rows.append({"minutes": minutes, "estimator": name, "read_s": t_read, "stages_s": stages,
                     "other": other, "error": err, "heading_err_arcsec": e,
                     "heading_sigma_arcsec": math.nan if est is None
                     else est.heading_sigma / ARCSEC})
    return rows


#: a small Python that forks the command and reports its wall time and its own peak RSS: a
#: child forked from this (large) process would start with this process's RSS as its high-water
#: mark (Linux keeps it across exec), so the command is forked from this small one instead
_WRAPPER = """import os, sys, time
t0 = time.perf_counter()
pid = os.fork()
if pid == 0:
    os.execv(sys.argv[1], sys.argv[1:])
_, status, usage = os.wait4(pid, 0)
sys.stderr.write(f"\\nNF_SPEED {time.perf_counter() - t0!r} {usage.ru_maxrss}\\n")
sys.exit(os.waitstatus_to_exitcode(status))
"""


def run_command(argv: Sequence[str], tmpdir: Path) -> tuple[float, float]:
    """Run ``python -m northfinder ARGV``; (wall from fork to exit [s], peak RSS of that
    process [MB] from ``os.wait4``). ValueError (one line) if it fails."""
    err = tmpdir / "stderr.txt"
    with open(err, "wb") as fh:
        rc = subprocess.call([sys.executable, "-S", "-c", _WRAPPER, sys.executable, "-m",
                              "northfinder", *argv], stdout=subprocess.DEVNULL, stderr=fh,
                             stdin=subprocess.DEVNULL)
    lines = err.read_text(errors="replace").strip().splitlines()
    if rc or not lines or not lines[-1].startswith("NF_SPEED "):
        msg = next((ln for ln in reversed(lines) if ln.strip() and
                    not ln.startswith("NF_SPEED")), "no message")
        raise ValueError(f"northfinder {' '.join(argv)} failed ({rc}): {msg}")
    _, wall, rss_kb = lines[-1].split()
    return float(wall), float(rss_kb) / 1024.0


def command_rows(path: Path, minutes: float, tmpdir: Path, repeat: int,
                 commands: Sequence[str]) -> list[dict[str, Any]]:
    """Each command on the log, ``repeat`` times interleaved (so that the machine's load hits
    every command alike); the minimum wall and the largest peak RSS of each."""
    walls: dict[str, list[float]] = {c: [] for c in commands}
    rss: dict[str, float] = {c: 0.0 for c in commands}
    for _ in range(repeat):
        for c in commands:
            w, r = run_command([*COMMANDS[c][:1], str(path), *COMMANDS[c][1:]], tmpdir)
            walls[c].append(w)
            rss[c] = max(rss[c], r)
    return [{"minutes": minutes, "command": c, "wall_s": min(walls[c]), "walls_s": walls[c],
             "peak_rss_mb": rss[c]} for c in commands]


def _ratio(x: float, ref: float) -> float:
    return x / ref if ref > 0 and math.isfinite(x) else math.nan


def stage_table(rows: Sequence[dict[str, Any]]) -> str:
    """The stage table: seconds of read, then every stage as a ratio to read."""
    heads = ["log [min]", "estimator", "read [s]", *[f"{s} /read" for s in STAGES],
             "heading err [\"]", "σ [\"]", "other stages", "error"]
    out = []
    for r in rows:
        st = r["stages_s"]
        out.append([r["minutes"], r["estimator"], r["read_s"],
                    *[_ratio(st.get(s, math.nan), r["read_s"]) for s in STAGES],
                    r["heading_err_arcsec"], r["heading_sigma_arcsec"], r["other"] or "-",
                    r["error"] or "-"])
    return C.md_table(heads, out)


def command_table(rows: Sequence[dict[str, Any]]) -> str:
    """End-to-end table: wall, ratio to info of the same size, peak RSS, real-time factor."""
    info = {r["minutes"]: r["wall_s"] for r in rows if r["command"] == "info"}
    out = []
    for r in rows:
        ref = info.get(r["minutes"], math.nan)
        target = TARGETS.get(r["command"])
        out.append([r["minutes"], r["command"], r["wall_s"], _ratio(r["wall_s"], ref),
                    "-" if target is None else f"<= {target:g}", r["peak_rss_mb"],
                    r["minutes"] * 60.0 / r["wall_s"] if r["wall_s"] > 0 else math.nan,
                    " ".join(f"{w:.3g}" for w in r["walls_s"])])
    return C.md_table(["log [min]", "command", "wall [s]", "/info", "target", "peak RSS [MB]",
                       "real-time factor", "all runs [s]"], out)


def affine_fit(minutes: Sequence[float], wall_s: Sequence[float]) -> tuple[float, float, float]:
    """``wall = a + b T`` fitted to the sizes ``T`` (weighted by ``1 / wall``: every size counts
    alike): ``a`` [s] the fixed cost (interpreter start, imports, the coarse alignment's fixed
    10 min), ``b`` [s per hour of log] the marginal cost, and the largest relative deviation of
    a size from the fit. NaN with fewer than three sizes (two always fit)."""
    T = np.asarray(minutes, dtype=float) / 60.0
    w = np.asarray(wall_s, dtype=float)
    if len(T) < 3 or np.any(w <= 0):
        return math.nan, math.nan, math.nan
    A = np.stack([np.ones_like(T), T], axis=1) / w[:, None]
    a, b = np.linalg.lstsq(A, np.ones_like(w), rcond=None)[0]
    return float(a), float(b), float(np.max(np.abs((a + b * T) / w - 1.0)))


def linearity(rows: Sequence[dict[str, Any]],
              stages: Sequence[dict[str, Any]] = ()
              ) -> tuple[str, dict[str, float], dict[str, dict[str, float]]]:
    """Seconds per hour of log at each size and worst / best, and the affine fit
    (:func:`affine_fit`): each command end to end (with the interpreter's start, a fixed cost),
    and each estimator's call in process (``total``)."""
    walls = [(r["command"], r["minutes"], r["wall_s"]) for r in rows]
    walls += [(f"{r['estimator']} (in process)", r["minutes"], r["stages_s"]["total"])
              for r in stages if "total" in r["stages_s"]]
    sizes = sorted({m for _, m, _ in walls})
    out, spread, affine = [], {}, {}
    for c in dict.fromkeys(name for name, _, _ in walls):
        per_h = {m: w / (m / 60.0) for name, m, w in walls if name == c}
        vals = [per_h[m] for m in sizes if m in per_h]
        spread[c] = max(vals) / min(vals) if vals and min(vals) > 0 else math.nan
        mins = [m for m in sizes if m in per_h]
        a, b, dev = affine_fit(mins, [per_h[m] * m / 60.0 for m in mins])
        affine[c] = {"fixed_s": a, "s_per_h": b, "max_deviation": dev}
        out.append([c, *[per_h.get(m, math.nan) for m in sizes], spread[c], a, b,
                    f"{100 * dev:.1f} %" if math.isfinite(dev) else "-"])
    return C.md_table(["run", *[f"s per h at {m:g} min" for m in sizes], "worst / best",
                       "fit: fixed [s]", "fit: s per h", "max deviation from fit"],
                      out), spread, affine


def _machine_line() -> str:
    """CPU, cores and the load average now (the machine may be shared)."""
    try:
        load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        load = "unknown"
    return f"{C.cpu_model()}, {os.cpu_count()} cores, load average (1, 5, 15 min) {load}"


def _versions() -> str:
    from importlib import metadata

    def v(name: str) -> str:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return "not installed"
    return ", ".join(f"{n} {v(n)}" for n in ("northfinder", "numpy", "gtsam", "mcap"))


def _gtsam_rows(path: Path, minutes: float, truth_rad: float) -> list[list[Any]]:
    from northfinder.benchmarks.gtsam_chain import gtsam_imu_chain
    from northfinder.graph.io import read_log

    log = read_log(path)
    r, wall, err = _timed(lambda: gtsam_imu_chain(log, C.noise_model("navgrade")))
    if r is None:
        return [[minutes, wall, math.nan, math.nan, f"FAILED: {err}"]]
    e = ((r["heading"] - truth_rad + math.pi) % (2 * math.pi) - math.pi) / ARCSEC
    return [[minutes, wall, e, r["heading_sigma"] / ARCSEC,
             f"integrate {r['integrate_s']:.1f} s, solve {r['solve_s']:.1f} s"]]


def _sizes(text: str) -> list[float]:
    try:
        sizes = [float(s) for s in text.split(",")]
    except ValueError:
        raise ValueError(f"--sizes must be minutes separated by commas, got {text!r}") from None
    if any(not 0.2 <= s <= 1440 for s in sizes):
        raise ValueError("each size must be within 0.2-1440 min")
    return sizes


def _parser() -> Any:
    p = C.base_parser("speed", "Every stage and command of batch, window and KF as a ratio "
                               "to reading the log.")
    p.add_argument("--sizes", default=None, help="log lengths [min], comma-separated "
                                                 "(10,60,240; quick 0.3,0.6)")
    p.add_argument("--repeat", type=int, default=None,
                   help="runs of each command per size, minimum reported (1; quick 1)")
    p.add_argument("--estimators", default="batch,window,kf",
                   help="in-process stage rows: comma-separated subset of batch,window,kf")
    p.add_argument("--commands", default=",".join(COMMANDS),
                   help=f"end-to-end commands, comma-separated subset of {','.join(COMMANDS)}"
                        " (info is always run: it is the reference)")
    p.add_argument("--gtsam", action="store_true",
                   help="also the gtsam ImuFactor chain cross-check (slow)")
    p.add_argument("--memory", action="store_true",
                   help="only the memory targets: smooth --window 60 on 24 h, smooth on 4 h")
    p.add_argument("--rate-hz", type=float, default=C.RATE_HZ,
                   help=f"sample rate of the benchmark log [Hz] ({C.RATE_HZ:g})")
    p.add_argument("--tmp", default=None, help="directory for the temporary MCAP files")
    return p


def _parse(argv: Sequence[str] | None) -> tuple[Any, list[float], list[str], list[str]]:
    args = _parser().parse_args(argv)
    sizes = _sizes(args.sizes or ("0.3,0.6" if args.quick else "10,60,240"))
    if args.repeat is None:
        args.repeat = 1
    if not 1 <= args.repeat <= 20:
        raise ValueError("--repeat must be 1-20")
    if not 10.0 <= args.rate_hz <= 2000.0:
        raise ValueError("--rate-hz must be 10-2000")
    est = [e.strip() for e in args.estimators.split(",") if e.strip()]
    bad = [e for e in est if e not in ("batch", "window", "kf")]
    cmds = ["info", *(c.strip() for c in args.commands.split(",")
                      if c.strip() and c.strip() != "info")]
    bad += [c for c in cmds if c not in COMMANDS]
    if bad:
        raise ValueError(f"unknown estimator or command {', '.join(bad)}")
    names = [n for n in _estimators(None) if n.split()[0] in est]
    return args, sizes, names, cmds


def memory_mode(out: Any, tmpdir: Path, settings: dict[str, Any]) -> int:
    """Peak RSS of the window on 24 h and the batch on 4 h against the targets."""
    rows = []
    for cmd, (minutes, target) in MEMORY_TARGETS_MB.items():
        path, _, t_sim = write_log(minutes, tmpdir)
        wall, rss = run_command([*COMMANDS[cmd][:1], str(path), *COMMANDS[cmd][1:]], tmpdir)
        rows.append([minutes, cmd, wall, rss, target, "yes" if rss <= target else "NO"])
        print(f"  {minutes:g} min {cmd}: {wall:.1f} s, peak RSS {rss:.0f} MB "
              f"(target {target:g} MB; log written in {t_sim:.0f} s)", flush=True)
        path.unlink()
    md = "## Memory\n\n" + C.md_table(["log [min]", "command", "wall [s]", "peak RSS [MB]",
                                       "target [MB]", "met"], rows) + "\n"
    out.write(settings, md, {"memory": rows})
    print(md)
    return 0


def _body(stages: list[dict[str, Any]], cmds: list[dict[str, Any]],
          gtsam: list[list[Any]]) -> tuple[str, dict[str, Any]]:
    """The report's markdown and the linearity figures (``spread``, ``affine``)."""
    lin, spread, affine = linearity(cmds, stages)
    md = ("## Stages in process (ratio to read of the same log, this run)\n\n"
          + stage_table(stages)
          + "\n\n\"-\": the estimator does not report that stage (Estimate.extra[\"timing_s\"])."
            " total: the estimator's call, without read and validate.\n\n"
          "## End to end (subprocesses, ratio to `northfinder info` of the same log)\n\n"
          + command_table(cmds) + "\n\n## Linearity (seconds per hour of log)\n\n" + lin
          + "\n\nfit: ``wall = fixed + (s per h) x hours`` over the sizes (three or more), each"
            " size weighted alike; its largest deviation says how far the cost is from linear"
            " once the fixed start is counted.\n")
    if gtsam:
        md += ("\n## gtsam ImuFactor chain (cross-check; rectangle rule, no arm terms)\n\n"
               + C.md_table(["log [min]", "wall [s]", "heading err [\"]", "σ [\"]", "note"],
                            gtsam) + "\n")
    return md, {"spread": spread, "affine": affine}


def _plot(out: Any, cmds: Sequence[dict[str, Any]], rate_hz: float) -> None:
    C.use_agg()
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for c in dict.fromkeys(r["command"] for r in cmds):
        rr = [r for r in cmds if r["command"] == c]
        ax.semilogx([r["minutes"] for r in rr],
                    [r["wall_s"] / (r["minutes"] / 60.0) for r in rr], "o-", label=c)
    ax.set_xlabel("log length [min]")
    ax.set_ylabel("wall time per hour of log [s]")
    ax.set_title(f"End to end, {rate_hz:g} Hz navgrade reciprocating log (flat = linear)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    out.png(fig, "speed")


def main(argv: Sequence[str] | None = None) -> int:
    """Stages and commands at every size; tables, JSON and a PNG."""
    args, sizes, names, commands = _parse(argv)
    out = C.Output("speed", args.out)
    settings = {"sizes_min": ",".join(f"{s:g}" for s in sizes), "repeat": args.repeat,
                "estimators": ",".join(names), "commands": ",".join(commands),
                "profile": "reciprocating", "imu": "navgrade", "rate_hz": args.rate_hz,
                "machine_now": _machine_line(), "versions": _versions(),
                "note": "shared machines: compare ratios within one run, not wall times"}
    print(C.header("speed", settings, out.machine), flush=True)
    with tempfile.TemporaryDirectory(dir=args.tmp) as d:
        tmpdir = Path(d)
        if args.memory:
            return memory_mode(out, tmpdir, settings)
        stages: list[dict[str, Any]] = []
        cmds: list[dict[str, Any]] = []
        gtsam: list[list[Any]] = []
        for m in sizes:
            path, sc, t_sim = write_log(m, tmpdir, rate_hz=args.rate_hz)
            print(f"  {m:g} min: log {path.stat().st_size / 1e6:.1f} MB written in "
                  f"{t_sim:.1f} s", flush=True)
            cmds += command_rows(path, m, tmpdir, args.repeat, commands)
            stages += stage_rows(path, m, sc.heading_rad, tmpdir, names, args.repeat)
            if args.gtsam:
                gtsam += _gtsam_rows(path, m, sc.heading_rad)
            path.unlink()
    md, lin = _body(stages, cmds, gtsam)
    _plot(out, cmds, args.rate_hz)
    out.write(settings, md, {"stages": stages, "commands": cmds, "linearity": lin["spread"],
                             "linearity_fit": lin["affine"], "gtsam": gtsam})
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(C.cli_main(main))


__all__ = ["COMMANDS", "STAGES", "main", "run_command", "stage_rows"]
