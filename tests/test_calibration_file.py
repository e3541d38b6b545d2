"""The calibration file other tools read: `calibrate -o arms.yaml --json arms.json` writes Kalibr's
ImuParameters keys (rostopic, update_rate, the four noise densities) and a schema_version, both
files validate against docs/schema/calibration.schema.json, load back, and `smooth --calib` labels
what the file holds "held by the calibration file" instead of blaming the motion."""
from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest
import yaml

from northfinder.graph.cli.main import main
from northfinder.graph.io.calibfile import load_calibration

ROOT = Path(__file__).resolve().parents[1]
KALIBR_KEYS = ("rostopic", "update_rate", "accelerometer_noise_density",
               "accelerometer_random_walk", "gyroscope_noise_density", "gyroscope_random_walk")


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """(log, arms.yaml, arms.json) of a 60 s seeded reciprocating log with encoder."""
    d = tmp_path_factory.mktemp("cal")
    log = d / "run.mcap"
    assert main(["simulate", "-o", str(log), "--duration", "60", "--seed", "8", "--quiet"]) == 0
    y, j = d / "arms.yaml", d / "arms.json"
    assert main(["calibrate", str(log), "-o", str(y), "--json", str(j), "--quiet"]) == 0
    return log, y, j


def test_kalibr_keys_and_schema(calibrated: tuple[Path, Path, Path]) -> None:
    """Both files carry Kalibr's keys (the log's topic and rate) and validate against the
    schema, and the YAML and its JSON twin hold the same content."""
    _, y, j = calibrated
    schema = json.loads((ROOT / "docs" / "schema" / "calibration.schema.json").read_text())
    dy, dj = yaml.safe_load(y.read_text()), json.loads(j.read_text())
    for d in (dy, dj):
        jsonschema.validate(d, schema)
        assert all(k in d for k in KALIBR_KEYS), sorted(d)
        assert d["rostopic"] == "/imu/data_raw" and d["update_rate"] == 200.0
        assert d["northfinder"]["schema_version"] == "1.0"
    assert dy == dj


def test_file_loads_back(calibrated: tuple[Path, Path, Path]) -> None:
    """Loading ignores Kalibr's topic and rate (they are not noise figures) and keeps the arms."""
    _, y, j = calibrated
    a, b = load_calibration(y), load_calibration(j)
    assert "rostopic" not in a.noise and "update_rate" not in a.noise
    assert a.r1_m == b.r1_m and a.noise == b.noise


def test_smooth_says_held_by_the_calibration(calibrated: tuple[Path, Path, Path],
                                             tmp_path: Path) -> None:
    """smooth --calib on the log that made the calibration: the arms and z scale carry the
    reason "held by the calibration file", not a motion that does not excite them."""
    log, y, _ = calibrated
    out = tmp_path / "e.json"
    assert main(["smooth", str(log), "--calib", str(y), "--json", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    text = json.dumps(d)
    assert "held by the calibration file" in text
    assert "does not excite it beyond its prior" not in text
    assert "no encoder, or the rate does not reverse" not in text
