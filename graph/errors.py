"""User-facing errors: one line on stderr, exit code 2, never a traceback."""
from __future__ import annotations


class NorthfinderError(Exception):
    """Bad input or an impossible request; the message is shown to the user as one line."""

    exit_code = 2
