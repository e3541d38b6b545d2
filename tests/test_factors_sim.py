"""Factors against the independent simulator: zero residual at the truth on noise-free logs, and
whitened residuals N(0, 1) at the truth on noisy logs."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from northfinder.factors.imu_noise import NAVGRADE, TACTICAL
from northfinder.factors.preintegration import keyframe_indices
from northfinder.graph.gtsam_graph import custom_graph
from northfinder.graph.model import ModelOptions, build_graph
from northfinder.sim import ImuErrors
from tests.sim_cases import simulate_case
from tests.truth_tools import truth_values


def _factor_errors(sc, log, noise, encoder: bool, keyframe_s: float = 1.0,
                   alpha_cutoff_hz: float | None = 10.0):
    kf = keyframe_indices(log.t, keyframe_s)
    v, lin = truth_values(sc, kf, log.t)
    # the simulated bases here do not move: the fixed base's factors (the moving base's truth
    # test is tests/test_base_motion.py)
    opts = ModelOptions(use_encoder=encoder, keyframe_s=keyframe_s,
                        alpha_cutoff_hz=alpha_cutoff_hz, instrument_model="basic")
    b = build_graph(log, noise, opts, kf, lin, lat_rad=sc.latitude_rad, with_priors=False)
    n = b.n_rot
    graph = custom_graph(b.stack)
    rot = [graph.at(i) for i in range(0, 2 * n, 2)]
    acc = [graph.at(i) for i in range(1, 2 * n, 2)]
    con = [graph.at(i) for i in range(2 * n, graph.size())]
    return v, rot, acc, con


def _whitened(factors, v):
    return np.concatenate([f.whitenedError(v) for f in factors])


@pytest.mark.parametrize("profile", ["reciprocate", "indexed", "oscillate"])
@pytest.mark.parametrize("encoder", [True, False])
def test_zero_residual_at_truth(profile, encoder):
    """Noise-free 200 Hz log, 60 deg/s, 3 cm arms, skew axes, all biases: every factor's whitened
    residual at the true values is below 1e-3 sigma (navgrade sigmas). The model is checked
    without the default 10 Hz denoising of the angular acceleration (which trades up to 0.04 sigma
    at jerk discontinuities for robustness to gyro noise; see the next test)."""
    sc, log = simulate_case(profile, 120.0, encoder=encoder)
    if encoder:  # noise-free encoder too
        from dataclasses import replace

        from northfinder.sim import simulate
        from northfinder.sim.scenario import EncoderModel

        sc = replace(sc, encoder=EncoderModel(resolution_rad=0.0, noise_rad=0.0))
        log = simulate(sc)
    v, rot, acc, con = _factor_errors(sc, log, NAVGRADE, encoder, alpha_cutoff_hz=None)
    for name, fs in (("rotation", rot), ("accelerometer", acc), ("encoder/axis", con)):
        e = np.abs(_whitened(fs, v)).max()
        assert e < 1e-3, f"{name} factor residual {e:.3g} sigma at the truth"


def test_default_alpha_filter_costs_little_at_truth():
    """With the default 10 Hz angular-acceleration low-pass, the median block residual at the
    truth stays below 1e-4 sigma and the worst (a jerk step of an indexed move) below 0.1 sigma."""
    sc, log = simulate_case("indexed", 120.0, encoder=False)
    v, rot, acc, con = _factor_errors(sc, log, NAVGRADE, False)
    e = np.array([np.abs(f.whitenedError(v)).max() for f in acc])
    assert np.median(e) < 1e-4 and e.max() < 0.1


@pytest.mark.parametrize("noise_name", ["navgrade", "tactical"])
def test_whitened_residuals_are_standard_normal(noise_name):
    """Noisy log: at the truth the whitened residuals of the rotation and accelerometer factors and
    the encoder angle pass a two-sided chi-square test and have unit variance per component."""
    noise = {"navgrade": NAVGRADE, "tactical": TACTICAL}[noise_name]
    imu = ImuErrors.preset(noise_name, seed=11)
    sc, log = simulate_case("reciprocate", 300.0, imu, seed=11)
    v, rot, acc, con = _factor_errors(sc, log, noise, True)
    enc_sig = con[0].noiseModel().sigmas()
    checks = {
        "rotation": _whitened(rot, v),
        "accelerometer": _whitened(acc, v),
        # the encoder's tilt rows are a constraint (zero in a wobble-free simulation); its angle
        # row carries the encoder noise
        "encoder angle": np.array([f.unwhitenedError(v)[2] for f in con]) / enc_sig[2],
    }
    for name, e in checks.items():
        dof = e.size
        chi2 = float(e @ e)
        p_lo, p_hi = stats.chi2.cdf(chi2, dof), stats.chi2.sf(chi2, dof)
        assert min(p_lo, p_hi) > 1e-3, f"{name}: chi2/dof = {chi2 / dof:.4f} over {dof} dof"
        assert abs(np.mean(e)) < 5 / np.sqrt(dof), f"{name}: mean {np.mean(e):.3g}"


def test_zero_residual_test_can_fail():
    """The truth-residual check detects a wrong arm: r1 off by 1 mm raises the block residual
    far above 1e-3 sigma."""
    import gtsam

    from northfinder.graph import keys as K

    sc, log = simulate_case("reciprocate", 60.0, encoder=False)
    v, rot, acc, con = _factor_errors(sc, log, NAVGRADE, False)
    bad = gtsam.Values(v)
    p = v.atVector(K.P).copy()
    p[0] += 1e-3
    bad.update(K.P, p)
    assert np.abs(_whitened(acc, bad)).max() > 0.1


@pytest.mark.parametrize("interval_mean", [True, False])
def test_block_rotations_equal_preintegrate(interval_mean):
    """The coarse alignment's Jacobian-free block_rotations give preintegrate's zero-bias
    DeltaR, mid-time attitudes Q and sample intervals bit for bit."""
    from northfinder.factors.preintegration import (
        BlockIndex,
        angular_acceleration,
        block_rotations,
        preintegrate,
    )

    _, log = simulate_case("reciprocate", 30.0, encoder=False)
    blocks = BlockIndex.from_keyframes(keyframe_indices(log.t, 1.0))
    alpha = angular_acceleration(log.t, log.omega_ib_b, interval_mean)
    rot, sa = preintegrate(log.t, log.omega_ib_b, blocks, np.zeros(3), 0.0, 1.0, alpha=alpha,
                           interval_mean=interval_mean)
    dR, Q, dt = block_rotations(log.t, log.omega_ib_b, blocks, alpha, interval_mean)
    assert sa is not None
    assert np.array_equal(dR, rot.dR) and np.array_equal(Q, sa.Q) and np.array_equal(dt, sa.dt)
