"""northfinder: heading, accelerometer biases and inner lever arms of a single-axis rotating IMU.

The Python API: the command line's verbs as functions, each taking a log file's path or an
:class:`ImuLog` and applying the command line's rules (IMU noise ``imu`` > the log's site
metadata > ``navgrade``; latitude ``lat_deg`` > the site's; the log checks; the same model
defaults), so that a function and its command report the same numbers::

    import northfinder as nf

    est = nf.smooth("run.mcap")                  # batch factor graph (window_s=60: sliding window)
    print(est.summary())                         # the table `northfinder smooth` prints
    df = est.to_dataframe()                      # the same rows and units, for pandas
    cal, _ = nf.calibrate("calib-run.mcap")      # arms for later runs: smooth(..., calib=cal)
    base = nf.kf("run.mcap")                     # the paper's Kalman filter, as a baseline

Verbs: :func:`read_log`, :func:`check_log`, :func:`smooth`, :func:`calibrate`, :func:`kf`,
:func:`plan`, :func:`allan`, :func:`simulate` (:mod:`northfinder.api`). Types: :class:`Estimate`,
:class:`ImuNoise`, :class:`ModelOptions`, :class:`ImuLog`, :class:`ArmCalibration`,
:class:`Scenario`, :class:`ImuErrors`, :class:`NorthfinderError`, :class:`LogWarning`;
:func:`estimate_document` is the JSON every command writes. Everything is imported on first use
(``import northfinder`` itself loads no estimator).

Subpackages, bottom layer first: ``northfinder.factors`` (measurement models and GTSAM factors),
``northfinder.sim`` (the truth simulator), ``northfinder.graph`` (the estimators, with
``graph.io``, ``graph.analysis`` and ``graph.cli``), ``northfinder.benchmarks``. Frames, signs
and units: ``docs/conventions.md``.
"""
from __future__ import annotations

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from typing import Any

# first: in the ``northfinder`` command, signals exit cleanly from here on (northfinder/_startup.py)
from northfinder import _startup  # noqa: F401, I001

try:
    __version__ = version("northfinder")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"

#: public name -> the module that defines it (imported on first access)
_HOMES = {
    "read_log": "northfinder.api", "check_log": "northfinder.api",
    "smooth": "northfinder.api", "calibrate": "northfinder.api", "kf": "northfinder.api",
    "plan": "northfinder.api", "allan": "northfinder.api", "simulate": "northfinder.api",
    "Estimate": "northfinder.graph.results",
    "estimate_document": "northfinder.graph.results",
    "ImuNoise": "northfinder.factors.imu_noise", "PRESETS": "northfinder.factors.imu_noise",
    "ImuLog": "northfinder.factors.imu_log",
    "ModelOptions": "northfinder.graph.model",
    "ArmCalibration": "northfinder.graph.calibration",
    "NorthfinderError": "northfinder.graph.errors",
    "LogWarning": "northfinder.graph.io.errors",
    "Scenario": "northfinder.sim.scenario",
    "ImuErrors": "northfinder.sim.imu_model",
}

__all__ = [
    "__version__", "read_log", "check_log", "smooth", "calibrate", "kf", "plan", "allan",
    "simulate", "Estimate", "estimate_document", "ImuNoise", "PRESETS", "ImuLog", "ModelOptions",
    "ArmCalibration", "NorthfinderError", "LogWarning", "Scenario", "ImuErrors",
]

def __getattr__(name: str) -> Any:
    """Import a public name's module on first access (keeps ``import northfinder`` cheap)."""
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'northfinder' has no attribute {name!r}")
    value = getattr(import_module(home), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The public names (``__all__``)."""
    return sorted(__all__)
