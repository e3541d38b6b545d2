"""northfinder: heading, accelerometer biases and inner lever arms of a single-axis rotating IMU.

Subpackages, bottom layer first:

- ``northfinder.factors``: measurement models and GTSAM factors (pure numpy error functions).
- ``northfinder.sim``: the truth simulator (rigid-body motion of every proof mass).
- ``northfinder.graph``: the estimators (batch, sliding window, calibration, the paper's KF), with
  ``graph.io`` (logs and files), ``graph.analysis`` (plan, Allan deviation, reports) and
  ``graph.cli`` (the ``northfinder`` command) as subpackages.
- ``northfinder.benchmarks``: benchmark scripts on the public API.

Frames, signs and units: ``docs/conventions.md``.
"""
from __future__ import annotations

# first: in the ``northfinder`` command, signals exit cleanly from here on (northfinder/_startup.py)
from northfinder import _startup  # noqa: F401, I001

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("northfinder")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
