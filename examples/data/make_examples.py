"""Write the example input files of docs/formats.md (3000 rows each, 30 s at 100 Hz).

Run from the repository root: ``python examples/data/make_examples.py``. The data is a seeded
simulated turntable run (navgrade IMU, 45 deg latitude, table reciprocating one turn each way
at 30 deg/s), so the files are the same on every run. 30 s is the shortest such run whose
heading is observable (``smooth`` gives about 30.02 +- 0.12 deg, not "determined mainly by the
priors" as a 3 s run did); the CSV values carry 10 significant digits, far below the noise, to
keep the files small (about 1 MB in all). Each file is written with a plain writer (csv module,
numpy, scipy.io), independent of northfinder's own log writer.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import scipy.io
from northfinder.factors.units import DEG, G0
from northfinder.sim import ImuErrors, Scenario, simulate
from northfinder.sim.profiles import reciprocate

HERE = Path(__file__).resolve().parent
RATE_HZ = 100.0
DT_S = 1.0 / RATE_HZ
DURATION_S = 30.0
#: significant digits of the CSV values
DIGITS = 10


def simulated_log():
    """The seeded 30 s run behind every example file."""
    sc = Scenario(45.0 * DEG, 50.0, 30.0 * DEG, 0.5 * DEG, -0.3 * DEG,
                  reciprocate(30.0 * DEG, 1.0, DURATION_S - DT_S, ramp_s=0.5),
                  ImuErrors.preset("navgrade", seed=1), rate_hz=RATE_HZ, seed=1)
    return simulate(sc)


def write_kalibr(log, path: Path) -> None:
    """Kalibr imu0.csv: ns stamps, rad/s, m/s^2, plus an encoder column in degrees."""
    ns = log.t0_ns + np.round(log.t * 1e9).astype(np.int64)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["timestamp", "omega_x", "omega_y", "omega_z", "alpha_x", "alpha_y",
                    "alpha_z", "table_deg"])
        for k in range(log.n):
            w.writerow([int(ns[k]), *(f"{v:.{DIGITS}g}" for v in log.omega_ib_b[k]),
                        *(f"{v:.{DIGITS}g}" for v in log.f_ib_b[k]),
                        f"{log.theta_encoder[k] / DEG:.{DIGITS}g}"])


def psins_imu(log) -> np.ndarray:
    """PSINS imu = [wm vm t]: increments [rad], [m/s] over each interval ending at t [s]."""
    return np.column_stack([log.omega_ib_b * DT_S, log.f_ib_b * DT_S, log.t + DT_S])


def write_generic(log, path: Path) -> None:
    """A lab CSV: time in ms, accelerometers in g, gyros in deg/s, semicolon separated."""
    data = np.column_stack([1000.0 * log.t, log.f_ib_b / G0, log.omega_ib_b / DEG])
    np.savetxt(path, data, delimiter=";", fmt=f"%.{DIGITS}g", comments="",
               header="time_ms;acc_x_g;acc_y_g;acc_z_g;gyro_x_dps;gyro_y_dps;gyro_z_dps")


def main() -> None:
    log = simulated_log()
    write_kalibr(log, HERE / "imu0.csv")
    scipy.io.savemat(HERE / "psins_imu.mat", {"imu": psins_imu(log), "ts": DT_S})
    psins_imu(log).astype("<f8").tofile(HERE / "psins_imu.bin")
    write_generic(log, HERE / "lab_imu.csv")
    print(f"wrote 4 example files of {log.n} rows to {HERE}")


if __name__ == "__main__":
    main()
