"""Simulated scenarios shared by the estimator tests (seeded)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from northfinder.factors.units import DEG, DPH, MM, UG
from northfinder.sim import ImuErrors, Scenario, simulate
from northfinder.sim.profiles import dwell, indexed, oscillate, reciprocate

#: proof masses whose sensitive axes do not intersect: r1 = r2 = 30 mm, outer arm (10, -8) mm,
#: and small heights of the x / y masses
RHO = dict(rho_x_b=(0.040, -0.008, 0.0), rho_y_b=(0.010, 0.022, 0.0), rho_z_b=(0.010, -0.008, 0.0))

PROFILES = {
    "reciprocate": lambda d: reciprocate(60 * DEG, 1, d, ramp_s=3.0),
    "indexed": lambda d: indexed(90 * DEG, 4.0, 10.0, d),
    "oscillate": lambda d: oscillate(60 * DEG, 1.0 / (2 * np.pi), d),   # peak rate 60 deg/s
    "dwell": dwell,
}


def errors_all_on() -> ImuErrors:
    """Noise-free sensor errors with every bias and the z scale factor on."""
    return ImuErrors(None, np.array([1.0, -2.0, 0.5]) * 0.01 * DPH,
                     np.array([50.0, -40.0, 30.0]) * UG, 10e-6)


def scenario(profile: str, duration_s: float, imu: ImuErrors | None = None, *,
             encoder: bool = True, seed: int = 3, heading_deg: float = 30.0) -> Scenario:
    """A 200 Hz scenario at 45 deg latitude with non-intersecting accelerometer axes."""
    kw = {} if encoder else {"encoder": None}
    return Scenario(45 * DEG, 50.0, heading_deg * DEG, 0.5 * DEG, -0.3 * DEG,
                    PROFILES[profile](duration_s), imu if imu is not None else errors_all_on(),
                    seed=seed, **RHO, **kw)


def simulate_case(*a, **k):
    """(scenario, log) of :func:`scenario`."""
    sc = scenario(*a, **k)
    return sc, simulate(sc)


def simulated_nav_fog(folder: Path, name: str, *, duration_s: float, seed: int,
                      instrument: str = "") -> Path:
    """``northfinder simulate --scenario``'s log ``folder/name.mcap`` of a reciprocating
    100 Hz nav-fog scenario, with more ``[instrument]`` lines ``instrument`` (TOML)."""
    from northfinder.graph.cli.main import main

    scen = folder / f"{name}.toml"
    scen.write_text(f'profile = "reciprocate"\nduration = {duration_s:g}\nrate = 100\n'
                    f'seed = {seed}\n[instrument]\npreset = "nav-fog"\n{instrument}\n')
    p = folder / f"{name}.mcap"
    assert main(["simulate", "--scenario", str(scen), "-o", str(p), "--quiet"]) == 0
    return p


__all__ = ["scenario", "simulate_case", "simulated_nav_fog", "errors_all_on", "PROFILES", "RHO",
           "MM"]
