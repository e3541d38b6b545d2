"""The extended instrument model is the default (library and CLI, named in the result); arms are
observable only from motion the table performs; the z accelerometer bias is reported as what the
log shows of it (bias + scale x g + quadratic x g^2)."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from northfinder.factors.units import DEG
from northfinder.graph import parameters as P
from northfinder.graph.cli.main import main
from northfinder.graph.model import ModelOptions
from northfinder.graph.verdict import ACCEL_BIAS_Z_INCLUDES, Motion, judge

ARM_NAMES = ("r1", "r2", "outer_arm_x", "outer_arm_y")


def test_model_options_default_is_extended():
    """ModelOptions() uses the extended instrument model; the basic one is available by name."""
    assert ModelOptions().instrument_model == "extended" and ModelOptions().extended
    assert not ModelOptions(instrument_model="basic").extended


def _dwell_log(duration_s: float, instrument: str = "rlg-dithered"):
    """A seeded log of a table at rest (sim API), with the instrument's noise model."""
    from northfinder.sim import Scenario, simulate
    from northfinder.sim.instruments import instrument_from_spec, with_instrument
    from northfinder.sim.profiles import dwell
    from tests.sim_cases import RHO

    sc = Scenario(34 * DEG, 50.0, 30 * DEG, 0.5 * DEG, -0.3 * DEG, dwell(duration_s), seed=3,
                  **RHO)
    sc = with_instrument(sc, instrument)
    return sc, simulate(sc), instrument_from_spec(instrument).noise


def test_cli_model_flags(tmp_path, capsys):
    """``smooth`` names its model in the JSON and the summary: extended by default and with the
    ``--extended-model`` alias, basic with ``--model basic``; the two flags contradicting exit 2."""
    path = tmp_path / "rec.mcap"
    assert main(["simulate", "-o", str(path), "--duration", "120", "--rate", "100"]) == 0
    for flags, model in (([], "extended"), (["--extended-model"], "extended"),
                         (["--model", "basic"], "basic")):
        out = tmp_path / f"{model}{len(flags)}.json"
        assert main(["smooth", str(path), "--json", str(out), *flags]) == 0
        assert json.loads(out.read_text())["instrument_model"] == model
        assert f"instrument model: {model}" in capsys.readouterr().out
    assert main(["smooth", str(path), "--model", "basic", "--extended-model"]) == 2
    assert "contradict" in capsys.readouterr().err


def test_arms_not_observable_at_rest():
    """900 s of a dithered-RLG IMU on a table at rest: r1, r2 and the outer arm are not
    observable (held at the prior with the reason), although the gyro noise differenced into
    the angular acceleration gives the accelerometer blocks apparent lever information."""
    from northfinder.graph.batch import smooth_batch

    sc, log, noise = _dwell_log(900.0)
    est = smooth_batch(log, noise, ModelOptions(instrument_model="basic"),
                       lat_rad=sc.latitude_rad)
    for name in ARM_NAMES:
        assert not est.observable[name], name
        assert "does not turn" in est.at_prior[name]
        assert est.value(name) == 0.0 and est.sigma(name) == pytest.approx(0.1)


def _verdict_of(motion: Motion):
    """The verdict of a fixed information matrix in which the data see the arms 1000x better
    than their prior, under ``motion``."""
    n = P.N_PARAMS
    prior_sigma = np.full(n, 1e-3)
    info_prior = np.diag(1.0 / prior_sigma ** 2)
    info_data = np.diag(1e6 / prior_sigma ** 2)
    return judge(info_data, info_prior, np.eye(3), prior_sigma, np.full(n, 1e-6), motion)


def test_arm_verdict_follows_the_motion():
    """The same information: arms not observable when the table neither turns nor moves, and
    observable (with the same data-only sigmas) when it turns or oscillates fast."""
    rest = _verdict_of(Motion(False, False, 0.0, 1e-5))
    turns = _verdict_of(Motion(True, True, 10.0, 0.3))
    small_fast = _verdict_of(Motion(False, False, 0.01, 0.4))
    for name in ARM_NAMES:
        assert not rest.observable[name] and "does not turn" in rest.reasons[name]
        assert turns.observable[name] and small_fast.observable[name]
    np.testing.assert_array_equal(rest.data_sigma, turns.data_sigma)
    assert all(rest.observable[n] == turns.observable[n] for n in P.NAMES
               if n not in ARM_NAMES)


def test_arms_stay_observable_when_the_table_turns():
    """A 300 s reciprocating nav-fog-installed log: r1, r2 and the outer arm are observable
    under the default model, with data-only sigmas far below their prior's quarter."""
    from northfinder.graph.batch import smooth_batch
    from tests.test_extended_model import _installed_log

    sc, log, noise = _installed_log(0, 300.0)
    est = smooth_batch(log, noise, ModelOptions(), lat_rad=sc.latitude_rad)
    for name in ARM_NAMES:
        assert est.observable[name], name
        assert est.sigma(name) < 0.01 * ModelOptions().arm_prior_sigma_m, name


def test_accel_bias_z_is_what_the_log_shows():
    """600 s nav-fog-installed at 100 Hz (bias instability off): the z accelerometer bias is
    within 3 sigma of bias + z scale x g + K2 g^2 (what a vertical z accelerometer shows), not of
    the bias alone, and the result says so in a note."""
    from northfinder.graph.batch import smooth_batch
    from northfinder.sim import simulate
    from northfinder.sim.instruments import preset_keys, with_instrument
    from tests.test_extended_model import _installed_log

    sc, _, noise = _installed_log(1, 600.0)
    keys = {**preset_keys("nav-fog-installed"), "accel_bias_instability_ug": 0.0,
            "gyro_bias_instability_dph": 0.0}
    sc = replace(with_instrument(sc, keys), rate_hz=100.0)
    log = simulate(sc)
    est = smooth_batch(log, noise, ModelOptions(), lat_rad=sc.latitude_rad)
    se = sc.sensor
    g = float(np.mean(log.f_ib_b[:, 2]))
    b_z = float(sc.truth_dict()["accel_bias_mps2"][2])
    shown = b_z + float(np.asarray(se.accel_matrix_error)[2, 2]) * g + float(se.accel_k2[2]) * g**2
    v, s = est.value("accel_bias_z"), est.sigma("accel_bias_z")
    assert est.observable["accel_bias_z"]
    assert abs(v - shown) < 3.0 * s, f"{(v - shown) / s:.2f} sigma from bias + scale g + K2 g^2"
    assert abs(v - b_z) > 10.0 * s   # the bias alone is not what the log shows
    assert ACCEL_BIAS_Z_INCLUDES in est.notes


def test_cli_default_at_rest_is_the_basic_model_with_its_reason(tmp_path, capsys):
    """On a table that does not move, ``smooth`` without ``--model`` uses the basic model (the
    extended terms are unseen there) and says why in the JSON and the summary."""
    from northfinder.graph.model import AT_REST_CHOICE

    path = tmp_path / "rest.mcap"
    assert main(["simulate", "-o", str(path), "--profile", "dwell", "--duration", "120",
                 "--rate", "100"]) == 0
    out = tmp_path / "rest.json"
    assert main(["smooth", str(path), "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["instrument_model"] == "basic" and d["instrument_model_choice"] == AT_REST_CHOICE
    assert f"instrument model: basic ({AT_REST_CHOICE})" in capsys.readouterr().out
