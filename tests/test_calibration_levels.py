"""`calibrate` makes `smooth`'s choices: the noise levels from the log where the model does not
fit it (a user's noise file kept as given, and a misfit of it refused), so a calibration file
carries the sigmas the log supports."""
from __future__ import annotations

import pytest
import yaml

import northfinder as nf
from northfinder.graph.cli.main import main
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.parameters import index
from tests.sim_cases import simulated_nav_fog

UNTRUSTED = "the sigmas are not to be trusted"


@pytest.fixture(scope="module")
def counted_log(tmp_path_factory):
    """120 s reciprocating nav-fog log whose accelerometers output 1.2 mm/s counts: the nav-fog
    model's white noise misfits it (chi2/dof in the thousands)."""
    return simulated_nav_fog(tmp_path_factory.mktemp("cal"), "cnt", duration_s=120, seed=2,
                             instrument="velocity_quantum_mps = 1.2e-3")


def test_calibration_is_smooth_s_estimate_at_the_log_s_levels(counted_log, tmp_path):
    """The calibration's arms and sigmas are plain `smooth`'s to 1e-12 (noise levels from the
    log, chi2/dof near 1, no untrusted note), and the file records the levels solved with."""
    cal, est = nf.calibrate(counted_log)
    smooth = nf.smooth(counted_log)
    for name in ("r1", "r2", "gyro_z_scale"):
        i = index(name)
        assert est.values[i] == pytest.approx(smooth.values[i], rel=1e-12, abs=1e-15), name
        assert est.sigmas[i] == pytest.approx(smooth.sigmas[i], rel=1e-12), name
    assert cal.sigmas[0] == pytest.approx(smooth.sigmas[index("r1")], rel=1e-12)
    assert est.extra["noise"]["source"] == "log"
    assert 0.8 < est.extra["chi2_per_dof"] < 1.3
    assert not any(UNTRUSTED in n for n in est.notes)
    out = tmp_path / "arms.yaml"
    assert main(["calibrate", str(counted_log), "-o", str(out), "--quiet"]) == 0
    written = yaml.safe_load(out.read_text())["accelerometer_noise_density"]
    site = nf.read_log(counted_log).site["imu"]["accelerometer_noise_density"]
    assert written > 5.0 * site                                  # the log's level, not the model's


def test_a_noise_file_is_kept_and_its_misfit_refused(counted_log, tmp_path, capsys):
    """With `--imu` the user's model is not rescaled; where the log misfits it, no calibration
    is written (a one-line error naming the misfit, exit 2, no file)."""
    with pytest.raises(NorthfinderError, match="no calibration written: .*chi2/dof"):
        nf.calibrate(counted_log, imu="navgrade")
    out = tmp_path / "arms.yaml"
    assert main(["calibrate", str(counted_log), "--imu", "navgrade", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no calibration written" in err[0] and UNTRUSTED in err[0]
    assert not out.exists()


def test_an_error_free_simulation_keeps_its_model(tmp_path):
    """On a log whose site says the IMU is error-free (`simulate --imu ideal`) the residuals are
    the model's own approximation: smooth keeps the model's levels and bias model (no drift
    read into them, no untrusted note), the window too, and calibrate writes its file."""
    p = tmp_path / "ideal.mcap"
    assert main(["simulate", "-o", str(p), "--duration", "120", "--imu", "ideal",
                 "--quiet"]) == 0
    est = nf.smooth(p)
    assert est.extra["noise"]["source"] == "model" and est.extra["bias_walk"]["source"] == "off"
    assert not any(UNTRUSTED in n for n in est.notes)
    assert abs(est.to_json_dict()["heading_deg"] - 30.0) < 1e-3
    win = nf.smooth(p, window_s=30.0)
    assert not any(UNTRUSTED in n for n in win.notes)
    assert main(["calibrate", str(p), "-o", str(tmp_path / "arms.yaml"), "--quiet"]) == 0
