"""The streamed log check: :func:`check_log`'s repairs and refusals on every piece of a stream.

:func:`iter_checked_log` applies the rules of :mod:`graph.io.validate` to consecutive pieces of
one log, with the state that makes them hold across piece boundaries: the last
``MAX_REORDER_SAMPLES + 1`` periods of each piece are held back and checked with the next, so
repeats, small reorderings and gaps that straddle two pieces are handled as in the whole log;
counts are summed, and the refusals that depend on a fraction of the whole log (NaN/Inf,
backward steps, saturation) or on all of it (a dead axis) are decided at the end; rate, unit and
large-reordering refusals as soon as a piece shows them (before any estimation). The time origin
moves to the first kept sample; warnings are collected once each in
:attr:`CheckedStream.warnings`. Unlike the batch, the rate is each piece's median step, gaps and
jitter use the first piece's period, and units are checked piece by piece.
"""
from __future__ import annotations

import re
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from northfinder.factors.imu_log import ImuLog, concat_logs, gap_steps
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.io import validate as v
from northfinder.graph.io.errors import LogWarning

__all__ = ["CheckedStream", "iter_checked_log"]

#: periods of each piece held back for the next one (a reordering moves a sample by <= 10)
HOLD_PERIODS = v.MAX_REORDER_SAMPLES + 1


def _cat(a: ImuLog | None, b: ImuLog) -> ImuLog:
    """``a`` then ``b`` (consecutive slices of one log)."""
    return b if a is None else concat_logs([a, b])


def _split(log: ImuLog, t_cut: float) -> tuple[ImuLog, ImuLog]:
    """(samples with t <= t_cut, the rest); encoder samples split at the same time."""
    k = int(np.searchsorted(log.t, t_cut, side="right"))
    te = th = te2 = th2 = None
    if log.t_encoder is not None:
        j = int(np.searchsorted(log.t_encoder, t_cut, side="right"))
        te, th = log.t_encoder[:j], log.theta_encoder[:j]
        te2, th2 = log.t_encoder[j:], log.theta_encoder[j:]
    head = replace(log, t=log.t[:k], omega_ib_b=log.omega_ib_b[:k], f_ib_b=log.f_ib_b[:k],
                   t_encoder=te, theta_encoder=th)
    tail = replace(log, t=log.t[k:], omega_ib_b=log.omega_ib_b[k:], f_ib_b=log.f_ib_b[k:],
                   t_encoder=te2, theta_encoder=th2)
    return head, tail


def _kind(message: str) -> str:
    """A warning with its numbers taken out (one warning of each kind is kept)."""
    return re.sub(r"[-+]?\d[\d.e+-]*", "#", message)


@dataclass
class _Tally:
    """What the check has counted so far over the stream."""

    n_in: int = 0                 #: IMU samples read
    nonfinite: int = 0
    nonfinite_enc: int = 0
    back: int = 0
    back_worst: float = 0.0
    steps: int = 0
    repeats: int = 0
    enc_repeats: int | None = None
    jitter: int = 0
    bridged: int = 0
    bridged_missing: int = 0
    rates: list[tuple[int, float]] = field(default_factory=list)   #: (steps, rate) per piece
    gaps: list[tuple[float, float]] = field(default_factory=list)
    saturated: dict[tuple[str, int], tuple[int, float]] = field(default_factory=dict)
    first: dict[tuple[str, int], float] = field(default_factory=dict)  #: first value per axis
    varies: dict[tuple[str, int], bool] = field(default_factory=dict)
    n_out: int = 0
    duration_s: float = 0.0


class CheckedStream:
    """Iterate over checked pieces; see the module docstring for the rules.

    Parameters
    ----------
    pieces : iterable of ImuLog
        Consecutive time slices of one log (same ``t0_ns``), e.g. :func:`graph.io.iter_log`.
    nominal_rate_hz : float, optional
        As in :func:`check_log`.

    Attributes
    ----------
    warnings : list of str
        Complete once the iteration has ended: the reader's LogWarnings, then the check's, in
        :func:`check_log`'s order.
    rate_hz : float
        Median rate [Hz] over the pieces (weighted by their steps).
    gaps : list of (float, float)
        Dropouts longer than ``MAX_BRIDGE_SAMPLES`` [s, rebased time].

    Raises
    ------
    NorthfinderError
        During iteration, with :func:`check_log`'s one-line messages.
    """

    def __init__(self, pieces: Iterable[ImuLog], *, nominal_rate_hz: float | None = None) -> None:
        v._check_rate_arg(nominal_rate_hz)
        self._pieces = iter(pieces)
        self._nominal = nominal_rate_hz
        self.warnings: list[str] = []
        self._read_warnings: list[str] = []
        self._other: dict[str, str] = {}        # kind -> first message (stuck, units ...)
        self.rate_hz = 0.0
        self.gaps: list[tuple[float, float]] = []
        self._tally = _Tally()
        self._held: ImuLog | None = None
        self._last_t: float | None = None       # last emitted stamp (original time)
        self._raw_last: float | None = None     # last stamp read, in stream order
        self._last_te: float | None = None
        self._origin: float | None = None       # original t of the first kept sample
        self._T: float = 0.0                    # period [s] of the first piece
        self._error_free = False                # the site says: error-free simulation

    def _next_raw(self) -> ImuLog | None:
        """The next piece; the reader's LogWarnings are collected, not printed."""
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", LogWarning)
            piece = next(self._pieces, None)
        for w in caught:
            if issubclass(w.category, LogWarning):
                self._read_warnings.append(str(w.message))
            else:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        return piece

    def __iter__(self) -> Iterator[ImuLog]:
        while True:
            raw = self._next_raw()
            if raw is not None:
                window = self._take_in(raw)
                # hold back the tail (everything while no period is known yet)
                t_cut = float(window.t[-1]) - HOLD_PERIODS * self._T \
                    if window.n and self._T > 0 else -np.inf
                out, self._held = _split(window, t_cut)
            elif self._held is not None:
                out, self._held = self._held, None
            else:
                break
            if out.n:
                yield self._emit(out)
        self._finish()

    # -- per piece -----------------------------------------------------------------------------
    def _take_in(self, raw: ImuLog) -> ImuLog:
        """Drop NaN/Inf, join the held tail, sort a small reordering, drop repeats."""
        ta = self._tally
        ta.n_in += raw.n
        log, nbad, nbad_enc = v.drop_nonfinite(raw)
        ta.nonfinite += nbad
        ta.nonfinite_enc += nbad_enc
        if not log.n:
            return _cat(self._held, log)
        # steps in stream order, as the batch sees them (the previous piece's last sample first)
        t = log.t if self._raw_last is None else np.concatenate([[self._raw_last], log.t])
        self._raw_last = float(log.t[-1])
        dt = np.diff(t)
        if self._T == 0.0 and np.any(dt > 0):
            self._T = float(np.median(dt[dt > 0]))
        ta.steps += len(dt)
        window = _cat(self._held, log)
        nback = int(np.sum(dt < 0))
        if nback:
            worst = float(-dt.min())
            ta.back += nback
            ta.back_worst = max(ta.back_worst, worst)
            self._refuse_large_reordering(worst)  # the fraction is decided at the end
            window = v._take(window, np.argsort(window.t, kind="stable"))
        window, nrep = v.drop_repeats(window)
        ta.repeats += nrep
        if self._last_t is not None:
            late = window.t <= self._last_t            # at or before an emitted stamp
            if np.any(window.t < self._last_t):
                self._refuse_large_reordering(float(self._last_t - window.t.min()), force=True)
            if late.any():
                ta.repeats += int(late.sum())
                window = v._take(window, ~late)
        return self._clean_encoder(window)

    def _refuse_large_reordering(self, worst: float, force: bool = False) -> None:
        """Refuse a backward step too large to be sorted (``force``: one past the held tail)."""
        ta = self._tally
        if force or self._T == 0.0 or worst > v.MAX_REORDER_SAMPLES * self._T:
            v.refuse_reordering(ta.back, 0, max(worst, ta.back_worst), self._T)

    def _clean_encoder(self, window: ImuLog) -> ImuLog:
        window, nenc = v.clean_encoder_stamps(window)
        if nenc is not None:
            self._tally.enc_repeats = (self._tally.enc_repeats or 0) + nenc
        if window.t_encoder is not None and self._last_te is not None:
            keep = window.t_encoder > self._last_te
            if not keep.all():
                self._tally.enc_repeats = (self._tally.enc_repeats or 0) + int((~keep).sum())
                window = replace(window, t_encoder=window.t_encoder[keep],
                                 theta_encoder=window.theta_encoder[keep])
        return window

    def _emit(self, out: ImuLog) -> ImuLog:
        """Check one piece that will not change any more and hand it out, rebased."""
        ta = self._tally
        t = out.t if self._last_t is None else np.concatenate([[self._last_t], out.t])
        dt = np.diff(t)
        if len(dt):
            rate = v.rate_from_steps(dt)
            msg = v.check_rate(rate, self._nominal, v.claimed_rate_hz(out))
            if msg:
                self._other.setdefault(_kind(msg), msg)
            ta.rates.append((len(dt), rate))
            nj, bridged, missing = v.step_stats(dt, self._T)
            ta.jitter, ta.bridged = ta.jitter + nj, ta.bridged + bridged
            ta.bridged_missing += missing
            big = np.nonzero(gap_steps(dt, self._T))[0]
            ta.gaps += [(float(t[k]), float(t[k + 1])) for k in big]
        if self._origin is None:
            self._origin = float(out.t[0])
        self._last_t = float(out.t[-1])
        if out.t_encoder is not None and len(out.t_encoder):
            self._last_te = float(out.t_encoder[-1])
        ta.duration_s = self._last_t - self._origin
        self._check_channels(out)
        if out.n >= 2:
            found: list[str] = []
            v.check_units(out, found)
            for m in found:
                self._other.setdefault(_kind(m), m)
        ta.n_out += out.n
        s = self._origin
        te = None if out.t_encoder is None else out.t_encoder - s
        return replace(out, t=out.t - s, t_encoder=te, t0_ns=int(out.t0_ns + round(s * 1e9)))

    def _check_channels(self, log: ImuLog) -> None:
        """Rule 5 on one piece: stuck (warn), saturated (counted), constant (tracked)."""
        ta = self._tally
        self._error_free = v.is_error_free(log)
        for name, arr in (("gyro", log.omega_ib_b), ("accelerometer", log.f_ib_b)):
            exempt = self._error_free or bool(np.all(arr == arr[0]))   # a constant triad
            for i in range(3):
                key = (name, i)
                x = arr[:, i]
                ta.first.setdefault(key, float(x[0]))
                ta.varies[key] = ta.varies.get(key, False) or bool(np.any(x != ta.first[key]))
                msg = v.stuck_warning(log, name, i, exempt)
                if msg:
                    self._other.setdefault(_kind(msg), msg)
                sat = v._saturation(x)
                if sat:
                    n0, level = ta.saturated.get(key, (0, 0.0))
                    ta.saturated[key] = (n0 + sat, max(level, float(np.max(np.abs(x)))))

    # -- end of the stream ---------------------------------------------------------------------
    def _finish(self) -> None:
        """The whole-log refusals and the warnings, in check_log's order."""
        ta = self._tally
        if ta.n_in < 2:
            raise NorthfinderError(f"log has {ta.n_in} IMU sample(s); at least 2 are needed")
        v.refuse_nonfinite(ta.nonfinite, ta.n_in)
        if ta.back:
            v.refuse_reordering(ta.back, ta.steps, ta.back_worst, self._T)
        if ta.n_out < 2:
            raise NorthfinderError("fewer than 2 usable IMU samples after cleaning")
        self._refuse_channels()
        w = list(self._read_warnings)
        if ta.nonfinite:
            w.append(v.nonfinite_warning(ta.nonfinite, ta.n_in))
        if ta.nonfinite_enc:
            w.append(v.encoder_nonfinite_warning(ta.nonfinite_enc))
        if ta.back:
            w.append(v.reorder_warning(ta.back, ta.back_worst))
        if ta.repeats:
            w.append(v.repeat_warning(ta.repeats))
        if ta.enc_repeats is not None:
            w.append(v.encoder_stamp_warning(ta.enc_repeats))
        steps = sum(k for k, _ in ta.rates)
        rates = sorted(ta.rates, key=lambda kr: kr[1])
        cum = np.cumsum([k for k, _ in rates])
        self.rate_hz = rates[int(np.searchsorted(cum, steps / 2))][1] if rates else 0.0
        if ta.jitter > 0.01 * steps:
            w.append(v.jitter_warning(ta.jitter, steps, self._T))
        if ta.bridged:
            w.append(v.bridged_warning(ta.bridged, ta.bridged_missing))
        s = self._origin or 0.0
        self.gaps = [(a - s, b - s) for a, b in ta.gaps]
        if self.gaps:
            w.append(v.gaps_warning(self.gaps))
        w += list(self._other.values())
        self.warnings = w

    def _refuse_channels(self) -> None:
        ta = self._tally
        for name in ("gyro", "accelerometer"):
            keys = [(name, i) for i in range(3)]
            const = [not ta.varies.get(k, False) for k in keys]
            for i, k in enumerate(keys):
                if const[i] and not all(const) and ta.duration_s > v.STUCK_S \
                        and not self._error_free:
                    raise NorthfinderError(v.dead_axis_message(name, i, ta.first[k]))
                if k in ta.saturated:
                    sat, level = ta.saturated[k]
                    msg = v.saturation_message(name, i, level, sat, ta.n_out)
                    v.refuse_saturation(msg, sat, ta.n_out)
                    self._other.setdefault(_kind(msg), msg)


def iter_checked_log(pieces: Iterable[ImuLog], *,
                     nominal_rate_hz: float | None = None) -> CheckedStream:
    """Checked pieces of a streamed log; :attr:`CheckedStream.warnings` once it is exhausted.

    Examples
    --------
    >>> stream = iter_checked_log(iter_log("run.mcap"))       # doctest: +SKIP
    >>> for piece in stream: ...                               # doctest: +SKIP
    >>> print(stream.warnings)                                 # doctest: +SKIP
    """
    return CheckedStream(pieces, nominal_rate_hz=nominal_rate_hz)
