"""A real static recording (PSINS lasergyro.imu, a dithered RLG SINS): our answers against a
peer's inertial-frame alignment and against themselves on segments. The recording is not in the
repository: these tests skip unless ``$NORTHFINDER_REAL_DATA/lasergyro.imu`` (default
/work/data) has its checksum (tests/real_data.py; source in benchmarks/RESULTS.md)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from northfinder.factors.units import DEG, DPH
from tests.real_data import (
    LASERGYRO,
    LASERGYRO_HEADER_HEADING_DEG,
    aligni0_heading,
    convert_segment,
    read_psins_imu_text,
    real_data_path,
)

PATH = real_data_path(LASERGYRO)
pytestmark = [pytest.mark.skipif(PATH is None, reason=f"{LASERGYRO} not present (set "
                                 "NORTHFINDER_REAL_DATA to its folder; see tests/real_data.py)"),
              pytest.mark.slow]
HALF_S = 923.5


@pytest.fixture(scope="module")
def rec():
    return read_psins_imu_text(PATH)


@pytest.fixture(scope="module")
def logs(rec, tmp_path_factory):
    """The whole recording and its two halves, converted with ``northfinder convert``."""
    d = tmp_path_factory.mktemp("real")
    return {"whole": convert_segment(rec, 0.0, None, d),
            "first": convert_segment(rec, 0.0, HALF_S, d),
            "last": convert_segment(rec, HALF_S, None, d)}


def _peer(rec, t0, t1):
    k0, k1 = int(round(t0 / rec.dt_s)), (None if t1 is None else int(round(t1 / rec.dt_s)))
    return aligni0_heading(rec.dtheta[k0:k1], rec.dv[k0:k1], rec.dt_s, rec.lat_deg * DEG,
                           rec.g_mps2)


def _smooth(log, tmp_path, *extra):
    from northfinder.graph.cli.main import main

    out = tmp_path / f"{log.stem}{len(extra)}.json"
    assert main(["smooth", str(log), *extra, "--json", str(out), "--quiet"]) == 0
    return json.loads(out.read_text())


def test_header_and_counts_are_read_as_psins_writes_them(rec):
    """The header gives 34.246048 N, 10 ms, yaw -90.6 deg; 184 718 rows; at rest the
    accelerometers read about 1 g up and the gyros about earth rate (15 deg/h times a few)."""
    assert rec.lat_deg == pytest.approx(34.246048) and rec.dt_s == pytest.approx(0.01)
    assert rec.header_heading_deg == pytest.approx(LASERGYRO_HEADER_HEADING_DEG)
    assert len(rec.dtheta) == 184718
    f = rec.dv.sum(axis=0) / (len(rec.dv) * rec.dt_s)
    assert np.linalg.norm(f) == pytest.approx(9.79, abs=0.02) and f[2] > 9.7
    w = np.linalg.norm(rec.dtheta.sum(axis=0) / (len(rec.dtheta) * rec.dt_s)) / DPH
    assert 5.0 < w < 30.0


def test_peer_alignment_agrees_on_every_segment_and_with_the_header(rec):
    """The inertial-frame alignment (immune to the tilting base) gives the header's 90.6 deg
    within 0.1 deg on the whole log, its halves and 0-300, 0-600, 600-1200, 1200-end s."""
    for t0, t1 in ((0, None), (0, 300), (0, 600), (600, 1200), (1200, None), (0, HALF_S),
                   (HALF_S, None)):
        h = _peer(rec, t0, t1)[0]
        assert abs(h - LASERGYRO_HEADER_HEADING_DEG) < 0.1, (t0, t1, h)


def test_the_base_tilts_during_the_recording(rec):
    """The peer's pitch creeps by more than 0.1 deg from the first 300 s to the end: the base
    moves (what a fixed-base model misreads as earth rate)."""
    p_early = _peer(rec, 0, 300)[1]
    p_end = _peer(rec, 0, None)[1]
    assert p_end - p_early > 0.1


def test_allan_curve_equals_allantools_and_drops_the_dither_bump(logs, tmp_path):
    """allan on the converted recording: its gyro curves equal allantools.oadev of the same
    rates to 1e-9; the dither bump near 0.15 s is left out of every gyro fit, and the dip after
    it is not read as a bias-instability floor of tens of deg/h; the bumps over decades of tau
    are said to make the gyro figures upper bounds."""
    allantools = pytest.importorskip("allantools")
    from northfinder.graph.cli.main import main
    from northfinder.graph.io import read_log

    js = tmp_path / "a.json"
    assert main(["allan", str(logs["whole"]), "--json", str(js), "--quiet"]) == 0
    d = json.loads(js.read_text())
    log = read_log(logs["whole"])
    tau = np.array(d["tau_s"])
    for c in range(3):
        _, ref, _, _ = allantools.oadev(log.omega_ib_b[:, c], rate=log.rate_hz,
                                        data_type="freq", taus=tau)
        assert np.allclose(np.array(d["gyro_adev_radps"])[:, c], ref, rtol=1e-9, atol=0)
    g = d["gyroscope"]
    for c in range(3):
        assert any(lo <= 0.15 <= hi for lo, hi in g["bumps_tau_s"][c]), g["bumps_tau_s"][c]
        assert g["bias_instability_radps"][c] < 10.0 * DPH
    # the sway covers the gyro curves over decades: said, and the figures called upper bounds
    assert any("left out over" in n and "gyro x" in n for n in d["notes"]), d["notes"]


def test_plain_smooth_matches_the_peer(logs, rec, tmp_path):
    """Plain smooth on the whole recording: at rest the tilt is left free per keyframe and the
    noise levels come from the log; a converged heading without 'not to be trusted', sigma <= 1
    deg, within 3 sigma of the peer's alignment on the same data; the window (noise levels from
    the log's first 300 s) the same, its sigma within 5 % of the batch's."""
    d = _smooth(logs["whole"], tmp_path)
    w = _smooth(logs["whole"], tmp_path, "--window", "120")
    peer = _peer(rec, 0, None)[0]
    assert d["converged"] and d["tilt_choice"] and d["noise"]["source"] == "log"
    for e in (d, w):
        assert not any("not to be trusted" in n for n in e["notes"]), e["notes"]
        assert e["heading_sigma_deg"] <= 1.0
        assert abs(e["heading_deg"] - peer) <= 3.0 * e["heading_sigma_deg"]
    assert any(n.startswith("noise levels estimated from the log's first") for n in w["notes"])
    assert w["heading_sigma_deg"] == pytest.approx(d["heading_sigma_deg"], rel=0.05)


@pytest.mark.xfail(strict=True, reason="the file's gyro figures are this log's Allan curve, "
                   "which the base's sway and the dither dominate at every tau (bumps from 0.02 "
                   "to 80 s): its noise density is 70x the white noise the smoother's own fit "
                   "finds and its bias instability the 95 % bound of that curve (~5 deg/h), "
                   "which a static log cannot tell from heading: 90.3 deg with sigma 22 deg, "
                   "within 3 sigma of the peer but over 1 deg")
def test_smooth_with_the_allan_file_matches_the_peer(logs, rec, tmp_path):
    """The natural route (convert, allan, smooth --imu): a converged heading without 'not to be
    trusted', sigma <= 1 deg, within 3 sigma of the peer's alignment on the same data."""
    from northfinder.graph.cli.main import main

    noise = tmp_path / "imu.yaml"
    assert main(["allan", str(logs["whole"]), "-o", str(noise), "--quiet"]) == 0
    d = _smooth(logs["whole"], tmp_path, "--imu", str(noise))
    peer = _peer(rec, 0, None)[0]
    assert d["converged"] and not any("not to be trusted" in n for n in d["notes"])
    assert d["heading_sigma_deg"] <= 1.0
    assert abs(d["heading_deg"] - peer) <= 3.0 * d["heading_sigma_deg"]


def test_allan_file_with_the_datasheet_bias_matches_the_peer(logs, rec, tmp_path):
    """The natural route with what a static log cannot measure taken from a datasheet, as the
    file's comments ask (turn-on bias 0.01 deg/h and 50 ug, bias instability 0.002 deg/h for
    the bound the log gives): converged, no 'not to be trusted', sigma <= 1 deg, within 3
    sigma of the peer."""
    from northfinder.factors.units import DPH
    from northfinder.graph.cli.main import main

    noise = tmp_path / "imu.yaml"
    assert main(["allan", str(logs["whole"]), "-o", str(noise), "--quiet"]) == 0
    text = noise.read_text()
    assert "# gyroscope_bias_sigma:" in text and "# accelerometer_bias_sigma:" in text
    lines = [ln[2:] if ln.startswith(("# gyroscope_bias_sigma:", "# accelerometer_bias_sigma:"))
             else (f"gyroscope_bias_instability: {0.002 * DPH / 0.664:.6e}"
                   if ln.startswith("gyroscope_bias_instability:") else ln)
             for ln in text.splitlines()]
    noise.write_text("\n".join(lines) + "\n")
    d = _smooth(logs["whole"], tmp_path, "--imu", str(noise))
    peer = _peer(rec, 0, None)[0]
    assert d["converged"] and not any("not to be trusted" in n for n in d["notes"]), d["notes"]
    assert d["heading_sigma_deg"] <= 1.0
    assert abs(d["heading_deg"] - peer) <= 3.0 * d["heading_sigma_deg"]


def test_smooth_first_and_last_halves_agree(logs, rec, tmp_path):
    """Plain smooth on the first and last halves (the tilt free per keyframe at rest, the noise
    levels from the log): trusted headings that agree within 3 combined sigma, each within 3
    sigma of the peer's on the same half, with sigma <= 1 deg."""
    a, b = _smooth(logs["first"], tmp_path), _smooth(logs["last"], tmp_path)
    for d in (a, b):
        assert not any("not to be trusted" in n for n in d["notes"])
    comb = math.hypot(a["heading_sigma_deg"], b["heading_sigma_deg"])
    assert abs(a["heading_deg"] - b["heading_deg"]) <= 3.0 * comb
    for d, (t0, t1) in ((a, (0.0, HALF_S)), (b, (HALF_S, None))):
        assert d["heading_sigma_deg"] <= 1.0
        assert abs(d["heading_deg"] - _peer(rec, t0, t1)[0]) <= 3.0 * d["heading_sigma_deg"]


def test_kf_is_within_3_sigma_of_the_peer_or_says_it_is_not_to_be_trusted(logs, rec, tmp_path):
    """kf on the whole recording: within 3 sigma of the peer's heading, or a note saying its
    answer is not to be trusted."""
    from northfinder.graph.cli.main import main

    out = tmp_path / "kf.json"
    assert main(["kf", str(logs["whole"]), "--json", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    peer = _peer(rec, 0, None)[0]
    untrusted = any("not to be trusted" in n and "arms ignored" not in n for n in d["notes"])
    assert untrusted or abs(d["heading_deg"] - peer) <= 3.0 * d["heading_sigma_deg"]
