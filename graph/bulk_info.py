"""Information of the bulk linear system (graph.bulk) on the reported parameters, by one QR
elimination (Schur complement)::

    [A_e A_k] = Q [[R_ee, R_ek], [0, R_kk]],   Lambda_k = R_kk^T R_kk,

eliminating the keyframe attitudes in GTSAM (``eliminatePartialMultifrontal``, QR) and the
rest (the base or first attitude, later bias segments) by one numpy QR of the small dense
remainder. Priors are linear in the constants they touch, so the data's information is this
minus the prior information (graph.model.prior_information): one elimination gives both.
"""
from __future__ import annotations

from typing import cast

import gtsam
import numpy as np

from northfinder.graph import keys as K
from northfinder.graph import parameters as P
from northfinder.graph.bulk import Layout


def bulk_schur_information(lin: gtsam.GaussianFactorGraph, lay: Layout, base_attitude: bool,
                           blocks: tuple[tuple[int, slice], ...]) -> np.ndarray:
    """Information (n, n) on the parameter vector (graph.parameters; ``n`` from ``blocks``):
    the attitude is the tangent of ``T`` (``base_attitude``) or of ``R(0)``, the constants are
    ``blocks`` ((key, parameter slice)); everything else eliminated exactly (QR).

    Parameters
    ----------
    lin : gtsam.GaussianFactorGraph
        :func:`graph.bulk.linearize` at the solution (priors included or not).
    lay : Layout
        Its variable layout.
    base_attitude : bool
        Report the base attitude ``T`` (with an encoder) or the first keyframe's.
    blocks : tuple of (int, slice)
        Constant keys and their slices in the parameter vector.
    """
    order = gtsam.Ordering()
    for k in range(0 if base_attitude else 1, lay.n_kf):
        order.push_back(K.R(k))
    _, rem = lin.eliminatePartialMultifrontal(order, gtsam.EliminateQR)
    keep_keys = gtsam.Ordering()
    keep_keys.push_back(K.C)
    if not base_attitude:
        keep_keys.push_back(K.R(0))
    A, _ = rem.jacobian(keep_keys)       # columns: C, then R(0)
    if A.shape[0] < A.shape[1]:          # fewer rows than columns: pad (R keeps its shape)
        A = np.vstack([A, np.zeros((A.shape[1] - A.shape[0], A.shape[1]))])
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
