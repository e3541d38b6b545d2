"""Normalised errors ``z = (x_hat - x_true) / sigma`` of every batch parameter and the whitened
arm NEES ``e^T P^-1 e`` (``e`` the error of ``p = [r1, r2, d_x, d_y]``, ``P`` its 4x4 covariance,
chi-square(4) when the arm sigmas are true) over seeded navgrade logs, the scenario of
tests/sim_cases.py (inner arms 30 mm, outer arm (10, -8) mm, encoder, 45 deg N, 200 Hz, heading
30 deg, pitch 0.5 deg, roll -0.3 deg).

Prints each seed's z and arm NEES, then mean z^2 per parameter and the mean arm NEES / 4, each with
its chi-square 95 % band. The truth is the log metadata's (``graph.results.truth_vector``); with
the bias random walks on (the default) the biases' truth is the initial bias.

    python -m northfinder.benchmarks.arm_nees [--profile reciprocate] [--duration 300]
        [--keyframe 5] [--seeds 0 30] [--no-rw]
"""
from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from northfinder.sim.profiles import Profile


def _profile(name: str, duration_s: float) -> Profile:
    """The motion profiles of tests/sim_cases.py."""
    from northfinder.factors.units import DEG
    from northfinder.sim.profiles import indexed, oscillate, reciprocate

    if name == "indexed":
        return indexed(90 * DEG, 4.0, 10.0, duration_s)
    if name == "oscillate":
        return oscillate(60 * DEG, 1.0 / (2 * np.pi), duration_s)
    return reciprocate(60 * DEG, 1, duration_s, ramp_s=3.0)


def _run(profile: str, duration_s: float, keyframe_s: float, seed: int, no_rw: bool
         ) -> tuple[np.ndarray, float]:
    """(z (14,), arm NEES) of one seeded log."""
    from northfinder.factors.imu_noise import NAVGRADE
    from northfinder.factors.units import DEG, MM
    from northfinder.graph import parameters as P
    from northfinder.graph.batch import smooth_batch
    from northfinder.graph.model import ModelOptions
    from northfinder.graph.results import heading_error, truth_vector
    from northfinder.sim import ImuErrors, Scenario, simulate

    imu = ImuErrors.preset("navgrade", seed=seed)
    if no_rw:
        imu = dataclasses.replace(imu, gyro_bias_rw=False, accel_bias_rw=False)
    sc = Scenario.with_arms(45 * DEG, 50.0, 30 * DEG, 0.5 * DEG, -0.3 * DEG,
                            _profile(profile, duration_s), imu, r1_m=30 * MM, r2_m=30 * MM,
                            outer_arm_m=(10 * MM, -8 * MM), seed=seed)
    est = smooth_batch(simulate(sc), NAVGRADE, ModelOptions(keyframe_s=keyframe_s),
                       lat_rad=sc.latitude_rad)
    tv = truth_vector(sc.truth_dict())
    err = est.values - tv
    h = P.index("heading")
    err[h] = heading_error(est.values[h], tv[h])
    ea = err[P.ARMS]
    return err / est.sigmas, float(ea @ np.linalg.solve(est.covariance[P.ARMS, P.ARMS], ea))


def main(argv: list[str] | None = None) -> int:
    """Run and print."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--profile", default="reciprocate",
                    choices=("reciprocate", "indexed", "oscillate"))
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--keyframe", type=float, default=5.0)
    ap.add_argument("--seeds", type=int, nargs=2, default=(0, 30), metavar=("FIRST", "END"))
    ap.add_argument("--no-rw", action="store_true")
    a = ap.parse_args(argv)
    from scipy.stats import chi2

    from northfinder.graph import parameters as P

    print(f"machine: {platform.platform()}, python {platform.python_version()}; {a.profile} "
          f"{a.duration:g} s, keyframe {a.keyframe:g} s, navgrade, seeds {a.seeds[0]}-"
          f"{a.seeds[1] - 1}, bias random walk {'off' if a.no_rw else 'on'}")
    zs, nees = [], []
    for seed in range(*a.seeds):
        z, q = _run(a.profile, a.duration, a.keyframe, seed, a.no_rw)
        zs.append(z)
        nees.append(q)
        print(f"seed {seed}: arm NEES {q:6.2f}  " + " ".join(
            f"{n}={v:+.2f}" for n, v in zip(P.NAMES, z, strict=True)), flush=True)
    n = len(zs)
    lo, hi = chi2.ppf([0.025, 0.975], n) / n
    print(f"mean z^2 over {n} seeds (95 % band [{lo:.2f}, {hi:.2f}]):")
    for name, m in zip(P.NAMES, np.mean(np.array(zs) ** 2, axis=0), strict=True):
        print(f"  {name:<14}{m:6.2f}{'' if lo <= m <= hi else '  outside'}")
    lo4, hi4 = chi2.ppf([0.025, 0.975], 4 * n) / (4 * n)
    print(f"arm NEES / 4: {np.mean(nees) / 4:.2f} (95 % band [{lo4:.2f}, {hi4:.2f}])")
    return 0


if __name__ == "__main__":
    sys.exit(main())
