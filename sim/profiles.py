"""Turntable motion profiles ``theta(t)`` with exact rate ``w = dtheta/dt`` and ``alpha = dw/dt``.

A profile is a chain of pieces, each defined analytically (or by a C2 spline) on its own local
time ``tau in [0, T]``; the angle accumulates from piece to piece. Every join keeps the rate AND the
angular acceleration continuous. Rate changes use the blend::

    s(u) = u - sin(2 pi u) / (2 pi),   s'(u) = 1 - cos(2 pi u),   u = tau / T,

so ``w = w0 + (w1 - w0) s(u)`` reaches ``w1`` with zero angular acceleration at both ends, and a
rest-to-rest move by ``dtheta`` is ``theta = dtheta s(u)``. Outside ``[0, duration]`` a profile is
extended by holding its end state (angle continued at the end rate, ``alpha = 0``): a dwell stays a
dwell, and the interval ``(-dt, 0]`` of the first sample is well defined. An optional fast angular
vibration ``A sin(2 pi f t + phase)`` (``with_vibration``) is superimposed for all ``t``.

``Profile.breakpoints()`` lists the times where a derivative of ``alpha`` may jump (joins, spline
knots, the ends); the simulator splits its quadrature there so interval means stay exact.
All angles [rad], rates [rad/s], accelerations [rad/s^2], times [s].
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

TWO_PI = 2.0 * math.pi
#: tolerance of the continuity check at joins [rad/s] and [rad/s^2] (relative to 1 + |value|)
JOIN_TOL = 1e-9

__all__ = [
    "Profile", "dwell", "constant_rate", "rate_ramp", "reciprocate", "indexed", "oscillate", "custom_table",
    "with_vibration", "concat",
]


def _check_pos(name: str, v: float, *, allow_zero: bool = False) -> float:
    v = float(v)
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        cond = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {cond}, got {v!r}")
    return v


def _check_finite(name: str, v: float) -> float:
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return v


# --------------------------------------------------------------------------------------------
# pieces: local time tau in [0, T]; theta relative to the piece start (theta(0) == 0)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Rate:
    """Rate blend from ``w0`` to ``w1`` [rad/s] over ``T`` [s] (a hold when ``w0 == w1``)."""

    T: float
    w0: float
    w1: float

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        dw = self.w1 - self.w0
        if dw == 0.0:
            return self.w0 * tau, np.full_like(tau, self.w0), np.zeros_like(tau)
        u = tau / self.T
        sp = np.sin(math.pi * u)
        # S(u) = int_0^u s = u^2/2 + (cos 2 pi u - 1) / (4 pi^2)
        S = 0.5 * u * u - sp * sp / (2.0 * math.pi**2)
        s = u - np.sin(TWO_PI * u) / TWO_PI
        theta = self.w0 * tau + dw * self.T * S
        w = self.w0 + dw * s
        alpha = (dw / self.T) * 2.0 * sp * sp  # 1 - cos 2 pi u = 2 sin^2 pi u
        return theta, w, alpha

    def breakpoints(self) -> np.ndarray:
        return np.empty(0)

    def max_frequency_hz(self) -> float:
        return 0.0 if self.w1 == self.w0 else 1.0 / self.T

    def describe(self) -> str:
        if self.w0 == self.w1:
            return f"hold {math.degrees(self.w0):g} deg/s for {self.T:g} s"
        return f"ramp {math.degrees(self.w0):g}->{math.degrees(self.w1):g} deg/s in {self.T:g} s"


@dataclass(frozen=True)
class _Move:
    """Rest-to-rest move by ``dtheta`` [rad] in ``T`` [s]: ``theta = dtheta s(tau/T)``."""

    T: float
    dtheta: float

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        u = tau / self.T
        sp = np.sin(math.pi * u)
        theta = self.dtheta * (u - np.sin(TWO_PI * u) / TWO_PI)
        w = (self.dtheta / self.T) * 2.0 * sp * sp
        alpha = (self.dtheta / self.T**2) * TWO_PI * np.sin(TWO_PI * u)
        return theta, w, alpha

    def breakpoints(self) -> np.ndarray:
        return np.empty(0)

    def max_frequency_hz(self) -> float:
        return 1.0 / self.T

    def describe(self) -> str:
        return f"move {math.degrees(self.dtheta):g} deg in {self.T:g} s"


@dataclass(frozen=True)
class _Sine:
    """``theta = A (sin(W tau + phase) - sin(phase))`` for ``T`` [s]."""

    T: float
    A: float
    W: float
    phase: float = 0.0

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        arg = self.W * tau + self.phase
        s, c = np.sin(arg), np.cos(arg)
        return (self.A * (s - math.sin(self.phase)), self.A * self.W * c,
                -self.A * self.W**2 * s)

    def breakpoints(self) -> np.ndarray:
        return np.empty(0)

    def max_frequency_hz(self) -> float:
        return self.W / TWO_PI

    def describe(self) -> str:
        return (f"oscillate {math.degrees(self.A):g} deg at {self.W / TWO_PI:g} Hz "
                f"for {self.T:g} s")


@dataclass(frozen=True, eq=False)
class _Spline:
    """Natural cubic spline through ``(tau_i, theta_i)`` (C2; alpha piecewise linear)."""

    T: float
    knots: np.ndarray
    values: np.ndarray
    _cs: object = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        from scipy.interpolate import CubicSpline

        object.__setattr__(self, "_cs", CubicSpline(self.knots, self.values, bc_type="natural"))

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cs = self._cs
        return cs(tau) - self.values[0], cs(tau, 1), cs(tau, 2)  # type: ignore[operator]

    def breakpoints(self) -> np.ndarray:
        return self.knots[1:-1]

    def max_frequency_hz(self) -> float:
        return 1.0 / float(np.min(np.diff(self.knots)))

    def describe(self) -> str:
        return f"table of {len(self.knots)} points over {self.T:g} s"


_Piece = _Rate | _Move | _Sine | _Spline


def _piece_state(p: _Piece, tau: float) -> tuple[float, float, float]:
    th, w, a = p.evaluate(np.array([float(tau)]))
    return float(th[0]), float(w[0]), float(a[0])


# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Profile:
    """A table motion: pieces chained in time, optional superimposed vibration.

    Parameters
    ----------
    pieces : tuple
        Motion pieces (built by the helper functions, not by hand).
    duration_s : float
        Profile length [s]; pieces may run longer (they are cut there).
    theta0_rad : float
        Table angle at ``t = 0`` [rad].
    vibration : tuple of (amplitude_rad, freq_hz, phase_rad)
        Fast angular vibrations ``A sin(2 pi f t + phase)`` added for all ``t``.
    description : str
        Human-readable summary (stored in the log truth).
    """

    pieces: tuple
    duration_s: float
    theta0_rad: float = 0.0
    vibration: tuple = ()
    description: str = ""
    _starts: np.ndarray = field(init=False, repr=False)
    _offsets: np.ndarray = field(init=False, repr=False)
    _end: tuple = field(init=False, repr=False)
    _w_start: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        _check_pos("profile duration_s", self.duration_s)
        if not self.pieces:
            raise ValueError("a profile needs at least one piece")
        Ts = np.array([p.T for p in self.pieces], dtype=float)
        starts = np.concatenate(([0.0], np.cumsum(Ts)[:-1]))
        if starts[-1] + Ts[-1] < self.duration_s * (1 - 1e-12):
            raise ValueError(f"profile pieces last {starts[-1] + Ts[-1]:g} s, shorter than "
                             f"duration {self.duration_s:g} s")
        offsets = np.empty(len(self.pieces))
        th = float(self.theta0_rad)
        prev: tuple[float, float, float] | None = None
        for i, p in enumerate(self.pieces):
            offsets[i] = th
            if prev is not None:
                _, w0, a0 = _piece_state(p, 0.0)
                if (abs(w0 - prev[1]) > JOIN_TOL * (1 + abs(w0))
                        or abs(a0 - prev[2]) > JOIN_TOL * (1 + abs(a0))):
                    raise ValueError(
                        f"profile join at t = {starts[i]:g} s is not smooth: rate "
                        f"{prev[1]:.6g} -> {w0:.6g} rad/s, alpha {prev[2]:.6g} -> {a0:.6g} rad/s^2")
            end = _piece_state(p, p.T)
            th += end[0]
            prev = end
        for amp, f, ph in self.vibration:
            _check_finite("vibration amplitude", amp)
            _check_pos("vibration frequency", f)
            _check_finite("vibration phase", ph)
        object.__setattr__(self, "_starts", starts)
        object.__setattr__(self, "_offsets", offsets)
        object.__setattr__(self, "_w_start", _piece_state(self.pieces[0], 0.0)[1])
        th_e, w_e, _ = self._base(np.array([self.duration_s]), extrapolate=False)
        object.__setattr__(self, "_end", (float(th_e[0]), float(w_e[0])))

    # ---------------------------------------------------------------------------------------
    def _base(self, t: np.ndarray, *, extrapolate: bool = True
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        theta = np.empty_like(t)
        w = np.empty_like(t)
        alpha = np.empty_like(t)
        D = self.duration_s
        inside = (t >= 0.0) & (t <= D) if extrapolate else np.ones(t.shape, bool)
        idx = np.searchsorted(self._starts, t, side="right") - 1
        np.clip(idx, 0, len(self.pieces) - 1, out=idx)
        for i in np.unique(idx[inside]):
            m = inside & (idx == i)
            th_i, w_i, a_i = self.pieces[i].evaluate(t[m] - self._starts[i])
            theta[m] = self._offsets[i] + th_i
            w[m] = w_i
            alpha[m] = a_i
        if extrapolate:
            before = t < 0.0
            if before.any():
                theta[before] = self.theta0_rad + self._w_start * t[before]
                w[before] = self._w_start
                alpha[before] = 0.0
            after = t > D
            if after.any():
                th_e, w_e = self._end
                theta[after] = th_e + w_e * (t[after] - D)
                w[after] = w_e
                alpha[after] = 0.0
        return theta, w, alpha

    def evaluate(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Table angle, rate and angular acceleration at times ``t``.

        Parameters
        ----------
        t : array_like, any shape
            Times [s] from the profile start; values outside ``[0, duration]`` are extrapolated
            by holding the end state.

        Returns
        -------
        theta, w, alpha : ndarray, shape of ``t``
            Angle [rad], rate [rad/s], angular acceleration [rad/s^2].
        """
        t = np.asarray(t, dtype=float)
        shape = t.shape
        tf = t.reshape(-1)
        theta, w, alpha = self._base(tf)
        for amp, f, ph in self.vibration:
            W = TWO_PI * f
            arg = W * tf + ph
            s, c = np.sin(arg), np.cos(arg)
            theta = theta + amp * s
            w = w + amp * W * c
            alpha = alpha - amp * W * W * s
        return theta.reshape(shape), w.reshape(shape), alpha.reshape(shape)

    def breakpoints(self) -> np.ndarray:
        """Sorted times [s] in ``[0, duration]`` where a derivative of alpha may jump."""
        pts = [np.array([0.0, self.duration_s]), self._starts]
        for s, p in zip(self._starts, self.pieces):
            pts.append(s + p.breakpoints())
        b = np.unique(np.concatenate(pts))
        return b[(b >= 0.0) & (b <= self.duration_s)]

    def max_frequency_hz(self) -> float:
        """Highest characteristic frequency [Hz] of the motion (ramps, oscillation, vibration)."""
        f = max(p.max_frequency_hz() for p in self.pieces)
        for _, fv, _ in self.vibration:
            f = max(f, fv)
        return f

    @property
    def end_rate_radps(self) -> float:
        """Rate at ``t = duration`` [rad/s] (vibration excluded)."""
        return self._end[1]

    def __repr__(self) -> str:
        return f"Profile({self.description!r}, duration_s={self.duration_s:g})"


# --------------------------------------------------------------------------------------------
# builders
# --------------------------------------------------------------------------------------------
def dwell(duration_s: float) -> Profile:
    """Table at rest at ``theta = 0`` for ``duration_s`` [s]."""
    D = _check_pos("duration_s", duration_s)
    return Profile((_Rate(D, 0.0, 0.0),), D, description=f"dwell {D:g} s")


def constant_rate(rate_radps: float, duration_s: float, ramp_s: float = 2.0) -> Profile:
    """Spin up from rest to ``rate_radps`` in ``ramp_s`` [s], then hold until ``duration_s``."""
    D = _check_pos("duration_s", duration_s)
    w = _check_finite("rate_radps", rate_radps)
    R = _check_pos("ramp_s", ramp_s)
    pieces: list = [_Rate(R, 0.0, w)]
    if D > R:
        pieces.append(_Rate(D - R, w, w))
    return Profile(tuple(pieces), D,
                   description=f"continuous {math.degrees(w):g} deg/s, ramp {R:g} s")


def rate_ramp(from_radps: float, to_radps: float, ramp_s: float) -> Profile:
    """A smooth rate change from ``from_radps`` to ``to_radps`` in ``ramp_s`` [s] (for ``concat``)."""
    w0 = _check_finite("from_radps", from_radps)
    w1 = _check_finite("to_radps", to_radps)
    R = _check_pos("ramp_s", ramp_s)
    return Profile((_Rate(R, w0, w1),), R,
                   description=f"ramp {math.degrees(w0):g}->{math.degrees(w1):g} deg/s in {R:g} s")


def reciprocate(rate_radps: float, turns: float, duration_s: float, ramp_s: float = 2.0,
                dwell_s: float = 0.0) -> Profile:
    """``turns`` turns forward at ``rate_radps``, then back, repeated to fill ``duration_s``.

    Each leg ramps up in ``ramp_s``, holds, ramps down in ``ramp_s`` (angle exactly
    ``turns * 2 pi``), then dwells ``dwell_s``; the last cycle is cut at ``duration_s``.
    """
    D = _check_pos("duration_s", duration_s)
    w = _check_pos("rate_radps", abs(_check_finite("rate_radps", rate_radps)))
    n = _check_pos("turns", turns)
    R = _check_pos("ramp_s", ramp_s)
    Dw = _check_pos("dwell_s", dwell_s, allow_zero=True)
    hold = (n * TWO_PI - w * R) / w
    if hold < 0:
        raise ValueError(f"{n:g} turn(s) at {math.degrees(w):g} deg/s is too short for ramps of "
                         f"{R:g} s: lower ramp_s or the rate")
    sign = 1.0 if rate_radps > 0 else -1.0
    cycle: list = []
    for d in (sign, -sign):
        cycle.append(_Rate(R, 0.0, d * w))
        if hold > 0:
            cycle.append(_Rate(hold, d * w, d * w))
        cycle.append(_Rate(R, d * w, 0.0))
        if Dw > 0:
            cycle.append(_Rate(Dw, 0.0, 0.0))
    T_cycle = sum(p.T for p in cycle)
    pieces = cycle * max(1, math.ceil(D / T_cycle - 1e-12))
    return Profile(tuple(pieces), D,
                   description=(f"reciprocate {n:g} turn(s) at {math.degrees(w):g} deg/s, "
                                f"ramp {R:g} s, dwell {Dw:g} s"))


INDEX_PATTERNS = ("updown", "forward", "halfturn")


def indexed(step_rad: float, move_s: float, dwell_s: float, duration_s: float,
            pattern: str = "updown") -> Profile:
    """Indexed positions with dwells, starting with a dwell at 0.

    Patterns: ``updown`` steps ``step_rad`` up to the last position below a full turn and back
    (90 deg: 0, 90, 180, 270, 180, 90, 0, ...); ``forward`` keeps stepping in one direction;
    ``halfturn`` alternates +180 deg and -180 deg (two-position, odd half-turns; step ignored).
    Each move is rest-to-rest in ``move_s`` [s], each dwell lasts ``dwell_s`` [s].
    """
    D = _check_pos("duration_s", duration_s)
    M = _check_pos("move_s", move_s)
    Dw = _check_pos("dwell_s", dwell_s)
    if pattern not in INDEX_PATTERNS:
        raise ValueError(f"unknown index pattern {pattern!r}: use {', '.join(INDEX_PATTERNS)}")
    if pattern == "halfturn":
        steps = [math.pi, -math.pi]
    else:
        st = _check_finite("step_rad", step_rad)
        if st == 0 or abs(st) > TWO_PI:
            raise ValueError(f"step must be non-zero and at most 360 deg, got "
                             f"{math.degrees(st):g} deg")
        if pattern == "forward":
            steps = [st]
        else:
            n_up = max(1, math.ceil(TWO_PI / abs(st) - 1e-9) - 1)
            steps = [st] * n_up + [-st] * n_up
    cycle: list = []
    for s in steps:
        cycle += [_Rate(Dw, 0.0, 0.0), _Move(M, s)]
    T_cycle = sum(p.T for p in cycle)
    pieces = cycle * max(1, math.ceil(D / T_cycle - 1e-12))
    pieces.append(_Rate(Dw, 0.0, 0.0))
    step_txt = "180" if pattern == "halfturn" else f"{math.degrees(step_rad):g}"
    return Profile(tuple(pieces), D,
                   description=f"indexed {pattern} {step_txt} deg, move {M:g} s, dwell {Dw:g} s")


def oscillate(amplitude_rad: float, freq_hz: float, duration_s: float) -> Profile:
    """Sinusoidal oscillation ``theta = A sin(2 pi f t)`` (the paper's case)."""
    D = _check_pos("duration_s", duration_s)
    A = _check_finite("amplitude_rad", amplitude_rad)
    f = _check_pos("freq_hz", freq_hz)
    return Profile((_Sine(D, A, TWO_PI * f),), D,
                   description=f"oscillate {math.degrees(A):g} deg at {f:g} Hz")


def custom_table(t_s: Sequence[float] | np.ndarray, angle_rad: Sequence[float] | np.ndarray
                 ) -> Profile:
    """A user table of (time [s], angle [rad]) through a natural C2 cubic spline.

    Times must be strictly increasing; they are shifted so the table starts at ``t = 0``.
    The natural end conditions give ``alpha = 0`` at both ends, so holding the end rate outside
    the table keeps rate and acceleration continuous.
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    a = np.asarray(angle_rad, dtype=float).reshape(-1)
    if len(t) != len(a):
        raise ValueError(f"table has {len(t)} times but {len(a)} angles")
    if len(t) < 3:
        raise ValueError(f"table needs at least 3 rows, got {len(t)}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(a))):
        raise ValueError("table contains non-finite values")
    if np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0)) + 1
        raise ValueError(f"table times must be strictly increasing (row {k + 1}: {t[k]:g} s)")
    tau = t - t[0]
    T = float(tau[-1])
    return Profile((_Spline(T, tau, a),), T, theta0_rad=float(a[0]),
                   description=f"custom table of {len(t)} points over {T:g} s")


def with_vibration(profile: Profile, amplitude_rad: float, freq_hz: float,
                   phase_rad: float = 0.0) -> Profile:
    """Superimpose ``amplitude_rad sin(2 pi freq_hz t + phase_rad)`` (paper: 0.1 deg, 50 Hz)."""
    A = _check_finite("vibration amplitude_rad", amplitude_rad)
    f = _check_pos("vibration freq_hz", freq_hz)
    ph = _check_finite("vibration phase_rad", phase_rad)
    return Profile(profile.pieces, profile.duration_s, profile.theta0_rad,
                   profile.vibration + ((A, f, ph),),
                   description=(f"{profile.description} + vibration {math.degrees(A):g} deg "
                                f"at {f:g} Hz"))


class _Cut:
    """A piece cut to a shorter duration (end state is the piece's state at the cut)."""

    def __init__(self, piece: _Piece, T: float) -> None:
        self.piece, self.T = piece, T

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.piece.evaluate(tau)

    def breakpoints(self) -> np.ndarray:
        b = self.piece.breakpoints()
        return b[b < self.T]

    def max_frequency_hz(self) -> float:
        return self.piece.max_frequency_hz()

    def describe(self) -> str:
        return f"{self.piece.describe()} cut at {self.T:g} s"


def _cut_pieces(p: Profile) -> list:
    out: list = []
    t = 0.0
    for piece in p.pieces:
        if t >= p.duration_s * (1 - 1e-15):
            break
        if t + piece.T > p.duration_s:
            out.append(_Cut(piece, p.duration_s - t))
        else:
            out.append(piece)
        t += piece.T
    return out


def concat(*profiles: Profile) -> Profile:
    """Play profiles one after the other; each continues from the previous end angle.

    Every join must have the same rate and angular acceleration on both sides (ValueError
    otherwise). Vibration must be added after concatenation.
    """
    if not profiles:
        raise ValueError("concat needs at least one profile")
    pieces: list = []
    for p in profiles:
        if not isinstance(p, Profile):
            raise ValueError(f"concat takes profiles, got {type(p).__name__}")
        if p.vibration:
            raise ValueError("apply with_vibration after concat, not before")
        pieces += _cut_pieces(p)
    D = sum(p.duration_s for p in profiles)
    return Profile(tuple(pieces), D, profiles[0].theta0_rad,
                   description=" then ".join(p.description for p in profiles))
