"""Signal handling from the first instruction of the ``northfinder`` command.

Imported first by the package, so it runs before anything heavy is imported: in the command's
own process (console script or ``python -m northfinder...``) SIGINT, SIGTERM and SIGHUP exit
at once with 128 + the signal number and one line, without a traceback, until the command
installs its own handlers (:func:`northfinder.graph.io.atomic.signals_as_interrupt`). Nothing
has been written at that point, so there is nothing to clean up. A Python program that imports
northfinder keeps its own handlers.
"""
from __future__ import annotations

import os
import signal
import sys

#: the signals handled, each exiting with 128 + its number
HANDLED_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP")
                        if hasattr(signal, n))


def exit_at_startup(signum: int, frame: object) -> None:
    """Signal handler: one line on stderr, exit ``128 + signum`` at once."""
    os.write(2, f"northfinder: interrupted ({signal.Signals(signum).name}) before the command "
                "started: nothing written\n".encode())
    os._exit(128 + signum)


def is_command_process() -> bool:
    """True when this process is the ``northfinder`` command: the console script, or
    ``python -m northfinder`` / ``python -m northfinder.graph.cli.main`` (not ``python -m
    pytest`` or any other program that imports northfinder)."""
    argv = list(getattr(sys, "orig_argv", []) or sys.argv)
    if sys.argv and os.path.basename(sys.argv[0]) == "northfinder":
        return True
    if "-m" in argv[:-1]:
        module = argv[argv.index("-m") + 1]
        return module == "northfinder" or module.startswith("northfinder.graph.cli")
    return False


def install() -> None:
    """Install :func:`exit_at_startup` for :data:`HANDLED_SIGNALS` (main thread only)."""
    import threading

    if threading.current_thread() is threading.main_thread():
        for s in HANDLED_SIGNALS:
            signal.signal(s, exit_at_startup)


if is_command_process():
    install()
