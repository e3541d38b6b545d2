"""Information of a solved graph on the reported parameters, by one QR elimination of its bulk
linear system (graph.linearize; Schur complement)::

    [A_e A_k] = Q [[R_ee, R_ek], [0, R_kk]],   Lambda_k = R_kk^T R_kk,   P_k = Lambda_k^-1,

eliminating the keyframe attitudes in GTSAM (``eliminatePartialMultifrontal``, QR) and the rest
(the base or first attitude, later bias segments) by one numpy QR of the small dense remainder.
Priors are linear in the constants they touch, so the data's information is the whole less the
prior information (graph.model.prior_information): one elimination gives both. The batch, the
window, calibration and ``plan`` all take their covariances and verdicts from here.
"""
from __future__ import annotations

from typing import cast

import gtsam
import numpy as np

from northfinder.graph import keys as K
from northfinder.graph import parameters as P
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.factor_rows import FactorStack
from northfinder.graph.linearize import GraphState, Layout, linearize


def _remainder(lin: gtsam.GaussianFactorGraph, lay: Layout, base_attitude: bool) -> np.ndarray:
    """The rows on ``C`` (and ``R(0)`` unless ``base_attitude``) left by eliminating the
    keyframe attitudes (QR): ``A`` with ``A^T A`` their joint information, columns ``C`` then
    ``R(0)``'s."""
    order = gtsam.Ordering()
    for j in range(0 if base_attitude else 1, lay.n_var):
        order.push_back(lay.var_key(j))
    _, rem = lin.eliminatePartialMultifrontal(order, gtsam.EliminateQR)
    keep_keys = gtsam.Ordering()
    keep_keys.push_back(K.C)
    if not base_attitude:
        keep_keys.push_back(lay.var_key(0))
    A, _ = rem.jacobian(keep_keys)       # columns: C, then the first variable (R(0) first)
    if A.shape[0] < A.shape[1]:          # fewer rows than columns: pad (R keeps its shape)
        A = np.vstack([A, np.zeros((A.shape[1] - A.shape[0], A.shape[1]))])
    return cast(np.ndarray, A)


def tilt_covariance(stack: FactorStack, state: GraphState, base_attitude: bool,
                    linear: gtsam.GaussianFactorGraph | None = None, group: int = 1
                    ) -> np.ndarray:
    """Marginal covariance (n_coef dim, n_coef dim) [rad^2] of the moving base's tilt-spline
    coefficients (graph.factor_rows.TiltRows) at the solution ``state`` (everything else, priors
    included, in the joint information; ``linear`` as :func:`solution_information`'s)."""
    lay = Layout.of(stack, group)
    lin = linear if linear is not None else linearize(stack, state, lay)
    A = _remainder(lin, lay, base_attitude)
    H = A.T @ A
    cov = covariance_of_information(0.5 * (H + H.T))
    return cov[lay.tilt_start:lay.dim, lay.tilt_start:lay.dim]


def schur_information(lin: gtsam.GaussianFactorGraph, lay: Layout, base_attitude: bool,
                      blocks: tuple[tuple[int, slice], ...]) -> np.ndarray:
    """Information (n, n) on the parameter vector (graph.parameters; ``n`` from ``blocks``):
    the attitude is the tangent of ``T`` (``base_attitude``) or of ``R(0)``, the constants are
    ``blocks`` ((key, parameter slice)); everything else eliminated exactly (QR).

    Parameters
    ----------
    lin : gtsam.GaussianFactorGraph
        :func:`graph.linearize.linearize` at the solution (priors included or not).
    lay : Layout
        Its variable layout.
    base_attitude : bool
        Report the base attitude ``T`` (with an encoder) or the first keyframe's.
    blocks : tuple of (int, slice)
        Constant keys and their slices in the parameter vector.
    """
    A = _remainder(lin, lay, base_attitude)
    att = np.arange(3) if base_attitude else lay.dim + np.arange(3)
    mine = [(att, P.ATTITUDE)] + [(np.arange(lay.columns(key).start, lay.columns(key).stop), sl)
                                  for key, sl in blocks]
    keep = np.concatenate([c for c, _ in mine])
    elim = np.setdiff1d(np.arange(A.shape[1]), keep)
    # QR with the eliminated columns first: the trailing triangle is the Schur complement's
    R = cast(np.ndarray, np.linalg.qr(A[:, np.concatenate([elim, keep])], mode="r"))
    R_kk = R[len(elim):, len(elim):]
    H = R_kk.T @ R_kk
    n = max(sl.stop for _, sl in mine)
    dst = np.concatenate([np.arange(sl.start, sl.stop) for _, sl in mine])
    out = np.zeros((n, n))
    out[np.ix_(dst, dst)] = H
    return 0.5 * (out + out.T)


def solution_information(stack: FactorStack, state: GraphState, base_attitude: bool,
                         blocks: tuple[tuple[int, slice], ...], prior_info: np.ndarray,
                         linear: gtsam.GaussianFactorGraph | None = None, group: int = 1
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Information on the parameter vector of the whole graph (``stack`` with its priors) and
    of its data (the whole less ``prior_info``, the weak priors' information: a calibration
    prior stays with the data, as a measurement from an earlier run).

    Parameters
    ----------
    stack : FactorStack
        The solved graph's factors, priors included.
    state : GraphState
        The solution.
    base_attitude, blocks
        As :func:`schur_information`.
    prior_info : ndarray, shape (n, n)
        graph.model.prior_information of the model.
    linear : gtsam.GaussianFactorGraph, optional
        The linear system already taken at ``state`` (keyframes grouped by ``group``): reused
        instead of linearising again.
    """
    lay = Layout.of(stack, group)
    lin = linear if linear is not None else linearize(stack, state, lay)
    full = schur_information(lin, lay, base_attitude, blocks)
    return full, full - prior_info


def covariance_of_information(A: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive (semi-)definite matrix, Jacobi-scaled for conditioning;
    NorthfinderError when it is singular (nothing pins some direction, not even a prior)."""
    d = np.sqrt(np.clip(np.diag(A), 1e-300, None))
    As = A / np.outer(d, d)
    w, V = np.linalg.eigh(As)
    if not np.all(np.isfinite(w)) or w.min() <= 1e-14 * max(w.max(), 1e-300):
        raise NorthfinderError("covariance failed: the log does not constrain the attitude")
    return (V / w) @ V.T / np.outer(d, d)


__all__ = ["schur_information", "solution_information", "covariance_of_information",
           "tilt_covariance"]
