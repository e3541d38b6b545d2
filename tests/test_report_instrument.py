"""``northfinder report --extended-model``: the extended model's terms are in the index with
value +- sigma in display units, observable or at prior with the verdict's reason, and against
the simulator's truth."""
from __future__ import annotations

import json

import pytest

from northfinder.graph.cli.main import main


@pytest.fixture(scope="module")
def installed_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("rep_inst") / "inst.mcap"
    assert main(["simulate", "-o", str(path), "--duration", "120", "--seed", "4",
                 "--instrument", "nav-fog-installed", "--quiet"]) == 0
    return path


def _row(md: str, label: str) -> list[str]:
    line = next(x for x in md.splitlines() if x.startswith(f"| {label} |"))
    return [c.strip() for c in line.strip("|").split("|")]


def test_report_shows_the_extended_terms(installed_log, tmp_path):
    """Each of the ten terms is a row whose value and sigma are the JSON's in display units and
    whose truth column is the simulator's (latency 1 ms, asymmetry 30 ppm, within 3 sigma);
    terms the verdict holds at the prior carry its reason; the basic model's report has none."""
    from northfinder.graph import parameters as P

    out = tmp_path / "rep"
    assert main(["report", str(installed_log), "-o", str(out), "--extended-model",
                 "--quiet"]) == 0
    md = (out / "index.md").read_text()
    html = (out / "index.html").read_text()
    inst = json.loads((out / "estimate.json").read_text())["instrument"]
    assert "## extended instrument model" in md and "extended instrument model" in html
    for p in P.INSTRUMENT_PARAMETERS:
        row = _row(md, p.label)
        e = inst[p.name]
        assert float(row[1]) == pytest.approx(p.to_display(e["value"]), rel=1e-3, abs=1e-9)
        assert float(row[2]) == pytest.approx(p.to_display(e["sigma"]), rel=1e-2)
        assert row[3] == p.display_unit
        if e["observable"]:
            assert row[-1] == "yes"
        else:
            assert row[-1] == f"no (at prior): {e['at_prior']}"
    lat, asym = _row(md, "encoder latency"), _row(md, "z-gyro scale asymmetry")
    assert float(lat[4]) == pytest.approx(1.0) and float(asym[4]) == pytest.approx(30.0)
    assert abs(float(lat[5])) < 3.0 and abs(float(asym[5])) < 3.0
    basic = tmp_path / "basic"
    assert main(["report", str(installed_log), "-o", str(basic), "--model", "basic", "--quiet"]) == 0
    assert "extended instrument model" not in (basic / "index.md").read_text()


def test_instrument_truth_of_a_wobble_is_the_equivalent_tilt():
    """A log truth with a rotor wobble only: the mount-tilt truth is the wobble's equivalent
    tilt; a wobble of unrecorded phase leaves the tilt truth out (blank, not a wrong number)."""
    import math

    from northfinder.factors.mount import wobble_equivalent
    from northfinder.graph.analysis.instrument_table import instrument_truth

    eps, phi = 4e-4, 0.7
    tilt, (c2, s2) = wobble_equivalent(eps, phi)
    t = instrument_truth({"wobble_deg": math.degrees(eps), "instrument": {
        "installation": {"rotor_wobble_rad": eps, "rotor_wobble_phase_rad": phi}, "sensor": {}}})
    assert [t["mount_tilt_x"], t["mount_tilt_y"]] == pytest.approx(list(tilt))
    assert t["encoder_harmonic_sin2"] == pytest.approx(s2) and t["encoder_latency"] == 0.0
    assert "mount_tilt_x" not in instrument_truth({"wobble_deg": 0.02})
    assert instrument_truth({"wobble_deg": 0.0})["mount_tilt_x"] == 0.0


def test_smooth_prints_the_extended_terms(installed_log, capsys):
    """smooth --extended-model prints the ten terms (value +- sigma, unit, observable) after its
    summary; the basic model prints no such block."""
    from northfinder.graph import parameters as P

    assert main(["smooth", str(installed_log), "--extended-model"]) == 0
    out = capsys.readouterr().out
    assert "extended instrument model (value +- 1 sigma):" in out
    block = out.split("extended instrument model (value +- 1 sigma):")[1].splitlines()[1:]
    assert [line[:26].strip() for line in block[:10]] == [p.label for p in
                                                          P.INSTRUMENT_PARAMETERS]
    assert all(" +- " in line for line in block[:10])
    assert main(["smooth", str(installed_log), "--model", "basic"]) == 0
    assert "extended instrument model" not in capsys.readouterr().out
