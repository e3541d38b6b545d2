"""Arm self-calibration files: load and save :class:`graph.calibration.ArmCalibration` as YAML
(Kalibr's ``rostopic``, ``update_rate`` and noise keys at the top level, a ``northfinder:``
section with ``schema_version``); a JSON twin holds the same dict. Both validate against
docs/schema/calibration.schema.json.

A later run holds the calibrated values with their covariance as a prior (``smooth --calib``).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from northfinder.graph.io.atomic import atomic_open, write_json
from northfinder.graph.io.topics import DEFAULT_IMU_TOPIC
from northfinder.graph.calibration import ArmCalibration
from northfinder.graph.errors import NorthfinderError


#: Kalibr ``ImuParameters`` keys that are not noise figures: the IMU topic and its rate [Hz]
KALIBR_META_KEYS = ("rostopic", "update_rate")


def calibration_document(cal: ArmCalibration, *, rostopic: str = DEFAULT_IMU_TOPIC,
                         update_rate_hz: float | None = None,
                         config: dict[str, Any] | None = None) -> dict[str, Any]:
    """The calibration file's content (docs/schema/calibration.schema.json).

    On top what Kalibr's ``ImuParameters`` reads: ``rostopic``, ``update_rate`` [Hz] (when
    given; the CLI always gives the log's rate) and the noise keys; the estimates under
    ``northfinder`` with its ``schema_version``, and ``config`` (the options the calibration
    ran with) as ``northfinder.config``, which loading ignores.
    """
    from northfinder.graph.schema import VERSIONS

    d = cal.to_dict()
    doc: dict[str, Any] = {"rostopic": str(rostopic)}
    if update_rate_hz is not None:
        doc["update_rate"] = float(f"{float(update_rate_hz):.9g}")   # 200.0, not 200.00000000004
    doc.update({k: v for k, v in d.items() if k != "northfinder"})
    doc["northfinder"] = {"schema_version": VERSIONS["calibration"], **d["northfinder"]}
    if config:
        doc["northfinder"]["config"] = dict(config)
    return doc


def save_calibration(cal: ArmCalibration, yaml_path: str | Path,
                     json_path: str | Path | None = None, *,
                     config: dict[str, Any] | None = None, rostopic: str = DEFAULT_IMU_TOPIC,
                     update_rate_hz: float | None = None) -> None:
    """Write the YAML (and optional JSON twin, the same content) atomically; the content is
    :func:`calibration_document`."""
    import yaml

    d = calibration_document(cal, rostopic=rostopic, update_rate_hz=update_rate_hz,
                             config=config)
    with atomic_open(yaml_path, "w") as fh:
        yaml.safe_dump(d, fh, sort_keys=False)
    if json_path is not None:
        write_json(json_path, d)


def load_calibration(path: str | Path) -> ArmCalibration:
    """Read a calibration YAML or JSON file; NorthfinderError with one line if it is bad."""
    import yaml

    p = Path(path)
    try:
        text = p.read_text()
        d = json.loads(text) if p.suffix.lower() == ".json" else yaml.safe_load(text)
        if isinstance(d, dict):          # Kalibr's topic and rate are not noise figures
            d = {k: v for k, v in d.items() if k not in KALIBR_META_KEYS}
            if isinstance(d.get("northfinder"), dict):
                d["northfinder"] = {k: v for k, v in d["northfinder"].items()
                                    if k != "schema_version"}
        return ArmCalibration.from_dict(d)
    except OSError as e:
        raise NorthfinderError(f"cannot read calibration file {p}: {e.strerror}") from None
    except (ValueError, yaml.YAMLError) as e:
        raise NorthfinderError(f"bad calibration file {p}: {str(e).splitlines()[0]}") from None
