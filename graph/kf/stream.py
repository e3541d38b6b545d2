"""The KF's inputs from a streamed log with bounded per-sample memory.

The log's pieces (consecutive time slices, e.g. ``graph.io.iter_checked_log``) are cut into
chunks of whole KF intervals; each chunk's interval means, arm regressor (with enough samples on
both sides for the zero-phase derivative), body increments and interval integrals are computed
as on the whole log (the same formulas; sums differ by round-off) and handed out as
:class:`Chunk` s (about 45 numbers per KF interval) for the filter to consume; the caller
decides whether to keep them (one read, 13 MB per hour at 10 Hz) or to read the log again.
The stream itself keeps only bounded summaries: the coarse attitude from the first ``coarse_s``
seconds, the turntable motion, the counts of the distinct interval lengths (for their exact
median), and the table angle at the requested interval ends.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from northfinder.factors.imu_log import ImuLog, gap_steps
from northfinder.graph.coarse import increments_alignment
from northfinder.graph.kf.arms import ArmSpec, angular_acceleration, arm_regressor
from northfinder.graph.kf.mechanisation import (
    BodyIncrements,
    IntervalIntegrals,
    body_increments,
    interval_integrals,
    interval_means,
)
from northfinder.graph.threads import Background
from northfinder.graph.verdict import RATE_VARIATION, TURN_RANGE_RAD, Motion

#: samples kept on both sides of a chunk beyond the derivative window
EDGE_PAD = 3
#: KF intervals per chunk (a chunk's per-sample arrays are the only ones held)
CHUNK_INTERVALS = 600

@dataclass(frozen=True)
class Chunk:
    """Integrals of consecutive KF intervals ``j0 .. j0 + len(ii.T) - 1``.

    Attributes
    ----------
    j0 : int
        Global index of the first interval.
    ii : IntervalIntegrals
        Their integrals (``k_start``/``k_end`` are global sample indices).
    t_end : ndarray, shape (J_chunk,)
        Interval end times [s] from the first sample.
    """

    j0: int
    ii: IntervalIntegrals
    t_end: np.ndarray


class _Buffer:
    """IMU samples from global index ``off`` on (stamps from the first sample)."""

    def __init__(self) -> None:
        self.t = np.zeros(0)
        self.w = np.zeros((0, 3))
        self.f = np.zeros((0, 3))
        self.off = 0
        self.t0: float | None = None

    def append(self, piece: ImuLog) -> None:
        if self.t0 is None:
            self.t0 = float(piece.t[0])
        self.t = np.concatenate([self.t, np.asarray(piece.t, float) - self.t0])
        self.w = np.concatenate([self.w, piece.omega_ib_b])
        self.f = np.concatenate([self.f, piece.f_ib_b])

    @property
    def end(self) -> int:
        """Global index one past the last buffered sample."""
        return self.off + len(self.t)

    def drop_before(self, k: int) -> None:
        """Forget the samples before global index ``k``."""
        i = max(0, k - self.off)
        self.t, self.w, self.f = self.t[i:], self.w[i:], self.f[i:]
        self.off += i


class _MotionSummary:
    """Running version of ``Motion.of`` (range of the z-gyro angle, spread of its rate^2)."""

    def __init__(self) -> None:
        self.angle, self.lo, self.hi = 0.0, math.inf, -math.inf
        self.n, self.s1, self.s2 = 0, 0.0, 0.0
        self.t_last: float | None = None

    def add(self, t: np.ndarray, wz: np.ndarray) -> None:
        dt = np.diff(t, prepend=t[0] if self.t_last is None else self.t_last)
        ang = self.angle + np.cumsum(wz * dt)
        self.angle, self.t_last = float(ang[-1]), float(t[-1])
        self.lo, self.hi = min(self.lo, float(ang.min())), max(self.hi, float(ang.max()))
        w2 = wz ** 2
        self.n, self.s1, self.s2 = self.n + len(w2), self.s1 + float(w2.sum()), \
            self.s2 + float((w2 ** 2).sum())

    def motion(self) -> Motion:
        turns = (self.hi - self.lo) > TURN_RANGE_RAD if self.n else False
        mean = self.s1 / max(self.n, 1)
        std = math.sqrt(max(self.s2 / max(self.n, 1) - mean ** 2, 0.0))
        return Motion(bool(turns), bool(turns and std > RATE_VARIATION * max(mean, 1e-12)))


class _DistinctCounts:
    """The distinct values of a stream and their counts: ``np.median`` of the whole stream,
    exactly, in memory that grows with the distinct values only (the KF interval lengths of a
    regularly stamped log take a few dozen values, one more set per doubling of the time)."""

    def __init__(self) -> None:
        self.values = np.zeros(0)
        self.counts = np.zeros(0, np.int64)

    def add(self, x: np.ndarray) -> None:
        v, inv = np.unique(np.concatenate([self.values, x]), return_inverse=True)
        c = np.zeros(len(v), np.int64)
        np.add.at(c, inv, np.concatenate([self.counts, np.ones(len(x), np.int64)]))
        self.values, self.counts = v, c

    def median(self) -> float:
        """``np.median`` of every value added (ValueError if none)."""
        n = int(self.counts.sum())
        if not n:
            raise ValueError("no values")
        cum = np.cumsum(self.counts)
        lo = self.values[np.searchsorted(cum, (n - 1) // 2, "right")]
        hi = self.values[np.searchsorted(cum, n // 2, "right")]
        return float(np.mean(np.array([lo, hi])))


class _EncoderTrack:
    """The unwrapped table angle at requested times, from the encoder samples seen so far."""

    def __init__(self) -> None:
        self.te = np.zeros(0)
        self.th = np.zeros(0)
        self.pending: list[np.ndarray] = []
        self.out: list[np.ndarray] = []

    def append(self, te: np.ndarray, th: np.ndarray) -> None:
        if len(te) == 0:
            return
        prev = self.th[-1:] if len(self.th) else np.zeros(0)
        uw = np.unwrap(np.concatenate([prev, th]))[len(prev):]
        self.te, self.th = np.concatenate([self.te, te]), np.concatenate([self.th, uw])

    def request(self, t: np.ndarray, final: bool = False) -> None:
        """Queue times [s]; resolve every queued time the samples so far bracket (all when
        ``final``)."""
        self.pending.append(np.asarray(t, float))
        q = np.concatenate(self.pending)
        if not len(self.te):
            if final:
                raise ValueError("encoder channel has no samples")
            return
        n_ok = len(q) if final else int(np.searchsorted(q, self.te[-1], "right"))
        if n_ok:
            tq = q[:n_ok]
            theta = np.interp(tq, self.te, self.th)
            theta[(tq < self.te[0] - 1.0) | (tq > self.te[-1] + 1.0)] = np.nan   # not covered
            self.out.append(theta)
            keep = max(int(np.searchsorted(self.te, tq[-1], "left")) - 1, 0)
            self.te, self.th = self.te[keep:], self.th[keep:]
        self.pending = [q[n_ok:]]

    def forget_before(self, t: float) -> None:
        """Drop the samples no request at or after ``t`` [s] (nor a queued one) needs."""
        q = np.concatenate(self.pending) if self.pending else np.zeros(0)
        t_cut = min(t, float(q.min())) if len(q) else t
        keep = max(int(np.searchsorted(self.te, t_cut, "left")) - 1, 0)
        self.te, self.th = self.te[keep:], self.th[keep:]

    def values(self) -> np.ndarray:
        return np.concatenate(self.out) if self.out else np.zeros(0)


class IntervalStream:
    """Cut a log's pieces into :class:`Chunk` s of integrated KF intervals (:meth:`chunks`);
    after the last chunk, the whole log's summary (coarse attitude, motion, gaps, intervals,
    the table angle at the requested interval ends).

    Parameters
    ----------
    spec : ArmSpec
        Arms and scale factor to compensate.
    augment : bool
        Integrate the arm regressor (arms as filter states).
    step : int
        IMU samples per KF interval.
    coarse_s : float
        Coarse-alignment window [s].
    domega_window_s : float
        Zero-phase derivative window [s].
    rate_hz : float
        IMU rate [Hz] (sets the derivative's sample window).
    w_ie, g : ndarray, shape (3,)
        Earth rate [rad/s] and gravity [m/s^2] in n.
    use_encoder : bool
        Track the table angle.
    theta_every : int or None
        Table angle wanted at the end of every interval ``j`` with ``(j + 1) % theta_every
        == 0`` and at the last one (None: the last one only); memory grows with these only.
    """

    def __init__(self, spec: ArmSpec, augment: bool, step: int, coarse_s: float,
                 domega_window_s: float, rate_hz: float, w_ie: np.ndarray, g: np.ndarray,
                 use_encoder: bool, theta_every: int | None = None) -> None:
        self.spec, self.augment, self.step = spec, augment, step
        self.coarse_s, self.dw_s = coarse_s, domega_window_s
        self.w_ie, self.g = w_ie, g
        self.period_s, self.gaps = 1.0 / rate_hz, 0
        self.pad = max(5, int(round(domega_window_s * rate_hz)) | 1) + EDGE_PAD
        #: the first chunk waits for this much data [s] (it holds the coarse window)
        self.first_chunk_s = coarse_s + 1.0 + 2.0 * step / max(rate_hz, 1e-9)
        self.buf = _Buffer()
        self.motion = _MotionSummary()
        self.enc = _EncoderTrack() if use_encoder else None
        self.theta_every = theta_every
        self.theta_j: list[np.ndarray] = []
        self.j_done = 0
        self.last_j, self.last_t = -1, math.nan
        self.T_counts = _DistinctCounts()
        self.C_coarse: np.ndarray | None = None
        self.interval_mean = True
        self.site: dict = {}

    def chunks(self, pieces: Iterable[ImuLog]) -> Iterator[Chunk]:
        """Consume every piece, yielding the intervals as they are integrated.

        After the first chunk (which fixes the coarse start and the chunk sizes), each chunk's
        integrals are computed on a thread (graph.threads.Background: numpy on thousands of
        samples) while the next pieces are read; the chunks come out in order, the same."""
        it: Iterator[ImuLog] = iter(pieces)
        pending: _Pending | None = None
        for piece in it:
            if not piece.n:
                continue
            self._add_piece(piece)
            if self.C_coarse is None and self.buf.t[-1] < self.first_chunk_s:
                continue
            for job in self._process(final=False):
                done, pending = self._advance(pending, job)
                if done is not None:
                    yield done
        if self.buf.t0 is None:
            raise ValueError("log has no IMU samples")
        for job in self._process(final=True):
            done, pending = self._advance(pending, job)
            if done is not None:
                yield done
        if pending is not None:
            yield self._finish(pending[0], pending[1], pending[2].result())
        if self.last_j < 0:
            raise ValueError(f"log too short: {self.buf.end} samples give no KF interval "
                             f"of {self.step} samples")
        if self.enc is not None:
            if self.theta_every is None or (self.last_j + 1) % self.theta_every:
                self._request_theta(np.array([self.last_j]), np.array([self.last_t]))
            self.enc.request(np.zeros(0), final=True)

    @property
    def intervals(self) -> int:
        """KF intervals integrated so far."""
        return self.last_j + 1

    @property
    def samples(self) -> int:
        """IMU samples seen so far."""
        return self.buf.end

    def kf_interval_s(self) -> float:
        """The nominal KF interval [s]: the median length of the intervals so far."""
        return self.T_counts.median()

    def theta_at(self, j: np.ndarray) -> np.ndarray:
        """The unwrapped table angle [rad] at the end of requested intervals ``j`` (NaN more
        than 1 s from any encoder sample), after the last chunk."""
        assert self.enc is not None, "no encoder"
        js = np.concatenate(self.theta_j) if self.theta_j else np.zeros(0, int)
        i = np.searchsorted(js, j)
        assert np.all(i < len(js)) and np.all(js[np.minimum(i, len(js) - 1)] == j), \
            "table angle not requested there"
        return self.enc.values()[i]

    def _add_piece(self, piece: ImuLog) -> None:
        if self.buf.t0 is None:
            self.interval_mean, self.site = piece.interval_mean, dict(piece.site)
        t_prev = self.buf.t[-1:] + (self.buf.t0 or 0.0)
        steps = np.diff(np.concatenate([t_prev, np.asarray(piece.t, float)]))
        self.gaps += int(np.sum(gap_steps(steps, self.period_s)))
        self.buf.append(piece)
        self.motion.add(np.asarray(piece.t, float) - self.buf.t0, piece.omega_ib_b[:, 2])
        if self.enc is not None and piece.t_encoder is not None:
            self.enc.append(np.asarray(piece.t_encoder, float) - self.buf.t0,
                            np.asarray(piece.theta_encoder, float))

    def _advance(self, pending: _Pending | None, job: tuple[int, _Inputs]
                 ) -> tuple[Chunk | None, _Pending | None]:
        """Start ``job``'s integrals and finish the pending chunk (None: nothing finished);
        the first chunk is integrated and finished at once."""
        j0, inp = job
        if self.C_coarse is None:
            assert pending is None
            return self._finish(j0, inp, self._compute(inp)), None
        nxt = (j0, inp, Background(self._compute, inp))
        if pending is None:
            return None, nxt
        return self._finish(pending[0], pending[1], pending[2].result()), nxt

    def _process(self, final: bool) -> Iterator[tuple[int, _Inputs]]:
        """The inputs of every complete KF interval whose samples (and margins) are buffered,
        chunk by chunk (:meth:`_inputs`)."""
        step, buf = self.step, self.buf
        j_all = (buf.end - 1) // step                      # complete intervals so far
        j_ready = j_all if final else max((buf.end - 1 - self.pad) // step, 0)
        # the first chunk holds the coarse window, the others CHUNK_INTERVALS (bounded memory
        # even for a whole log given as one piece)
        first = max(CHUNK_INTERVALS, math.ceil(self.first_chunk_s / (self.period_s * step)))
        while self.j_done < j_ready:
            j1 = min(self.j_done + (first if self.C_coarse is None else CHUNK_INTERVALS),
                     j_ready)
            yield self.j_done, self._inputs(self.j_done, j1, final and j1 == j_all)
            self.j_done = j1
        buf.drop_before(self.j_done * step - 1 - self.pad)

    def _request_theta(self, j: np.ndarray, t: np.ndarray) -> None:
        assert self.enc is not None
        if len(j):
            self.theta_j.append(j)
            self.enc.request(t)

    def _inputs(self, j0: int, j1: int, at_end: bool) -> _Inputs:
        """The samples intervals ``j0 .. j1 - 1`` need (global sample indices ``j0 * step``
        ..; the buffer's arrays are replaced, never written, so views stay valid)."""
        step, buf = self.step, self.buf
        ks, ke = j0 * step, j1 * step
        a = max(0, ks - 1 - self.pad)
        b = buf.end if at_end else min(buf.end, ke + 1 + self.pad)
        la, lb = a - buf.off, b - buf.off
        first = 0 if ks == 0 else 1                 # the sample before the interval start
        s0, s1 = ks - first - a, (lb - la) if at_end else ke + 1 - a
        return _Inputs(buf.t[la:lb], buf.w[la:lb], buf.f[la:lb], first, s0, s1, ks - first)

    def _compute(self, inp: _Inputs) -> tuple[BodyIncrements, IntervalIntegrals]:
        """The body increments and interval integrals of one chunk's samples (numpy only)."""
        spec, t, (s0, s1) = self.spec, inp.t, (inp.s0, inp.s1)
        omega = interval_means(t, inp.w, self.interval_mean).copy()
        f = interval_means(t, inp.f, self.interval_mean).copy()
        if spec.gyro_z_scale != 0.0:
            omega[:, 2] /= 1.0 + spec.gyro_z_scale
        A = None
        if self.augment or not spec.is_zero:
            A = arm_regressor(omega, angular_acceleration(t, omega, self.dw_s))
            if not spec.is_zero:
                f = f - np.einsum("kij,j->ki", A, spec.p_m)
        inc = body_increments(t[s0:s1], omega[s0:s1], f[s0:s1])
        ii = interval_integrals(inc, self.step, None if not self.augment or A is None
                                else A[s0:s1], first=inp.first)
        return inc, ii

    def _finish(self, j0: int, inp: _Inputs, res: tuple[BodyIncrements, IntervalIntegrals]
                ) -> Chunk:
        """The chunk of intervals ``j0 ..`` from its integrals, with the stream's bookkeeping
        (coarse start, interval lengths, encoder requests), in chunk order."""
        inc, ii = res
        if self.C_coarse is None:
            self.C_coarse = increments_alignment(inc.t, inc.u, self.w_ie, self.g, self.coarse_s)
        off = inp.off
        t_end = inc.t[ii.k_end]
        js = np.arange(j0, j0 + len(t_end))
        self.T_counts.add(ii.T)
        self.last_j, self.last_t = int(js[-1]), float(t_end[-1])
        if self.enc is not None:
            if self.theta_every is not None:
                want = (js + 1) % self.theta_every == 0
                self._request_theta(js[want], t_end[want])
            self.enc.forget_before(self.last_t)
        return Chunk(j0, IntervalIntegrals(ii.k_start + off, ii.k_end + off, ii.T, ii.U, ii.W,
                                           ii.M, ii.Q, ii.C_end, ii.N), t_end)


@dataclass(frozen=True)
class _Inputs:
    """One chunk's buffered samples (views) and where its intervals start in them."""

    t: np.ndarray
    w: np.ndarray
    f: np.ndarray
    first: int     #: 1 when the sample before the first interval is included
    s0: int        #: first sample of the integration in ``t``
    s1: int        #: end of it
    off: int       #: global index of ``t[s0]``


#: a chunk whose integrals are being computed: its first interval, inputs and the job
_Pending = tuple[int, _Inputs, Background]

__all__ = ["CHUNK_INTERVALS", "Chunk", "IntervalStream"]
