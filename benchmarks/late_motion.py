"""The window on a base that starts to move after its first minutes::

    z = heading error / heading sigma,   NEES = mean(z^2)   (about 1 when the sigmas are true)

benchmarks.real_instruments' every-term logs (1x: output counts, bias warm-up and instability, a
thermal tilt cycle) whose base settling starts at ``--start-min`` instead of at the log's start,
so the window's 300 s head sees a still base. Two runs per log: the window as ``smooth --window
60`` runs it (the head's choices, then the whole-log check of graph.noise_fit.window_adaptive),
and the window with the head's choices alone (no whole-log check: what it did before).

Run: ``python -m northfinder.benchmarks.late_motion [--seeds 3] [--minutes 30]``.
"""
from __future__ import annotations

import argparse
import dataclasses
import time
import warnings
from typing import Any

import numpy as np

from northfinder.benchmarks import common as C
from northfinder.benchmarks.real_instruments import PROFILES, make_scenario, record_of
from northfinder.factors.units import ARCSEC
from northfinder.sim import simulate

#: the window's lag [s]
WINDOW_S = 60.0


def run_window(log: Any, whole_log: bool) -> tuple[dict[str, Any], float]:
    """``smooth --window 60``'s estimate of ``log`` as a JSON dict and its wall time [s]; with
    ``whole_log`` False the whole-log check is off (the source is a one-piece stream, which
    cannot be replayed)."""
    from northfinder.graph.inputs import latitude_rad, model_options, resolve_noise
    from northfinder.graph.noise_fit import HEAD_S, window_adaptive

    noise, _, _ = resolve_noise(None, log.site)
    opts = model_options(motion_log=log, tilt_log=log, rate_hz=log.rate_hz)
    t0 = float(log.t[0])
    tic = time.perf_counter()
    res, _ = window_adaptive(log if whole_log else iter([log]), log.slice_time(t0, t0 + HEAD_S),
                             noise, opts, window_s=WINDOW_S, lat_rad=latitude_rad(None, log.site))
    return res.estimate.to_json_dict(), time.perf_counter() - tic


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--minutes", type=float, default=30.0, help="log duration [min]")
    p.add_argument("--start-min", type=float, default=15.0, help="settling onset [min]")
    p.add_argument("--profiles", default=",".join(PROFILES))
    args = p.parse_args(argv)
    settings = {"seeds": args.seeds, "minutes": args.minutes, "start_min": args.start_min,
                "profiles": args.profiles, "window_s": WINDOW_S, "encoder": "both",
                "scale": 1.0}
    print(C.header("late_motion", settings, C.machine_info()), flush=True)
    heads = ["profile", "encoder", "seed", "head only: err [\"]", "z", "note", "time [s]",
             "whole log: err [\"]", "z", "note", "time [s]"]
    rows: list[list[Any]] = []
    z: dict[str, list[float]] = {"head only": [], "whole log": []}
    for prof in args.profiles.split(","):
        for enc in (True, False):
            for seed in range(args.seeds):
                sc, _ = make_scenario(prof, seed, args.minutes * 60.0, 1.0, enc, every_term=True)
                sc = dataclasses.replace(sc, installation=dataclasses.replace(
                    sc.installation, base_settle_start_s=args.start_min * 60.0))
                log = simulate(sc)
                row: list[Any] = [prof, "yes" if enc else "no", seed]
                for name, whole in (("head only", False), ("whole log", True)):
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        d, dt = run_window(log, whole)
                    r = record_of(d, sc, "fg-window")
                    zz = r["heading_err_rad"] / r["heading_sigma_rad"]
                    z[name].append(zz)
                    said = "moving base" if any(n.startswith("moving base turned on over")
                                                for n in d["notes"]) else (
                        "drift" if any(n.startswith("the residuals drift") for n in d["notes"])
                        else ("misfit" if d["chi2_per_dof"] >= 3.0 else "-"))
                    row += [r["heading_err_rad"] / ARCSEC, zz, said, dt]
                rows.append(row)
                print(C.md_table(heads, rows[-1:]).splitlines()[-1], flush=True)
    print()
    print(C.md_table(heads, rows))
    print()
    for name, zs in z.items():
        a = np.asarray(zs)
        print(f"{name}: NEES {float(np.mean(a ** 2)):.3g} over {len(a)} logs, "
              f"max |z| {float(np.max(np.abs(a))):.3g}, "
              f"|z| > 3 on {int(np.sum(np.abs(a) > 3))}")
    lo, hi = C.nees_band(len(z["whole log"]))
    print(f"NEES band (95 %, {len(z['whole log'])} logs): {lo:.3g}-{hi:.3g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
