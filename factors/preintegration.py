"""Preintegration of interval-mean gyro samples between keyframes, with earth rate handled exactly.

For a stationary base the body attitude in the (rotating, earth-fixed) ENU frame obeys exactly::

    C_nb(t_j) = Exp(-omega_ie_n (t_j - t_i)) C_nb(t_i) DeltaR_ij,
    DeltaR_ij = prod_k Exp(phi_k),  phi_k = theta_k + (theta_{k-1} x theta_k) / 12,

with ``theta_k = D(s) (omega_k - b_g) dt_k`` the bias- and scale-corrected increment of sample ``k``
(``D(s) = diag(1, 1, 1/(1+s))``) and the two-sample coning correction. Bias and scale enter to first
order, ``DeltaR(b, s) ~= DeltaR(b_, s_) Exp(J_g (b - b_) + J_s (s - s_))`` with::

    J_g = -DeltaR^T sum_k P_k J_r(phi_k) D dt_k,
    J_s = -DeltaR^T sum_k P_k J_r(phi_k) e_z w_k dt_k/(1+s)

(``P_k`` the prefix product up to sample ``k``).

The extended instrument model (``gyro_extra = [m_x, m_y, a]``, all off unless given) adds the x / y
gyros' sensitivity to the z rate and the z-scale asymmetry (sim.sensor_errors' definitions)::

    omega_z,meas = (1 + s + (a/2) sgn(omega_z)) omega_z + b_z,
    omega_x,meas = omega_x + m_x omega_z + b_x,   omega_y,meas = omega_y + m_y omega_z + b_y,

inverted sample by sample; they enter to first order like the scale factor,
``J_x = DeltaR^T sum_k P_k J_r(phi_k) (d omega_k / d x) dt_k`` (:func:`rate_sensitivities`).

White gyro noise of density ``N`` gives an isotropic covariance ``N^2 (t_j - t_i) I``. The prefix
products are one loop over a block's samples on all blocks at once (so3.quat_cumprod). The same pass
yields, for every sample, the attitude at the sample's mid-time relative to its keyframe, which the
accelerometer blocks need.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np

from northfinder.factors import so3

E_Z = np.array([0.0, 0.0, 1.0])


def sample_dt(t: np.ndarray) -> np.ndarray:
    """Length [s] of each sample's interval ``(t_{k-1}, t_k]``, shape (N,); the first copies the
    second."""
    dt = np.empty_like(t, dtype=float)
    dt[1:] = np.diff(t)
    dt[0] = dt[1] if len(t) > 1 else 0.0
    return dt


def _sample_dt_at(t: np.ndarray, i: np.ndarray) -> np.ndarray:
    """:func:`sample_dt` of ``t`` at indices ``i`` (any shape) without the whole array."""
    lo = np.maximum(i - 1, 0)
    out = t[i] - t[lo]
    if len(t) > 1:
        out = np.where(i == 0, t[1] - t[0], out)
    return out


def corrected_rates(omega_ib_b: np.ndarray, b_g: np.ndarray, s_z: float) -> np.ndarray:
    """``D(s) (omega - b_g)``, shape (N, 3) [rad/s]: the bias- and scale-corrected rate."""
    w = np.asarray(omega_ib_b, dtype=float) - np.asarray(b_g, dtype=float)
    w[:, 2] /= 1.0 + s_z
    return w


def extended_rates(omega_ib_b: np.ndarray, b_g: np.ndarray, s_z: float,
                   gyro_extra: np.ndarray) -> np.ndarray:
    """Corrected rate [rad/s], shape (N, 3), of the extended gyro model (module docstring):
    bias, scale ``s_z`` with asymmetry ``a`` on z, then the x / y rows' z sensitivity
    ``m_x, m_y``; ``gyro_extra = [m_x, m_y, a]``."""
    m_x, m_y, a = np.asarray(gyro_extra, dtype=float).reshape(3)
    w = np.asarray(omega_ib_b, dtype=float) - np.asarray(b_g, dtype=float)
    w[:, 2] /= 1.0 + s_z + 0.5 * a * np.sign(w[:, 2])
    w[:, 0] -= m_x * w[:, 2]
    w[:, 1] -= m_y * w[:, 2]
    return w


def rate_sensitivities(w: np.ndarray, s_z: float, gyro_extra: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First-order sensitivities of the extended corrected rate ``w`` (..., 3).

    Returns
    -------
    D_b : ndarray, shape (..., 3, 3)
        ``d w / d b_g`` [1].
    d_s : ndarray, shape (..., 3)
        ``d w / d s_z`` [rad/s].
    D_x : ndarray, shape (..., 3, 3)
        ``d w / d [m_x, m_y, a]`` [rad/s].
    """
    m_x, m_y, a = np.asarray(gyro_extra, dtype=float).reshape(3)
    wz = w[..., 2]
    scale = 1.0 + s_z + 0.5 * a * np.sign(wz)
    u = np.stack(np.broadcast_arrays(-m_x, -m_y, 1.0 + 0.0 * wz), axis=-1)   # d w / d w_z
    D_b = np.zeros(w.shape + (3,))
    D_b[..., 0, 0] = D_b[..., 1, 1] = -1.0
    D_b[..., :, 2] = -u / scale[..., None]
    d_s = -(wz / scale)[..., None] * u
    D_x = np.zeros(w.shape + (3,))
    D_x[..., 0, 0] = -wz
    D_x[..., 1, 1] = -wz
    D_x[..., :, 2] = -(0.5 * np.abs(wz) / scale)[..., None] * u
    return D_b, d_s, D_x


def angular_acceleration(t: np.ndarray, omega: np.ndarray,
                         interval_mean: bool = True) -> np.ndarray:
    """Angular acceleration [rad/s^2], shape (N, 3): the interval mean over each sample's interval
    (interval-mean samples) or the value at the stamp (instantaneous samples).

    On uniform stamps the five-point stencil
    ``(w_{k-2} - 8 w_{k-1} + 8 w_{k+1} - w_{k+2}) / (12 dt)`` is fourth-order for both (for cell
    means it is the difference of the fourth-order boundary reconstructions); second-order
    differences where the spacing is uneven and at the ends.
    """
    n = len(t)
    if n < 3:
        return np.zeros_like(omega)
    tm = t - 0.5 * sample_dt(t) if interval_mean else t
    out = np.gradient(omega, tm, axis=0, edge_order=2)
    if n >= 5:
        dt = np.diff(t)
        h = dt[1:-1]  # spacing around each interior k = 2..n-3, checked on both sides
        uni = (np.abs(dt[:-3] - dt[1:-2]) < 1e-9 * dt[1:-2]) & (np.abs(dt[2:-1] - dt[1:-2])
                                                                < 1e-9 * dt[1:-2])
        uni &= np.abs(dt[3:] - dt[1:-2]) < 1e-9 * dt[1:-2]
        if interval_mean:
            uni &= np.abs(dt[:-3] - dt[1:-2]) < 1e-9 * dt[1:-2]
        five = (omega[:-4] - 8.0 * omega[1:-3] + 8.0 * omega[3:-1] - omega[4:]) / (
            12.0 * h[:-1, None] if len(h) > 1 else 12.0 * dt[0])
        idx = np.nonzero(uni)[0] + 2
        out[idx] = five[idx - 2]
        # one-sided five-point stencils at the two first / last samples
        for sl, sign in ((slice(0, 5), 1.0), (slice(n - 5, n), -1.0)):
            d = np.diff(t[sl])
            if np.all(np.abs(d - d[0]) < 1e-9 * d[0]) and (not interval_mean or sl.start == 0
                                                           or abs(t[sl.start] - t[sl.start - 1]
                                                                  - d[0]) < 1e-9 * d[0]):
                w5 = omega[sl] if sign > 0 else omega[sl][::-1]
                e0 = (-25 * w5[0] + 48 * w5[1] - 36 * w5[2] + 16 * w5[3] - 3 * w5[4]) / (12 * d[0])
                e1 = (-3 * w5[0] - 10 * w5[1] + 18 * w5[2] - 6 * w5[3] + w5[4]) / (12 * d[0])
                if sign > 0:
                    out[0], out[1] = e0, e1
                else:
                    out[n - 1], out[n - 2] = -e0, -e1
    return out


def motion_bandwidth_hz(t: np.ndarray, omega: np.ndarray, gyro_noise_density: float,
                        snr: float = 100.0) -> float:
    """Highest frequency [Hz] at which the table's angular acceleration carries signal: the top
    of the band where the Hann-windowed periodogram of the differenced rate exceeds ``snr`` x
    what white gyro noise of density ``N`` gives through the same five-point stencil."""
    n = len(t)
    if n < 64:
        return 0.0
    h = float(np.median(np.diff(t)))
    a = (omega[:-4] - 8.0 * omega[1:-3] + 8.0 * omega[3:-1] - omega[4:]) / (12.0 * h)
    m = len(a)
    win = np.hanning(m)
    nfft = next_fast_len(m)      # a prime-ish length makes the FFT 10x slower
    P = np.sum(np.abs(np.fft.rfft((a - a.mean(axis=0)) * win[:, None], n=nfft, axis=0)) ** 2,
               axis=1)
    P *= h / np.sum(win**2)
    f = np.fft.rfftfreq(nfft, h)
    x = 2.0 * np.pi * f * h
    stencil = (8.0 * np.sin(x) - np.sin(2.0 * x)) / (6.0 * h)      # |D(f)| of the stencil
    noise = 3.0 * 2.0 * gyro_noise_density**2 * stencil**2          # three axes, one-sided
    band = (f > 0) & (f < 0.4 / h)          # the stencil's response vanishes at Nyquist
    above = np.nonzero(band & (P > snr * np.maximum(noise, 1e-300)))[0]
    return float(f[above[-1]]) if len(above) else 0.0


def smoothed_angular_acceleration(t: np.ndarray, omega: np.ndarray, interval_mean: bool = True,
                                  cutoff_hz: float | None = 10.0,
                                  gyro_noise_density: float | None = None) -> np.ndarray:
    """:func:`angular_acceleration` through a zero-phase 4th-order Butterworth low-pass
    (:func:`zero_phase_lowpass`, one FFT pass).

    Differencing white gyro noise of density ``N`` gives an angular-acceleration noise that grows
    as ``f^2``; unfiltered at 200 Hz it is ~1e-3 rad/s^2 for a navgrade gyro, enough to make the
    arm terms ``alpha x rho`` look excited when the table turns at a constant rate (errors in the
    regressor). ``cutoff_hz`` is the lowest cutoff; with ``gyro_noise_density`` the cutoff is
    raised to 4x the table's motion bandwidth (:func:`motion_bandwidth_hz`), where the filter's
    gain is flat to 3e-5, so a dither or vibration keeps its true angular acceleration. ``None``
    or a cutoff above 0.4 x the sample rate: no filtering.
    """
    a = angular_acceleration(t, omega, interval_mean)
    if cutoff_hz is None or len(t) < 30:
        return a
    rate = 1.0 / float(np.median(np.diff(t)))
    if gyro_noise_density is not None and gyro_noise_density > 0:
        cutoff_hz = max(cutoff_hz, 4.0 * motion_bandwidth_hz(t, omega, gyro_noise_density))
    if cutoff_hz >= 0.4 * rate:
        return a
    padlen = min(len(t) - 1, int(3 * rate / cutoff_hz))
    return zero_phase_lowpass(a, cutoff_hz / rate, padlen)


def next_fast_len(n: int) -> int:
    """Smallest ``2^i 3^j 5^k >= n`` (a length numpy's FFT handles fast)."""
    best = 1 << max(int(n - 1).bit_length(), 0)
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            m = p35 * (1 << max(int(-(-n // p35) - 1).bit_length(), 0))   # p35 * 2^i >= n
            best = min(best, m)
            p35 *= 3
        p5 *= 5
    return best


#: order of the Butterworth low-pass whose zero-phase (forward-backward) response
#: :func:`zero_phase_lowpass` applies
LOWPASS_ORDER = 4
#: the FFT's constant extension beyond the odd padding, in padding lengths: the forward-backward
#: filter's memory has decayed far below round-off across it, so the FFT's wrap-around adds none
FFT_GUARD_PADLENS = 10


def zero_phase_lowpass(a: np.ndarray, cutoff: float, padlen: int) -> np.ndarray:
    """Zero-phase 4th-order Butterworth low-pass of ``a`` (N, ...) along axis 0 in one FFT pass.

    The gain is scipy's ``sosfiltfilt(butter(4, 2 cutoff))``'s, ``|H|^2 = 1 / (1 + (tan(pi f) /
    tan(pi cutoff))^8)`` (``f``, ``cutoff`` in cycles per sample; the bilinear Butterworth), on
    the signal odd-extended by ``padlen`` samples at each end as sosfiltfilt does, then held at
    its end values (sosfiltfilt's steady-state start) for :data:`FFT_GUARD_PADLENS` x ``padlen``
    more. Far from the ends it equals sosfiltfilt to round-off; within about ``padlen`` of an end
    the two start the filter differently (sosfiltfilt's backward pass starts from the forward
    output's last value) and differ by a small fraction of the signal's local step.
    """
    a = np.asarray(a, dtype=float)
    n = len(a)
    pad = max(int(padlen), 1)
    left = 2.0 * a[0] - a[pad:0:-1]
    right = 2.0 * a[-1] - a[-2:-pad - 2:-1]
    guard = FFT_GUARD_PADLENS * pad + 64
    ext = np.concatenate([np.repeat(left[:1], guard, axis=0), left, a, right,
                          np.repeat(right[-1:], guard, axis=0)])
    nfft = next_fast_len(len(ext))
    f = np.fft.rfftfreq(nfft)
    ratio = np.tan(np.pi * np.minimum(f, 0.5 - 1e-12)) / np.tan(np.pi * cutoff)
    gain = 1.0 / (1.0 + ratio ** (2 * LOWPASS_ORDER))
    shape = (len(f),) + (1,) * (a.ndim - 1)
    y = np.fft.irfft(np.fft.rfft(ext, n=nfft, axis=0) * gain.reshape(shape), n=nfft, axis=0)
    o = guard + len(left)
    return y[o:o + n]


def keyframe_indices(t: np.ndarray, spacing_s: float) -> np.ndarray:
    """Sample indices of keyframes, shape (K+1,), nearest to multiples of ``spacing_s`` from
    ``t[0]``.

    The last sample is always a keyframe (the final interval may be short); the rule needs only
    the samples seen so far, so a streaming smoother picks the same keyframes.
    """
    if not np.isfinite(spacing_s) or spacing_s <= 0:
        raise ValueError(f"keyframe spacing must be > 0 s, got {spacing_s}")
    n = len(t)
    if n < 3:
        raise ValueError("a log needs at least 3 samples")
    targets = np.arange(t[0], t[-1] + 1e-9, spacing_s)
    idx = np.unique(np.clip(np.searchsorted(t, targets), 0, n - 1))
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    if len(idx) < 2:
        idx = np.array([0, n - 1])
    return idx


@dataclass(frozen=True)
class BlockIndex:
    """Samples of each keyframe interval as a padded (K, M) index array.

    Attributes
    ----------
    kf : ndarray, shape (K+1,)
        Keyframe sample indices; interval ``k`` holds samples ``kf[k]+1 .. kf[k+1]``.
    idx : ndarray, shape (K, M)
        Sample index per slot (padding slots repeat a valid index).
    mask : ndarray, shape (K, M)
        True for real samples.
    """

    kf: np.ndarray
    idx: np.ndarray
    mask: np.ndarray

    @classmethod
    def from_keyframes(cls, kf: np.ndarray) -> BlockIndex:
        """Build from keyframe sample indices."""
        kf = np.asarray(kf, dtype=np.int64)
        lens = np.diff(kf)
        if np.any(lens < 1):
            raise ValueError("keyframe indices must be strictly increasing")
        m = int(lens.max())
        off = np.arange(m)
        mask = off[None, :] < lens[:, None]
        idx = np.where(mask, kf[:-1, None] + 1 + off[None, :], kf[1:, None])
        return cls(kf, idx, mask)

    @property
    def n_blocks(self) -> int:
        """Number of keyframe intervals K."""
        return len(self.kf) - 1


@dataclass(frozen=True)
class RotationPreintegration:
    """Preintegrated gyro rotation of each keyframe interval.

    Attributes
    ----------
    dt : ndarray, shape (K,)
        Interval length [s].
    dR : ndarray, shape (K, 3, 3)
        ``DeltaR`` at the linearisation point.
    J_g : ndarray, shape (K, 3, 3)
        d(DeltaR) / d(b_g) in the right tangent space [rad per rad/s].
    J_s : ndarray, shape (K, 3)
        d(DeltaR) / d(s_z) [rad].
    sigma : ndarray, shape (K,)
        Isotropic 1-sigma of the rotation error [rad].
    b_g_lin : ndarray, shape (3,)
        Gyro bias linearisation point [rad/s].
    s_lin : float
        Scale-factor linearisation point.
    J_x : ndarray, shape (K, 3, 3), or None
        d(DeltaR) / d[m_x, m_y, a] of the extended gyro model [rad] (None: basic model).
    x_lin : ndarray, shape (3,), or None
        Its linearisation point.
    """

    dt: np.ndarray
    dR: np.ndarray
    J_g: np.ndarray
    J_s: np.ndarray
    sigma: np.ndarray
    b_g_lin: np.ndarray
    s_lin: float
    J_x: np.ndarray | None = None
    x_lin: np.ndarray | None = None


@dataclass(frozen=True)
class SampleAttitudes:
    """Per-sample quantities of a set of blocks, shape (K, M, ...), padded as :class:`BlockIndex`.

    Attributes
    ----------
    tau : (K, M)
        Sample mid-time minus keyframe time [s].
    dt : (K, M)
        Sample interval [s] (0 on padding).
    Q : (K, M, 3, 3)
        Body attitude at the sample mid-time relative to the keyframe body frame (gyro only).
    Jg : (K, M, 3, 3)
        d(Q)/d(b_g), right tangent [rad per rad/s].
    Js : (K, M, 3)
        d(Q)/d(s_z) [rad].
    omega : (K, M, 3)
        Corrected rate ``D(s)(omega - b_g)`` [rad/s].
    alpha : (K, M, 3)
        Corrected angular acceleration [rad/s^2].
    Jx : (K, M, 3, 3) or None
        d(Q)/d[m_x, m_y, a] of the extended gyro model [rad] (None: basic model).
    """

    tau: np.ndarray
    dt: np.ndarray
    Q: np.ndarray
    Jg: np.ndarray
    Js: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray
    Jx: np.ndarray | None = None


def preintegrate(t: np.ndarray, omega_ib_b: np.ndarray, blocks: BlockIndex, b_g: np.ndarray,
                 s_z: float, gyro_noise_density: float, *, alpha: np.ndarray | None = None,
                 with_samples: bool = True, interval_mean: bool = True,
                 gyro_extra: np.ndarray | None = None,
                 ) -> tuple[RotationPreintegration, SampleAttitudes | None]:
    """Preintegrate all keyframe intervals of ``blocks`` at once.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample stamps [s].
    omega_ib_b : ndarray, shape (N, 3)
        Gyro samples [rad/s] (interval means unless ``interval_mean`` is False).
    blocks : BlockIndex
        Keyframe intervals to preintegrate (may be a subset of the log).
    b_g : ndarray, shape (3,)
        Gyro bias linearisation point [rad/s].
    s_z : float
        z-gyro scale-factor linearisation point.
    gyro_noise_density : float
        [rad/s/sqrt(Hz)].
    alpha : ndarray, shape (N, 3), optional
        Angular acceleration of the raw rates; computed when omitted.
    with_samples : bool
        Also return the per-sample :class:`SampleAttitudes`.
    gyro_extra : ndarray, shape (3,), optional
        Linearisation point ``[m_x, m_y, a]`` of the extended gyro model (module docstring);
        None: the basic model (bias and z scale only).

    Returns
    -------
    RotationPreintegration, SampleAttitudes or None
    """
    b_g = np.asarray(b_g, dtype=float).reshape(3)
    ext = None if gyro_extra is None else np.asarray(gyro_extra, dtype=float).reshape(3)
    idx, mask = blocks.idx, blocks.mask
    dt, w, theta, phi = _increments(t, omega_ib_b, blocks, b_g, s_z, ext, interval_mean)
    q = so3.quat_exp(phi)
    P = so3.quat_cumprod(q)                                     # inclusive prefix (K, M, 4)
    Pm = so3.quat_to_matrix(P)                                 # (K, M, 3, 3)
    dR = Pm[:, -1]
    # J_r(phi) = I - [phi]x / 2 + O(phi^2): per-sample angles are < 0.01 rad, and this only
    # enters the first-order bias / scale Jacobians
    Wg = (Pm - 0.5 * _times_skew(Pm, phi)) * dt[..., None, None]   # P_k J_r(phi_k) dt_k
    dRt = np.swapaxes(dR, -1, -2)
    if ext is None:
        D = np.diag([1.0, 1.0, 1.0 / (1.0 + s_z)])
        S = np.cumsum(Wg, axis=1)
        J_g = -dRt @ S[:, -1] @ D
        Wz = Wg[..., :, 2] * (w[..., 2] / (1.0 + s_z))[..., None]   # (K, M, 3)
        Wx = None
    else:
        sens, S, Wz, Wx = _extended_sums(Wg, w, mask, s_z, ext)
        J_g = dRt @ S[:, -1]
    T = np.cumsum(Wz, axis=1)
    J_s = -np.einsum("kij,kj->ki", dRt, T[:, -1])
    J_x = None if Wx is None else dRt @ Wx[:, -1]
    tk = t[blocks.kf[:-1]]
    dt_blk = t[blocks.kf[1:]] - tk
    rot = RotationPreintegration(dt_blk, dR, J_g, J_s, gyro_noise_density * np.sqrt(dt_blk),
                                 b_g.copy(), float(s_z), J_x, None if ext is None else ext.copy())
    if not with_samples:
        return rot, None
    if alpha is None:
        alpha = angular_acceleration(t, omega_ib_b, interval_mean)
    a = _corrected_alpha(alpha[idx], w, s_z, ext)
    # "mid" attitude: the rotation whose first-order effect equals the interval mean of the
    # rotating frame, P_{j-1} Exp(theta_j / 2 - alpha_j dt^2 / 12) (the second-order part is
    # the accelerometer model's M = I + dt^2/24 [omega]x^2)
    Q = _mid_attitudes(P, theta, a, dt, interval_mean)
    Qt = np.swapaxes(Q, -1, -2)
    Pprev_m = np.concatenate([np.broadcast_to(np.eye(3), Pm[:, :1].shape), Pm[:, :-1]], axis=1)
    if ext is None:
        S_prev = S - Wg
        T_prev = T - Wz
        if interval_mean:
            half_g = S_prev + 0.5 * Pprev_m * dt[..., None, None]
            half_s = T_prev + 0.5 * Pprev_m[..., :, 2] * (w[..., 2] * dt / (1.0 + s_z))[..., None]
        else:
            half_g, half_s = S, T
        Jg = (Qt @ half_g) * -np.diag(D)                              # -Q^T half_g D
        Jx = None
    else:
        half_g, half_s, half_x = _half_sums(S, T, cast(np.ndarray, Wx), Wz, Pprev_m, dt, sens,
                                            interval_mean)
        Jg = Qt @ half_g
        Jx = Qt @ half_x
    Js = -np.einsum("kmij,kmj->kmi", Qt, half_s)
    tm = t[idx] - (0.5 * dt if interval_mean else 0.0)
    tau = np.where(mask, tm - tk[:, None], 0.0)
    return rot, SampleAttitudes(tau, dt, Q, Jg, Js, w, a, Jx)


def _increments(t: np.ndarray, omega_ib_b: np.ndarray, blocks: BlockIndex, b_g: np.ndarray,
                s_z: float, ext: np.ndarray | None, interval_mean: bool
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-sample interval ``dt`` (K, M) [s], corrected rate ``w`` (K, M, 3) [rad/s], angle
    increment ``theta = w dt`` and coning-corrected rotation vector ``phi`` (K, M, 3) [rad] of
    ``blocks`` (zero on padding)."""
    idx, mask = blocks.idx, blocks.mask
    # only the blocks' samples and each one's predecessor (a chunk of a long log needs no
    # pass over the whole log): the same numbers as sample_dt / corrected_rates of it all
    prev = np.where(idx - 1 >= 0, idx - 1, 0)
    sel = np.concatenate([idx.reshape(-1), prev.reshape(-1)])
    dt_sel = _sample_dt_at(t, sel)
    w_sel = (corrected_rates(omega_ib_b[sel], b_g, s_z) if ext is None
             else extended_rates(omega_ib_b[sel], b_g, s_z, ext))
    n_idx = idx.size
    dt = np.where(mask, dt_sel[:n_idx].reshape(idx.shape), 0.0)      # (K, M)
    w = w_sel[:n_idx].reshape(idx.shape + (3,))                       # (K, M, 3)
    theta = w * dt[..., None]
    # two-sample coning correction (previous sample may sit in the previous block)
    theta_prev = (w_sel[n_idx:] * dt_sel[n_idx:, None]).reshape(idx.shape + (3,))
    if not interval_mean:
        phi = theta
    else:
        phi = theta + np.cross(theta_prev, theta) / 12.0
    return dt, w, theta, np.where(mask[..., None], phi, 0.0)


def _mid_attitudes(P: np.ndarray, theta: np.ndarray, a: np.ndarray, dt: np.ndarray,
                   interval_mean: bool) -> np.ndarray:
    """Attitude (K, M, 3, 3) at each sample's mid-time from the inclusive prefix quaternions
    ``P`` (K, M, 4): ``P_{j-1} Exp(theta_j / 2 - alpha_j dt^2 / 12)`` (``P`` itself for
    instantaneous samples)."""
    P_prev = np.concatenate([np.broadcast_to([1.0, 0, 0, 0], P[:, :1].shape), P[:, :-1]], axis=1)
    half = 0.5 * theta - a * (dt[..., None] ** 2 / 12.0)
    Qq = so3.quat_mul(P_prev, so3.quat_exp(half)) if interval_mean else P
    return so3.quat_to_matrix(Qq)


def delta_rotations(t: np.ndarray, omega_ib_b: np.ndarray, blocks: BlockIndex, b_g: np.ndarray,
                    s_z: float, interval_mean: bool = True,
                    gyro_extra: np.ndarray | None = None) -> np.ndarray:
    """``DeltaR`` (K, 3, 3) of each block exactly as :func:`preintegrate` gives it, without its
    Jacobians and per-sample attitudes (what gyro propagation of keyframe attitudes needs: a
    third of the work)."""
    ext = None if gyro_extra is None else np.asarray(gyro_extra, dtype=float).reshape(3)
    _, _, _, phi = _increments(t, omega_ib_b, blocks, np.asarray(b_g, dtype=float).reshape(3),
                               s_z, ext, interval_mean)
    return so3.quat_to_matrix(so3.quat_cumprod(so3.quat_exp(phi))[:, -1])


def block_rotations(t: np.ndarray, omega_ib_b: np.ndarray, blocks: BlockIndex,
                    alpha: np.ndarray, interval_mean: bool = True
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The raw gyros' (zero bias, unit scale) ``DeltaR`` of each block and attitude at each
    sample's mid-time, as :func:`preintegrate` gives them, without any Jacobian (the coarse
    alignment's need).

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample stamps [s].
    omega_ib_b : ndarray, shape (N, 3)
        Gyro samples [rad/s].
    blocks : BlockIndex
        Keyframe intervals.
    alpha : ndarray, shape (N, 3)
        Angular acceleration of the raw rates [rad/s^2].
    interval_mean : bool
        Interval-mean (True) or instantaneous samples.

    Returns
    -------
    dR : ndarray, shape (K, 3, 3)
        Block rotations.
    Q : ndarray, shape (K, M, 3, 3)
        Mid-time attitude relative to the block's keyframe (padded as ``blocks``).
    dt : ndarray, shape (K, M)
        Sample intervals [s] (0 on padding).
    """
    dt, _, theta, phi = _increments(t, omega_ib_b, blocks, np.zeros(3), 0.0, None, interval_mean)
    P = so3.quat_cumprod(so3.quat_exp(phi))
    Q = _mid_attitudes(P, theta, alpha[blocks.idx].copy(), dt, interval_mean)
    return so3.quat_to_matrix(P[:, -1]), Q, dt


def _times_skew(P: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``P [v]x`` (..., 3, 3) of matrices (..., 3, 3) and vectors (..., 3): row ``i`` is
    ``p_i x v`` (no matrix product)."""
    out = np.empty_like(P)
    v0, v1, v2 = (v[..., None, i] for i in range(3))
    out[..., 0] = P[..., 1] * v2 - P[..., 2] * v1
    out[..., 1] = P[..., 2] * v0 - P[..., 0] * v2
    out[..., 2] = P[..., 0] * v1 - P[..., 1] * v0
    return out


def _extended_sums(Wg: np.ndarray, w: np.ndarray, mask: np.ndarray, s_z: float, ext: np.ndarray
                   ) -> tuple[tuple[np.ndarray, ...], np.ndarray, np.ndarray, np.ndarray]:
    """Extended model: the rate sensitivities (:func:`rate_sensitivities`) with each sample's
    own terms ``P J_r (dw/db) dt``, ``P J_r (dw/dx) dt`` (K, M, 3, 3), and the running sums
    ``S`` (K, M, 3, 3) of the first, the per-sample scale term ``Wz`` (K, M, 3) (sign as the
    basic model's) and the running sums ``X`` (K, M, 3, 3) of the second."""
    D_b, d_s, D_x = rate_sensitivities(w, s_z, ext)
    D_b = np.where(mask[..., None, None], D_b, 0.0)
    own_b, own_x = _times_sensitivity(Wg, D_b), _times_sensitivity(Wg, D_x)  # carry -D
    Wz = -np.einsum("kmij,kmj->kmi", Wg, d_s)
    return ((D_b, d_s, D_x, own_b, own_x), np.cumsum(own_b, axis=1), Wz,
            np.cumsum(own_x, axis=1))


def _times_sensitivity(M: np.ndarray, D: np.ndarray) -> np.ndarray:
    """``M @ D`` (..., 3, 3) for a rate sensitivity ``D`` of :func:`rate_sensitivities`
    (``d w / d b_g`` or ``d w / d x``): nonzero only on ``D[0, 0]``, ``D[1, 1]`` and the last
    column, so two column scales and one matrix-vector product."""
    out = np.empty(np.broadcast_shapes(M.shape, D.shape))
    out[..., 0] = M[..., 0] * D[..., None, 0, 0]
    out[..., 1] = M[..., 1] * D[..., None, 1, 1]
    out[..., 2] = np.einsum("...ij,...j->...i", M, D[..., :, 2])
    return out


def _corrected_alpha(alpha: np.ndarray, w: np.ndarray, s_z: float,
                     ext: np.ndarray | None) -> np.ndarray:
    """The raw angular acceleration (K, M, 3) through the gyro model's scale (and, extended,
    asymmetry and z sensitivity) [rad/s^2]."""
    a = alpha.copy()
    if ext is None:
        a[..., 2] /= 1.0 + s_z
        return a
    a[..., 2] /= 1.0 + s_z + 0.5 * ext[2] * np.sign(w[..., 2])
    a[..., 0] -= ext[0] * a[..., 2]
    a[..., 1] -= ext[1] * a[..., 2]
    return a


def _half_sums(S: np.ndarray, T: np.ndarray, X: np.ndarray, Wz: np.ndarray, Pprev_m: np.ndarray,
               dt: np.ndarray, sens: tuple[np.ndarray, ...], interval_mean: bool
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Extended model: the bias / scale / extra-term sums up to each sample's mid-time
    (``P J_r (dw/dp) dt`` summed over the earlier samples plus half of the sample's own;
    ``sens`` and ``Wz`` as :func:`_extended_sums` gives them)."""
    D_b, d_s, D_x, own_b, own_x = sens
    if not interval_mean:
        return S, T, X
    hdt = 0.5 * dt[..., None, None]
    return (S - own_b + _times_sensitivity(Pprev_m, D_b) * hdt,
            T - Wz - np.einsum("kmij,kmj->kmi", Pprev_m, d_s) * hdt[..., 0],
            X - own_x + _times_sensitivity(Pprev_m, D_x) * hdt)
