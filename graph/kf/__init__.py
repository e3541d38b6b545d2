"""KF baseline (the paper's method): SINS coarse alignment + 12-state fine-alignment Kalman filter
with zero-velocity updates, accelerometer inner-arm compensation ``a0 = ap - w x (w x r)``
(paper eq. 20, plus ``dw/dt x r``) or arms as extra states.

Public API: :func:`run_kf` (returns graph.results.Estimate), :class:`KfConfig`, :class:`ArmSpec`.
"""
from northfinder.graph.kf.arms import ArmSpec, parse_arms, parse_arms_mm
from northfinder.graph.kf.filter import KfConfig, run_kf

__all__ = ["ArmSpec", "KfConfig", "parse_arms", "parse_arms_mm", "run_kf"]
