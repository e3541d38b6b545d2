"""The smooth / calibrate / demo commands: JSON contract, one-line errors, no partial outputs."""
from __future__ import annotations

import json

import pytest

from northfinder.graph.cli.main import main

KEYS = {"heading_deg", "heading_sigma_deg", "pitch_deg", "roll_deg", "r1_m", "r1_sigma_m", "r2_m",
        "r2_sigma_m", "outer_arm_m", "accel_bias_mps2", "accel_bias_sigma_mps2",
        "gyro_bias_radps", "gyro_bias_sigma_radps", "observable", "method", "duration_s",
        "samples", "runtime_s"}


@pytest.fixture(scope="module")
def log_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("cli") / "run.mcap"
    assert main(["simulate", "-o", str(p), "--duration", "90", "--quiet", "--seed", "3"]) == 0
    return p


def test_smooth_json_contract(log_path, tmp_path, capsys):
    """smooth prints a summary and writes JSON with every contract key; the input is unchanged."""
    before = log_path.read_bytes()
    out = tmp_path / "r.json"
    assert main(["smooth", str(log_path), "--json", str(out), "--no-progress"]) == 0
    d = json.loads(out.read_text())
    assert KEYS <= set(d)
    assert d["method"] == "fg-batch" and d["samples"] == 18001
    assert len(d["accel_bias_mps2"]) == 3 and len(d["outer_arm_m"]) == 2
    assert "heading" in capsys.readouterr().out
    assert log_path.read_bytes() == before


def test_smooth_window_json(log_path, tmp_path):
    """smooth --window runs the sliding window and adds its time series to the JSON."""
    out = tmp_path / "w.json"
    assert main(["smooth", str(log_path), "--window", "30", "--json", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert d["method"] == "fg-window" and len(d["series"]["t_s"]) > 3


@pytest.mark.parametrize("argv,msg", [
    (["smooth", "/nonexistent.mcap"], "northfinder: error:"),
    (["smooth", "LOG", "--lat", "95"], "outside"),
    (["smooth", "LOG", "--keyframe-s", "0"], "keyframe"),
    (["smooth", "LOG", "--calib", "/nonexistent.yaml"], "calibration"),
    (["smooth", "LOG", "--imu", "nosuch"], "unknown IMU"),
    (["smooth", "LOG", "--window", "0.5"], "window"),
])
def test_smooth_bad_input_one_line(log_path, tmp_path, capsys, argv, msg):
    """Bad input: exit 2, one line on stderr starting northfinder: error:, no JSON written."""
    out = tmp_path / "x.json"
    argv = [str(log_path) if a == "LOG" else a for a in argv] + ["--json", str(out), "--quiet"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("northfinder: error:") and msg in err[0]
    assert not out.exists()


def test_not_mcap_is_refused(tmp_path, capsys):
    """A file that is not MCAP: one-line error, exit 2."""
    p = tmp_path / "junk.mcap"
    p.write_bytes(b"this is not an mcap file" * 10)
    assert main(["smooth", str(p), "--quiet"]) == 2
    assert capsys.readouterr().err.startswith("northfinder: error:")


def test_calibrate_cli_writes_yaml_and_json(log_path, tmp_path, capsys):
    """calibrate writes the YAML and its JSON twin atomically, and smooth --calib reads it."""
    y, j = tmp_path / "arms.yaml", tmp_path / "arms.json"
    assert main(["calibrate", str(log_path), "-o", str(y), "--json", str(j), "--no-progress"]) == 0
    assert "r1 =" in capsys.readouterr().out
    assert json.loads(j.read_text())["northfinder"]["covariance"]["names"][0] == "r1_m"
    assert not list(tmp_path.glob(".*.part"))
    assert main(["smooth", str(log_path), "--calib", str(y), "--quiet"]) == 0


def test_demo_runs(capsys):
    """demo simulates, writes and reads a log, and prints the estimate beside the truth;
    with --quiet it prints nothing (errors only, as every command)."""
    assert main(["demo", "--duration", "60"]) == 0
    out = capsys.readouterr().out
    assert "fg-batch" in out and "err/sigma" in out
    assert main(["demo", "--duration", "60", "--quiet"]) == 0
    assert capsys.readouterr() == ("", "")


def test_simulate_json(tmp_path):
    """simulate --json records the site, the truth and the sample count it wrote."""
    out = tmp_path / "s.json"
    assert main(["simulate", "-o", str(tmp_path / "s.mcap"), "--duration", "5", "--quiet",
                 "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["samples"] == 1001 and abs(d["truth"]["heading_deg"] - 30.0) < 1e-9
