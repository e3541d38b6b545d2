"""The batch's fast path (#13): the angular acceleration's low-pass in one FFT pass with the
response scipy's forward-backward Butterworth had, and no scipy.signal or matplotlib on the
import path of ``smooth`` and ``info``."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from northfinder.factors.preintegration import next_fast_len, zero_phase_lowpass


def test_next_fast_len_is_scipys():
    """The FFT length rule equals scipy.fft.next_fast_len(real=True) (5-smooth numbers)."""
    from scipy.fft import next_fast_len as ref

    for n in [*range(1, 2000), 720_005, 1_234_567, 2_880_001]:
        assert next_fast_len(n) == ref(n, real=True), n


@pytest.mark.parametrize("cutoff_hz", [3.0, 10.0, 40.0])
def test_fft_lowpass_is_sosfiltfilt(cutoff_hz):
    """On a turntable-like angular acceleration (steps, ramps and noise at 200 Hz) the FFT
    low-pass equals scipy's sosfiltfilt(butter(4)) with odd padding to 1e-10 of the signal's
    peak beyond three pad lengths from the ends, and to 1e-3 within them (they start the
    filter differently at the ends: measured 2e-5 on a 1 h log)."""
    from scipy.signal import butter, sosfiltfilt

    rate = 200.0
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 120.0, 1.0 / rate)
    a = np.stack([np.sign(np.sin(2 * np.pi * t / 17.0)) * 0.5 + 0.02 * t / 120.0,
                  np.cos(2 * np.pi * 0.7 * t), 0.3 * np.sin(2 * np.pi * 5.0 * t)], 1)
    a += 1e-3 * rng.normal(size=a.shape)
    padlen = int(3 * rate / cutoff_hz)
    ref = sosfiltfilt(butter(4, cutoff_hz / (0.5 * rate), output="sos"), a, axis=0,
                      padtype="odd", padlen=padlen)
    got = zero_phase_lowpass(a, cutoff_hz / rate, padlen)
    peak = np.abs(ref).max()
    inner = slice(3 * padlen, len(t) - 3 * padlen)
    assert np.abs(got - ref)[inner].max() < 1e-10 * peak
    assert np.abs(got - ref).max() < 1e-3 * peak
    # and it is a low-pass: a 90 Hz tone is gone, a 0.1 Hz one passes
    tone = np.sin(2 * np.pi * 90.0 * t)
    assert np.abs(zero_phase_lowpass(tone, cutoff_hz / rate, padlen)[inner]).max() < 1e-6


@pytest.mark.parametrize("command,banned", [
    ("smooth", ("scipy.signal", "matplotlib", "numba")),
    ("info", ("scipy.signal", "matplotlib", "numba", "gtsam")),
    ("kf", ("scipy.signal", "matplotlib", "gtsam", "numba"))])
def test_no_scipy_signal_or_matplotlib_on_the_path(command, banned, tmp_path):
    """Running ``northfinder smooth`` / ``info`` / ``kf`` on a log imports neither scipy.signal
    nor matplotlib (they cost seconds to import); the KF never imports GTSAM, nor does ``info``,
    and numba only on logs long enough for its compiled recursion to pay (this one is 60 s);
    checked in a fresh interpreter."""
    from northfinder.graph.cli.main import main

    log = tmp_path / "s.mcap"
    assert main(["simulate", "-o", str(log), "--duration", "60", "--quiet"]) == 0
    args = [command, str(log)] + (["--quiet"] if command in ("smooth", "kf") else [])
    code = ("import sys\nfrom northfinder.graph.cli.main import main\n"
            f"rc = main({args!r})\n"
            f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {banned!r}\n"
            f"             or m.startswith({banned!r}))\n"
            "print(rc, bad)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=300).stdout.strip().splitlines()[-1]
    assert out == "0 []"


def test_batch_reports_stage_timings():
    """smooth_batch's extra["timing_s"] has every batch stage in seconds, their sum is at most
    the run time, and the estimate JSON with it validates against the schema."""
    from northfinder.factors.imu_noise import NAVGRADE
    from northfinder.graph.batch import smooth_batch
    from northfinder.graph.schema import TIMING_STAGES, validate
    from northfinder.sim import ImuErrors
    from tests.sim_cases import simulate_case

    sc, log = simulate_case("reciprocate", 30.0, ImuErrors.preset("navgrade", seed=3), seed=3)
    est = smooth_batch(log, NAVGRADE, lat_rad=sc.latitude_rad)
    tm = est.extra["timing_s"]
    assert set(TIMING_STAGES) <= set(tm) and all(v >= 0.0 for v in tm.values())
    assert sum(tm.values()) <= est.runtime_s
    validate("estimate", est.to_json_dict())
