"""Error budget of the instrument terms the model does not estimate: closed-form sensitivities,
linearity, the tolerances' root-sum-square, ``plan --budget`` and ``smooth --tolerances``."""
from __future__ import annotations

import json
import math

import pytest

from northfinder.factors.units import ARCSEC, DEG, G0, UG
from northfinder.graph.analysis import budget as B
from northfinder.graph.cli.main import main
from northfinder.graph.schema import validate


@pytest.fixture(scope="module")
def recip_budget() -> B.Budget:
    """A 120-s reciprocating budget of the terms the closed-form tests need."""
    from northfinder.sim import profiles as Pr
    from northfinder.sim.imu_model import ImuErrors
    from northfinder.sim.scenario import Scenario

    sc = Scenario.with_arms(45 * DEG, 50.0, 30 * DEG, 0.5 * DEG, -0.3 * DEG,
                            Pr.reciprocate(30 * DEG, 1.0, 120.0), ImuErrors.from_spec("navgrade"),
                            r1_m=0.03, r2_m=0.03, outer_arm_m=(0.01, -0.008), rate_hz=100.0)
    names = ("accel_misalignment_xz", "accel_misalignment_yz", "gyro_misalignment_xz",
             "gyro_misalignment_yz", "mount_tilt_x", "mount_tilt_y", "mount_azimuth",
             "angle_quantum")
    from northfinder.graph.model import ModelOptions

    # the closed forms are the fixed base's (the moving base absorbs part of a z-sensitivity)
    return B.sensitivities(sc, terms=tuple(B.TERMS_BY_NAME[n] for n in names),
                           opts=ModelOptions(keyframe_s=B.BUDGET_KEYFRAME_S, base_motion=None))


def test_accel_misalignment_to_z_is_a_bias_one_to_one(recip_budget):
    """An x (y) accelerometer sensing z by m reads m g more: the x (y) bias moves by g per rad."""
    expected = G0 * ARCSEC / UG          # ug per arcsec
    for term, axis, other in (("accel_misalignment_xz", "accel_bias_x", "accel_bias_y"),
                              ("accel_misalignment_yz", "accel_bias_y", "accel_bias_x")):
        assert recip_budget.sensitivity(term, axis) == pytest.approx(expected, rel=0.01)
        assert abs(recip_budget.sensitivity(term, other)) < 0.01 * expected
        assert abs(recip_budget.sensitivity(term, "heading")) < 0.05


def test_gyro_z_sensitivity_acts_as_the_mount_tilt_on_the_basic_model(recip_budget):
    """The mount-tilt argument: a tilt (t_x, t_y) is, to the x/y gyros, a z-sensitivity
    (m_x, m_y) = (-t_y, t_x), plus g x tilt on the y/x accelerometer. The accelerometer part
    lands 1:1 in the bias (1 %); the heading agrees within 15 % (measured 1 % for y and 12 % for
    x at 120 s: the rest is the encoder chain's view of a really tilted case)."""
    s = recip_budget.sensitivity
    g_per_arcsec = G0 * ARCSEC / UG
    assert s("mount_tilt_x", "accel_bias_y") - s("gyro_misalignment_yz", "accel_bias_y") == \
        pytest.approx(g_per_arcsec, rel=0.01)
    assert s("mount_tilt_y", "accel_bias_x") + s("gyro_misalignment_xz", "accel_bias_x") == \
        pytest.approx(-g_per_arcsec, rel=0.01)
    for m, t, sign in (("gyro_misalignment_yz", "mount_tilt_x", 1.0),
                       ("gyro_misalignment_xz", "mount_tilt_y", -1.0)):
        hm, ht = s(m, "heading"), sign * s(t, "heading")
        assert abs(hm) > 10.0                                   # tens of arcsec per arcsec
        assert abs(hm - ht) <= 0.15 * max(abs(hm), abs(ht)), (m, hm, ht)


def test_mount_azimuth_turns_the_base_heading_one_to_one(recip_budget):
    """A case turned by a about the rotor axis moves the base heading by -a (3600 "/deg)."""
    assert recip_budget.sensitivity("mount_azimuth", "heading") == pytest.approx(-3600.0,
                                                                                  rel=1e-3)


def test_linearity_is_checked_at_two_sizes(recip_budget):
    """Misalignments are linear at d and 2 d; the angle quantum's rounding is flagged not."""
    rows = {r.term.name: r for r in recip_budget.rows}
    assert rows["accel_misalignment_xz"].is_linear and rows["mount_tilt_x"].is_linear
    assert not rows["angle_quantum"].is_linear


def _fake_budget(rows: dict[str, tuple[dict[str, float], dict[str, float]]]) -> B.Budget:
    return B.Budget("fake", {}, {}, tuple(B.Sensitivity(B.TERMS_BY_NAME[n], a, b)
                                          for n, (a, b) in rows.items()), (), 0.0)


def _q(h: float, ax: float = 0.0) -> dict[str, float]:
    return {"heading": h, "r1": 0.0, "r2": 0.0, "accel_bias_x": ax, "accel_bias_y": 0.0}


def test_tolerances_rss_arithmetic():
    """sigma_model = sqrt(sum (S limit)^2); one number fills every component; an encoder
    harmonic's limit covers its sine and cosine; a nonlinear term uses its larger sensitivity."""
    b = _fake_budget({"gyro_scale_x": (_q(0.3), _q(0.3)), "gyro_scale_y": (_q(-0.4), _q(-0.4)),
                      "encoder_harmonic_1_sin": (_q(1.0), _q(1.0)),
                      "encoder_harmonic_1_cos": (_q(2.0), _q(2.0)),
                      "angle_quantum": (_q(1.0, 5.0), _q(-3.0, 5.0))})
    limits = B.term_limits({"gyro_scale_ppm": 10, "encoder_harmonics_arcsec": [2, 0],
                            "angle_quantum_arcsec": 1.0})
    assert limits["gyro_scale_x"] == limits["gyro_scale_y"] == 10.0
    assert limits["encoder_harmonic_1_cos"] == 2.0 and limits["encoder_harmonic_2_sin"] == 0.0
    mu = B.model_uncertainty(b, limits)
    expected = math.sqrt(3.0**2 + 4.0**2 + 2.0**2 + 4.0**2 + 3.0**2)   # arcsec
    assert mu["heading"]["sigma_model"] / ARCSEC == pytest.approx(expected)
    assert mu["heading"]["terms"]["angle_quantum"] / ARCSEC == pytest.approx(-3.0)
    assert mu["accel_bias_x"]["sigma_model"] / UG == pytest.approx(5.0)
    assert set(mu) == set(B.QUANTITIES)


def test_z_sensitivity_key_fills_the_gyro_misalignment():
    """gyro_z_sensitivity_arcsec sets the [0][2], [1][2] entries, as the simulator's keys do."""
    lim = B.term_limits({"gyro_misalignment_arcsec": 5, "gyro_z_sensitivity_arcsec": [30, 40]})
    assert lim["gyro_misalignment_xz"] == 30 and lim["gyro_misalignment_yz"] == 40
    assert lim["gyro_misalignment_xy"] == 5


@pytest.mark.parametrize("tol, msg", [
    ({"gyro_scale": 50}, "unknown tolerance key 'gyro_scale'"),
    ({"gyro_scale_ppm": -1}, "gyro_scale_ppm must be"),
    ({"mount_tilt_arcsec": [1, 2, 3]}, "mount_tilt_arcsec must be"),
    ({"accel_scale_ppm": "lots"}, "accel_scale_ppm must be"),
])
def test_bad_tolerances_are_refused(tol, msg):
    """A bad key or value is one ValueError naming it (and the valid keys for a bad key)."""
    with pytest.raises(ValueError, match=msg) as e:
        B.term_limits(tol)
    if "unknown" in msg:
        assert "gyro_scale_ppm" in str(e.value)


def test_cli_plan_budget_json_validates(tmp_path, capsys):
    """plan --budget --extended-model --json writes a valid budget without the extended terms."""
    out = tmp_path / "b.json"
    assert main(["plan", "--budget", "--extended-model", "--profile", "indexed", "--duration",
                 "40", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    validate("budget", doc)
    names = {t["term"] for t in doc["terms"]}
    assert "mount_tilt_x" not in names and "mount_tilt_x" in doc["estimated_not_budgeted"]
    assert "gyro_scale_x" in names and doc["settings"]["instrument_model"] == "extended"
    assert "keyframe 5 s" in capsys.readouterr().out


@pytest.fixture(scope="module")
def short_log(tmp_path_factory) -> str:
    """A 60-s seeded reciprocating log."""
    p = str(tmp_path_factory.mktemp("budget") / "run.mcap")
    assert main(["simulate", "-o", p, "--duration", "60", "--seed", "4", "--rate", "100",
                 "--quiet"]) == 0
    return p


def test_cli_smooth_tolerances_adds_a_model_part(short_log, tmp_path, capsys):
    """smooth --tolerances adds the model sigma beside an unchanged statistical sigma."""
    tol = tmp_path / "tol.toml"
    tol.write_text("accel_misalignment_arcsec = 20\ngyro_scale_ppm = 50\n")
    plain, extra = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["smooth", short_log, "--quiet", "--json", str(plain)]) == 0
    assert main(["smooth", short_log, "--tolerances", str(tol), "--json", str(extra)]) == 0
    assert "largest model term" in capsys.readouterr().out
    a, b = json.loads(plain.read_text()), json.loads(extra.read_text())
    validate("estimate", b)
    for key in ("heading_sigma_deg", "r1_sigma_m", "accel_bias_sigma_mps2", "heading_deg"):
        assert b[key] == a[key]
    mu = b["model_uncertainty"]
    assert mu["heading"]["sigma_statistical"] == pytest.approx(a["heading_sigma_deg"] * DEG)
    # the x accelerometer sensing z by 20" reads 20" x g: the model part of its bias
    assert mu["accel_bias_x"]["sigma_model"] / UG == pytest.approx(20 * G0 * ARCSEC / UG, rel=0.05)
    assert set(mu["heading"]["terms"]) >= {"gyro_scale_x", "accel_misalignment_xz"}
    assert b["model_uncertainty_budget"]["tolerances"] == str(tol)


@pytest.mark.parametrize("argv, msg", [
    (["--tolerances", "{tol}"], "unknown tolerance key 'gyro_scale'"),
    (["--tolerances", "{tol}", "--window", "30"], "needs the batch smoother"),
    (["--tolerances", "{tol}", "--json", "{tol}"], "--tolerances"),
])
def test_cli_smooth_tolerances_refusals(short_log, tmp_path, capsys, argv, msg):
    """A bad tolerances file, --window, or an output onto the file: one line, exit 2."""
    tol = tmp_path / "tol.yaml"
    tol.write_text("gyro_scale: 50\n")
    before = tol.read_text()
    assert main(["smooth", short_log, *[a.format(tol=tol) for a in argv]]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("northfinder: error:") and msg in err[0]
    assert tol.read_text() == before


def test_cli_smooth_tolerances_of_estimated_terms_add_nothing(short_log, tmp_path, capsys):
    """With --extended-model a mount-tilt limit is estimated, not budgeted: model part 0."""
    tol = tmp_path / "tol.yaml"
    tol.write_text("mount_tilt_arcsec: 60\n")
    out = tmp_path / "e.json"
    assert main(["smooth", short_log, "--extended-model", "--tolerances", str(tol),
                 "--json", str(out)]) == 0
    assert "estimated by the model" in capsys.readouterr().out
    d = json.loads(out.read_text())
    assert d["model_uncertainty"]["heading"]["sigma_model"] == 0.0
    assert d["model_uncertainty_budget"]["estimated_by_the_model"] == ["mount_tilt_x",
                                                                       "mount_tilt_y"]
