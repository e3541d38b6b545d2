"""The JSON contract of every command's ``--json`` as JSON Schemas (draft 2020-12), and one
validator, :func:`validate`. Each kind of document has a version its writers put in it
(:data:`VERSIONS`, ``schema_version``) and a schema in docs/schema/ that is this module's output
(``python -m northfinder.graph.schema --write docs/schema``; docs/schema/README.md says which
command writes which kind).

An estimate's version "2.0" has ``schema_version``, the full ``covariance`` of the 14 reported
parameters with their names and units, ``at_prior`` (reasons), and the optional ``series`` and
``timing_s`` (seconds per stage, which readers may ignore); "2.1" adds the window's optional
``drift``, ``heading_wander``, ``chi2`` and ``tilt_coefficients`` and the noise fit's
``accel_sample_scale`` and ``accelerometer_sample_excess``; a document without
``schema_version`` is version 1. The other kinds start at "1.0" (a document of theirs without a
version is version 0).
"""
from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from northfinder.graph import parameters as P
from northfinder.graph.results import SCHEMA_VERSION

_NUM = {"type": "number"}
_NONNEG = {"type": "number", "minimum": 0}
#: the stages of an estimate's optional ``timing_s`` (seconds) every batch writes
TIMING_STAGES = ("coarse", "preintegrate", "build", "solve", "covariances")


def _vec(n: int, item: dict[str, Any] = _NUM) -> dict[str, Any]:
    return {"type": "array", "items": item, "minItems": n, "maxItems": n}


def _estimate_fields() -> dict[str, Any]:
    """The required top-level properties of an estimate (every one :meth:`to_json_dict` writes
    whatever the estimator)."""
    n = P.N_PARAMS
    return {
        "schema_version": {"const": SCHEMA_VERSION},
        "heading_deg": {"type": "number", "minimum": 0, "exclusiveMaximum": 360},
        "heading_sigma_deg": _NONNEG, "heading_of": {"enum": ["base", "imu_t0"]},
        "pitch_deg": _NUM, "pitch_sigma_deg": _NONNEG,
        "roll_deg": _NUM, "roll_sigma_deg": _NONNEG,
        "r1_m": _NUM, "r1_sigma_m": _NONNEG, "r2_m": _NUM, "r2_sigma_m": _NONNEG,
        "outer_arm_m": _vec(2), "outer_arm_sigma_m": _vec(2, _NONNEG),
        "accel_bias_mps2": _vec(3), "accel_bias_sigma_mps2": _vec(3, _NONNEG),
        "gyro_bias_radps": _vec(3), "gyro_bias_sigma_radps": _vec(3, _NONNEG),
        "gyro_z_scale": _NUM, "gyro_z_scale_sigma": _NONNEG,
        "covariance": {
            "type": "object", "required": ["names", "units", "matrix"],
            "properties": {
                "names": {"const": list(P.NAMES)},
                "units": {"const": [p.si_unit for p in P.PARAMETERS]},
                "matrix": _vec(n, _vec(n)),
            },
            "additionalProperties": False,
        },
        "observable": {"type": "object", "required": list(P.NAMES),
                       "properties": {k: {"type": "boolean"} for k in P.NAMES},
                       "additionalProperties": False},
        "at_prior": {"type": "object", "properties": {k: {"type": "string"} for k in P.NAMES},
                     "additionalProperties": False},
        "method": {"type": "string", "minLength": 1},
        "duration_s": _NONNEG, "samples": {"type": "integer", "minimum": 0},
        "runtime_s": _NONNEG,
        "notes": {"type": "array", "items": {"type": "string"}},
    }


def instrument_schema(with_values: bool = True) -> dict[str, Any]:
    """``instrument``: the extended model's terms (graph.parameters' INSTRUMENT_NAMES), each
    with its sigma (SI and display unit), ``observable``, ``at_prior`` (the reason) and, for the
    mount tilt, ``includes`` (what the estimated tilt stands for); ``value`` unless
    ``with_values`` is False (a plan)."""
    req = (["value"] if with_values else []) + ["sigma", "unit", "observable"]
    item = {"type": "object", "required": req,
            "properties": {"value": _NUM, "sigma": _NONNEG, "unit": {"type": "string"},
                           "observable": {"type": "boolean"}, "at_prior": {"type": "string"},
                           "includes": {"type": "string"}}}
    return {"type": "object", "required": list(P.INSTRUMENT_NAMES),
            "properties": {n: item for n in P.INSTRUMENT_NAMES}, "additionalProperties": False}


def noise_fit_schema() -> dict[str, Any]:
    """``noise``: the noise levels the batch used and where they came from (graph.noise_fit):
    ``source`` ``log`` (estimated from the residuals), ``file`` (``--imu``, never rescaled) or
    ``model`` (the metadata's or default model, kept because it fits); ``passes`` the solves
    after the first and ``extra_passes_s`` their wall seconds (with the variance components);
    ``whiteness_after`` the kinds whose residuals still drift after them (graph.noise_fit);
    ``accel_sample_scale`` the accelerometer's level at the sample rate (what the keyframe
    compression sets aside) over the model's density, ``accelerometer_sample_excess`` its ratio
    to the keyframes' ``accel_scale``."""
    scales = ("gyro_scale", "accel_scale", "gyro_walk_scale", "accel_walk_scale")
    dens = ("gyroscope_noise_density", "accelerometer_noise_density", "gyroscope_random_walk",
            "accelerometer_random_walk")
    return {"type": "object",
            "required": ["source", "model", "passes", "chi2_per_dof_before", *dens, *scales],
            "properties": {"source": {"enum": ["log", "file", "model"]},
                           "model": {"type": "string"},
                           "passes": {"type": "integer", "minimum": 0},
                           "chi2_per_dof_before": _NONNEG, "extra_passes_s": _NONNEG,
                           "whiteness_after": {"type": "object",
                                               "additionalProperties": _NONNEG},
                           "accelerometer_sample_excess": _NONNEG, "accel_sample_scale": _NONNEG,
                           **{k: _NONNEG for k in dens + scales}},
            "additionalProperties": False}


def bias_walk_schema() -> dict[str, Any]:
    """``bias_walk``: the bias segment length [s] the batch used (null: constant biases) and
    who chose it: ``options`` (``--bias-segment-s``), ``log`` (the residuals or the noise model
    called for it; with the ``reason`` and the whiteness statistics) or ``off``."""
    return {"type": "object", "required": ["bias_segment_s", "source"],
            "properties": {"bias_segment_s": {"type": ["number", "null"], "exclusiveMinimum": 0},
                           "source": {"enum": ["options", "log", "off"]},
                           "reason": {"type": "string"},
                           "whiteness": {"type": "object", "additionalProperties": _NONNEG}},
            "additionalProperties": False}


def estimate_schema() -> dict[str, Any]:
    """The JSON Schema of :meth:`Estimate.to_json_dict` (extra top-level keys allowed)."""
    fields = _estimate_fields()
    props = dict(fields)
    props["series"] = {"type": "object", "required": ["t_s"],
                       "additionalProperties": {"type": "array"}}
    props["instrument_model"] = {"enum": ["basic", "extended"]}
    props["instrument"] = instrument_schema()
    arr = {"type": "array", "items": _NUM}
    props["base_motion"] = {
        "type": "object",
        "description": "the moving base (batch): a tilt spline with knots every knot_s [s] and "
                       "random-walk density tilt_random_walk [rad/sqrt(s)]; at the knot times "
                       "t_s [s from the first keyframe] the tilt about x and y [rad] and its "
                       "1-sigma [rad]; the tilt change from the start to the end [deg] and "
                       "whether it is significant (99 %); the heading is the base's at the start",
        "required": ["knot_s", "tilt_random_walk", "t_s", "tilt_x_rad", "tilt_y_rad",
                     "tilt_sigma_rad", "total_tilt_change_deg", "significant"],
        "properties": {"knot_s": _NONNEG, "tilt_random_walk": _NONNEG, "t_s": arr,
                       "tilt_x_rad": arr, "tilt_y_rad": arr,
                       "tilt_sigma_rad": {"type": "array", "items": _NONNEG},
                       "total_tilt_change_deg": _NONNEG, "significant": {"type": "boolean"}},
        "additionalProperties": False,
    }
    props["timing_s"] = {
        "type": "object",
        "description": "wall seconds per stage of the estimator (batch: coarse, preintegrate, "
                       "build, solve, covariances; other stages may be added)",
        "properties": {k: _NONNEG for k in TIMING_STAGES},
        "additionalProperties": _NONNEG,
    }
    props["noise"] = noise_fit_schema()
    props["bias_walk"] = bias_walk_schema()
    props["drift"] = {"type": "object", "additionalProperties": _NONNEG,
                      "description": "the window: the factor kinds (rotation, accelerometer, "
                                     "encoder, axis) whose whitened residuals drift over the "
                                     "log, with their whiteness W (above the white band; "
                                     "empty: white)"}
    props["heading_wander"] = {**_NONNEG, "description": "the window: the largest move of the "
                                                        "heading from an update to the end, in "
                                                        "sigmas of that difference (N(0, 1) "
                                                        "per update for a still base)"}
    props["chi2"] = {**_NONNEG, "description": "the window: every row's whitened chi2 (the "
                                               "total behind chi2_per_dof)"}
    props["tilt_coefficients"] = {**_INT, "description": "the window: moving-base spline "
                                                        "coefficients held (0: a fixed base)"}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": "northfinder/estimate.schema.json",
        "title": "northfinder estimate",
        "description": "Heading, pitch, roll, biases, arms and z-gyro scale with 1-sigma and full "
                       "covariance (SI inside the covariance; units in the key suffixes), written "
                       "by smooth, smooth --window, kf and report.",
        "type": "object",
        "required": list(fields),
        "properties": props,
    }


def _document(kind: str, title: str, description: str, fields: dict[str, Any],
              optional: dict[str, Any] | None = None, extra: bool = True) -> dict[str, Any]:
    """A top-level schema: ``fields`` required, ``optional`` allowed, more keys if ``extra``."""
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": f"northfinder/{kind}.schema.json",
        "title": title,
        "description": description,
        "type": "object",
        "required": list(fields),
        "properties": {**fields, **(optional or {})},
        "additionalProperties": extra,
    }


def _version(kind: str) -> dict[str, Any]:
    return {"const": VERSIONS[kind]}


_STR = {"type": "string"}
_INT = {"type": "integer", "minimum": 0}
_STRINGS = {"type": "array", "items": _STR}
_OBJ = {"type": "object"}


def calibration_schema() -> dict[str, Any]:
    """``calibrate --json``: the calibration file's layout (Kalibr noise keys on top, the
    estimates under ``northfinder``, which also holds ``schema_version``)."""
    from northfinder.graph.calibration import CALIB_NAMES

    n = len(CALIB_NAMES)
    section = {
        "schema_version": _version("calibration"),
        "r1_m": _NUM, "r1_sigma_m": _NONNEG, "r2_m": _NUM, "r2_sigma_m": _NONNEG,
        "outer_arm_m": _vec(2), "outer_arm_sigma_m": _vec(2, _NONNEG),
        "gyro_z_scale": _NUM, "gyro_z_scale_sigma": _NONNEG,
        "covariance": {"type": "object", "required": ["names", "matrix"],
                       "properties": {"names": {"const": list(CALIB_NAMES)},
                                      "matrix": _vec(n, _vec(n))}},
        "observable": {"type": "object", "additionalProperties": {"type": "boolean"}},
        "source": _STR,
    }
    out = _document("calibration", "northfinder arm calibration",
                    "Calibrated inner arms r1, r2, outer arm and z-gyro scale with 1-sigma and "
                    "covariance (SI), the verdict per parameter and the noise model's Kalibr keys; "
                    "the JSON twin of the calibration YAML, written by calibrate --json and read "
                    "back by smooth --calib / kf --arms.",
                    {"northfinder": {"type": "object", "required": list(section),
                                     "properties": section}},
                    extra=False)
    out["properties"]["rostopic"] = _STR                                 # Kalibr's topic
    out["properties"]["update_rate"] = {"type": "number", "exclusiveMinimum": 0}   # [Hz]
    out["additionalProperties"] = _NUM      # the rest of the top level is Kalibr's noise keys
    return out


def info_schema() -> dict[str, Any]:
    """``info --json``: what a log holds."""
    topic = {"type": "object", "required": ["topic", "type", "count"],
             "properties": {"topic": _STR, "type": _STR, "count": _INT}}
    fields = {
        "schema_version": _version("info"),
        "file": _STR, "size_bytes": _INT, "profile": {"type": ["string", "null"]},
        "topics": {"type": "array", "items": topic},
        "imu_topic": _STR, "encoder_topic": {"type": ["string", "null"]},
        "samples": _INT, "encoder_samples": _INT, "duration_s": _NUM, "rate_hz": _NUM,
        "interval_mean": {"type": "boolean"}, "t0_ns": {"type": "integer"},
        "gaps": {"type": "array", "items": _vec(2)}, "bridged_dropouts": _INT,
        "site": _OBJ, "mean_gyro_radps": _vec(3), "mean_accel_mps2": _vec(3),
        "output_counts": {"type": "object", "required": ["gyro_rad", "accel_mps"],
                          "properties": {k: {"type": "array", "minItems": 3, "maxItems": 3,
                                             "items": {"type": ["number", "null"]}}
                                         for k in ("gyro_rad", "accel_mps")}},
        "warnings": _STRINGS,
    }
    return _document("info", "northfinder log summary",
                     "Topics, counts, duration, rate, gaps, site and mean rates of an IMU log "
                     "(truth when it is a simulation, problem when a check failed), written by "
                     "info --json.", fields, {"truth": _OBJ, "problem": _STR})


#: estimate keys a plan repeats (the predicted sigmas and the verdict)
PLAN_ESTIMATE_KEYS = ("heading_sigma_deg", "pitch_sigma_deg", "roll_sigma_deg", "r1_sigma_m",
                      "r2_sigma_m", "outer_arm_sigma_m", "accel_bias_sigma_mps2",
                      "gyro_bias_sigma_radps", "gyro_z_scale_sigma", "observable", "at_prior",
                      "notes", "heading_of")


def plan_schema() -> dict[str, Any]:
    """``plan --json``: one plan, or a list of two or more (``--compare``, ``--durations``)."""
    est = _estimate_fields()
    fields = {
        "schema_version": _version("plan"),
        "profile": _STR, "imu": _STR, "latitude_deg": _NUM, "duration_s": _NONNEG,
        "rate_hz": _NONNEG,
        **{k: est[k] for k in PLAN_ESTIMATE_KEYS},
        "heading_sigma_arcsec": _NONNEG,
        "gyrocompass_bound_deg": {"type": ["number", "null"]},
        "method": _STR, "runtime_s": _NONNEG,
    }
    one = _document("plan", "northfinder experiment plan", "", fields,
                    {"instrument_model": {"enum": ["basic", "extended"]},
                     "instrument": instrument_schema(with_values=False)})
    out = {k: one[k] for k in ("$schema", "$id")}
    out.update({
        "title": "northfinder experiment plan",
        "description": "Predicted 1-sigma of heading, attitude, arms and biases (the estimate's "
                       "key names) and their observability for a planned run, written by plan "
                       "--json: one object, or an array of them when several runs are planned.",
        "$defs": {"plan": {k: v for k, v in one.items() if k not in ("$schema", "$id", "title",
                                                                     "description")}},
        "anyOf": [{"$ref": "#/$defs/plan"},
                  {"type": "array", "items": {"$ref": "#/$defs/plan"}, "minItems": 2}],
    })
    return out


def budget_schema() -> dict[str, Any]:
    """``plan --budget --json``: the error budget of one profile, or a list (``--compare``)."""
    q = ("heading_arcsec", "r1_mm", "r2_mm", "accel_bias_x_ug", "accel_bias_y_ug")
    per = {"type": "object", "required": list(q), "properties": {k: _NUM for k in q},
           "additionalProperties": False}
    term = {"type": "object",
            "required": ["term", "key", "component", "unit", "size", "linear", "per_unit",
                         "per_unit_at_double_size"],
            "properties": {"term": _STR, "key": _STR, "component": {"type": "array",
                                                                     "items": _INT},
                           "unit": _STR, "size": {"type": "number", "exclusiveMinimum": 0},
                           "linear": {"type": "boolean"}, "per_unit": per,
                           "per_unit_at_double_size": per}}
    settings = ("duration_s", "rate_hz", "keyframe_s", "instrument_model", "encoder",
                "latitude_deg", "heading_deg", "imu")
    fields = {
        "schema_version": _version("budget"), "profile": _STR,
        "settings": {"type": "object", "required": list(settings)},
        "observable": {"type": "object", "additionalProperties": {"type": "boolean"}},
        "terms": {"type": "array", "items": term, "minItems": 1},
        "estimated_not_budgeted": _STRINGS, "method": _STR, "runtime_s": _NONNEG,
    }
    one = _document("budget", "", "", fields)
    out = {k: one[k] for k in ("$schema", "$id")}
    out.update({
        "title": "northfinder error budget",
        "description": "Heading, r1, r2 and x/y accelerometer bias error per unit of each "
                       "instrument term the model does not estimate (noise-free simulation, "
                       "estimate with the term minus without, over its size; at d and 2 d), "
                       "written by plan --budget --json: one object or an array (--compare).",
        "$defs": {"budget": {k: v for k, v in one.items() if k not in ("$schema", "$id",
                                                                       "title", "description")}},
        "anyOf": [{"$ref": "#/$defs/budget"},
                  {"type": "array", "items": {"$ref": "#/$defs/budget"}, "minItems": 2}],
        "required": list(fields),       # applies to the one-object form only
    })
    return out


def allan_schema() -> dict[str, Any]:
    """``allan --json``: Allan deviation curves and noise fits of every axis."""
    def fits(unit: str, rw_unit: str, q_unit: str, r_unit: str) -> dict[str, Any]:
        f = {f"noise_density_{unit}": _vec(3), f"bias_instability_{unit.split('_')[0]}": _vec(3),
             f"random_walk_{rw_unit}": _vec(3),
             "random_walk_is_upper_bound": _vec(3, {"type": "boolean"}),
             "bias_instability_is_upper_bound": _vec(3, {"type": "boolean"}),
             "tau_of_minimum_s": _vec(3), "white_fit_tau_s": _vec(3, {"type": "array"})}
        term = {"type": "object", "required": ["value", "ci95", "resolved"],
                "properties": {"value": _NONNEG, "ci95": {"type": "array", "items": _NONNEG,
                                                          "minItems": 2, "maxItems": 2},
                               "resolved": {"type": "boolean"}}}
        names = (f"quantisation_{q_unit}", f"random_walk_{unit}",
                 f"bias_instability_{unit.split('_')[0]}", f"rate_random_walk_{rw_unit}",
                 f"rate_ramp_{r_unit}")
        f["ieee952"] = {"type": "object", "required": list(names),
                        "properties": {n: _vec(3, term) for n in names}}
        f["bumps_tau_s"] = _vec(3, {"type": "array", "items": {"type": "array"}})
        f["fit_chi2_dof"] = _vec(3)
        return {"type": "object", "required": list(f), "properties": f}

    kalibr = ("gyroscope_noise_density", "accelerometer_noise_density", "gyroscope_random_walk",
              "accelerometer_random_walk")
    curve = {"type": "array", "items": _vec(3)}
    fields = {
        "schema_version": _version("allan"),
        "kalibr": {"type": "object", "required": list(kalibr),
                   "properties": {k: _NONNEG for k in kalibr}},
        "gyroscope": fits("radps_rthz", "radps2_rthz", "rad", "radps2"),
        "accelerometer": fits("mps2_rthz", "mps3_rthz", "mps", "mps3"),
        "rate_hz": _NONNEG, "duration_s": _NONNEG, "static": {"type": "boolean"},
        "decimate": {"type": "integer", "minimum": 1},
        "tau_s": {"type": "array", "items": _NONNEG}, "gyro_adev_radps": curve,
        "accel_adev_mps2": curve, "n_terms": {"type": "array", "items": _INT},
        "notes": _STRINGS, "log": _STR,
    }
    return _document("allan", "northfinder Allan deviation",
                     "Overlapping Allan deviation of the three gyros and accelerometers (SI) with "
                     "the IEEE Std 952 terms fitted per axis (quantisation, white noise, bias "
                     "instability, rate random walk, rate ramp, each with a 95 % interval), the "
                     "bumps left out, and the Kalibr keys (axis means), written by "
                     "allan --json.", fields)


def simulate_schema() -> dict[str, Any]:
    """``simulate --json``: what was written and the truth behind it."""
    truth = ("heading_deg", "pitch_deg", "roll_deg", "latitude_deg", "r1_m", "r2_m",
             "outer_arm_m")
    fields = {
        "schema_version": _version("simulate"),
        "log": _STR, "samples": _INT, "rate_hz": _NONNEG, "duration_s": _NONNEG,
        "site": {"type": "object", "required": ["latitude_deg", "height_m", "imu"]},
        "truth": {"type": "object", "required": list(truth)},
    }
    return _document("simulate", "northfinder simulated log",
                     "The simulated log's path, sample count, rate and length, its site "
                     "metadata and the simulator's truth (degrees for angles, SI otherwise), "
                     "written by simulate --json.", fields)


def demo_schema() -> dict[str, Any]:
    """``demo --json``: the estimates of every method run on the demo log."""
    est = {k: v for k, v in estimate_schema().items() if k not in ("$schema", "$id")}
    fields = {
        "schema_version": _version("demo"),
        "log": {"type": ["string", "null"]},
        "truth": _OBJ,
        "estimates": {"type": "object", "minProperties": 1,
                      "additionalProperties": {"$ref": "#/$defs/estimate"}},
    }
    out = _document("demo", "northfinder demo results",
                    "The simulated demo log (its path when kept), its truth and one estimate per "
                    "method run on it (fg-batch, fg-window, kf ...), written by demo --json.",
                    fields)
    out["$defs"] = {"estimate": est}
    return out


#: every kind of JSON document a command writes, with the version its writers put in it
VERSIONS: dict[str, str] = {"estimate": SCHEMA_VERSION, "calibration": "1.0", "info": "1.1",
                            "plan": "1.0", "allan": "1.1", "simulate": "1.0", "demo": "1.0",
                            "budget": "1.0"}

SCHEMAS: dict[str, Callable[[], dict[str, Any]]] = {
    "estimate": estimate_schema, "calibration": calibration_schema, "info": info_schema,
    "plan": plan_schema, "allan": allan_schema, "simulate": simulate_schema,
    "demo": demo_schema, "budget": budget_schema,
}


def validate(kind: str, d: Any) -> None:
    """ValueError with one line naming the first violation when ``d`` is not a valid ``kind``
    document (a key of :data:`SCHEMAS`)."""
    import jsonschema

    if kind not in SCHEMAS:
        raise ValueError(f"unknown JSON document kind {kind!r}: use {', '.join(SCHEMAS)}")
    validator = jsonschema.Draft202012Validator(SCHEMAS[kind]())
    errors = sorted(validator.iter_errors(d), key=lambda e: list(e.absolute_path))
    if errors:
        e = errors[0]
        where = "/".join(str(x) for x in e.absolute_path) or "(top level)"
        raise ValueError(f"{kind} JSON breaks schema {VERSIONS[kind]} at {where}: "
                         f"{e.message.splitlines()[0]}")


def validate_estimate(d: dict[str, Any]) -> None:
    """:func:`validate` of an estimate."""
    validate("estimate", d)


def write_schemas(folder: str | Path) -> list[Path]:
    """Write ``<kind>.schema.json`` for every kind into ``folder`` (docs/schema); the paths."""
    out = []
    for kind, make in SCHEMAS.items():
        path = Path(folder) / f"{kind}.schema.json"
        path.write_text(json.dumps(make(), indent=2) + "\n")
        out.append(path)
    return out


if __name__ == "__main__":
    import sys

    if len(sys.argv) == 3 and sys.argv[1] == "--write":
        for written in write_schemas(sys.argv[2]):
            print(f"wrote {written}")
    elif len(sys.argv) <= 2 and (len(sys.argv) == 1 or sys.argv[1] in SCHEMAS):
        print(json.dumps(SCHEMAS[sys.argv[1] if len(sys.argv) == 2 else "estimate"](), indent=2))
    else:
        sys.exit(f"usage: python -m northfinder.graph.schema [{'|'.join(SCHEMAS)}] | --write DIR")


__all__ = ["SCHEMAS", "VERSIONS", "PLAN_ESTIMATE_KEYS", "validate", "validate_estimate",
           "write_schemas", "estimate_schema", "calibration_schema", "info_schema",
           "plan_schema", "budget_schema", "allan_schema", "simulate_schema", "demo_schema"]
