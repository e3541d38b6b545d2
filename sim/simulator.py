"""Truth IMU readings of a rotating north-finder from rigid-body motion in the earth frame.

For accelerometer ``a`` with proof mass at ``rho_a_b`` the position in ECEF is::

    R_e(t) = R_O_e + C_et C_tb(t) rho_a_b,          C_et = C_en C_nt (constant, site fixed),

so its velocity and acceleration relative to the earth are ``v_e = C_et (dC_tb/dt) rho`` and
``a_e = C_et (d^2C_tb/dt^2) rho``, from the analytic ``theta, w, alpha`` by the chain rule through
``C_tb = Rx(a) Ry(b) Rz(theta)`` (wobble ``a = eps cos(theta + phi)``, ``b = eps sin(theta + phi)``).
With an :class:`sim.installation.Installation` the chain grows to
``C_et(t) C_tb(t) = C_et0 Rx(dx(t)) Ry(dy(t)) Rx(a) Ry(b) Rz(theta) C_rb`` (base tilt drift, the
same rule once more per factor; the mount ``C_rb`` is constant, so ``rho`` is rotated once into the
rotor frame and the outputs back into the case frame). The specific force is::

    f_e = a_e + 2 omega_ie_e x v_e - g_e(R_e),      f_a = e_a . (C_be f_e),

with ``g_e`` the WGS-84 normal gravity of the site (optionally plus the point-mass gradient at the
proof mass). Gyro: ``omega_ib_b = C_bt omega_ie_t + omega_tb_b``, ``[omega_tb_b]x = C_tb^T dC_tb/dt``.
No arm formula of an estimator is used.

A sample stamped ``t_k = k / rate`` (``k = 0 .. N-1``, ``N = floor(duration * rate) + 1``) holds the
MEAN over ``(t_{k-1}, t_k]`` by Gauss-Legendre quadrature (composite when the motion is fast,
split at profile breakpoints), or the instantaneous value with ``instantaneous=True``; then the
sensor errors, in this order: :mod:`sim.sensor_errors`'s deterministic terms (from the true
means) and :mod:`sim.imu_model`'s z scale and biases; white noise and bias random walks; the bias
instability, warm-up and dither residual; the quantisation of the increments. The encoder reads the rotor angle with the
installation's harmonics and latency, then its noise and quantisation. Random numbers come in fixed blocks of samples, each from
its own ``SeedSequence(seed, spawn_key=(stream, block))``, so results do not depend on the chunk
size and chunk ``i`` needs only the random-walk state of the chunks before it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from northfinder.factors.earth import C_en, OMEGA_IE, ecef_position, g_n, normal_gravity, omega_ie_n
from northfinder.factors.imu_log import ImuLog

from northfinder.sim.bias_instability import GaussMarkovStream, fit_flat_floor, take_blocks
from northfinder.sim.quantisation import IncrementQuantiser
from northfinder.sim.scenario import EncoderModel, Scenario
from northfinder.sim.sensor_errors import accel_error, dither_means, gyro_error, warmup_means

#: samples per random-number block (the unit of reproducibility)
NOISE_BLOCK: int = 1 << 15
#: noise stream ids (spawn keys)
_GYRO_WHITE, _ACCEL_WHITE, _GYRO_RW, _ACCEL_RW, _ENCODER = 1, 2, 3, 4, 5
_GYRO_BIAS_INSTABILITY, _ACCEL_BIAS_INSTABILITY = 6, 7
_AXES = np.arange(3)
#: sub-intervals per sample are chosen so that ``f_max * dt / m <= MAX_CYCLES_PER_SUB``
MAX_CYCLES_PER_SUB: float = 0.25
MAX_SUBINTERVALS: int = 64

Vec = tuple[np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class Chunk:
    """A run of consecutive samples.

    Attributes
    ----------
    t : ndarray, shape (n,)
        IMU stamps [s] from the first sample.
    omega_ib_b : ndarray, shape (n, 3)
        Gyro readings [rad/s].
    f_ib_b : ndarray, shape (n, 3)
        Accelerometer readings [m/s^2].
    t_encoder, theta_encoder : ndarray, shape (m,), or None
        Encoder stamps [s] and angles [rad]; None without an encoder.
    k0 : int
        Index of the first sample.
    """

    t: np.ndarray
    omega_ib_b: np.ndarray
    f_ib_b: np.ndarray
    t_encoder: np.ndarray | None
    theta_encoder: np.ndarray | None
    k0: int = 0


# --------------------------------------------------------------------------------------------
# component-wise vector helpers (element-wise numpy only: bit-identical for any array length)
# --------------------------------------------------------------------------------------------
def _cmv(C: np.ndarray, v: Vec) -> Vec:
    """Constant 3x3 matrix times a vector field given by components."""
    return tuple(C[i, 0] * v[0] + C[i, 1] * v[1] + C[i, 2] * v[2] for i in range(3))  # type: ignore


def _cross_const(a: np.ndarray, v: Vec) -> Vec:
    """Constant vector ``a`` (3,) cross a vector field."""
    return (a[1] * v[2] - a[2] * v[1], a[2] * v[0] - a[0] * v[2], a[0] * v[1] - a[1] * v[0])


def _rz(c: np.ndarray, s: np.ndarray, v: Vec) -> Vec:
    return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])


def _rzT(c: np.ndarray, s: np.ndarray, v: Vec) -> Vec:
    return (c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2])


def _ry(c: np.ndarray, s: np.ndarray, v: Vec) -> Vec:
    return (c * v[0] + s * v[2], v[1], -s * v[0] + c * v[2])


def _ryT(c: np.ndarray, s: np.ndarray, v: Vec) -> Vec:
    return (c * v[0] - s * v[2], v[1], s * v[0] + c * v[2])


def _rx(c: np.ndarray, s: np.ndarray, v: Vec) -> Vec:
    return (v[0], c * v[1] - s * v[2], s * v[1] + c * v[2])


def _rxT(c: np.ndarray, s: np.ndarray, v: Vec) -> Vec:
    return (v[0], c * v[1] + s * v[2], -s * v[1] + c * v[2])


def _gx(v: Vec) -> Vec:  # e_x x v
    return (np.zeros_like(v[1]), -v[2], v[1])


def _gy(v: Vec) -> Vec:  # e_y x v
    return (v[2], np.zeros_like(v[0]), -v[0])


def _gz(v: Vec) -> Vec:  # e_z x v
    return (-v[1], v[0], np.zeros_like(v[0]))


def _lin(*terms: tuple[np.ndarray | float, Vec]) -> Vec:
    """Sum of scalar-field times vector-field terms."""
    out = [0.0, 0.0, 0.0]
    for k, v in terms:
        for i in range(3):
            out[i] = out[i] + k * v[i]
    return tuple(out)  # type: ignore[return-value]


def _level(rot, gen, c: np.ndarray, s: np.ndarray, d1: np.ndarray, d2: np.ndarray,
           q: Vec, qd: Vec, qdd: Vec) -> tuple[Vec, Vec, Vec]:
    """Position, velocity, acceleration after one more rotation ``R(angle)`` of the chain.

    ``rot`` applies ``R`` (cos ``c``, sin ``s``), ``gen`` its generator ``e x``; ``d1``, ``d2``
    are the angle's first and second time derivatives: ``(R q)' = R (q' + d1 e x q)``.
    """
    g0 = gen(q)
    u1 = _lin((d1, g0), (1.0, qd))
    u2 = _lin((d2, g0), (d1 * d1, gen(g0)), (2.0 * d1, gen(qd)), (1.0, qdd))
    return rot(c, s, q), rot(c, s, u1), rot(c, s, u2)


class _Model:
    """Constants of a scenario and the instantaneous truth at arbitrary times."""

    def __init__(self, sc: Scenario) -> None:
        self.sc = sc
        lat = sc.latitude_rad
        C_nt = sc.C_nt
        C_en_ = C_en(lat, 0.0)
        self.C_et = C_en_ @ C_nt
        self.C_te = self.C_et.T.copy()
        self.omega_ie_t = C_nt.T @ omega_ie_n(lat)
        self.omega_ie_e = np.array([0.0, 0.0, OMEGA_IE])
        self.g0_e = C_en_ @ g_n(lat, sc.height_m)
        self.Gamma_e: np.ndarray | None = None
        if sc.gravity_gradient:
            R = ecef_position(lat, 0.0, sc.height_m)
            r = float(np.linalg.norm(R))
            u = R / r
            self.Gamma_e = normal_gravity(lat, sc.height_m) / r * (3.0 * np.outer(u, u)
                                                                   - np.eye(3))
        self.rho = sc.rho_b
        self.eps = sc.wobble_rad
        self.phi = sc.wobble_phase_rad
        inst = sc.installation
        self.drift = inst if inst.has_base_drift else None
        self.C_br: np.ndarray | None = None
        if inst.has_mount:  # proof masses fixed in the case, resolved in the rotor frame
            C_rb = inst.C_rb
            self.rho = sc.rho_b @ C_rb.T
            self.C_br = C_rb.T.copy()

    def outputs(self, t: np.ndarray, full: bool = False) -> np.ndarray:
        """True instantaneous gyro and accelerometer outputs.

        Returns shape (6,) + t.shape (gyro xyz, then accelerometer ``a``'s own axis at its own
        proof mass), or with ``full`` shape (12,) + t.shape: gyro xyz, then the whole specific
        force vector (case axes) at the x, y and z proof masses.
        """
        theta, w, al = self.sc.profile.evaluate(t)
        c, s = np.cos(theta), np.sin(theta)
        z = np.zeros_like(theta)
        eps = self.eps
        if eps != 0.0:
            arg = theta + self.phi
            a_ = eps * np.cos(arg)
            b_ = eps * np.sin(arg)
            da, db = -b_ * w, a_ * w
            dda, ddb = -a_ * w * w - b_ * al, -b_ * w * w + a_ * al
            ca, sa, cb, sb = np.cos(a_), np.sin(a_), np.cos(b_), np.sin(b_)
        drift, C_br = self.drift, self.C_br
        if drift is not None:
            (bx, bx_d, bx_dd), (by, by_d, by_dd) = drift.base_tilt(t + z)
            cbx, sbx, cby, sby = np.cos(bx), np.sin(bx), np.cos(by), np.sin(by)

        def to_rotor(v: Vec) -> Vec:  # base frame at t = 0 -> rotor: W^T D^T
            if drift is not None:
                v = _ryT(cby, sby, _rxT(cbx, sbx, v))
            if eps != 0.0:
                v = _ryT(cb, sb, _rxT(ca, sa, v))
            return v

        def to_b(v: Vec) -> Vec:  # C_bt = C_br Rz^T Ry^T Rx^T (D^T)
            v = _rzT(c, s, to_rotor(v))
            return v if C_br is None else _cmv(C_br, v)

        # gyro: earth rate resolved in b plus the table rate (exact derivative of C_tb)
        om_e = to_b((self.omega_ie_t[0] + z, self.omega_ie_t[1] + z, self.omega_ie_t[2] + z))
        if eps != 0.0:
            om_t = _rzT(c, s, (cb * da, db, sb * da))
            om_t = (om_t[0], om_t[1], om_t[2] + w)
        else:
            om_t = (z, z, w)
        if drift is not None:  # D^T dD/dt = Ry^T (dbx e_x) + dby e_y, resolved in the rotor
            r = (cby * bx_d, by_d, sby * bx_d)
            if eps != 0.0:
                r = _ryT(cb, sb, _rxT(ca, sa, r))
            r = _rzT(c, s, r)
            om_t = (om_t[0] + r[0], om_t[1] + r[1], om_t[2] + r[2])
        if C_br is not None:
            om_t = _cmv(C_br, om_t)
        out = np.empty(((12 if full else 6),) + theta.shape)
        for i in range(3):
            out[i] = om_e[i] + om_t[i]

        # accelerometers: motion of each proof mass in the earth frame
        for a in range(3):
            rho = self.rho[a]
            q0 = _rz(c, s, (rho[0] + z, rho[1] + z, rho[2] + z))
            gq0 = _gz(q0)
            q0d = _lin((w, gq0))
            q0dd = _lin((al, gq0), (w * w, _gz(gq0)))
            p, pd, pdd = q0, q0d, q0dd
            if eps != 0.0:  # C_tr = Rx(a) Ry(b) Rz(theta)
                p, pd, pdd = _level(_ry, _gy, cb, sb, db, ddb, p, pd, pdd)
                p, pd, pdd = _level(_rx, _gx, ca, sa, da, dda, p, pd, pdd)
            if drift is not None:  # C_t0t = Rx(bx) Ry(by)
                p, pd, pdd = _level(_ry, _gy, cby, sby, by_d, by_dd, p, pd, pdd)
                p, pd, pdd = _level(_rx, _gx, cbx, sbx, bx_d, bx_dd, p, pd, pdd)
            v_e = _cmv(self.C_et, pd)
            a_e = _cmv(self.C_et, pdd)
            cor = _cross_const(self.omega_ie_e, v_e)
            f_e = [a_e[i] + 2.0 * cor[i] - self.g0_e[i] for i in range(3)]
            if self.Gamma_e is not None:
                dg = _cmv(self.Gamma_e, _cmv(self.C_et, p))
                f_e = [f_e[i] - dg[i] for i in range(3)]
            f_b = to_b(_cmv(self.C_te, tuple(f_e)))  # type: ignore[arg-type]
            if full:
                for i in range(3):
                    out[3 + 3 * a + i] = f_b[i]
            else:
                out[3 + a] = f_b[a]
        return out


def instantaneous_truth(sc: Scenario, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Error-free instantaneous sensor outputs.

    Parameters
    ----------
    sc : Scenario
    t : ndarray, shape (n,)
        Times [s].

    Returns
    -------
    omega_ib_b : ndarray, shape (n, 3)  [rad/s]
    f_ib_b : ndarray, shape (n, 3)  [m/s^2] (each accelerometer at its own proof mass)
    """
    out = _Model(sc).outputs(np.asarray(t, dtype=float).reshape(-1))
    return out[:3].T.copy(), out[3:].T.copy()


# --------------------------------------------------------------------------------------------
# quadrature
# --------------------------------------------------------------------------------------------
def _rule(n_nodes: int, n_sub: int) -> tuple[np.ndarray, np.ndarray]:
    """Composite Gauss-Legendre rule on [0, 1]: nodes and weights (sum 1), shape (n*m,)."""
    x, wt = np.polynomial.legendre.leggauss(n_nodes)
    u = 0.5 * (x + 1.0)
    w = 0.5 * wt
    i = np.arange(n_sub)[:, None]
    return ((i + u[None, :]) / n_sub).reshape(-1), np.tile(w / n_sub, n_sub)


def n_subintervals(sc: Scenario) -> int:
    """Composite sub-intervals per sample for the fastest motion component of the profile."""
    f = sc.profile.max_frequency_hz()
    m = math.ceil(f / sc.rate_hz / MAX_CYCLES_PER_SUB - 1e-9)
    return int(min(MAX_SUBINTERVALS, max(1, m)))


def _weighted(out: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``sum_j w_j out[:, j]`` in a fixed order, shape (channels, n)."""
    acc = w[0] * out[:, 0]
    for j in range(1, len(w)):
        acc = acc + w[j] * out[:, j]
    return acc


def _interval_means(model: _Model, k: np.ndarray, rate: float, u: np.ndarray, w: np.ndarray,
                    bps: np.ndarray, full: bool = False) -> np.ndarray:
    """Means over ``((k-1)/rate, k/rate]``, shape (6 or 12, n), exact across profile breakpoints
    (channels of :meth:`_Model.outputs`)."""
    nodes = (k[None, :] + (u[:, None] - 1.0)) / rate
    mean = _weighted(model.outputs(nodes, full), w)
    lo = (k - 1) / rate
    hi = k / rate
    i_lo = np.searchsorted(bps, lo, side="right")
    i_hi = np.searchsorted(bps, hi, side="left")
    cnt = i_hi - i_lo
    sel = np.nonzero(cnt > 0)[0]
    if len(sel) == 0:
        return mean
    # pieces of the split intervals: [lo, b1], [b1, b2], ..., [bn, hi]
    c = cnt[sel]
    rep = np.repeat(np.arange(len(sel)), c)
    first = np.cumsum(c) - c
    inner = np.arange(int(c.sum())) - first[rep]
    b = bps[i_lo[sel][rep] + inner]
    pts_t = np.concatenate((lo[sel], b, hi[sel]))
    pts_i = np.concatenate((np.arange(len(sel)), rep, np.arange(len(sel))))
    pts_p = np.concatenate((np.zeros(len(sel)), inner + 1.0, c + 1.0))
    order = np.lexsort((pts_p, pts_i))
    pt, pi = pts_t[order], pts_i[order]
    same = pi[:-1] == pi[1:]
    p_lo, p_hi, p_int = pt[:-1][same], pt[1:][same], pi[:-1][same]
    p_nodes = p_lo[None, :] + (p_hi - p_lo)[None, :] * u[:, None]
    p_mean = _weighted(model.outputs(p_nodes, full), w) * ((p_hi - p_lo) * rate)[None, :]
    acc = np.zeros((len(sel), mean.shape[0]))
    np.add.at(acc, p_int, p_mean.T)
    mean[:, sel] = acc.T
    return mean


# --------------------------------------------------------------------------------------------
# noise streams
# --------------------------------------------------------------------------------------------
class _Blocks:
    """Standard normals for sample indices, in fixed blocks: block m from its own seed."""

    def __init__(self, seed: int, stream: int, dim: int, cumulative: bool = False) -> None:
        self.seed, self.stream, self.dim, self.cumulative = int(seed), stream, dim, cumulative
        self._cache: dict[int, np.ndarray] = {}
        self._next = 0  # next block to integrate (cumulative streams)
        self._state = np.zeros(dim)

    def _raw(self, m: int) -> np.ndarray:
        ss = np.random.SeedSequence(self.seed, spawn_key=(self.stream, m))
        x = np.random.default_rng(ss).standard_normal((NOISE_BLOCK, self.dim))
        if self.cumulative and m == 0:
            x[0] = 0.0  # the random walk starts at its initial value
        return x

    def _block(self, m: int) -> np.ndarray:
        if m in self._cache:
            return self._cache[m]
        if not self.cumulative:
            x = self._raw(m)
        else:
            if m < self._next:  # rewind (only when called out of order)
                self._next, self._state = 0, np.zeros(self.dim)
            while True:
                x = self._state + np.cumsum(self._raw(self._next), axis=0)
                self._state = x[-1].copy()
                self._next += 1
                if self._next > m:
                    break
        self._cache = {k: v for k, v in self._cache.items() if k >= m - 1}
        self._cache[m] = x
        return x

    def take(self, k0: int, k1: int) -> np.ndarray:
        """Values for sample indices ``k0 <= k < k1``, shape (k1 - k0, dim)."""
        return take_blocks(self._block, NOISE_BLOCK, self.dim, k0, k1)


class _SensorTerms:
    """Per-run state of the instrument's sensor terms (:mod:`sim.sensor_errors`): the bias
    instability streams and the increment quantisers."""

    def __init__(self, sc: Scenario, dt: float) -> None:
        se = self.se = sc.sensor
        self.dt = dt
        self.full = se.needs_full_specific_force
        self.gm_g = self.gm_a = None
        if any(se.gyro_bias_instability) or any(se.accel_bias_instability):
            corr, sig = fit_flat_floor(1.0, se.bias_instability_band_s)  # unit floor, scaled
            if any(se.gyro_bias_instability):
                self.gm_g = GaussMarkovStream(sc.seed, _GYRO_BIAS_INSTABILITY, corr, sig, dt)
            if any(se.accel_bias_instability):
                self.gm_a = GaussMarkovStream(sc.seed, _ACCEL_BIAS_INSTABILITY, corr, sig, dt)
        self.q_g = (IncrementQuantiser(se.angle_quantum_rad, dt)
                    if se.angle_quantum_rad > 0 else None)
        self.q_a = (IncrementQuantiser(se.velocity_quantum_mps, dt)
                    if se.velocity_quantum_mps > 0 else None)

    def deterministic(self, om: np.ndarray, f: np.ndarray, f_full: np.ndarray | None
                      ) -> tuple[np.ndarray, np.ndarray]:
        """Scale / misalignment / asymmetry / g-sensitivity and Ka / K2 errors, (n, 3) each."""
        return gyro_error(self.se, om, f), accel_error(self.se, f, f_full)

    def finish(self, k0: int, k1: int, om: np.ndarray, f: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        """Add the bias instability, warm-up and dither residual, then quantise the
        increments."""
        se = self.se
        if any(se.gyro_warmup) or any(se.accel_warmup) or any(se.gyro_dither_amplitude_rad):
            t = np.arange(k0, k1) * self.dt
            if any(se.gyro_warmup):
                om = om + warmup_means(se.gyro_warmup, se.warmup_time_s, t, self.dt)
            if any(se.accel_warmup):
                f = f + warmup_means(se.accel_warmup, se.warmup_time_s, t, self.dt)
            if any(se.gyro_dither_amplitude_rad):
                om = om + dither_means(se.gyro_dither_amplitude_rad, se.dither_frequency_hz, t,
                                       self.dt)
        if self.gm_g is not None:
            om = om + self.gm_g.take(k0, k1) * np.array(self.se.gyro_bias_instability)
        if self.gm_a is not None:
            f = f + self.gm_a.take(k0, k1) * np.array(self.se.accel_bias_instability)
        if self.q_g is not None:
            om = self.q_g(om)
        if self.q_a is not None:
            f = self.q_a(f)
        return om, f


def _encoder_stamps(enc: EncoderModel, k0: int, k1: int, N: int, rate: float, t: np.ndarray
                    ) -> tuple[int, int, np.ndarray]:
    """Encoder sample indices ``j0 <= j < j1`` and stamps [s] that belong to IMU chunk [k0, k1)."""
    if enc.rate_hz is None:
        return k0, k1, t
    re = enc.rate_hz
    j_max = math.floor((N - 1) / rate * re + 1e-9)
    j0 = min(j_max + 1, math.ceil(k0 * re / rate - 1e-9))
    j1 = j_max + 1 if k1 == N else min(j_max + 1, math.ceil(k1 * re / rate - 1e-9))
    return j0, j1, np.arange(j0, j1) / re


def _encoder_angles(sc: Scenario, te: np.ndarray) -> np.ndarray:
    """Encoder angle before noise and quantisation at stamps ``te`` [rad]."""
    if not sc.installation.has_encoder_errors:
        return sc.profile.evaluate(te)[0]
    return sc.installation.encoder_reading(lambda t: sc.profile.evaluate(t)[0], te)


# --------------------------------------------------------------------------------------------
def simulate_chunks(sc: Scenario, chunk_s: float = 60.0, *, instantaneous: bool = False
                    ) -> Iterator[Chunk]:
    """Generate the log in chunks of about ``chunk_s`` seconds (memory stays flat).

    Concatenating the chunks gives exactly :func:`simulate` for any ``chunk_s``.

    Parameters
    ----------
    sc : Scenario
    chunk_s : float
        Chunk length [s] (rounded to whole samples, at least one).
    instantaneous : bool
        Instantaneous samples at ``t_k`` instead of interval means.

    Yields
    ------
    Chunk
    """
    if not (isinstance(chunk_s, (int, float)) and math.isfinite(chunk_s) and chunk_s > 0):
        raise ValueError(f"chunk_s must be > 0, got {chunk_s!r}")
    rate = sc.rate_hz
    dt = 1.0 / rate
    N = sc.n_samples
    n_chunk = max(1, int(round(chunk_s * rate)))
    model = _Model(sc)
    if instantaneous:
        u, w = np.array([1.0]), np.array([1.0])
        bps = np.empty(0)
    else:
        u, w = _rule(sc.quad_nodes, n_subintervals(sc))
        bps = sc.profile.breakpoints()
    imu = sc.imu
    noise = imu.noise
    white_g = white_a = rw_g = rw_a = None
    if noise is not None:
        white_g = _Blocks(sc.seed, _GYRO_WHITE, 3)
        white_a = _Blocks(sc.seed, _ACCEL_WHITE, 3)
        if imu.gyro_rw_density > 0:
            rw_g = _Blocks(sc.seed, _GYRO_RW, 3, cumulative=True)
        if imu.accel_rw_density > 0:
            rw_a = _Blocks(sc.seed, _ACCEL_RW, 3, cumulative=True)
    enc = sc.encoder
    enc_noise = _Blocks(sc.seed, _ENCODER, 1) if enc is not None and enc.noise_rad > 0 else None
    terms = None if sc.sensor.is_off else _SensorTerms(sc, dt)
    full = terms is not None and terms.full
    bg = np.array(imu.gyro_bias_radps)
    ba = np.array(imu.accel_bias_mps2)
    sqdt = math.sqrt(dt)

    for k0 in range(0, N, n_chunk):
        k1 = min(N, k0 + n_chunk)
        k = np.arange(k0, k1)
        t = k / rate
        if instantaneous:
            mean = model.outputs(t[None, :], full)[:, 0]
        else:
            mean = _interval_means(model, k.astype(float), rate, u, w, bps, full)
        om = mean[:3].T.copy()
        f_full = mean[3:].T.reshape(-1, 3, 3) if full else None
        f = f_full[:, _AXES, _AXES].copy() if f_full is not None else mean[3:].T.copy()
        if terms is not None:
            dg, da = terms.deterministic(om, f, f_full)
        om[:, 2] *= 1.0 + imu.gyro_z_scale
        om += bg
        f += ba
        if terms is not None:
            om += dg
            f += da
        if noise is not None:
            om += white_g.take(k0, k1) * (noise.gyroscope_noise_density / sqdt)
            f += white_a.take(k0, k1) * (noise.accelerometer_noise_density / sqdt)
            if rw_g is not None:
                om += rw_g.take(k0, k1) * (imu.gyro_rw_density * sqdt)
            if rw_a is not None:
                f += rw_a.take(k0, k1) * (imu.accel_rw_density * sqdt)
        if terms is not None:
            om, f = terms.finish(k0, k1, om, f)
        te = th = None
        if enc is not None:
            j0, j1, te = _encoder_stamps(enc, k0, k1, N, rate, t)
            th = _encoder_angles(sc, te)
            if enc_noise is not None:
                th = th + enc_noise.take(j0, j1)[:, 0] * enc.noise_rad
            if enc.resolution_rad > 0:
                th = np.round(th / enc.resolution_rad) * enc.resolution_rad
        yield Chunk(t, om, f, te, th, k0)


def simulate(sc: Scenario, instantaneous: bool = False) -> ImuLog:
    """The whole log in memory (see :func:`simulate_chunks` for long logs).

    Returns
    -------
    ImuLog
        With ``site = sc.site_dict()``, ``truth = sc.truth_dict()``, ``t0_ns = sc.t0_ns``.
    """
    chunks = list(simulate_chunks(sc, instantaneous=instantaneous))
    te = th = None
    if sc.encoder is not None:
        te = np.concatenate([c.t_encoder for c in chunks])
        th = np.concatenate([c.theta_encoder for c in chunks])
    return ImuLog(np.concatenate([c.t for c in chunks]),
                  np.concatenate([c.omega_ib_b for c in chunks]),
                  np.concatenate([c.f_ib_b for c in chunks]),
                  te, th, interval_mean=not instantaneous, site=sc.site_dict(),
                  truth=sc.truth_dict(), t0_ns=sc.t0_ns)
