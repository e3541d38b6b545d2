"""Estimates over time as an MCAP file that Foxglove and PlotJuggler plot without plugins.

``smooth --mcap-out FILE`` writes JSON-encoded messages (``message_encoding="json"``) whose
channels carry a JSON Schema (schema encoding ``jsonschema``), which both tools decode natively:

- ``/northfinder/estimate``, one message per window update: every key of the window's
  ``series`` (heading, biases, arms with their sigmas...);
- ``/northfinder/keyframes``, one per keyframe (batch): heading / pitch / roll of the IMU
  ``C_nb`` and of the base ``C_nt`` [deg], and the table angle;
- ``/northfinder/residuals/<kind>``, one per data factor (batch): the norm and dimension of its
  whitened residual (``rotation``, ``accelerometer``, ``encoder``, ``axis``).

Message times are the input log's ``t0_ns`` plus ``t_s``, so the estimates line up with the log
in a viewer; a 3-vector becomes ``{"x", "y", "z"}``, NaN and infinities ``null``. The final
estimate (``smooth --json``'s document) is the metadata record ``northfinder.estimate``.
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from northfinder.factors.attitude import euler_from_C
from northfinder.factors.units import DEG
from northfinder.graph.io.cdr import NS_PER_S
from northfinder.graph.io.metadata import encode_meta

__all__ = ["ESTIMATE_TOPIC", "KEYFRAMES_TOPIC", "RESIDUALS_TOPIC", "META_ESTIMATE",
           "keyframe_attitudes", "write_estimate_mcap"]

ESTIMATE_TOPIC = "/northfinder/estimate"
KEYFRAMES_TOPIC = "/northfinder/keyframes"
#: prefix of the residual channels: one per factor kind, ``/northfinder/residuals/<kind>``
RESIDUALS_TOPIC = "/northfinder/residuals"
#: metadata record holding the final estimate
META_ESTIMATE = "northfinder.estimate"
#: MCAP header profile: not a ROS profile (the messages are JSON)
PROFILE = ""
_AXES = ("x", "y", "z")
_NUMBER = {"type": ["number", "null"]}


def keyframe_attitudes(sol: Any, log: Any) -> dict[str, np.ndarray]:
    """Keyframe attitudes of a solved batch graph, in degrees.

    Parameters
    ----------
    sol : graph.batch.Solution
        The solved graph.
    log : ImuLog
        Its log (keyframe times).

    Returns
    -------
    dict
        ``t_s`` (n,) [s]; ``imu_heading_deg``, ``imu_pitch_deg``, ``imu_roll_deg`` (n,) of each
        keyframe's ``C_nb``; with an encoder also ``base_heading_deg`` / ``base_pitch_deg`` /
        ``base_roll_deg`` (n,) of the one base ``C_nt`` and ``table_angle_deg`` (n,), the angle
        of ``C_tb = C_nt^T C_nb`` about z in [-180, 180).
    """
    from northfinder.graph import keys as K

    kf = np.asarray(sol.built.kf)
    C_nb = np.array([sol.values.atRot3(K.R(k)).matrix() for k in range(len(kf))])
    hpr = np.array([euler_from_C(C) for C in C_nb]) / DEG
    out = {"t_s": np.asarray(log.t)[kf], "imu_heading_deg": hpr[:, 0] % 360.0,
           "imu_pitch_deg": hpr[:, 1], "imu_roll_deg": hpr[:, 2]}
    if sol.built.has_encoder:
        C_nt = sol.values.atRot3(K.T).matrix()
        base = np.array(euler_from_C(C_nt)) / DEG
        n = len(kf)
        out["base_heading_deg"] = np.full(n, base[0] % 360.0)
        out["base_pitch_deg"] = np.full(n, base[1])
        out["base_roll_deg"] = np.full(n, base[2])
        C_tb = np.einsum("ji,njk->nik", C_nt, C_nb)
        out["table_angle_deg"] = np.arctan2(C_tb[:, 1, 0], C_tb[:, 0, 0]) / DEG
    return out


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _row_value(v: np.ndarray) -> Any:
    """One row of a series column as JSON: a number, ``{x, y, z}`` or a list."""
    if v.ndim == 0:
        return _finite(float(v))
    flat = [_finite(float(a)) for a in v.reshape(-1)]
    return dict(zip(_AXES, flat, strict=True)) if len(flat) == 3 else flat


def _field_schema(column: np.ndarray) -> dict[str, Any]:
    if column.ndim == 1:
        return dict(_NUMBER)
    width = int(np.prod(column.shape[1:]))
    if width == 3:
        return {"type": "object", "properties": {a: dict(_NUMBER) for a in _AXES},
                "required": list(_AXES)}
    return {"type": "array", "items": dict(_NUMBER), "minItems": width, "maxItems": width}


def _table(columns: Mapping[str, Any], what: str) -> tuple[dict[str, np.ndarray], int]:
    """Columns as arrays with one row per message; they must share ``t_s``'s length."""
    cols = {k: np.asarray(v, dtype=float) for k, v in columns.items()}
    if "t_s" not in cols or cols["t_s"].ndim != 1:
        raise ValueError(f"{what}: needs a 1-D 't_s' column [s]")
    n = len(cols["t_s"])
    bad = [k for k, v in cols.items() if v.ndim == 0 or len(v) != n]
    if bad:
        raise ValueError(f"{what}: columns {', '.join(bad)} do not have {n} rows like 't_s'")
    return cols, n


def _schema(title: str, cols: Mapping[str, np.ndarray], extra: Mapping[str, Any] = {}) -> bytes:
    props = {k: _field_schema(v) for k, v in cols.items()}
    props["t_s"] = {"type": "number", "description": "seconds from the log's first sample"}
    props.update(extra)
    return json.dumps({"$schema": "https://json-schema.org/draft/2020-12/schema",
                       "title": title, "type": "object", "properties": props,
                       "required": sorted(props)}).encode()


class _Out:
    """The ``mcap`` library's Writer with one schema + channel per topic."""

    def __init__(self, fh: Any, t0_ns: int) -> None:
        from mcap.writer import CompressionType, Writer

        self.w = Writer(fh, compression=CompressionType.LZ4)
        self.w.start(profile=PROFILE, library="northfinder")
        self.t0_ns = int(t0_ns)

    def table(self, topic: str, title: str, cols: Mapping[str, np.ndarray], n: int,
              constant: Mapping[str, Any] = {}) -> None:
        """One message per row of ``cols`` (plus the ``constant`` fields) on ``topic``."""
        extra = {k: {"type": "string"} for k in constant}
        sid = self.w.register_schema(title, "jsonschema", _schema(title, cols, extra))
        cid = self.w.register_channel(topic, "json", sid)
        for i in range(n):
            msg = {k: _row_value(v[i]) for k, v in cols.items()}
            msg.update(constant)
            t = float(cols["t_s"][i])
            ns = self.t0_ns + round(t * NS_PER_S) if math.isfinite(t) else self.t0_ns
            self.w.add_message(cid, log_time=ns, publish_time=ns, sequence=i,
                               data=json.dumps(msg, allow_nan=False).encode())


def write_estimate_mcap(path: str | Path, estimate: Mapping[str, Any], *, t0_ns: int,
                        series: Mapping[str, Any] | None = None,
                        keyframes: Mapping[str, Any] | None = None,
                        residuals: Mapping[str, Mapping[str, Any]] | None = None) -> None:
    """Write the estimate and its time series as a JSON-message MCAP file, atomically.

    Parameters
    ----------
    path : str or Path
        Output file (replaced atomically; its folder must exist).
    estimate : dict
        The final estimate's JSON (``Estimate.to_json_dict()`` and the CLI's additions):
        the metadata record :data:`META_ESTIMATE`; a ``series`` key in it is left out (it
        is the ``/northfinder/estimate`` channel).
    t0_ns : int
        Absolute time of the log's first sample [ns] (``ImuLog.t0_ns``).
    series : dict, optional
        Window series, key -> array with one row per update, ``t_s`` [s] among them.
    keyframes : dict, optional
        :func:`keyframe_attitudes` (or any columns with ``t_s``).
    residuals : dict, optional
        ``{kind: {"t_s": (n,), "e": (n, d)}}`` whitened residuals (``graph.analysis.report.
        whitened_residuals``): each row's norm and number of finite components are written.

    Raises
    ------
    ValueError
        A table whose columns do not share ``t_s``'s length.
    """
    from northfinder.graph.io.atomic import atomic_path

    tables = []
    if series is not None:
        tables.append((ESTIMATE_TOPIC, "northfinder.EstimateUpdate",
                       *_table(series, "series"), {}))
    if keyframes is not None:
        tables.append((KEYFRAMES_TOPIC, "northfinder.Keyframe",
                       *_table(keyframes, "keyframes"), {}))
    for kind, r in sorted((residuals or {}).items()):
        e = np.asarray(r["e"], dtype=float).reshape(len(r["t_s"]), -1)
        cols = {"t_s": r["t_s"], "norm": np.sqrt(np.nansum(e ** 2, axis=1)),
                "dim": np.sum(np.isfinite(e), axis=1)}
        tables.append((f"{RESIDUALS_TOPIC}/{kind}", "northfinder.WhitenedResidual",
                       *_table(cols, f"residuals {kind}"), {"kind": str(kind)}))
    meta = encode_meta({k: v for k, v in estimate.items() if k != "series"})
    with atomic_path(path, suffix=".mcap") as tmp, open(tmp, "wb") as fh:
        out = _Out(fh, t0_ns)
        for topic, title, cols, n, constant in tables:
            out.table(topic, title, cols, n, constant)
        out.w.add_metadata(META_ESTIMATE, meta)
        out.w.finish()
