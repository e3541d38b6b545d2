"""The single copies of the SO(3) maps (factors/so3), attitude maps (factors/attitude) and the
lever-arm regressor (factors/lever_arm) against independent constructions."""
from __future__ import annotations

import numpy as np
import pytest

from northfinder.factors import so3
from northfinder.factors.accel_factor import arms_to_rho
from northfinder.factors.attitude import (
    C_nt_from_euler,
    euler_from_C,
    euler_jacobian,
    nearest_rotation,
    wahba,
)
from northfinder.factors.lever_arm import arm_jacobian, arm_regressor, lever_matrix

RNG = np.random.default_rng(11)


def test_batched_and_single_maps_agree():
    """so3.exp, the quaternion route, exp1 (GTSAM) and skew/skew1 give the same matrices;
    log1 inverts exp."""
    phi = RNG.normal(0.0, 1.0, (50, 3))
    R = so3.exp(phi)
    assert np.max(np.abs(R - so3.quat_to_matrix(so3.quat_exp(phi)))) < 1e-14
    for k in range(len(phi)):
        assert np.max(np.abs(R[k] - so3.exp1(phi[k]))) < 1e-14
        assert np.array_equal(so3.skew(phi[k]), so3.skew1(phi[k]))
        assert np.max(np.abs(so3.log1(R[k]) - phi[k])) < 1e-12 or np.linalg.norm(phi[k]) > np.pi
    assert np.allclose(so3.skew(phi) @ phi[:, :, None], 0.0)   # [v]x v = 0


def test_nearest_rotation_is_proper_and_keeps_a_rotation():
    """The nearest rotation of a rotation is itself; of a reflection it is still proper."""
    R = so3.exp1(np.array([0.3, -0.2, 1.1]))
    assert np.max(np.abs(nearest_rotation(R) - R)) < 1e-14
    M = R @ np.diag([1.0, 1.0, -1.0]) + 1e-3 * RNG.normal(size=(3, 3))
    Q = nearest_rotation(M)
    assert abs(np.linalg.det(Q) - 1.0) < 1e-12 and np.allclose(Q.T @ Q, np.eye(3), atol=1e-12)


def test_wahba_recovers_the_rotation_from_noisy_vector_pairs():
    """Wahba's solution maps body vectors onto reference vectors: a known rotation is found to
    the noise level from 40 pairs."""
    C = C_nt_from_euler(0.7, 0.02, -0.01)
    v_b = RNG.normal(size=(40, 3))
    v_ref = v_b @ C.T + 1e-6 * RNG.normal(size=(40, 3))
    assert np.max(np.abs(wahba(v_ref, v_b) - C)) < 1e-5


def test_left_and_right_euler_jacobians_differ_by_the_attitude():
    """``Exp(d) C = C Exp(C^T d)``: the left-perturbation Jacobian is the right one times C^T,
    and both match a direct difference of the Euler angles."""
    C = C_nt_from_euler(1.2, 0.05, -0.03)
    J_r, J_l = euler_jacobian(C), euler_jacobian(C, left=True)
    assert np.max(np.abs(J_l - J_r @ C.T)) < 1e-6
    d = np.array([2e-6, -1e-6, 3e-6])
    step = np.array(euler_from_C(C @ so3.exp1(d))) - np.array(euler_from_C(C))
    assert np.max(np.abs(step - J_r @ d)) < 1e-10


def test_arm_regressor_equals_the_reading_of_each_proof_mass():
    """``A p`` equals ``e_a . K rho_a`` of the proof-mass positions built from ``p``, for random
    rates and angular accelerations (both the KF's and the factor graph's use of it)."""
    omega = RNG.normal(0.0, 0.5, (30, 3))
    alpha = RNG.normal(0.0, 2.0, (30, 3))
    p = np.array([0.03, -0.02, 0.011, -0.007])
    rho = arms_to_rho(p)
    K = lever_matrix(omega, alpha)
    direct = np.stack([(K @ rho[a])[:, a] for a in range(3)], axis=1)
    assert np.max(np.abs(arm_regressor(omega, alpha) @ p - direct)) < 1e-15
    assert np.max(np.abs(arm_jacobian(K) @ p - direct)) < 1e-15
    # K rho = alpha x rho + omega x (omega x rho)
    cross = np.cross(alpha, rho[0]) + np.cross(omega, np.cross(omega, rho[0]))
    assert np.max(np.abs(K @ rho[0] - cross)) < 1e-15


@pytest.mark.parametrize("scale", [1e-9, 1e-5, 1e-3, 0.3, 3.1])
def test_batched_log_and_jacobians_equal_gtsams(scale):
    """so3.log, right_jacobian and right_jacobian_inv on a batch equal GTSAM's Rot3.Logmap,
    ExpmapDerivative and LogmapDerivative one by one (the single-rotation path) to 1e-14 of
    the angle / 1e-14."""
    rng = np.random.default_rng(2)
    phi = rng.normal(size=(40, 3))
    phi *= scale * rng.uniform(0.5, 1.0, (40, 1)) / np.linalg.norm(phi, axis=1)[:, None]
    R = so3.exp(phi)
    one = np.array([so3.log(r) for r in R])
    assert np.abs(so3.log(R) - one).max() < 1e-13 * scale
    for batched, single in ((so3.right_jacobian, so3.right_jacobian1),
                            (so3.right_jacobian_inv, so3.right_jacobian_inv1)):
        assert np.abs(batched(phi) - np.array([single(p) for p in phi])).max() < 1e-14
