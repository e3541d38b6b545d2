"""The ``northfinder`` command line: one sub-command per module ``northfinder.graph.cli.<name>``.

Every error the user can cause ends as one line ``northfinder: error: ...`` on stderr and exit
code 2 (a bug in northfinder: one line and exit 1, the traceback with ``NORTHFINDER_DEBUG=1``);
Python warnings become single ``northfinder: warning: ...`` lines (silenced by ``--quiet``).

**Signals** (Ctrl-C 130, SIGTERM 143, SIGHUP 129; what each command keeps:
docs/cli-behaviour.md) are handled from the first line of the package on
(:mod:`northfinder._startup`). One that arrives while an extension module initialises surfaces
as an ImportError; the handler recorded it, so it is still reported as the interruption it is.
"""
from __future__ import annotations

import argparse
import importlib
import signal
import sys
import warnings
from collections.abc import Sequence
from typing import Any

from northfinder import __version__
from northfinder.graph.errors import NorthfinderError

#: sub-command modules, in the order of ``northfinder --help``
COMMAND_MODULES = (
    "northfinder.graph.cli.demo",
    "northfinder.graph.cli.simulate",
    "northfinder.graph.cli.info",
    "northfinder.graph.cli.convert",
    "northfinder.graph.cli.smooth",
    "northfinder.graph.cli.calibrate",
    "northfinder.graph.cli.kf",
    "northfinder.graph.cli.plan",
    "northfinder.graph.cli.report",
    "northfinder.graph.cli.allan",
    "northfinder.graph.cli.bench",
)
#: set this environment variable to see the traceback of an internal error
DEBUG_ENV = "NORTHFINDER_DEBUG"
#: library failures whose own text does not tell the user what to do: (fragment, hint)
_HINTS = (
    ("did not converge", "the solver met non-finite or degenerate numbers: check the log with "
                         "'northfinder info' and the noise model (--imu) for unit mistakes"),
    ("NoiseModel has dimension", "internal error: a factor was built with the wrong dimension "
                                 "(too few samples in a keyframe block?); please report it with "
                                 "the command line (a longer --keyframe-s may avoid it)"),
    ("array of sample points is empty", "no samples left to interpolate: the log or the "
                                        "requested span holds no usable samples"),
)


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are a single line and exit 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"northfinder: error: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    """The full parser with every available sub-command."""
    p = _Parser(prog="northfinder", description="North-finding with a rotating strapdown IMU.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    p.add_argument("--version", action="version", version=f"northfinder {__version__}")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return p


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def _explain(e: BaseException) -> str:
    """One line for a library exception: its text, plus what to do when that is unclear."""
    msg = _first_line(e)
    for fragment, hint in _HINTS:
        if fragment in msg:
            return f"{hint} ({msg})"
    return msg


#: numpy's floating-point warnings, which name an operation, not the cause
_NUMPY_FP_WARNINGS = ("overflow encountered", "divide by zero encountered",
                      "invalid value encountered", "underflow encountered")


def _show_warning(quiet: bool) -> Any:
    seen: set[str] = set()

    def show(message: Any, category: Any, filename: str, lineno: int, file: Any = None,
             line: Any = None) -> None:
        text = _first_line(message) if isinstance(message, BaseException) else \
            str(message).strip().splitlines()[0] if str(message).strip() else category.__name__
        if issubclass(category, RuntimeWarning) and text.startswith(_NUMPY_FP_WARNINGS):
            text = (f"a computation met numbers out of range ({text}): an input holds values "
                    "far outside an IMU's (check the log with 'northfinder info' and the noise "
                    "model's units)")
        if quiet or text in seen:
            return
        seen.add(text)
        sys.stderr.write(f"northfinder: warning: {text}\n")

    return show


def _run(args: argparse.Namespace) -> int:
    """Run the command with warnings and signals handled; exceptions propagate."""
    from northfinder.graph.io.atomic import signals_as_interrupt

    with warnings.catch_warnings():      # Python's filters stay (no deprecation noise)
        warnings.showwarning = _show_warning(bool(getattr(args, "quiet", False)))
        with signals_as_interrupt():
            return int(args.func(args) or 0)


def _interrupted(signum: int) -> int:
    sys.stderr.write(f"northfinder: interrupted ({signal.Signals(signum).name}): no output "
                     "written (outputs are atomic)\n")
    return 128 + int(signum)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    from northfinder.graph.io import atomic

    atomic.received_signal = None
    try:
        return _main(argv)
    except NorthfinderError as e:
        sys.stderr.write(f"northfinder: error: {_first_line(e)}\n")
        return e.exit_code
    except atomic.Interrupted as e:            # SIGTERM / SIGHUP: nothing written
        return _interrupted(e.signum)
    except KeyboardInterrupt:
        return _interrupted(signal.SIGINT)
    except RecursionError:
        sys.stderr.write("northfinder: error: an input is nested too deeply to be read\n")
        return 2
    except MemoryError:
        sys.stderr.write("northfinder: error: out of memory: the request is too large "
                         "(a shorter log, a lower rate or a longer --keyframe-s)\n")
        return 2
    except (ValueError, OSError, ArithmeticError, RuntimeError) as e:
        if atomic.received_signal is not None:
            return _interrupted(atomic.received_signal)
        if isinstance(e, RuntimeError) and type(e) is not RuntimeError:
            return _internal_error(e)      # gtsam reports bad graphs as plain RuntimeError
        sys.stderr.write(f"northfinder: error: {_explain(e)}\n")
        return 2
    except Exception as e:  # noqa: BLE001 - a bug: still one line, the traceback on request
        if atomic.received_signal is not None:   # e.g. ImportError from an interrupted import
            return _interrupted(atomic.received_signal)
        return _internal_error(e)


def _main(argv: Sequence[str] | None) -> int:
    """Parse (the --config file read here, inside main's error handling) and run."""
    from northfinder.graph.cli.options import parse_args_with_config

    parser = build_parser()
    args = parse_args_with_config(parser, None if argv is None else list(argv))
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return _run(args)


def _internal_error(e: BaseException) -> int:
    """A bug, not bad input: one line and exit 1; ``NORTHFINDER_DEBUG=1`` shows the traceback."""
    import os

    if os.environ.get(DEBUG_ENV):
        raise e
    sys.stderr.write(f"northfinder: error: internal error ({type(e).__name__}: {_first_line(e)}); "
                     f"please report it with the command line ({DEBUG_ENV}=1 shows the "
                     "traceback)\n")
    return 1


if __name__ == "__main__":
    sys.exit(main())
