"""northfinder's MCAP metadata records: names and the JSON encoding of their values.

Metadata records ``northfinder.site``, ``northfinder.truth`` and ``northfinder.log`` store each
key as its own entry, JSON-encoded (MCAP metadata values are strings); a value that is not JSON
(written by another tool) is kept as the plain string. See docs/conventions.md "Log files".
"""
from __future__ import annotations

import json
from typing import Any

from northfinder.graph.io.atomic import json_default

__all__ = ["META_SITE", "META_TRUTH", "META_LOG", "encode_meta", "decode_meta"]

META_SITE = "northfinder.site"
META_TRUTH = "northfinder.truth"
META_LOG = "northfinder.log"


def encode_meta(d: dict[str, Any]) -> dict[str, str]:
    """``{key: value}`` -> ``{key: JSON text}``; numpy arrays and scalars become JSON lists/numbers.

    Raises
    ------
    ValueError
        A value that is not JSON-serialisable (the message names the key).
    """
    out = {}
    for k, v in d.items():
        try:
            out[str(k)] = json.dumps(v, default=json_default, allow_nan=True)
        except TypeError as e:
            raise ValueError(f"metadata value for {k!r} is not JSON-serialisable: "
                             f"{str(e).removeprefix('not JSON serialisable: ')}") from None
    return out


def decode_meta(d: dict[str, str]) -> dict[str, Any]:
    """``{key: JSON text}`` -> ``{key: value}``; text that is not JSON stays a string."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        try:
            out[k] = json.loads(v)
        except (ValueError, RecursionError):
            out[k] = v  # a plain string written by another tool
    return out
