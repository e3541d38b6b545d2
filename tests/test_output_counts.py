"""Output counts read from the data (factors.output_counts): the quantum of whole increment
counts, what `info` prints of it and the estimators' note where the counts exceed the noise."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from northfinder.api import simulate
from northfinder.factors.imu_noise import NAVGRADE
from northfinder.factors.output_counts import (
    COUNT_SIGMA_PER_SAMPLE,
    count_to_white,
    log_quanta,
    output_quantum,
)
from northfinder.factors.units import ARCSEC, DEG
from northfinder.graph.cli.main import main
from northfinder.graph.misfit import count_note
from northfinder.graph.schema import validate
from northfinder.sim import EncoderModel, ImuErrors, Scenario, SensorErrors
from northfinder.sim.profiles import constant_rate
from northfinder.sim.quantisation import IncrementQuantiser

DT = 0.01


def _counted(q: float, n: int = 20_000, seed: int = 3) -> np.ndarray:
    """Interval-mean rates of a slowly varying signal with white noise, counted in quanta q."""
    rng = np.random.default_rng(seed)
    y = 9.8 + 0.01 * np.sin(np.arange(n) * 1e-3) + 1e-3 * rng.standard_normal(n)
    return IncrementQuantiser(q, DT, dim=1)(y[:, None])[:, 0]


def test_whole_counts_give_their_quantum():
    """Rates delivered as whole counts of q (the simulator's quantiser) give q back to 1e-12."""
    for q in (1.2225e-3, 5e-5):
        assert output_quantum(_counted(q), DT) == pytest.approx(q, rel=1e-12)


def test_continuous_or_unreadable_channels_give_none():
    """A continuous channel, one stored as float32, a constant one, a short one, a bad step
    and rates divided by a jittered step are no counts."""
    rng = np.random.default_rng(1)
    x = 9.8 + 1e-3 * rng.standard_normal(20_000)
    assert output_quantum(x, DT) is None
    assert output_quantum(x.astype(np.float32).astype(float), DT) is None
    assert output_quantum(np.full(20_000, 9.8), DT) is None
    assert output_quantum(_counted(1e-3)[:50], DT) is None
    assert output_quantum(_counted(1e-3), 0.0) is None
    dt = DT * (1.0 + 0.01 * rng.standard_normal(20_000))
    assert output_quantum(_counted(1e-3) * DT / dt, DT) is None


def test_count_to_white_is_the_ratio_of_the_per_sample_sigmas():
    """sqrt(2/12) q / dt against density / sqrt(dt), in closed form."""
    q, density = 1e-3, 1e-4
    want = math.sqrt(2.0 / 12.0) * q / DT / (density / math.sqrt(DT))
    assert COUNT_SIGMA_PER_SAMPLE == pytest.approx(math.sqrt(1.0 / 6.0), rel=1e-15)
    assert count_to_white(q, density, DT) == pytest.approx(want, rel=1e-12)


def _scenario(sensor: SensorErrors) -> Scenario:
    return Scenario(45.0 * DEG, 50.0, 30.0 * DEG, 0.0, 0.0, constant_rate(10.0 * DEG, 120.0),
                    ImuErrors.preset("navgrade"), encoder=EncoderModel(0.0, 0.0), rate_hz=100.0,
                    seed=2, sensor=sensor)


def test_simulated_counts_are_read_back_per_sensor():
    """A simulated log with 0.1" and 1.2 mm/s counts gives those quanta on every axis; without
    counts every axis is None."""
    counted = simulate(_scenario(SensorErrors(angle_quantum_rad=0.1 * ARCSEC,
                                              velocity_quantum_mps=1.2e-3)))
    g, a = log_quanta(counted.t, counted.omega_ib_b, counted.f_ib_b)
    assert g == pytest.approx([0.1 * ARCSEC] * 3, rel=1e-9)
    assert a == pytest.approx([1.2e-3] * 3, rel=1e-9)
    plain = simulate(_scenario(SensorErrors()))
    assert log_quanta(plain.t, plain.omega_ib_b, plain.f_ib_b) == ([None] * 3, [None] * 3)


def test_the_note_appears_where_the_counts_exceed_the_white_noise():
    """1.2 mm/s counts at 100 Hz are about 50x navgrade's white noise per sample: noted with the
    quantum; 1 um/s counts (below the white noise) and a log without counts: no note."""
    coarse = simulate(_scenario(SensorErrors(velocity_quantum_mps=1.2e-3)))
    note = count_note(coarse, NAVGRADE)
    assert note is not None and "1.2 mm/s" in note and "larger than the errors" in note
    fine = simulate(_scenario(SensorErrors(velocity_quantum_mps=1e-6)))
    assert count_to_white(1e-6, NAVGRADE.accelerometer_noise_density, 0.01) < 1.0
    assert count_note(fine, NAVGRADE) is None
    assert count_note(simulate(_scenario(SensorErrors())), NAVGRADE) is None


def test_info_and_smooth_say_it(tmp_path, capsys):
    """`info` prints and writes the quanta (schema-valid JSON), and `smooth` notes the coarse
    accelerometer counts, on a simulated log with counts."""
    p = tmp_path / "c.mcap"
    simulate(_scenario(SensorErrors(angle_quantum_rad=0.1 * ARCSEC,
                                    velocity_quantum_mps=1.2e-3)), p)
    assert main(["info", str(p), "--json", str(tmp_path / "i.json")]) == 0
    assert "output counts    gyro 0.1 arcsec, accel 1.2 mm/s per count" in capsys.readouterr().out
    d = json.loads((tmp_path / "i.json").read_text())
    validate("info", d)
    assert d["output_counts"]["accel_mps"] == pytest.approx([1.2e-3] * 3, rel=1e-9)
    assert main(["smooth", str(p), "--quiet", "--json", str(tmp_path / "e.json")]) == 0
    notes = json.loads((tmp_path / "e.json").read_text())["notes"]
    assert any(n.startswith("the accelerometers output whole counts of 1.2 mm/s") for n in notes)
