"""Test helpers: the true values of every graph key, from a simulator scenario (tests only)."""
from __future__ import annotations

import gtsam
import numpy as np

from factors.accel_factor import rho_to_arms
from factors.attitude import Rz
from graph import keys as K
from graph.model import Linearization


def truth_values(sc, kf: np.ndarray, t: np.ndarray) -> tuple[gtsam.Values, Linearization]:
    """Values and linearisation point at the truth of scenario ``sc`` (no wobble)."""
    theta, _, _ = sc.profile.evaluate(t[kf])
    C_nt = sc.C_nt
    R_kf = np.array([C_nt @ Rz(a) for a in theta])
    v = gtsam.Values()
    for k, R in enumerate(R_kf):
        v.insert(K.R(k), gtsam.Rot3(R))
    v.insert(K.T, gtsam.Rot3(C_nt))
    b_g = np.asarray(sc.imu.gyro_bias_radps, float)
    s = float(sc.imu.gyro_z_scale)
    v.insert(K.G, b_g)
    v.insert(K.S, np.array([s]))
    v.insert(K.A, np.asarray(sc.imu.accel_bias_mps2, float))
    v.insert(K.P, rho_to_arms(np.array(sc.rho_x_b), np.array(sc.rho_y_b)))
    return v, Linearization(b_g, s, R_kf)


def whitened_errors(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> np.ndarray:
    """|whitened residual| of every factor, shape (n_factors,)."""
    return np.array([np.sqrt(2.0 * graph.at(i).error(values)) for i in range(graph.size())])
