"""``northfinder plan``: predicted sigmas of a planned experiment before anyone runs it.

Fisher information of a noise-free simulation of the planned motion, weighted with the IMU's noise
densities (:mod:`graph.plan`); takes the ``simulate`` options. ``--compare P [P ...]`` (or a
repeated ``--profile``) and ``--durations S [S ...]`` print several rotation schemes and run
lengths side by side so a lab can choose one. ``--budget`` prints the error budget of the
instrument terms the model does not estimate instead (:mod:`graph.analysis.budget`): per unit of
each term, the heading, arm and accelerometer-bias error, from short noise-free simulations
(180 s at 100 Hz and 5-s keyframes unless --duration / --rate / --keyframe-s say otherwise).
It plans with smooth's instrument model (``--model``, default extended: its ten terms get rows,
observable or at their prior with graph.verdict's reason; ``--budget`` then estimates them).
"""
from __future__ import annotations

import argparse
from typing import Any

from northfinder.graph.cli import options
from northfinder.graph.errors import NorthfinderError


def register(subparsers: Any) -> None:
    """Add the ``plan`` sub-command."""
    from northfinder.graph.cli.simulate import PROFILES, add_scenario_arguments

    p = subparsers.add_parser(
        "plan", help="predict the sigmas of a planned experiment (no log needed)",
        description="Predict the 1-sigma uncertainty of heading, level, biases, arms and z-gyro "
                    "scale that 'smooth' would reach on a planned run (Fisher information of a "
                    "noise-free simulation), and which parameters the motion leaves "
                    "unobservable. Takes the 'simulate' options.")
    add_scenario_arguments(p, multi_profile=True)
    p.add_argument("--compare", nargs="+", metavar="PROFILE", choices=PROFILES,
                   help="compare these profiles (" + ", ".join(PROFILES) + ") side by side, "
                        "all other options equal")
    p.add_argument("--durations", nargs="+", type=float, metavar="S",
                   help="compare these run lengths [s] (with every profile compared)")
    lo, hi = options.KEYFRAME_S_RANGE
    p.add_argument("--keyframe-s", type=float, default=None, metavar="S",
                   help=f"estimator keyframe spacing [s] (1, --budget 5; {lo:g}-{hi:g})")
    p.add_argument("--budget", action="store_true",
                   help="error budget: heading / arms / accel-bias error per unit of each "
                        "instrument term the model does not estimate (noise-free simulations)")
    options.add_instrument_model_argument(p)   # --budget estimates the extended terms
    p.add_argument("--moving-base", action="store_true",
                   help="plan with smooth --moving-base (the base may tilt slowly)")
    p.add_argument("--fixed-base", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--json", metavar="OUT",
                   help="write the plan as JSON (smooth's key names; a list for several)")
    options.add_quiet_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Plan one or several experiments; returns the exit code."""
    from northfinder.graph.analysis.plan import (
        format_comparison,
        format_plan,
        plan_experiment,
    )
    from northfinder.graph.cli.simulate import scenario_from_args, scenario_inputs

    options.guard_outputs(args, {"--json": args.json}, inputs=scenario_inputs(args))
    if args.budget:
        return _run_budget(args)
    opts = _model_options(args, 1.0)
    durations: list[float | None] = list(dict.fromkeys(args.durations or [])) or [None]
    scenarios = []
    for prof in _profiles(args):
        for dur in durations:
            over: dict[str, Any] = {} if prof is None else {"profile": prof}
            if dur is not None:
                over.update(duration=dur, _duration_given=True)
            scenarios.append(scenario_from_args(args, **over))
    with options.stage(args, "plan", "step", 3 * len(scenarios)) as step:
        plans = [plan_experiment(sc, opts=opts, progress=step) for sc in scenarios]
    return _write(args, [p.to_json_dict() for p in plans],
                  format_plan(plans[0]) if len(plans) == 1 else format_comparison(plans))


def _run_budget(args: argparse.Namespace) -> int:
    """``plan --budget``: one budget per profile (``--compare``), table and ``--json``."""
    from northfinder.graph.analysis.budget import (
        BUDGET_DURATION_S,
        BUDGET_KEYFRAME_S,
        BUDGET_RATE_HZ,
        budget_json,
        format_budget,
        sensitivities,
    )
    from northfinder.graph.batch import check_duration
    from northfinder.graph.cli.simulate import scenario_from_args

    if args.durations:
        raise NorthfinderError("--durations does not apply to --budget: give --duration S")
    opts = _model_options(args, BUDGET_KEYFRAME_S)
    over: dict[str, Any] = {}
    if args.duration is None and args.scenario is None:
        over.update(duration=BUDGET_DURATION_S, _duration_given=True)
    if args.rate is None and args.scenario is None:
        over["rate"] = BUDGET_RATE_HZ
    budgets = []
    for prof in _profiles(args):
        sc = scenario_from_args(args, **over, **({} if prof is None else {"profile": prof}))
        check_duration(sc, opts, "a planned run")
        try:
            budgets.append(sensitivities(sc, opts=opts))
        except ValueError as e:
            raise NorthfinderError(str(e).splitlines()[0]) from None
    return _write(args, [budget_json(b) for b in budgets],
                  "\n\n".join(format_budget(b) for b in budgets))


def _profiles(args: argparse.Namespace) -> list[str | None]:
    """The profiles of ``--profile`` and ``--compare`` once each, in order; ``[None]``: the
    scenario's own."""
    return list(dict.fromkeys(list(args.profile or []) + list(args.compare or []))) or [None]


def _model_options(args: argparse.Namespace, default_keyframe_s: float) -> Any:
    """``ModelOptions`` of ``--keyframe-s``, ``--model`` and ``--moving-base``."""
    from northfinder.graph.model import ModelOptions

    try:
        return ModelOptions(keyframe_s=default_keyframe_s if args.keyframe_s is None
                            else args.keyframe_s,
                            instrument_model=options.instrument_model_from_args(args),
                            **_base_motion(args))
    except ValueError as e:
        raise NorthfinderError(f"--keyframe-s: {e}") from None


def _write(args: argparse.Namespace, docs: list[Any], text: str) -> int:
    """``--json`` (one document, or a list for several) and the printed table."""
    from northfinder.graph.io.atomic import write_json

    if args.json:
        write_json(args.json, docs[0] if len(docs) == 1 else docs)
    if not args.quiet:
        print(text)
        if args.json:
            print(f"wrote {args.json}")
    return 0


def _base_motion(args: argparse.Namespace) -> dict[str, Any]:
    """``ModelOptions`` keywords of ``--moving-base`` (factors.base_motion imports GTSAM, which
    the other commands' start-up never needs)."""
    if not args.moving_base:
        return {}
    from northfinder.factors.base_motion import BaseMotion

    return {"base_motion": BaseMotion()}
