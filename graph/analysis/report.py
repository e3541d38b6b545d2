"""A results report a person would rather look at than read: PNG plots and an index page.

Heading with ``+-3 sigma`` over time, arms and biases with sigma over time (from the sliding-window
series when there is one), whitened factor residuals ``e_i = Sigma_i^(-1/2) r_i(x*)`` at the
solution with their histogram against ``N(0, 1)`` (a right noise model gives unit spread), the table
angle and rate, and, when the log carries the simulator's truth, the errors ``(x - x_true)/sigma``.
Every file is written atomically (:mod:`graph.io.atomic`).
"""
from __future__ import annotations

import html
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from northfinder.factors.imu_log import ImuLog
from northfinder.factors.units import ARCSEC, DEG, DPH, MM, PPM, UG
from northfinder.graph import parameters as P
from northfinder.graph.analysis.figures import save_png, subplots
from northfinder.graph.analysis.instrument_table import (
    instrument_head,
    instrument_markdown,
    instrument_rows,
)
from northfinder.graph.io.atomic import atomic_open, write_json
from northfinder.graph.results import Estimate

#: most points drawn per curve (longer series are decimated for plotting only)
MAX_PLOT_POINTS = 20000
AXES_COLORS = ("tab:red", "tab:green", "tab:blue")


# --------------------------------------------------------------------------------------------
# residuals
# --------------------------------------------------------------------------------------------
def whitened_residuals(sol: Any, log: ImuLog) -> dict[str, dict[str, np.ndarray]]:
    """Whitened residuals of every data factor at the solution, grouped by kind.

    Parameters
    ----------
    sol : graph.batch.Solution
        Solved graph (factors, solution state, keyframes).
    log : ImuLog
        The log (for keyframe times).

    Returns
    -------
    dict
        ``{"rotation" | "accelerometer" | "encoder" | "axis": {"t_s": (n,), "e": (n, d)}}`` with
        ``e`` the whitened residual components (dimensionless, ~N(0, 1); before the Huber
        weight), at the interval's middle (rotation) or its first keyframe. Priors and the
        gauges (which fix the yaw's origin, not a measurement) are left out.
    """
    from northfinder.graph.linearize import Layout, rows_by_kind

    stack = sol.built.stack
    t_kf = log.t[np.asarray(sol.built.kf)]
    res = {}
    for kind, rows in rows_by_kind(stack, sol.state, Layout.of(stack)).items():
        if kind == "gauge":
            continue
        k = np.asarray(rows.k)
        t = 0.5 * (t_kf[k] + t_kf[k + 1]) if kind == "rotation" else t_kf[k]
        res[kind] = {"t_s": np.asarray(t, float), "e": np.asarray(rows.e, float)}
    return res


# --------------------------------------------------------------------------------------------
# plotting helpers
# --------------------------------------------------------------------------------------------
def _save(fig: Any, path: Path) -> None:
    save_png(fig, path, dpi=100)


def _thin(n: int) -> slice:
    return slice(None, None, max(1, int(math.ceil(n / MAX_PLOT_POINTS))))


def _band(ax: Any, t: np.ndarray, y: np.ndarray, s: np.ndarray, color: str, label: str,
          k: float = 3.0) -> None:
    ax.plot(t, y, color=color, lw=1.4, label=label)
    ax.fill_between(t, y - k * s, y + k * s, color=color, alpha=0.18, lw=0,
                    label=f"{label} +-{k:g} sigma" if label else None)


def _heading_wrap(d_deg: np.ndarray) -> np.ndarray:
    return (np.asarray(d_deg) + 180.0) % 360.0 - 180.0


def _truth_arms(truth: dict[str, Any] | None) -> list[float | None]:
    if not truth or "r1_m" not in truth:
        return [None] * 4
    oa = truth.get("outer_arm_m", [None, None])
    return [truth.get("r1_m"), truth.get("r2_m"), oa[0], oa[1]]


# --------------------------------------------------------------------------------------------
# the figures
# --------------------------------------------------------------------------------------------
def plot_table(log: ImuLog, path: Path) -> None:
    """Table angle [deg] (encoder, else the integrated z gyro) and rate [deg/s] over time."""
    fig, (a1, a2) = subplots(2, 1, figsize=(10, 6), sharex=True, constrained_layout=True)
    sl = _thin(log.n)
    if log.has_encoder:
        se = _thin(len(log.t_encoder))
        a1.plot(log.t_encoder[se], np.unwrap(log.theta_encoder)[se] / DEG, color="k", lw=1.2)
        a1.set_title("encoder angle theta", fontsize=10)
    else:
        dt = np.diff(log.t, prepend=log.t[0])
        wz = log.omega_ib_b[:, 2]
        a1.plot(log.t[sl], np.cumsum((wz - np.median(wz) * (np.ptp(wz) < 1e-3)) * dt)[sl] / DEG,
                color="k", lw=1.2)
        a1.set_title("integrated z gyro (the log has no encoder)", fontsize=10)
    a1.set_ylabel("table angle theta [deg]")
    a1.grid(alpha=0.3)
    a2.plot(log.t[sl], log.omega_ib_b[sl, 2] / DEG, color="tab:blue", lw=1.0)
    a2.set_title("z gyro = table rate + earth rate + bias", fontsize=10)
    a2.set_ylabel("table rate [deg/s]")
    a2.set_xlabel("time since first sample [s]")
    a2.grid(alpha=0.3)
    fig.suptitle(f"table motion: {log.duration_s:.0f} s at {log.rate_hz:.0f} Hz")
    _save(fig, path)


def plot_heading(est: Estimate, series: dict[str, np.ndarray] | None,
                 truth: dict[str, Any] | None, path: Path) -> None:
    """Heading relative to the final estimate [arcsec] with +-3 sigma over time."""
    fig, ax = subplots(figsize=(10, 5), constrained_layout=True)
    h0 = est.heading / DEG % 360.0
    s0 = est.heading_sigma / ARCSEC
    if series is not None and len(series.get("t_s", [])):
        t = np.asarray(series["t_s"])
        y = _heading_wrap(np.asarray(series["heading_deg"]) - h0) * 3600.0
        s = np.asarray(series["heading_sigma_deg"]) * 3600.0
        _band(ax, t, y, s, "tab:blue", "sliding-window estimate")
        t_end = (t[0], t[-1])
    else:
        t_end = (0.0, est.duration_s)
        ax.text(0.5, 0.92, "batch solution: one value for the whole log (run with --window S "
                "for the estimate over time)", transform=ax.transAxes, ha="center", fontsize=9)
    ax.axhline(0.0, color="k", lw=1.2, label=f"final estimate {h0:.5f} deg")
    ax.axhspan(-3 * s0, 3 * s0, color="0.5", alpha=0.15, label=f"final +-3 sigma "
                                                               f"(sigma = {s0:.3g} arcsec)")
    if truth is not None and "heading_deg" in truth and est.heading_of == "base":
        d = float(_heading_wrap(truth["heading_deg"] - h0)) * 3600.0
        ax.axhline(d, color="tab:red", ls="--", lw=1.5,
                   label=f"truth {truth['heading_deg']:.5f} deg")
    ax.set_xlim(*t_end)
    ax.set_xlabel("time since first sample [s]")
    ax.set_ylabel(f"heading - {h0:.5f} deg [arcsec]")
    what = "base (encoder)" if est.heading_of == "base" else "IMU at the first sample"
    ax.set_title(f"heading of the {what}: {h0:.5f} deg +- {s0:.3g} arcsec (1 sigma)")
    if series is not None and len(series.get("t_s", [])):
        lo = min(-4 * s0, float(np.nanpercentile(y - 3 * s, 2)))
        hi = max(4 * s0, float(np.nanpercentile(y + 3 * s, 98)))
        ax.set_ylim(lo, hi)
    ax.legend(loc="lower right", fontsize=9)
    ax.grid(alpha=0.3)
    _save(fig, path)


def plot_arms(est: Estimate, series: dict[str, np.ndarray] | None,
              truth: dict[str, Any] | None, path: Path) -> None:
    """Inner arms r1, r2 [mm] over time (series) and all four arms with +-3 sigma (final)."""
    has_series = series is not None and "r1_m" in series and len(series["t_s"])
    fig, axes = subplots(1, 3 if has_series else 1, figsize=(14 if has_series else 7, 4.5),
                         constrained_layout=True, squeeze=False)
    axes = axes[0]
    tarm = _truth_arms(truth)
    if has_series:
        t = np.asarray(series["t_s"])
        for ax, nm, i, c in ((axes[0], "r1", 0, "tab:red"), (axes[1], "r2", 1, "tab:green")):
            _band(ax, t, np.asarray(series[f"{nm}_m"]) / MM,
                  np.asarray(series[f"{nm}_sigma_m"]) / MM, c, f"{nm} estimate")
            if tarm[i] is not None:
                ax.axhline(tarm[i] / MM, color="k", ls="--", lw=1.2, label=f"truth {nm}")
            ax.set_xlabel("time since first sample [s]")
            ax.set_ylabel(f"inner arm {nm} [mm]")
            ax.set_title(f"{nm} over time (+-3 sigma)")
            ax.legend(fontsize=8)
            ax.grid(alpha=0.3)
    ax = axes[-1]
    keys = P.ARM_NAMES
    names = [P.BY_NAME[k].label for k in keys]
    x = np.arange(4)
    v, s = est.arms / MM, est.arms_sigma / MM
    for j in range(4):
        obs = est.observable.get(keys[j], True)
        ax.errorbar([x[j]], [0.0], yerr=[3 * s[j]], fmt="o", capsize=6,
                    color="tab:blue" if obs else "0.6",
                    label=("estimate +-3 sigma" if j == 0 else None))
        if not obs:
            ax.annotate("not observable\n(at prior)", (x[j], 0.0), textcoords="offset points",
                        xytext=(0, 12), ha="center", fontsize=8, color="0.4")
    if any(a is not None for a in tarm):
        ax.plot(x, [np.nan if a is None else a / MM - v[j] for j, a in enumerate(tarm)], "x",
                color="tab:red", ms=10, mew=2, label="truth")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xticks(x, [f"{n}\n{v[j]:.3f} mm" for j, n in enumerate(names)])
    ax.set_ylabel("arm - estimate [mm]")
    ax.set_title("final arms (value under each name), +-3 sigma", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.suptitle("accelerometer lever arms (inner r1, r2 and outer arm d)")
    _save(fig, path)


def plot_biases(est: Estimate, series: dict[str, np.ndarray] | None,
                truth: dict[str, Any] | None, path: Path) -> None:
    """Accelerometer biases [ug] over time (series); final gyro and accel biases [deg/h, ug]."""
    has_series = series is not None and "accel_bias_mps2" in series and len(series["t_s"])
    fig, axes = subplots(1, 3 if has_series else 2, figsize=(15 if has_series else 11, 4.5),
                         constrained_layout=True)
    tb = np.asarray(truth["accel_bias_mps2"]) if truth and "accel_bias_mps2" in truth else None
    tg = np.asarray(truth["gyro_bias_radps"]) if truth and "gyro_bias_radps" in truth else None
    if has_series:
        ax = axes[0]
        t = np.asarray(series["t_s"])
        B = np.asarray(series["accel_bias_mps2"]) / UG
        S = np.asarray(series["accel_bias_sigma_mps2"]) / UG
        for i, c in enumerate(AXES_COLORS):
            _band(ax, t, B[:, i], S[:, i], c, f"{'xyz'[i]}")
            if tb is not None:
                ax.axhline(tb[i] / UG, color=c, ls="--", lw=1)
        ax.set_xlabel("time since first sample [s]")
        ax.set_ylabel("accelerometer bias [ug]")
        ax.set_title("accelerometer bias over time (+-3 sigma; dashed: truth)")
        ax.legend(fontsize=8, ncol=2)
        ax.grid(alpha=0.3)
    for ax, vals, sig, tv, unit, scale, what, key in (
            (axes[-2], est.gyro_bias, est.gyro_bias_sigma, tg, "deg/h", DPH, "gyro", "gyro_bias"),
            (axes[-1], est.accel_bias, est.accel_bias_sigma, tb, "ug", UG, "accelerometer",
             "accel_bias")):
        for i, c in enumerate(AXES_COLORS):
            obs = est.observable.get(f"{key}_{'xyz'[i]}", True)
            ax.errorbar([i], [vals[i] / scale], yerr=[3 * sig[i] / scale], fmt="o", capsize=6,
                        color=c if obs else "0.6")
            if not obs:
                ax.annotate("at prior", (i, vals[i] / scale), textcoords="offset points",
                            xytext=(8, 0), fontsize=8, color="0.4")
        if tv is not None:
            ax.plot(range(3), tv / scale, "x", color="k", ms=10, mew=2, label="truth")
            ax.legend(fontsize=8)
        ax.set_xticks(range(3), ["x", "y", "z"])
        ax.set_ylabel(f"{what} bias [{unit}]")
        ax.set_title(f"final {what} bias (+-3 sigma)")
        ax.grid(alpha=0.3)
    fig.suptitle("sensor biases")
    _save(fig, path)


def plot_residuals(res: dict[str, dict[str, np.ndarray]], path_t: Path, path_h: Path) -> None:
    """Whitened residuals over time per factor kind, and their histogram against N(0, 1)."""
    kinds = [k for k in ("rotation", "accelerometer", "encoder", "axis") if k in res]
    fig, axes = subplots(len(kinds), 1, figsize=(10, 2.6 * len(kinds) + 0.6), sharex=True,
                         constrained_layout=True, squeeze=False)
    for ax, k in zip(axes[:, 0], kinds, strict=True):
        t, E = res[k]["t_s"], res[k]["e"]
        for j in range(E.shape[1]):
            c = AXES_COLORS[j] if E.shape[1] <= 3 else "tab:blue"
            ax.plot(t, E[:, j], ".", ms=2, color=c, alpha=0.6,
                    label=f"component {j + 1}" if E.shape[1] <= 3 else None)
        if E.shape[1] <= 3:
            ax.legend(fontsize=7, loc="upper right", markerscale=4)
        ax.axhline(3, color="0.4", ls=":", lw=1)
        ax.axhline(-3, color="0.4", ls=":", lw=1)
        rms = float(np.sqrt(np.nanmean(E ** 2)))
        ax.set_ylabel("whitened [sigma]")
        ax.set_title(f"{k} factors: {E.shape[0]} x {E.shape[1]} components, RMS {rms:.2f} "
                     "(1 = noise model right); dotted +-3", fontsize=10)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time since first sample [s]")
    fig.suptitle("whitened factor residuals at the solution")
    _save(fig, path_t)

    fig, axes = subplots(1, len(kinds), figsize=(4.2 * len(kinds), 4),
                         constrained_layout=True, squeeze=False)
    z = np.linspace(-5, 5, 400)
    pdf = np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)
    for ax, k in zip(axes[0], kinds, strict=True):
        e = res[k]["e"].ravel()
        e = e[np.isfinite(e)]
        lim = max(5.0, float(np.percentile(np.abs(e), 99.9)) if e.size else 5.0)
        ax.hist(np.clip(e, -lim, lim), bins=60, range=(-lim, lim), density=True,
                color="tab:blue", alpha=0.6, label=f"{e.size} components")
        ax.plot(z, pdf, color="k", lw=1.5, label="N(0, 1)")
        ax.set_xlabel("whitened residual [sigma]")
        ax.set_ylabel("density")
        ax.set_title(f"{k}: std {np.std(e):.2f}", fontsize=10)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle("residual histograms against the standard normal")
    _save(fig, path_h)


def error_table(est: Estimate, truth: dict[str, Any]) -> list[tuple[str, float, float, bool]]:
    """(name, error in sigmas, error in display units, observable) per parameter with truth."""
    rows = []
    if "heading_deg" in truth and est.heading_of == "base":
        e = float(_heading_wrap(est.heading / DEG - truth["heading_deg"])) * DEG
        rows.append(("heading", e / est.heading_sigma, e / ARCSEC, est.observable["heading"]))
    for nm, val, sig in (("pitch", est.pitch, est.pitch_sigma), ("roll", est.roll, est.roll_sigma)):
        if f"{nm}_deg" in truth and est.heading_of == "base":
            e = val - truth[f"{nm}_deg"] * DEG
            rows.append((nm, e / sig, e / ARCSEC, est.observable[nm]))
    for key, tv, v, s, scale in (("gyro_bias", truth.get("gyro_bias_radps"), est.gyro_bias,
                                  est.gyro_bias_sigma, DPH),
                                 ("accel_bias", truth.get("accel_bias_mps2"), est.accel_bias,
                                  est.accel_bias_sigma, UG)):
        if tv is None:
            continue
        for i, ax in enumerate("xyz"):
            e = float(v[i] - tv[i])
            rows.append((f"{key}_{ax}", e / s[i], e / scale, est.observable[f"{key}_{ax}"]))
    for j, (nm, tv) in enumerate(zip(P.ARM_NAMES, _truth_arms(truth), strict=True)):
        if tv is not None:
            e = float(est.arms[j] - tv)
            rows.append((nm, e / est.arms_sigma[j], e / MM, est.observable[nm]))
    if "gyro_z_scale" in truth:
        e = est.gyro_z_scale - float(truth["gyro_z_scale"])
        rows.append(("gyro_z_scale", e / est.gyro_z_scale_sigma, e / PPM,
                     est.observable["gyro_z_scale"]))
    return rows


def _unit(name: str) -> str:
    """Display unit of parameter ``name`` (graph.parameters), '' for other names."""
    p = P.BY_NAME.get(name)
    return "" if p is None else p.display_unit


def plot_errors(est: Estimate, series: dict[str, np.ndarray] | None, truth: dict[str, Any],
                path: Path) -> None:
    """Errors against the truth in sigmas (bar chart) and the heading error over time."""
    rows = error_table(est, truth)
    has_series = (series is not None and len(series.get("t_s", [])) and "heading_deg" in truth
                  and est.heading_of == "base")
    fig, axes = subplots(1, 2 if has_series else 1, figsize=(15 if has_series else 9, 5),
                         constrained_layout=True, squeeze=False)
    ax = axes[0, 0]
    z = np.array([r[1] for r in rows])
    cols = ["tab:blue" if r[3] else "0.6" for r in rows]
    y = np.arange(len(rows))
    ax.barh(y, np.clip(z, -6, 6), color=cols)
    ax.set_yticks(y, [f"{r[0]} ({r[2]:+.3g} {_unit(r[0])})" for r in rows], fontsize=8)
    ax.invert_yaxis()
    for k, ls in ((1, ":"), (3, "--")):
        ax.axvline(k, color="0.3", ls=ls, lw=1)
        ax.axvline(-k, color="0.3", ls=ls, lw=1)
    ax.set_xlim(-6, 6)
    ax.set_xlabel("(estimate - truth) / sigma   (clipped at +-6; grey: not observable)")
    ax.set_title("errors against the simulator truth (dotted 1 sigma, dashed 3 sigma)")
    ax.grid(alpha=0.3, axis="x")
    if has_series:
        ax = axes[0, 1]
        t = np.asarray(series["t_s"])
        e = _heading_wrap(np.asarray(series["heading_deg"]) - truth["heading_deg"]) * 3600.0
        s = np.asarray(series["heading_sigma_deg"]) * 3600.0
        ax.plot(t, e, color="tab:blue", lw=1.4, label="heading error")
        ax.fill_between(t, -3 * s, 3 * s, color="tab:blue", alpha=0.15, label="+-3 sigma")
        ax.axhline(0, color="k", lw=1)
        ax.set_xlabel("time since first sample [s]")
        ax.set_ylabel("heading - truth [arcsec]")
        ax.set_title("heading error over time")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    _save(fig, path)


# --------------------------------------------------------------------------------------------
# the index page
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Report:
    """What :func:`write_report` wrote."""

    directory: Path
    files: tuple[str, ...]   #: file names inside ``directory``


CAPTIONS = {
    "heading.png": "Heading of the base with +-3 sigma over time (relative to the final value).",
    "arms.png": "Accelerometer lever arms: inner r1, r2 over time and all four arms at the end.",
    "biases.png": "Accelerometer biases over time and the final gyro and accelerometer biases.",
    "residuals.png": "Whitened factor residuals at the solution over time (unit spread if the "
                     "noise model is right).",
    "residual_hist.png": "Histogram of the whitened residuals against N(0, 1).",
    "table.png": "Table angle and rate over the log.",
    "errors.png": "Errors against the simulator truth, in sigmas (and the heading error over "
                  "time).",
}


NO_RESIDUALS = ("Residual plots: not available for this result (the sliding-window smoother "
                "keeps no final graph); run the report without --window for them.")


def _summary_rows(est: Estimate, truth: dict[str, Any] | None) -> list[list[str]]:
    errs = {r[0]: r for r in error_table(est, truth)} if truth else {}
    tarm = _truth_arms(truth)
    out = []

    def row(key: str, label: str, v: float, s: float, unit: str, tv: float | None) -> None:
        obs = est.observable.get(key, True)
        r = [label, f"{v:.7g}", f"{s:.3g}", unit]
        if truth is not None:
            r.append("" if tv is None else f"{tv:.7g}")
            r.append(f"{errs[key][1]:+.2f}" if key in errs else "")
        r.append("yes" if obs else "no (at prior)")
        out.append(r)

    base = est.heading_of == "base"
    row("heading", "heading", est.heading / DEG % 360, est.heading_sigma / ARCSEC / 3600, "deg",
        truth.get("heading_deg") if truth and base else None)
    row("pitch", "pitch", est.pitch / DEG, est.pitch_sigma / DEG, "deg",
        truth.get("pitch_deg") if truth and base else None)
    row("roll", "roll", est.roll / DEG, est.roll_sigma / DEG, "deg",
        truth.get("roll_deg") if truth and base else None)
    tg = truth.get("gyro_bias_radps") if truth else None
    tb = truth.get("accel_bias_mps2") if truth else None
    for i, ax in enumerate("xyz"):
        row(f"gyro_bias_{ax}", f"gyro bias {ax}", est.gyro_bias[i] / DPH,
            est.gyro_bias_sigma[i] / DPH, "deg/h", None if tg is None else tg[i] / DPH)
    for i, ax in enumerate("xyz"):
        row(f"accel_bias_{ax}", f"accel bias {ax}", est.accel_bias[i] / UG,
            est.accel_bias_sigma[i] / UG, "ug", None if tb is None else tb[i] / UG)
    for j, key in enumerate(P.ARM_NAMES):
        row(key, P.BY_NAME[key].label, est.arms[j] / MM, est.arms_sigma[j] / MM, "mm",
            None if tarm[j] is None else tarm[j] / MM)
    ts = truth.get("gyro_z_scale") if truth else None
    row("gyro_z_scale", "z-gyro scale", est.gyro_z_scale / PPM, est.gyro_z_scale_sigma / PPM,
        "ppm", None if ts is None else ts / PPM)
    return out


def _html_table(head: list[str], rows: list[list[str]]) -> list[str]:
    """An HTML table of ``rows`` under the column names ``head``, escaped."""
    e = html.escape
    return ["<table>", "<tr>" + "".join(f"<th>{e(c)}</th>" for c in head) + "</tr>",
            *("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in rows),
            "</table>"]


def _index_texts(log: ImuLog, est: Estimate, truth: dict[str, Any] | None,
                 figs: list[str], title: str) -> tuple[str, str]:
    head = ["parameter", "estimate", "sigma", "unit"]
    if truth is not None:
        head += ["truth", "error/sigma"]
    head.append("observable")
    rows = _summary_rows(est, truth)
    hs = est.heading_sigma / ARCSEC
    intro = (f"{est.method}: {log.n} samples, {log.duration_s:.1f} s at {log.rate_hz:.0f} Hz; "
             f"heading {est.heading / DEG % 360:.5f} deg +- {hs:.3g} arcsec (1 sigma) of the "
             + ("base (encoder)" if est.heading_of == "base" else "IMU at the first sample")
             + f"; solved in {est.runtime_s:.1f} s.")
    md = [f"# {title}", "", intro, "",
          "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    md += ["| " + " | ".join(r) + " |" for r in rows]
    md.append("")
    if truth is not None:
        md += ["Truth: the simulator's record in the log (the estimator did not read it).", ""]
    md += instrument_markdown(est.extra, truth)
    md += [f"- note: {n}" for n in est.notes]
    if est.notes:
        md.append("")
    if "residuals.png" not in figs:
        md += [NO_RESIDUALS, ""]
    for f in figs:
        md += [f"## {f[:-4].replace('_', ' ')}", "", CAPTIONS.get(f, ""), "", f"![{f}]({f})", ""]
    md += ["Full result: [estimate.json](estimate.json)", ""]
    e = html.escape
    h = ["<!DOCTYPE html>", "<html><head><meta charset='utf-8'>", f"<title>{e(title)}</title>",
         "<style>body{font-family:sans-serif;max-width:1200px;margin:auto}"
         "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:3px 8px;"
         "text-align:right}td:first-child{text-align:left}img{max-width:100%}</style>",
         "</head><body>", f"<h1>{e(title)}</h1>", f"<p>{e(intro)}</p>", *_html_table(head, rows)]
    irows = instrument_rows(est.extra, truth)
    if irows:
        h += ["<h2>extended instrument model</h2>", *_html_table(instrument_head(truth), irows)]
    h += [f"<p>note: {e(n)}</p>" for n in est.notes]
    if "residuals.png" not in figs:
        h.append(f"<p>{e(NO_RESIDUALS)}</p>")
    for f in figs:
        h += [f"<h2>{e(f[:-4].replace('_', ' '))}</h2>", f"<p>{e(CAPTIONS.get(f, ''))}</p>",
              f"<img src='{e(f)}' alt='{e(f)}'>"]
    h += ["<p>Full result: <a href='estimate.json'>estimate.json</a></p>", "</body></html>"]
    return "\n".join(md), "\n".join(h) + "\n"


def write_report(log: ImuLog, estimate: Estimate, series: dict[str, np.ndarray] | None,
                 out_dir: str | Path, truth: dict[str, Any] | None = None, *,
                 residuals: dict[str, dict[str, np.ndarray]] | None = None,
                 title: str | None = None, progress: Any = None) -> Report:
    """Write the plots, ``estimate.json``, ``index.md`` and ``index.html`` into ``out_dir``.

    Parameters
    ----------
    log : ImuLog
        The log the estimate came from.
    estimate : Estimate
        The result.
    series : dict or None
        Sliding-window time series (``t_s``, ``heading_deg``, ``heading_sigma_deg``, ``r1_m``,
        ``r1_sigma_m``, ``r2_m``, ``r2_sigma_m``, ``accel_bias_mps2`` (n, 3),
        ``accel_bias_sigma_mps2`` (n, 3)); None for a batch result.
    out_dir : str or Path
        Report directory (created).
    truth : dict or None
        The log's simulator truth; error plots only when given.
    residuals : dict, optional
        :func:`whitened_residuals` of the solution; no residual plots without it.
    title : str, optional
        Page title.
    progress : callable, optional
        Called with each file name before it is drawn.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"report directory {out} exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    step = progress or (lambda _n: None)
    figs: list[str] = []

    def fig(name: str, fn: Any, *a: Any) -> None:
        step(name)
        fn(*a)
        figs.append(name)

    fig("heading.png", plot_heading, estimate, series, truth, out / "heading.png")
    fig("arms.png", plot_arms, estimate, series, truth, out / "arms.png")
    fig("biases.png", plot_biases, estimate, series, truth, out / "biases.png")
    if residuals:
        step("residuals.png")
        plot_residuals(residuals, out / "residuals.png", out / "residual_hist.png")
        figs += ["residuals.png", "residual_hist.png"]
    fig("table.png", plot_table, log, out / "table.png")
    if truth is not None:
        fig("errors.png", plot_errors, estimate, series, truth, out / "errors.png")
    d = estimate.to_json_dict()
    if series is not None:
        d["series"] = {k: np.asarray(v).tolist() for k, v in series.items()}
    if truth is not None:
        d["truth"] = truth
    write_json(out / "estimate.json", d)
    md, page = _index_texts(log, estimate, truth, figs, title or "northfinder report")
    with atomic_open(out / "index.md", "w") as fh:
        fh.write(md)
    with atomic_open(out / "index.html", "w") as fh:
        fh.write(page)
    return Report(out, tuple(figs) + ("estimate.json", "index.md", "index.html"))


__all__ = ["write_report", "whitened_residuals", "Report", "plot_heading", "plot_arms",
           "plot_biases", "plot_residuals", "plot_table", "plot_errors", "error_table"]
