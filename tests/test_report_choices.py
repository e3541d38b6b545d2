"""`report` and `smooth --report` make `smooth`'s choices (noise levels from the log, the moving
base, the bias walk): the report shows the estimate the command gives, not the plain batch's."""
from __future__ import annotations

import json

import pytest

from northfinder.graph.cli.main import main
from tests.sim_cases import simulated_nav_fog

UNTRUSTED = "the sigmas are not to be trusted"


def _doc(tmp_path, argv: list[str]) -> dict:
    out = tmp_path / "out.json"
    assert main([*argv, "--json", str(out), "--quiet"]) == 0
    return json.loads(out.read_text())


def test_report_is_smooth_on_a_log_the_model_misfits(tmp_path):
    """With 1.2 mm/s accelerometer counts (nav-fog's model misfits by thousands in chi2/dof)
    `report` gives `smooth`'s heading, sigma and notes, with the noise levels from the log."""
    p = simulated_nav_fog(tmp_path, "cnt", duration_s=120, seed=4,
                          instrument="velocity_quantum_mps = 1.2e-3")
    smooth = _doc(tmp_path, ["smooth", str(p)])
    rep = _doc(tmp_path, ["report", str(p), "-o", str(tmp_path / "rep")])
    assert rep["heading_deg"] == pytest.approx(smooth["heading_deg"], abs=1e-12)
    assert rep["heading_sigma_deg"] == pytest.approx(smooth["heading_sigma_deg"], rel=1e-12)
    assert rep["notes"] == smooth["notes"] and rep["imu_model"] == smooth["imu_model"]
    assert not any(UNTRUSTED in n for n in rep["notes"])


def test_window_report_is_the_streamed_window_on_a_tilting_base(tmp_path):
    """On a tilting base `smooth --window 60 --report DIR` (the log in memory) gives the streamed
    `smooth --window 60`'s heading and notes: the moving base turned on in both."""
    p = simulated_nav_fog(tmp_path, "tilt", duration_s=120, seed=4,
                          instrument="base_tilt_rate_arcsec_per_h = [20000, -10000]")
    streamed = _doc(tmp_path, ["smooth", str(p), "--window", "60"])
    assert any(n.startswith("moving base turned on") for n in streamed["notes"])
    reported = _doc(tmp_path, ["smooth", str(p), "--window", "60", "--report",
                               str(tmp_path / "rep")])
    assert reported["heading_deg"] == pytest.approx(streamed["heading_deg"], abs=1e-9)
    assert reported["notes"] == streamed["notes"]
