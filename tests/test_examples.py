"""The scripts in examples/ run as a user runs them (a subprocess in an empty folder) and say
what they claim: calibration helps the constant-rate run, the PSINS heading meets the truth,
the Monte Carlo runs locally and on Dask with the same numbers."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run_example(name: str, cwd: Path, *args: str, ok: bool = True
                ) -> subprocess.CompletedProcess[str]:
    """Run ``examples/<name>`` with this interpreter in ``cwd``."""
    r = subprocess.run([sys.executable, str(EXAMPLES / name), *args], cwd=cwd,
                       capture_output=True, text=True, timeout=300)
    if ok:
        assert r.returncode == 0, r.stderr[-2000:]
    return r


def test_calibrate_then_smooth(tmp_path: Path) -> None:
    """The calibration file makes the constant-rate run's r1 at least 2x tighter and its x bias
    tighter, and keeps them and the heading within 4 sigma of the truth. (Under the extended
    model, the default, the x bias shares its direction with g x the mount tilt, so its sigma
    stops at g x the calibrated mount tilt's sigma: ~26 ug here, against 49 ug without.)"""
    r = run_example("calibrate_then_smooth.py", tmp_path)
    assert "$ northfinder calibrate calibration_run.mcap -o arms.yaml" in r.stdout
    assert (tmp_path / "arms.yaml").is_file()
    truth = json.loads((tmp_path / "truth.json").read_text())["truth"]
    w = json.loads((tmp_path / "with_calib.json").read_text())
    wo = json.loads((tmp_path / "without_calib.json").read_text())
    assert w["r1_sigma_m"] < 0.5 * wo["r1_sigma_m"]
    assert w["accel_bias_sigma_mps2"][0] < 0.6 * wo["accel_bias_sigma_mps2"][0]
    assert w["config"]["calib"] == "arms.yaml" and wo["config"]["calib"] is None
    assert abs(w["r1_m"] - truth["r1_m"]) < 4 * w["r1_sigma_m"]
    dh = (w["heading_deg"] - truth["heading_deg"] + 180) % 360 - 180
    assert abs(dh) < 4 * w["heading_sigma_deg"]


def test_convert_psins_demo(tmp_path: Path) -> None:
    """The simulated PSINS file converts (12001 interval-mean samples) and its heading is
    within 4 sigma of the truth."""
    r = run_example("convert_psins.py", tmp_path)
    assert (tmp_path / "psins_run.mat").is_file() and (tmp_path / "psins_run.mcap").is_file()
    assert "12001 samples, 120.00 s at 100 Hz, interval means" in r.stdout
    m = re.search(r"= ([+-][0-9.]+) sigma", r.stdout)
    assert m is not None and abs(float(m.group(1))) < 4.0, r.stdout


def test_convert_psins_given_file(tmp_path: Path) -> None:
    """A given PSINS file (the bundled example) converts with --rate/--lat; without --lat the
    script refuses with exit 2."""
    src = str(EXAMPLES / "data" / "psins_imu.mat")
    r = run_example("convert_psins.py", tmp_path, src, "--rate", "100", "--lat", "45")
    assert "wrote psins_imu.mcap: 3000 samples" in r.stdout
    bad = run_example("convert_psins.py", tmp_path, src, ok=False)
    assert bad.returncode == 2 and "--lat" in bad.stderr


def _table(stdout: str) -> list[str]:
    return [ln for ln in stdout.splitlines() if ln.startswith(("fg-batch", "kf-aug"))]


def test_monte_carlo_laptop_and_dask_agree(tmp_path: Path) -> None:
    """Both Monte Carlo scripts run 2 seeds x 1 min per method, with finite NEES, and the Dask
    LocalCluster gives exactly the local processes' numbers (the seeds fix the runs)."""
    pytest.importorskip("dask.distributed")
    local = _table(run_example("monte_carlo_laptop.py", tmp_path).stdout)
    dask = _table(run_example("monte_carlo_dask.py", tmp_path).stdout)
    assert len(local) == 2
    for line in local:
        cols = line.split()
        assert cols[1] == "2" and float(cols[-1]) > 0   # 2 runs, a NEES
    assert dask == local


def test_monte_carlo_dask_without_dask(tmp_path: Path) -> None:
    """Without Dask installed the example says in one line what to install (exit 2), not a
    ModuleNotFoundError traceback."""
    import os

    fake = tmp_path / "nodask"
    (fake / "dask").mkdir(parents=True)
    (fake / "dask" / "__init__.py").write_text("raise ImportError(\"No module named 'dask'\")\n")
    env = {**os.environ, "PYTHONPATH": str(fake) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    r = subprocess.run([sys.executable, str(EXAMPLES / "monte_carlo_dask.py")], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'northfinder[dask]'" in lines[0]
