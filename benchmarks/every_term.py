"""The terms real sensors and benches add to a log, drawn per seed within stated sizes::

    d(t) = S (1 - exp(-t / tau_s)) + A sin(2 pi t / P)          (base tilt, per axis)
    y_k = (round(S_k / q) - round(S_{k-1} / q)) q / dt            (output counts)
    b(t) = b_0 + B exp(-t / tau_w)                                (bias warm-up)

as sim.installation and sim.sensor_errors keys (``sim.instruments.instrument_from_keys``), for
benchmarks.real_instruments' ``--every-term``. The 1x sizes (:data:`EVERY_TERM_SIZES`: the
base settling real benches show, the counts and warm-up of sim.instruments' ``rlg-lab``, a
laboratory SINS shaped on the public PSINS recording): a base that settles by
``(0.1 + 0.4 u) deg`` in a random direction with a time constant of 10-40 min, a thermal tilt
cycle of up to 20 arcsec per axis (random sign) with a period of 0.5-2 h; an angle count of
0.05-0.1 arcsec and a coarse velocity count of 0.5-1 x 125 ug*s (0.6-1.2 mm/s); a warm-up of up
to 0.02 deg/h per gyro and 20 ug per accelerometer (uniform, random sign) with 10-20 min; a
dither residual only when asked (an RLG's, 0.5-1 x the amplitude per axis at 402.3 Hz,
aliased to 2.3 Hz at 200 Hz; the benchmark's class is a fibre-optic gyro, which has none).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

#: the every-term sizes at 1x (datasheet units; see the module docstring): base settling
#: range [deg] and time-constant range [min], thermal tilt amplitude [arcsec] and period range
#: [h], angle and velocity count ranges [arcsec], [m/s], warm-up amplitudes [deg/h], [ug] and
#: time-constant range [min], the dither frequency [Hz]
EVERY_TERM_SIZES: dict[str, Any] = {
    "base_settle_deg": (0.1, 0.5), "base_settle_time_min": (10.0, 40.0),
    "base_tilt_amplitude_arcsec": 20.0, "base_tilt_period_h": (0.5, 2.0),
    "angle_count_arcsec": (0.05, 0.1), "velocity_count_mps": (0.5 * 125e-6 * 9.780327,
                                                              125e-6 * 9.780327),
    "gyro_warmup_dph": 0.02, "accel_warmup_ug": 20.0, "warmup_time_min": (10.0, 20.0),
    "dither_frequency_hz": 402.3}


def _within(lo_hi: tuple[float, float], u: float) -> float:
    return float(lo_hi[0] + (lo_hi[1] - lo_hi[0]) * u)


def every_term_keys(seed: int, scale: float, dither_arcsec: float = 0.0) -> dict[str, Any]:
    """The every-term datasheet keys of seed ``seed`` (drawn within ``scale`` x
    :data:`EVERY_TERM_SIZES`, own random stream: the installation draws of
    benchmarks.real_instruments.instrument_keys are unchanged); a dither residual only with
    ``dither_arcsec``."""
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(0x2222,)))
    u = rng.uniform(size=15)
    s, z = float(scale), EVERY_TERM_SIZES
    settle = _within(z["base_settle_deg"], u[0]) * 3600.0 * s
    az = 2.0 * math.pi * u[1]
    sign = np.where(u[2:10] < 0.5, -1.0, 1.0)
    keys: dict[str, Any] = {
        "base_settle_arcsec": [settle * math.cos(az), settle * math.sin(az)],
        "base_settle_time_min": _within(z["base_settle_time_min"], u[10]),
        "base_tilt_amplitude_arcsec": list(z["base_tilt_amplitude_arcsec"] * s * u[11:13]
                                           * sign[0:2]),
        "base_tilt_period_h": _within(z["base_tilt_period_h"], u[13]),
        "angle_quantum_arcsec": _within(z["angle_count_arcsec"], u[14]) * s,
        "velocity_quantum_mps": _within(z["velocity_count_mps"], rng.uniform()) * s,
        "gyro_warmup_dph": list(z["gyro_warmup_dph"] * s * rng.uniform(size=3) * sign[2:5]),
        "accel_warmup_ug": list(z["accel_warmup_ug"] * s * rng.uniform(size=3) * sign[5:8]),
        "warmup_time_min": _within(z["warmup_time_min"], rng.uniform())}
    if dither_arcsec > 0:
        keys.update(gyro_dither_arcsec=list(float(dither_arcsec) * s
                                            * rng.uniform(0.5, 1.0, size=3)),
                    gyro_dither_frequency_hz=z["dither_frequency_hz"])
    return keys


def leave_out(keys: dict[str, Any], names: Sequence[str]) -> dict[str, Any]:
    """``keys`` (:func:`every_term_keys`) with the draws ``names`` set to zero, to measure what
    a term costs (``real_instruments --without``); ValueError naming the keys on another name."""
    bad = [n for n in names if n not in keys]
    if bad:
        raise ValueError(f"--without takes every-term keys ({', '.join(keys)}), got "
                         f"{', '.join(bad)}")
    return {k: ([0.0] * len(v) if isinstance(v, list) else 0.0) if k in names else v
            for k, v in keys.items()}


def add_every_term_options(p: Any) -> None:
    """``--every-term``, ``--dither-arcsec`` and ``--without`` on an argparse parser."""
    p.add_argument("--every-term", action="store_true",
                   help="add what real sensors and benches add (a settling and breathing base, "
                        "output counts, bias warm-up, bias instability; module docstring)")
    p.add_argument("--dither-arcsec", type=float, default=0.0,
                   help="with --every-term: a ring-laser gyro's dither residual of 0.5-1 x this "
                        "amplitude [arcsec] (0: none, the class is a FOG)")
    p.add_argument("--without", default="",
                   help="with --every-term: comma-separated every-term keys set to zero (e.g. "
                        "velocity_quantum_mps,angle_quantum_arcsec: no output counts)")


def every_term_options(args: Any, scales: Sequence[float]) -> list[str]:
    """Check the options of :func:`add_every_term_options` (ValueError saying what is wrong);
    the keys ``--without`` names."""
    if args.every_term and max(scales) > 2:
        raise ValueError("--every-term needs --scales <= 2 (the base settles by up to 0.5 deg "
                         "x scale; the simulator takes up to 1 deg)")
    if not 0.0 <= args.dither_arcsec <= 5.0 or (args.dither_arcsec and not args.every_term):
        raise ValueError("--dither-arcsec must be in [0, 5] and goes with --every-term")
    without = [w.strip() for w in args.without.split(",") if w.strip()]
    if without and not args.every_term:
        raise ValueError("--without goes with --every-term")
    leave_out(every_term_keys(0, 1.0), without)
    return without

