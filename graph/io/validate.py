"""Log validation: repair what is safe to repair, refuse what would give a silently wrong heading.

The estimators assume (docs/conventions.md) strictly increasing stamps ``t_k``, sample ``k`` the
mean over ``(t_{k-1}, t_k]``, SI units, finite values. :func:`check_log` enforces that, in this order:

1. **Non-finite stamps / samples** are dropped; more than ``MAX_BAD_FRACTION`` (1 %) refuses.
2. **Stamps**: exact repeats are dropped (first kept); a *small reordering* (fewer than 1 % of
   the steps go backwards and none by more than ``MAX_REORDER_SAMPLES`` = 10 periods) is sorted;
   anything else refuses (concatenated or corrupt recordings).
3. **Rate**: the median step gives the rate; a claimed rate (argument, ``site['rate_hz']`` or the
   Kalibr key ``site['imu']['update_rate']``) that differs by more than ``RATE_TOL_REFUSE``
   (5 %) refuses, by more than ``RATE_TOL_WARN`` (0.5 %) warns.
4. **Gaps**: a step longer than ``GAP_FACTOR`` (1.5) periods is a dropout of
   ``round(dt / T) - 1`` samples. Up to ``MAX_BRIDGE_SAMPLES`` (5) missing samples are bridged:
   the stamps are kept as they are, so the next sample still means the mean over the (longer)
   interval since the previous one. Longer gaps are reported; :func:`find_gaps` lists them as
   ``(t_start, t_end)`` and :func:`split_at_gaps` cuts the log into gap-free segments.
5. **Stuck / saturated channels**: a value repeated for more than ``STUCK_S`` warns; a channel
   constant over the whole log while its triad varies refuses (dead axis); a channel pinned at
   its extreme (runs of ``SAT_MIN_RUN`` at ``max |x|``, ``SAT_SIGMAS`` robust sigmas out) warns,
   above 1 % refuses. An ``ideal`` (error-free) site IMU is exempt from the repeat rules.
6. **Units**: a median ``|f|`` in g or milli-g bands, or off gravity by ``ACCEL_NORM_TOL``,
   refuses; a stationary mean ``|w|`` of about 57 earth rates (or a 99th-percentile ``|w|``
   above ``MAX_PLAUSIBLE_RATE``) means deg/s; with a turning encoder ``w_z`` regressed on
   ``dtheta/dt`` must have slope ~1 (~57: gyro in deg/s, ~1/57: encoder in degrees, ~-1: sign).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from northfinder.factors.earth import OMEGA_IE, normal_gravity
from northfinder.factors.imu_log import GAP_FACTOR, MAX_BRIDGE_SAMPLES, ImuLog, gap_steps
from northfinder.factors.units import DEG, G0
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.inputs import is_error_free as site_error_free

__all__ = ["check_log", "find_gaps", "split_at_gaps", "LogCheck", "inspect_log",
           "claimed_rate_hz"]

MAX_BAD_FRACTION = 0.01        #: NaN/Inf samples above this fraction refuse the log
MAX_BACKWARDS_FRACTION = 0.01  #: backward steps above this fraction are not a "small reordering"
MAX_REORDER_SAMPLES = 10       #: a backward step of more than this many periods refuses
RATE_TOL_WARN = 0.005          #: relative rate mismatch that warns
RATE_TOL_REFUSE = 0.05         #: relative rate mismatch that refuses
STUCK_S = 1.0                  #: identical consecutive values for longer than this warn [s]
SAT_MIN_RUN = 3                #: consecutive samples at the extreme that mean saturation
SAT_SIGMAS = 5.0               #: the extreme must be this many robust sigmas from the median
G_UNITS_BAND = (0.8, 1.2)      #: median |f| in this band [m/s^2] means the accelerometer is in g
MG_UNITS_BAND = (800.0, 1200.0)  #: ... and in this band, milli-g
ACCEL_NORM_TOL = 0.10          #: |f| must be within this fraction of normal gravity
STATIONARY_RATE = 1e-2         #: |w| or encoder rate below this is "not turning" [rad/s]
MIN_STATIONARY_S = 0.5         #: stationary segments shorter than this are ignored [s]
DEGPS_RATIO_BAND = (0.5 / DEG, 2.0 / DEG)  #: |mean w| / OMEGA_IE in this band means deg/s
MAX_PLAUSIBLE_RATE = 10.0      #: a 99th-percentile |w| above this [rad/s] means deg/s
#: no IMU reads beyond these; a sample past them is corrupt and treated like NaN (its squares
#: would overflow the solver: "overflow encountered in multiply")
PHYSICAL_RATE_LIMIT = 1e4      #: |w| per axis [rad/s]
PHYSICAL_ACCEL_LIMIT = 1e5     #: |f| per axis [m/s^2]

_AXES = ("x", "y", "z")


@dataclass
class LogCheck:
    """Result of :func:`inspect_log`: cleaned log, warnings and what was measured."""

    log: ImuLog
    warnings: list[str] = field(default_factory=list)
    rate_hz: float = 0.0
    gaps: list[tuple[float, float]] = field(default_factory=list)
    bridged: int = 0


def claimed_rate_hz(log: ImuLog) -> float | None:
    """The sample rate [Hz] claimed by the log's site metadata, if any."""
    site = log.site or {}
    imu = site.get("imu") if isinstance(site.get("imu"), dict) else {}
    for v in (site.get("rate_hz"), site.get("nominal_rate_hz"), imu.get("update_rate"),
              imu.get("rate_hz")):
        if v is not None:
            try:
                r = float(v)
            except (TypeError, ValueError):
                continue
            if math.isfinite(r) and r > 0:
                return r
    return None


def _take(log: ImuLog, keep: np.ndarray) -> ImuLog:
    return replace(log, t=log.t[keep], omega_ib_b=log.omega_ib_b[keep], f_ib_b=log.f_ib_b[keep])


def _rebase(log: ImuLog) -> ImuLog:
    """Shift the time origin so that ``t[0] == 0`` (``t0_ns`` and the encoder follow)."""
    if log.n == 0 or log.t[0] == 0.0:
        return log
    s = float(log.t[0])
    te = None if log.t_encoder is None else log.t_encoder - s
    return replace(log, t=log.t - s, t_encoder=te, t0_ns=int(log.t0_ns + round(s * 1e9)))


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) indices of the True runs of a boolean array."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]


def _period(log: ImuLog, nominal_rate_hz: float | None) -> float:
    if nominal_rate_hz:
        return 1.0 / nominal_rate_hz
    dt = np.diff(log.t)
    return float(np.median(dt)) if len(dt) else 0.0


def find_gaps(log: ImuLog, *, nominal_rate_hz: float | None = None,
              max_bridge: int = MAX_BRIDGE_SAMPLES) -> list[tuple[float, float]]:
    """Dropouts longer than ``max_bridge`` missing samples.

    Parameters
    ----------
    log : ImuLog
        Log with increasing stamps.
    nominal_rate_hz : float, optional
        Sample rate [Hz]; default the median step.
    max_bridge : int
        Gaps of up to this many missing samples are not reported (they are bridged).

    Returns
    -------
    list of (float, float)
        ``(t_start, t_end)`` [s]: the stamps of the samples before and after each gap.
    """
    if log.n < 2:
        return []
    T = _period(log, nominal_rate_hz)
    dt = np.diff(log.t)
    big = np.nonzero(gap_steps(dt, T, max_bridge))[0]
    return [(float(log.t[k]), float(log.t[k + 1])) for k in big]


def split_at_gaps(log: ImuLog, gaps: list[tuple[float, float]] | None = None, *,
                  nominal_rate_hz: float | None = None, min_duration_s: float = 0.0,
                  rebase: bool = True) -> list[ImuLog]:
    """Cut a log into gap-free segments.

    Parameters
    ----------
    log : ImuLog
        The log.
    gaps : list of (float, float), optional
        From :func:`find_gaps` (computed when not given).
    nominal_rate_hz : float, optional
        Sample rate [Hz] for :func:`find_gaps`.
    min_duration_s : float
        Segments shorter than this [s] are dropped.
    rebase : bool
        Shift each segment's time origin to its first sample (``t0_ns`` follows, so the
        absolute time is kept).

    Returns
    -------
    list of ImuLog
        Segments in time order; the first sample after a gap starts a segment (as the first
        sample of any log, it only marks the segment's start time).
    """
    if gaps is None:
        gaps = find_gaps(log, nominal_rate_hz=nominal_rate_hz)
    edges = [0]
    for _t0, t1 in gaps:
        k = int(np.searchsorted(log.t, t1, side="left"))
        edges.append(k)
    edges.append(log.n)
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        if b - a < 2:
            continue
        seg = replace(log.slice_time(float(log.t[a]), float(log.t[b - 1])),
                      t=log.t[a:b], omega_ib_b=log.omega_ib_b[a:b], f_ib_b=log.f_ib_b[a:b])
        if seg.duration_s < min_duration_s:
            continue
        out.append(_rebase(seg) if rebase else seg)
    return out


def check_log(log: ImuLog, *, nominal_rate_hz: float | None = None) -> tuple[ImuLog, list[str]]:
    """Clean a log and list what was wrong with it (see the module docstring for the rules).

    Parameters
    ----------
    log : ImuLog
        As read by :func:`graph.io.read_log`.
    nominal_rate_hz : float, optional
        The rate [Hz] the user says the IMU runs at; default the rate claimed in the site
        metadata, else none (the median step is used).

    Returns
    -------
    ImuLog
        Finite, strictly increasing stamps starting at 0.
    list of str
        Human-readable warnings (empty for a clean log).

    Raises
    ------
    NorthfinderError
        For what cannot be repaired: too many NaN/Inf, scrambled stamps, wrong units, a rate
        inconsistent with the claimed one, dead or heavily saturated channels, too few samples.
    """
    c = inspect_log(log, nominal_rate_hz=nominal_rate_hz)
    return c.log, c.warnings


def inspect_log(log: ImuLog, *, nominal_rate_hz: float | None = None) -> LogCheck:
    """:func:`check_log` with the measured rate, gaps and counts (used by ``northfinder info``)."""
    _check_rate_arg(nominal_rate_hz)
    warn: list[str] = []
    n0 = log.n
    if n0 < 2:
        raise NorthfinderError(f"log has {n0} IMU sample(s); at least 2 are needed")
    res = LogCheck(log=log)

    # 1. non-finite stamps and samples
    log, nbad, nbad_enc = drop_nonfinite(log)
    refuse_nonfinite(nbad, n0)
    if nbad:
        warn.append(nonfinite_warning(nbad, n0))
    if nbad_enc:
        warn.append(encoder_nonfinite_warning(nbad_enc))

    # 2. stamps: repeats and small reorderings
    dt = np.diff(log.t)
    nback, worst, T_est = backward_steps(dt)
    if nback:
        refuse_reordering(nback, len(dt), worst, T_est)
        log = _take(log, np.argsort(log.t, kind="stable"))
        warn.append(reorder_warning(nback, worst))
    log, nrep = drop_repeats(log)
    if nrep:
        warn.append(repeat_warning(nrep))
    log, nenc = clean_encoder_stamps(log)
    if nenc is not None:
        warn.append(encoder_stamp_warning(nenc))
    if log.n < 2:
        raise NorthfinderError("fewer than 2 usable IMU samples after cleaning")
    log = _rebase(log)

    # 3. rate
    dt = np.diff(log.t)
    rate = rate_from_steps(dt)
    rate_warn = check_rate(rate, nominal_rate_hz, claimed_rate_hz(log))
    if rate_warn:
        warn.append(rate_warn)
    res.rate_hz = rate
    T = 1.0 / rate
    nj, bridged, missing_bridged = step_stats(dt, T)
    if nj > 0.01 * len(dt):
        warn.append(jitter_warning(nj, len(dt), T))

    # 4. gaps
    if bridged:
        res.bridged = bridged
        warn.append(bridged_warning(bridged, missing_bridged))
    res.gaps = find_gaps(log, nominal_rate_hz=rate)
    if res.gaps:
        warn.append(gaps_warning(res.gaps))

    # 5. stuck and saturated channels (an error-free simulation legitimately repeats values)
    error_free = is_error_free(log)
    for name, arr in (("gyro", log.omega_ib_b), ("accelerometer", log.f_ib_b)):
        const = [bool(np.all(arr[:, i] == arr[0, i])) for i in range(3)]
        for i in range(3):
            if const[i] and not all(const) and log.duration_s > STUCK_S and not error_free:
                raise NorthfinderError(dead_axis_message(name, i, float(arr[0, i])))
            stuck = stuck_warning(log, name, i, error_free or all(const))
            if stuck:
                warn.append(stuck)
            sat = _saturation(arr[:, i])
            if sat:
                msg = saturation_message(name, i, float(np.max(np.abs(arr[:, i]))), sat, log.n)
                refuse_saturation(msg, sat, log.n)
                warn.append(msg)

    # 6. units
    check_units(log, warn)
    res.log = log
    res.warnings = warn
    return res


# ---- the rules, one function each (shared with the streamed check, graph.io.checked) ------

def _check_rate_arg(nominal_rate_hz: float | None) -> None:
    if nominal_rate_hz is not None and not (math.isfinite(nominal_rate_hz) and nominal_rate_hz > 0):
        raise ValueError(f"nominal_rate_hz must be a positive number, got {nominal_rate_hz}")


def unusable_rows(omega_ib_b: np.ndarray, f_ib_b: np.ndarray) -> np.ndarray:
    """Rows (bool, shape (N,)) with a NaN/Inf or a value beyond :data:`PHYSICAL_RATE_LIMIT` /
    :data:`PHYSICAL_ACCEL_LIMIT`: not a reading of any IMU."""
    with np.errstate(invalid="ignore"):
        ok_w = np.all(np.abs(omega_ib_b) <= PHYSICAL_RATE_LIMIT, axis=1)
        ok_f = np.all(np.abs(f_ib_b) <= PHYSICAL_ACCEL_LIMIT, axis=1)
    return ~(ok_w & ok_f)


def drop_nonfinite(log: ImuLog) -> tuple[ImuLog, int, int]:
    """The log without NaN/Inf (or physically impossible, :func:`unusable_rows`) IMU rows and
    NaN/Inf encoder samples; how many of each were dropped."""
    bad = ~np.isfinite(log.t) | unusable_rows(log.omega_ib_b, log.f_ib_b)
    nbad = int(bad.sum())
    if nbad:
        log = _take(log, ~bad)
    nbad_enc = 0
    if log.t_encoder is not None:
        eb = ~np.isfinite(log.t_encoder) | ~np.isfinite(log.theta_encoder)
        nbad_enc = int(eb.sum())
        if nbad_enc:
            log = replace(log, t_encoder=log.t_encoder[~eb], theta_encoder=log.theta_encoder[~eb])
    return log, nbad, nbad_enc


def refuse_nonfinite(nbad: int, n: int) -> None:
    """Refuse more than ``MAX_BAD_FRACTION`` of ``n`` IMU samples with NaN/Inf."""
    if nbad and nbad / n > MAX_BAD_FRACTION:
        raise NorthfinderError(f"{nbad} of {n} IMU samples ({100 * nbad / n:.2g} %) are NaN/Inf "
                               f"or beyond any IMU's range (|w| > {PHYSICAL_RATE_LIMIT:g} rad/s, "
                               f"|f| > {PHYSICAL_ACCEL_LIMIT:g} m/s^2); "
                               f"more than {100 * MAX_BAD_FRACTION:g} % is refused")


def nonfinite_warning(nbad: int, n: int) -> str:
    return (f"dropped {nbad} IMU sample(s) with NaN/Inf or values beyond any IMU's range "
            f"({100 * nbad / n:.2g} %)")


def encoder_nonfinite_warning(nbad: int) -> str:
    return f"dropped {nbad} encoder sample(s) with NaN/Inf"


def backward_steps(dt: np.ndarray) -> tuple[int, float, float]:
    """Steps [s] that go backwards: their number, the largest [s], and the median forward step."""
    back = dt < 0
    if not back.any():
        return 0, 0.0, 0.0
    T_est = float(np.median(dt[dt > 0])) if np.any(dt > 0) else 0.0
    return int(back.sum()), float(-dt.min()), T_est


def refuse_reordering(nback: int, n_steps: int, worst: float, T_est: float) -> None:
    """Refuse backward stamps that are not a small reordering (see the module docstring)."""
    if nback > MAX_BACKWARDS_FRACTION * n_steps or T_est == 0.0 \
            or worst > MAX_REORDER_SAMPLES * T_est:
        raise NorthfinderError(
            f"IMU stamps go backwards {nback} time(s), by up to {worst:.6g} s: not a small "
            "reordering (concatenated or corrupt recording?); fix the stamps")


def reorder_warning(nback: int, worst: float) -> str:
    return f"sorted {nback} out-of-order IMU stamp(s) (each by <= {worst:.3g} s)"


def drop_repeats(log: ImuLog) -> tuple[ImuLog, int]:
    """Drop IMU samples whose stamp repeats the previous one (sorted stamps; first kept)."""
    rep = np.concatenate([[False], np.diff(log.t) == 0])
    nrep = int(rep.sum())
    return (_take(log, ~rep) if nrep else log), nrep


def repeat_warning(nrep: int) -> str:
    return f"dropped {nrep} IMU sample(s) with a repeated stamp"


def clean_encoder_stamps(log: ImuLog) -> tuple[ImuLog, int | None]:
    """Sort the encoder stamps and drop repeats; None when they were already increasing."""
    if log.t_encoder is None or len(log.t_encoder) <= 1 or np.all(np.diff(log.t_encoder) > 0):
        return log, None
    order = np.argsort(log.t_encoder, kind="stable")
    te, th = log.t_encoder[order], log.theta_encoder[order]
    keep = np.concatenate([[True], np.diff(te) > 0])
    return replace(log, t_encoder=te[keep], theta_encoder=th[keep]), int((~keep).sum())


def encoder_stamp_warning(nrep: int) -> str:
    return f"sorted the encoder stamps and dropped {nrep} repeat(s)"


def rate_from_steps(dt: np.ndarray) -> float:
    """The sample rate [Hz] of increasing stamps: 1 / median step."""
    return 1.0 / float(np.median(dt))


def check_rate(rate: float, nominal_rate_hz: float | None, claimed: float | None) -> str | None:
    """Refuse a rate [Hz] more than ``RATE_TOL_REFUSE`` from the given (else claimed) one; the
    warning for more than ``RATE_TOL_WARN``, else None."""
    claimed = nominal_rate_hz if nominal_rate_hz is not None else claimed
    src = "given" if nominal_rate_hz is not None else "claimed in the metadata"
    if claimed is None:
        return None
    rel = abs(rate - claimed) / claimed
    if rel > RATE_TOL_REFUSE:
        raise NorthfinderError(f"stamps say {rate:.6g} Hz but {claimed:.6g} Hz is {src}: "
                               "fix the rate or the stamps")
    if rel > RATE_TOL_WARN:
        return (f"stamps say {rate:.6g} Hz, {claimed:.6g} Hz is {src} "
                f"({100 * rel:.2g} % apart); using the stamps")
    return None


def step_stats(dt: np.ndarray, T: float) -> tuple[int, int, int]:
    """Jittery steps (off by > 25 % of the period ``T`` [s], gaps excluded), bridged dropouts
    and the samples they miss."""
    jitter = np.abs(dt - T) > 0.25 * T
    gapmask = dt > GAP_FACTOR * T
    nj = int(np.sum(jitter & ~gapmask))
    missing = np.rint(dt / T).astype(np.int64) - 1
    small = gapmask & (missing <= MAX_BRIDGE_SAMPLES)
    return nj, int(small.sum()), int(missing[small].sum())


def jitter_warning(nj: int, n_steps: int, T: float) -> str:
    return (f"{nj} IMU steps ({100 * nj / n_steps:.2g} %) deviate by more than 25 % from "
            f"the {1e3 * T:.4g} ms period (jittery stamps)")


def bridged_warning(bridged: int, missing: int) -> str:
    return (f"bridged {bridged} short dropout(s) of <= {MAX_BRIDGE_SAMPLES} samples "
            f"({missing} samples missing; stamps kept, interval means still hold)")


def gaps_warning(gaps: list[tuple[float, float]]) -> str:
    lost = sum(b - a for a, b in gaps)
    shown = ", ".join(f"({a:.3f}, {b:.3f})" for a, b in gaps[:5])
    more = f" and {len(gaps) - 5} more" if len(gaps) > 5 else ""
    return (f"{len(gaps)} gap(s) longer than {MAX_BRIDGE_SAMPLES} samples, "
            f"{lost:.3g} s in total, at (t_start, t_end) s: {shown}{more}; "
            "use split_at_gaps to process the segments")


def is_error_free(log: ImuLog) -> bool:
    """The site says the IMU is an error-free simulation (exempt from the repeat rules;
    graph.inputs.is_error_free)."""
    return site_error_free(log.site)


def dead_axis_message(name: str, axis: int, value: float) -> str:
    return (f"{name} {_AXES[axis]} is constant ({value:.6g}) over the whole log while the "
            "other axes vary: dead or disconnected axis")


def stuck_warning(log: ImuLog, name: str, axis: int, exempt: bool) -> str | None:
    """The warning for one channel repeating a value for more than ``STUCK_S``, else None."""
    x = log.omega_ib_b[:, axis] if name == "gyro" else log.f_ib_b[:, axis]
    same = np.concatenate([[False], np.diff(x) == 0])
    if exempt or not same.any():
        return None
    s, e = _runs(same)
    dur = log.t[np.minimum(e, log.n - 1)] - log.t[s - 1]
    longest = float(dur.max())
    if longest <= STUCK_S:
        return None
    return (f"{name} {_AXES[axis]} repeats the same value for {longest:.3g} s "
            f"({int(np.sum(dur > STUCK_S))} stretch(es) > {STUCK_S:g} s): stuck channel?")


def saturation_message(name: str, axis: int, level: float, sat: int, n: int) -> str:
    return (f"{name} {_AXES[axis]} is pinned at its extreme {level:.6g} in "
            f"{sat} sample(s) ({100 * sat / n:.2g} %): saturated")


def refuse_saturation(msg: str, sat: int, n: int) -> None:
    if sat / n > MAX_BAD_FRACTION:
        raise NorthfinderError(msg + f"; more than {100 * MAX_BAD_FRACTION:g} % is refused")


def _saturation(x: np.ndarray) -> int:
    """Number of samples in runs of >= SAT_MIN_RUN exactly at max |x|, if that is an outlier."""
    a = np.abs(x)
    top = a.max()
    if top == 0:
        return 0
    pinned = a == top
    if pinned.sum() < SAT_MIN_RUN:
        return 0
    s, e = _runs(pinned)
    long = (e - s) >= SAT_MIN_RUN
    if not long.any():
        return 0
    med = np.median(x)
    mad = 1.4826 * np.median(np.abs(x - med))
    if mad == 0 or abs(top - abs(med)) < SAT_SIGMAS * mad:
        return 0
    return int(np.sum((e - s)[long]))


def _stationary_mask(log: ImuLog) -> np.ndarray:
    """IMU samples where the table is not turning (encoder rate, else raw |w|)."""
    rate = _table_rate(log)
    if rate is not None:
        return np.abs(rate) < STATIONARY_RATE
    return np.linalg.norm(log.omega_ib_b, axis=1) < STATIONARY_RATE


def _table_rate(log: ImuLog) -> np.ndarray | None:
    """The encoder's table rate [rad/s] at the IMU stamps, or None without an encoder."""
    if not log.has_encoder:
        return None
    te, th = log.t_encoder, np.unwrap(log.theta_encoder)
    rate = np.gradient(th, te) if len(te) > 2 else np.full(len(te), (th[1] - th[0]) /
                                                          max(te[1] - te[0], 1e-12))
    return np.interp(log.t, te, rate)


def _stationary_rate_ratio(log: ImuLog) -> float | None:
    """The median (by duration) over stationary stretches of ``|mean w|``, in earth rates.

    What the gyros read beyond the table: with an encoder its rate is taken off ``w_z``, so a
    table that is still speeding up (below :data:`STATIONARY_RATE`) is not read as a gyro bias.
    Without one, a stretch whose ``w_z`` drifts by more than half its mean across the stretch
    is a slow turn, not rest, and is left out. None when no stretch is long enough.
    """
    w = log.omega_ib_b.copy()
    rate = _table_rate(log)
    if rate is not None:
        w[:, 2] -= rate
    s, e = _runs(_stationary_mask(log))
    T = float(np.median(np.diff(log.t)))
    long = (e - s) * T >= MIN_STATIONARY_S
    s, e = s[long], e[long]
    if not len(s):
        return None
    # the sums of each long run in one reduceat: a reciprocating log's stationary mask
    # flickers into thousands of runs
    bounds = np.column_stack([s, e]).ravel()
    tt = log.t - log.t[0]
    cols = np.column_stack([w, tt, tt * tt, tt * w[:, 2], np.ones(len(tt))])
    sums = np.add.reduceat(np.vstack([cols, np.zeros((1, cols.shape[1]))]), bounds, axis=0)[::2]
    n = sums[:, 6]
    mean_w = sums[:, :3] / n[:, None]
    norms = np.linalg.norm(mean_w, axis=1)
    if rate is None:        # least-squares slope of w_z over each run, times its duration
        var_t = sums[:, 4] / n - (sums[:, 3] / n) ** 2
        cov = sums[:, 5] / n - (sums[:, 3] / n) * mean_w[:, 2]
        slope = np.divide(cov, var_t, out=np.zeros_like(cov), where=var_t > 0)
        still = np.abs(slope) * (e - s) * T <= 0.5 * norms
        if not still.any():
            return None
        norms, s, e = norms[still], s[still], e[still]
    order = np.argsort(norms)
    cw = np.cumsum((e - s)[order])
    return float(norms[order[int(np.searchsorted(cw, cw[-1] / 2))]] / OMEGA_IE)


def check_units(log: ImuLog, warn: list[str]) -> None:
    """Refuse g / milli-g / deg/s / degree units and a norm far from gravity (rule 6); the
    softer findings go to ``warn``."""
    fn = float(np.median(np.linalg.norm(log.f_ib_b, axis=1)))
    try:
        g = normal_gravity(log.latitude_rad, log.height_m) if "latitude_deg" in log.site else G0
    except (ValueError, TypeError, KeyError):
        g = G0
    if G_UNITS_BAND[0] <= fn <= G_UNITS_BAND[1]:
        raise NorthfinderError(f"accelerometer looks like it is in g, expected m/s^2 "
                               f"(median |f| = {fn:.4g}); multiply by {G0} m/s^2")
    if MG_UNITS_BAND[0] <= fn <= MG_UNITS_BAND[1]:
        raise NorthfinderError(f"accelerometer looks like it is in milli-g, expected m/s^2 "
                               f"(median |f| = {fn:.4g})")
    if abs(fn - g) > ACCEL_NORM_TOL * g:
        raise NorthfinderError(f"median accelerometer norm {fn:.4g} m/s^2 is not near gravity "
                               f"({g:.4f} m/s^2): wrong units, scale or a moving base")

    w = log.omega_ib_b
    p99 = float(np.percentile(np.linalg.norm(w, axis=1), 99))
    if p99 > MAX_PLAUSIBLE_RATE:
        raise NorthfinderError(f"gyro looks like deg/s, expected rad/s (99th percentile |w| = "
                               f"{p99:.4g}, implausible on a lab table in rad/s)")
    # norm of the mean over each stationary stretch, against earth rate
    ratio = _stationary_rate_ratio(log)
    if ratio is not None:
        if DEGPS_RATIO_BAND[0] <= ratio <= DEGPS_RATIO_BAND[1]:
            raise NorthfinderError(f"gyro looks like deg/s, expected rad/s: the stationary mean "
                                   f"|w| is {ratio:.3g} x earth rate (~57 x means deg/s)")
        if ratio > DEGPS_RATIO_BAND[1]:
            warn.append(f"stationary mean |w| is {ratio:.3g} x earth rate: a very large gyro bias "
                        "or wrong units; north-finding will not work")
    # gyro z against the encoder rate while turning
    if log.has_encoder and len(log.t_encoder) > 2:
        rate = _table_rate(log)
        moving = np.abs(rate) > 10 * STATIONARY_RATE
        if moving.sum() > 10:
            x, y = rate[moving], w[moving, 2]
            k = float(np.dot(x, y) / np.dot(x, x))
            if 0.5 / DEG <= k <= 2.0 / DEG:
                raise NorthfinderError(f"gyro looks like deg/s: gyro z = {k:.3g} x the encoder "
                                       "rate while turning")
            if 0.5 * DEG <= k <= 2.0 * DEG:
                raise NorthfinderError(f"encoder looks like degrees, expected rad: gyro z = "
                                       f"{k:.3g} x the encoder rate while turning")
            if -1.2 <= k <= -0.8:
                warn.append("encoder angle turns opposite to gyro z (slope "
                            f"{k:.3g}): theta must be right-handed about +z (conventions)")
            elif not 0.8 <= k <= 1.2:
                warn.append(f"gyro z is {k:.3g} x the encoder rate while turning (expected 1)")
