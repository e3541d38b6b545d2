"""``northfinder plan``: Fisher-information sigmas vs closed forms, observability verdicts, CLI."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from northfinder.factors.imu_noise import NAVGRADE
from northfinder.factors.units import DEG
from northfinder.graph.analysis.plan import gyrocompass_bound, plan_experiment
from northfinder.graph.cli.main import main
from northfinder.graph.cli.simulate import DEFAULTS, build_scenario
from northfinder.graph.model import ModelOptions

OMEGA_IE_WGS84 = 7.2921151467e-5  # rad/s, written out so the test does not share the constant


def _scenario(**kw):
    s = dict(DEFAULTS, **kw)
    s["_duration_given"] = True
    return build_scenario(s)


@pytest.fixture(scope="module")
def recip_plan():
    return _scenario(profile="reciprocate", duration=600.0), None


def test_reciprocating_heading_sigma_matches_gyrocompass_bound(recip_plan):
    """Navgrade, 10 min reciprocating: heading sigma within 10 % of N/(W cos(lat) sqrt(T)) x loss"""
    sc, _ = recip_plan
    p = plan_experiment(sc)
    T = sc.duration_s
    N = NAVGRADE.gyroscope_noise_density
    lat = sc.latitude_rad
    # modulation loss with the horizontal gyro biases free: the heading information of a gyro pair
    # rotating by theta(t) is (W_N/N)^2 T (1 - |<exp(i theta)>|^2)
    t = np.linspace(0.0, T, 200001)
    th = sc.profile.evaluate(t)[0]
    m = abs(np.mean(np.exp(1j * th)))
    closed = N / (OMEGA_IE_WGS84 * math.cos(lat) * math.sqrt(T)) / math.sqrt(1.0 - m * m)
    assert p.estimate.heading_sigma == pytest.approx(closed, rel=0.10)
    assert p.estimate.observable["heading"] and p.estimate.observable["r1"]
    assert p.bound_rad == pytest.approx(closed, rel=1e-3)
    d = p.to_json_dict()
    assert d["heading_sigma_deg"] == pytest.approx(p.estimate.heading_sigma / DEG)
    assert len(d["accel_bias_sigma_mps2"]) == 3 and len(d["gyro_bias_sigma_radps"]) == 3
    assert set(d["observable"]) >= {"r1", "r2", "heading", "gyro_bias_x"}


def test_constant_rate_plan_leaves_arms_unobservable():
    """Logged at a constant table rate (no spin-up in the log), r1, r2 merge with the bias."""
    from northfinder.sim.profiles import custom_table

    T, w = 300.0, 30.0 * DEG
    t = np.linspace(0.0, T, 301)
    sc0 = _scenario(profile="dwell", duration=T)
    from dataclasses import replace

    sc = replace(sc0, profile=custom_table(t, w * t))
    p = plan_experiment(sc, opts=ModelOptions(instrument_model="basic"))
    assert not p.estimate.observable["r1"] and not p.estimate.observable["r2"]
    assert p.estimate.arms_sigma[0] == pytest.approx(0.1)  # at the prior
    assert any("constant rate" in n for n in p.estimate.notes)
    assert p.estimate.observable["heading"]


def test_spin_up_ramp_alone_reveals_arms_but_poorly():
    """The 2-s spin-up of a 'continuous' run reveals the arms, >5x worse than reciprocating."""
    pc = plan_experiment(_scenario(profile="continuous", duration=300.0))
    pr = plan_experiment(_scenario(profile="reciprocate", duration=300.0))
    assert pc.estimate.observable["r1"]
    assert pc.estimate.arms_sigma[0] > 5 * pr.estimate.arms_sigma[0]
    assert not pc.estimate.observable["gyro_z_scale"]  # the rate never reverses


def test_dwell_plan_reports_horizontal_gyro_biases_unobservable():
    """A table at rest cannot tell the x/y gyro biases from heading: both flagged, with a reason."""
    p = plan_experiment(_scenario(profile="dwell", duration=300.0))
    assert not p.estimate.observable["gyro_bias_x"] and not p.estimate.observable["gyro_bias_y"]
    assert any("does not turn" in n for n in p.estimate.notes)
    # heading rests on the gyro-bias prior: b / (W cos lat) dominates the white-noise bound
    prior_floor = NAVGRADE.gyroscope_bias_sigma / (OMEGA_IE_WGS84 * math.cos(45 * DEG))
    assert p.estimate.heading_sigma > 0.9 * prior_floor


def test_gyrocompass_bound_edge_cases():
    """The bound is infinite at the pole and for a table at rest with free biases."""
    assert math.isinf(gyrocompass_bound(1e-6, math.pi / 2, 600.0))
    assert math.isinf(gyrocompass_bound(1e-6, 0.3, 600.0, np.zeros(100)))
    b = gyrocompass_bound(1e-6, 0.0, 100.0)
    assert b == pytest.approx(1e-6 / (OMEGA_IE_WGS84 * 10.0))


def test_cli_compare_writes_a_list_of_plans(tmp_path, capsys):
    """--compare prints one column per profile and --json writes a list with smooth's key names."""
    out = tmp_path / "plan.json"
    rc = main(["plan", "--duration", "60", "--compare", "reciprocate", "indexed", "--json",
               str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "plan comparison" in text and "reciprocate" in text and "indexed" in text
    d = json.loads(out.read_text())
    assert isinstance(d, list) and len(d) == 2
    for row in d:
        for k in ("heading_sigma_deg", "r1_sigma_m", "r2_sigma_m", "accel_bias_sigma_mps2",
                  "gyro_bias_sigma_radps", "observable", "profile"):
            assert k in row
    assert d[0]["profile"].startswith("reciprocate") and d[1]["profile"].startswith("indexed")


def test_cli_durations_compare_run_lengths(tmp_path, capsys):
    """--durations plans each length; on a fixed base (the default) the heading sigma shrinks
    about as 1/sqrt(T)."""
    out = tmp_path / "d.json"
    assert main(["plan", "--profile", "indexed", "--durations", "40", "160", "--quiet",
                 "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert [r["duration_s"] for r in d] == [40.0, 160.0]
    ratio = d[0]["heading_sigma_deg"] / d[1]["heading_sigma_deg"]
    assert 1.6 < ratio < 2.6  # sqrt(4) = 2, priors and modulation shift it a little


def test_cli_single_plan_json_is_a_dict(tmp_path, capsys):
    """One profile: a human table on stdout and a single JSON object."""
    out = tmp_path / "p.json"
    assert main(["plan", "--duration", "40", "--profile", "indexed", "--quiet", "--json",
                 str(out)]) == 0
    assert capsys.readouterr().out == ""
    d = json.loads(out.read_text())
    assert isinstance(d, dict) and d["duration_s"] == pytest.approx(40.0)


@pytest.mark.parametrize("argv,msg", [
    (["--duration", "0"], "--duration must be > 0"),
    (["--duration", "1"], "shorter than two keyframe"),
    (["--keyframe-s", "0"], "--keyframe-s"),
    (["--lat", "95"], "outside"),
    (["--compare", "bogus"], "invalid choice"),
    (["--durations", "0"], "--duration must be > 0"),
])
def test_cli_bad_input_is_one_line(tmp_path, capsys, argv, msg):
    """Bad planning options exit 2 with a single 'northfinder: error:' line."""
    with pytest.raises(SystemExit) if "bogus" in argv else _nullctx():
        rc = main(["plan", "--quiet", *argv])
        assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("northfinder: error:") and msg in err[0]


class _nullctx:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False
