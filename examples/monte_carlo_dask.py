"""Workflow: the Monte Carlo of ``monte_carlo_laptop.py`` on a Dask cluster.

Every seed is one task (``northfinder.benchmarks.mc.run_task``: simulate a log, run the
estimators, return the records) submitted to a Dask scheduler; the results come back as they
finish. Here a ``dask.distributed.LocalCluster`` on this machine stands in for the cluster.

To use a real cluster, start a scheduler and workers on machines that have northfinder
installed (``pip install 'northfinder[dask]'``; the workers import it)::

    dask scheduler                          # on the head node, prints tcp://HOST:8786
    dask worker tcp://HOST:8786 --nthreads 1 --nworkers 8     # on each compute node

and pass its address: ``python examples/monte_carlo_dask.py --scheduler tcp://HOST:8786``
(no LocalCluster is started then). One thread per worker process: the estimators are numpy /
GTSAM code that holds the GIL, and each keeps one BLAS thread.

Usage: ``python examples/monte_carlo_dask.py [--seeds 2] [--minutes 1] [--workers 2]``; without
Dask it says in one line what to install (exit 2).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from northfinder.benchmarks.mc import execute

sys.path.insert(0, str(Path(__file__).resolve().parent))   # the sibling example's helpers
from monte_carlo_laptop import PROFILE, report, tasks  # noqa: E402


def run(argv: list[str] | None = None) -> int:
    """Start a LocalCluster (unless --scheduler), run the seeds on it, print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=2, help="number of simulated logs (2)")
    p.add_argument("--minutes", type=float, default=1.0, help="log length [min] (1)")
    p.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes (2)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler (tcp://HOST:8786) instead of a LocalCluster")
    args = p.parse_args(argv)
    if args.seeds < 1 or args.workers < 1 or not args.minutes > 0:
        p.error("--seeds and --workers must be >= 1 and --minutes > 0")
    try:
        import dask.distributed  # noqa: F401 - only to say what to install when it is missing
    except ImportError:
        sys.stderr.write("monte_carlo_dask.py: error: this example needs Dask: "
                         "pip install 'northfinder[dask]'\n")
        return 2
    todo = tasks(args.seeds, args.minutes)
    if args.scheduler is not None:
        records = execute(todo, 1, args.scheduler)
        where = args.scheduler
    else:
        from dask.distributed import LocalCluster

        with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster:
            records = execute(todo, 1, cluster.scheduler_address)
        where = f"LocalCluster, {args.workers} workers"
    print(f"{PROFILE}, {args.seeds} seeds x {args.minutes:g} min, navgrade, on {where}")
    print(report(records))
    return 0


if __name__ == "__main__":
    sys.exit(run())
