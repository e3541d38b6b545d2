"""Table motion profiles: exact derivatives, smooth joins, extrapolation, validation."""
from __future__ import annotations

import math

import numpy as np
import pytest

from northfinder.factors.units import DEG
from northfinder.sim.profiles import (
    Profile,
    concat,
    constant_rate,
    custom_table,
    dwell,
    indexed,
    oscillate,
    rate_ramp,
    reciprocate,
    with_vibration,
)

PROFILES = {
    "dwell": dwell(10.0),
    "continuous": constant_rate(30 * DEG, 40.0, ramp_s=3.0),
    "reciprocate": reciprocate(30 * DEG, 1, 100.0, ramp_s=2.0, dwell_s=1.5),
    "indexed": indexed(90 * DEG, 2.0, 5.0, 100.0),
    "halfturn": indexed(0.0, 3.0, 4.0, 50.0, pattern="halfturn"),
    "oscillate": oscillate(5 * DEG, 0.5, 20.0),
    "custom": custom_table([0.0, 1.0, 2.5, 4.0, 6.0], np.array([0.0, 5.0, 20.0, 10.0, 12.0]) * DEG),
    "vibration": with_vibration(reciprocate(30 * DEG, 1, 60.0), 0.1 * DEG, 50.0),
    "concat": concat(dwell(2.0), rate_ramp(0.0, 20 * DEG, 2.0), rate_ramp(20 * DEG, 0.0, 2.0),
                     indexed(90 * DEG, 1.0, 1.0, 9.0)),
}


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_rate_and_alpha_are_derivatives_of_theta(name):
    """w and alpha match central differences of theta and w (away from breakpoints)."""
    p = PROFILES[name]
    rng = np.random.default_rng(0)
    t = rng.uniform(-1.0, p.duration_s + 1.0, 400)
    bps = p.breakpoints()
    h = 1e-5
    t = t[np.min(np.abs(t[:, None] - bps[None, :]), axis=1) > 10 * h]
    th, w, a = p.evaluate(t)
    thp, wp, _ = p.evaluate(t + h)
    thm, wm, _ = p.evaluate(t - h)
    w_scale = 1.0 + np.max(np.abs(w))
    a_scale = 1.0 + np.max(np.abs(a))
    assert np.max(np.abs((thp - thm) / (2 * h) - w)) < 1e-6 * w_scale * (1 + a_scale)
    assert np.max(np.abs((wp - wm) / (2 * h) - a)) < 1e-5 * a_scale * (1 + a_scale)


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_rate_and_alpha_continuous_at_every_join(name):
    """Angle, rate and angular acceleration have no jump at any breakpoint (ends included)."""
    p = PROFILES[name]
    b = p.breakpoints()
    e = 1e-7
    # one-sided linear extrapolations to b from each side: their difference is the jump
    left = [2 * x1 - x2 for x1, x2 in zip(p.evaluate(b - e), p.evaluate(b - 2 * e))]
    right = [2 * x1 - x2 for x1, x2 in zip(p.evaluate(b + e), p.evaluate(b + 2 * e))]
    for k, (x0, x1) in enumerate(zip(left, right)):
        scale = 1.0 + np.max(np.abs(x0))
        assert np.max(np.abs(x1 - x0)) < 1e-6 * scale, ("theta", "w", "alpha")[k]


def test_extrapolation_holds_the_end_state():
    """Before 0 and after the end the angle continues at the end rate with alpha = 0."""
    p = constant_rate(20 * DEG, 10.0, ramp_s=2.0)
    th, w, a = p.evaluate(np.array([10.0, 12.0, -3.0]))
    assert math.isclose(w[1], 20 * DEG) and a[1] == 0.0
    assert math.isclose(th[1], th[0] + 2.0 * 20 * DEG)
    assert th[2] == 0.0 and w[2] == 0.0 and a[2] == 0.0
    d = dwell(5.0)
    assert np.all(np.array(d.evaluate(np.array([-1.0, 7.0]))) == 0.0)
    osc = oscillate(1 * DEG, 2.0, 1.0)
    th0, w0, a0 = osc.evaluate(np.array([-0.01]))
    assert math.isclose(w0[0], 1 * DEG * 2 * math.pi * 2.0) and a0[0] == 0.0


def test_reciprocate_turns_forward_then_back():
    """A reciprocating leg turns exactly N turns and the next leg returns to the start."""
    w, R = 30 * DEG, 2.0
    p = reciprocate(w, 2, 200.0, ramp_s=R)
    leg = 2 * 2 * math.pi / w + R
    th, wr, _ = p.evaluate(np.array([leg, 2 * leg, 0.5 * leg]))
    assert abs(th[0] - 4 * math.pi) < 1e-9 and abs(th[1]) < 1e-9
    assert abs(wr[2] - w) < 1e-12
    with pytest.raises(ValueError, match="too short"):
        reciprocate(30 * DEG, 0.01, 100.0, ramp_s=2.0)


def test_indexed_visits_the_positions_and_dwells():
    """90 deg indexing visits 0, 90, 180, 270, 180, 90, 0 with zero rate during dwells."""
    p = indexed(90 * DEG, 2.0, 5.0, 100.0)
    mids = 2.5 + 7.0 * np.arange(7)
    th, w, a = p.evaluate(mids)
    assert np.allclose(th / DEG, [0, 90, 180, 270, 180, 90, 0], atol=1e-9)
    assert np.all(w == 0.0) and np.all(a == 0.0)
    th2 = indexed(0.0, 3.0, 4.0, 50.0, pattern="halfturn").evaluate(np.array([2.0, 9.0, 16.0]))[0]
    assert np.allclose(th2 / DEG, [0, 180, 0], atol=1e-9)
    with pytest.raises(ValueError, match="unknown index pattern"):
        indexed(90 * DEG, 2.0, 5.0, 100.0, pattern="zigzag")


def test_custom_table_passes_through_points():
    """The spline interpolates the table and has zero alpha at both ends (natural)."""
    t = [0.0, 1.0, 2.5, 4.0]
    ang = np.array([0.0, 0.1, 0.3, 0.2])
    p = custom_table(t, ang)
    th, _, a = p.evaluate(np.array(t))
    assert np.allclose(th, ang, atol=1e-15)
    assert abs(a[0]) < 1e-12 and abs(a[-1]) < 1e-12
    with pytest.raises(ValueError, match="strictly increasing"):
        custom_table([0.0, 2.0, 1.0], [0.0, 0.1, 0.2])


def test_concat_rejects_a_rate_jump():
    """Joining a spinning profile to a dwell is refused with the join time in the message."""
    with pytest.raises(ValueError, match="join at t = 10 s is not smooth"):
        concat(constant_rate(10 * DEG, 10.0), dwell(5.0))
    with pytest.raises(ValueError, match="with_vibration after concat"):
        concat(with_vibration(dwell(1.0), 0.1 * DEG, 50.0), dwell(1.0))


def test_vibration_superimposes_a_sine():
    """with_vibration adds A sin(2 pi f t) to theta (and its derivatives) everywhere."""
    base = constant_rate(10 * DEG, 5.0)
    A, f = 0.1 * DEG, 50.0
    p = with_vibration(base, A, f)
    t = np.linspace(-1.0, 6.0, 77)
    th, w, a = p.evaluate(t)
    th0, w0, a0 = base.evaluate(t)
    W = 2 * math.pi * f
    assert np.allclose(th - th0, A * np.sin(W * t), atol=1e-15)
    assert np.allclose(w - w0, A * W * np.cos(W * t), atol=1e-12)
    assert np.allclose(a - a0, -A * W * W * np.sin(W * t), atol=1e-9)
    assert p.max_frequency_hz() == 50.0 and isinstance(p, Profile)


def test_builders_validate_inputs():
    """Non-positive durations and non-finite rates give clear messages."""
    with pytest.raises(ValueError, match="duration_s must be finite and > 0"):
        dwell(0.0)
    with pytest.raises(ValueError, match="rate_radps must be finite"):
        constant_rate(float("nan"), 10.0)
    with pytest.raises(ValueError, match="freq_hz"):
        oscillate(0.1, -1.0, 10.0)
