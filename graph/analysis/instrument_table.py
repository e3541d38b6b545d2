"""The extended instrument model's terms as a table for people: per term (graph.parameters'
INSTRUMENT_PARAMETERS) ::

    value / per_display  +-  sigma / per_display  [display unit],  observable | at prior: reason

from ``Estimate.extra["instrument"]``, and with the simulator's truth the value the model's
term stands for (:func:`instrument_values`, e.g. a mount tilt that includes the rotor wobble)
and the error in sigmas.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from northfinder.factors.mount import wobble_equivalent
from northfinder.graph import parameters as P


def instrument_values(mount_tilt_rad: Any, wobble_rad: float, wobble_phase_rad: float,
                      gyro_matrix_error: Any, gyro_z_asymmetry: float,
                      encoder_harmonics_rad: Any, encoder_harmonic_phases_rad: Any,
                      encoder_latency_s: float) -> dict[str, float]:
    """The ten extended-model terms (name -> SI value) a simulated instrument amounts to.

    Parameters
    ----------
    mount_tilt_rad : array_like, shape (2,)
        Simulator mount tilt about rotor x, y [rad].
    wobble_rad, wobble_phase_rad : float
        Co-rotating rotor wobble amplitude and phase [rad].
    gyro_matrix_error : array_like, shape (3, 3)
        Gyro scale / misalignment matrix; ``[0][2]``, ``[1][2]`` are the z-sensitivities [1].
    gyro_z_asymmetry : float
        z-scale asymmetry [1].
    encoder_harmonics_rad, encoder_harmonic_phases_rad : array_like, shape (2,)
        ``A_k`` [rad] and ``p_k`` [rad] of ``A_k sin(k theta + p_k)``, k = 1, 2.
    encoder_latency_s : float
        Encoder latency [s].
    """
    tilt, harmonic2 = wobble_equivalent(wobble_rad, wobble_phase_rad)
    m = np.asarray(mount_tilt_rad, float).reshape(2) + tilt
    G = np.asarray(gyro_matrix_error, float).reshape(3, 3)
    (A1, A2), (p1, p2) = (np.asarray(encoder_harmonics_rad, float).reshape(2),
                          np.asarray(encoder_harmonic_phases_rad, float).reshape(2))
    x = [m[0], m[1], G[0, 2], G[1, 2], float(gyro_z_asymmetry),
         A1 * math.sin(p1), A1 * math.cos(p1), A2 * math.sin(p2) + harmonic2[0],
         A2 * math.cos(p2) + harmonic2[1], float(encoder_latency_s)]
    return {n: float(v) for n, v in zip(P.INSTRUMENT_NAMES, x, strict=True)}


def instrument_truth(truth: dict[str, Any] | None) -> dict[str, float]:
    """The extended-model terms of a log's simulator truth (``northfinder.truth``), name -> SI
    value; empty without truth. Without an ``instrument`` block every term is 0 but the mount
    tilt, which is left out when the log has a wobble of unrecorded phase."""
    if not truth:
        return {}
    inst = truth.get("instrument")
    wobble = math.radians(float(truth.get("wobble_deg", 0.0) or 0.0))
    if not inst:
        out = instrument_values((0, 0), 0.0, 0.0, np.zeros((3, 3)), 0.0, (0, 0), (0, 0), 0.0)
        if wobble != 0.0:
            for n in ("mount_tilt_x", "mount_tilt_y", "encoder_harmonic_cos2",
                      "encoder_harmonic_sin2"):
                out.pop(n)
        return out
    ins, sen = inst.get("installation", {}), inst.get("sensor", {})
    return instrument_values(
        ins.get("mount_tilt_rad", (0, 0)), float(ins.get("rotor_wobble_rad", wobble)),
        float(ins.get("rotor_wobble_phase_rad", 0.0)),
        sen.get("gyro_matrix_error", np.zeros((3, 3))), float(sen.get("gyro_z_asymmetry", 0.0)),
        ins.get("encoder_harmonics_rad", (0, 0)), ins.get("encoder_harmonic_phases_rad", (0, 0)),
        float(ins.get("encoder_latency_s", 0.0)))


def instrument_rows(extra: dict[str, Any], truth: dict[str, Any] | None = None
                    ) -> list[list[str]]:
    """Rows ``[label, value, sigma, unit, (truth, error/sigma), observable]`` of the extended
    model's terms in ``extra["instrument"]`` (empty without them); the truth columns only when
    ``truth`` is given, blank for a term it does not fix."""
    inst = extra.get("instrument") or {}
    tv = instrument_truth(truth) if truth is not None else {}
    rows = []
    for p in P.INSTRUMENT_PARAMETERS:
        if p.name not in inst:
            continue
        e = inst[p.name]
        r = [p.label, f"{p.to_display(e['value']):.4g}", f"{p.to_display(e['sigma']):.3g}",
             p.display_unit]
        if truth is not None:
            t = tv.get(p.name)
            r.append("" if t is None else f"{p.to_display(t):.4g}")
            ok = t is not None and e["sigma"] > 0
            r.append(f"{(e['value'] - t) / e['sigma']:+.2f}" if ok and t is not None else "")
        r.append("yes" if e["observable"] else f"no (at prior): {e.get('at_prior', '')}")
        rows.append(r)
    return rows


def instrument_head(truth: dict[str, Any] | None = None) -> list[str]:
    """Column names of :func:`instrument_rows`."""
    return (["instrument term", "estimate", "sigma", "unit"]
            + (["truth", "error/sigma"] if truth is not None else []) + ["observable"])


def instrument_markdown(extra: dict[str, Any], truth: dict[str, Any] | None = None) -> list[str]:
    """The report's markdown section of the extended model's terms (empty without them)."""
    rows = instrument_rows(extra, truth)
    if not rows:
        return []
    head = instrument_head(truth)
    return (["## extended instrument model", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
            + ["| " + " | ".join(r) + " |" for r in rows] + [""])


def instrument_text(extra: dict[str, Any]) -> list[str]:
    """Plain-text lines ``label  value +- sigma unit  observable`` for a terminal summary."""
    return [f"{r[0]:<26}{r[1]:>10} +- {r[2]:<8} {r[3]:<7}{r[-1]}"
            for r in instrument_rows(extra)]


def instrument_summary(extra: dict[str, Any]) -> str:
    """The terminal block printed after an estimate's summary: a heading and
    :func:`instrument_text`, newline-terminated; empty without the extended model's terms."""
    lines = instrument_text(extra)
    return "\n".join(["extended instrument model (value +- 1 sigma):", *lines]) + "\n" \
        if lines else ""


__all__ = ["instrument_values", "instrument_truth", "instrument_rows", "instrument_head",
           "instrument_markdown", "instrument_text", "instrument_summary"]
