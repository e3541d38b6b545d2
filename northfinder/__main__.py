"""``python -m northfinder``: the same as the ``northfinder`` command.

Importing :mod:`northfinder.graph.cli.main` installs its signal handlers before anything
heavy is imported: a Ctrl-C during start-up exits 130 without a traceback.
"""
from __future__ import annotations

import sys

from northfinder.graph.cli.main import main

if __name__ == "__main__":
    sys.exit(main())
