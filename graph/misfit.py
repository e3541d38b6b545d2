"""How well a solved graph fits its data, and the notes that say so::

    chi2 / dof = (sum_f |W_f e_f(x*)|^2 + chi2_rest) / (n_rows - n_params),

the whitened residual sum of squares (including what the accelerometer-block compression set
aside) per degree of freedom: about 1 when the noise model holds. The batch and the window
report it the same way, with the same notes for a misfit and for a solver that did not converge.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from northfinder.graph.model import BuiltGraph

#: whitened residual sum of squares per degree of freedom above which the base is declared
#: not stationary (about 1 when the model holds; the Huber loss caps short shocks)
MAX_CHI2_PER_DOF = 3.0


def data_dof(built: BuiltGraph, with_gauge: bool = True) -> int:
    """Residual dimensions of ``built``'s data factors (including what the block compression
    set aside); ``with_gauge``: the graph holds the no-encoder gauge factor (first keyframe)."""
    n_con = (3 * built.n_enc if built.has_encoder
             else 2 * built.n_enc + int(with_gauge) + built.n_gap_gauges)
    return 3 * built.n_rot + n_con + built.rest_dof + built.n_z * built.n_acc


def misfit(chi2: float, dof: int, n_par: int) -> float:
    """Whitened residual sum of squares ``chi2`` per degree of freedom (``dof`` residual
    dimensions less ``n_par`` parameters); about 1 when the noise model is right."""
    return float(chi2 / max(dof - n_par, 1))


def misfit_notes(fit: float) -> list[str]:
    """The note of a misfit ``fit`` (chi2/dof) at or above :data:`MAX_CHI2_PER_DOF`, else none."""
    if fit < MAX_CHI2_PER_DOF:
        return []
    return [f"the data do not fit a stationary base on a rigid single-axis table "
            f"(chi2/dof = {fit:.3g}): the base moved, or the IMU noise model is wrong; "
            "the sigmas are not to be trusted"]


def convergence_notes(converged: bool, iterations: int) -> list[str]:
    """The note of a solver that stopped before meeting its tolerance, else none."""
    if converged:
        return []
    return [f"the solver did not converge ({iterations} iterations): the estimate and its "
            "sigmas are not to be trusted (a longer log is easier)"]


__all__ = ["MAX_CHI2_PER_DOF", "data_dof", "misfit", "misfit_notes", "convergence_notes"]
