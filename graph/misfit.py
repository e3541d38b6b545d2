"""How well a solved graph fits its data, and the notes that say so::

    chi2 / dof = (sum_f |W_f e_f(x*)|^2 + chi2_rest) / (n_rows - n_params),

the whitened residual sum of squares (including what the accelerometer-block compression set
aside) per degree of freedom: about 1 when the noise model holds. The batch and the window
report it the same way, with the same notes for a misfit and for a solver that did not converge.

Whether the residuals of one factor kind are white, from their sums over ``M`` consecutive
stretches of the log (``n_m`` rows each)::

    W = mean_m( (sum_{i in m} e_i)^2 / n_m ) / mean_i(e_i^2),

about 1 for white residuals, growing with the stretch length for a drift (a bias warm-up, a
base that tilts); its sd is ``sqrt(2 / (M d))`` for rows ``d`` wide.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from northfinder.factors.output_counts import axis_quanta, count_to_white, sample_step
from northfinder.factors.units import MM

if TYPE_CHECKING:
    from northfinder.factors.imu_log import ImuLog
    from northfinder.factors.imu_noise import ImuNoise
    from northfinder.graph.model import BuiltGraph

#: the words of every note that says an estimate's sigmas must not be relied on (this module's,
#: graph.noise_fit's, the KF's): what calibrate refuses and the benchmarks count
UNTRUSTED = "not to be trusted"
#: whitened residual sum of squares per degree of freedom above which the base is declared
#: not stationary (about 1 when the model holds; the Huber loss caps short shocks)
MAX_CHI2_PER_DOF = 3.0
#: stretches of the whiteness test
WHITE_STRETCHES = 16
#: z-score of the whiteness test (its statistic's sd is sqrt(2 / (M d)))
WHITE_Z = 5.0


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


def whiteness(e: np.ndarray, stretches: int = WHITE_STRETCHES) -> float | None:
    """The whiteness statistic ``W`` of whitened residual rows ``e`` (n, d) in time order
    (module docstring; about 1 when white, larger for a drift), None with too few rows."""
    if len(e) < 4 * stretches:
        return None
    level = float(np.mean(e ** 2))
    if level <= 0.0:
        return None
    z2 = [np.sum(q, axis=0) ** 2 / len(q) for q in np.array_split(e, stretches)]
    return float(np.mean(z2)) / level


def white_band(e: np.ndarray) -> float:
    """The top of the white band of ``W`` for rows ``e`` (n, d): ``1 + WHITE_Z sqrt(2 / (M d))``."""
    return 1.0 + WHITE_Z * math.sqrt(2.0 / (WHITE_STRETCHES * e.shape[-1]))


#: the note on output counts: a sample's count error above this many times the white noise
COUNT_NOTE_RATIO = 1.0


def count_note(log: ImuLog, noise: ImuNoise) -> str | None:
    """The note on accelerometer output counts (factors.output_counts) whose error per sample
    exceeds :data:`COUNT_NOTE_RATIO` times the white noise of ``noise`` (the model before any
    fit to the log), else None. The estimators take the counts as white noise, which a sum of
    samples does not show: the sigmas come out large (benchmarks/RESULTS.md, every-term
    Monte Carlo: NEES 0.21 with coarse counts, 1.76 without)."""
    dt = sample_step(log.t)
    found = [q for q in axis_quanta(log.f_ib_b, dt) if q is not None]
    if not found or not noise.accelerometer_noise_density > 0:
        return None
    q = max(found)
    ratio = count_to_white(q, noise.accelerometer_noise_density, dt)
    if ratio <= COUNT_NOTE_RATIO:
        return None
    return (f"the accelerometers output whole counts of {q / MM:.3g} mm/s, whose error per "
            f"sample is {ratio:.3g}x the {noise.name} model's white noise: the estimator takes "
            "it as white noise, but it does not grow over a sum of samples, so the sigmas are "
            "likely larger than the errors (the heading's about 2x on simulated turning "
            "tables with such counts: benchmarks/RESULTS.md)")


def convergence_notes(converged: bool, iterations: int) -> list[str]:
    """The note of a solver that stopped before meeting its tolerance, else none."""
    if converged:
        return []
    return [f"the solver did not converge ({iterations} iterations): the estimate and its "
            "sigmas are not to be trusted (a longer log is easier)"]


__all__ = ["UNTRUSTED", "COUNT_NOTE_RATIO", "count_note", "MAX_CHI2_PER_DOF", "WHITE_STRETCHES",
           "WHITE_Z", "data_dof", "misfit", "misfit_notes", "convergence_notes", "whiteness",
           "white_band"]
