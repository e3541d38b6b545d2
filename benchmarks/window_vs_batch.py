"""The window against the batch on one log::

    ratio = sigma_window(heading) / sigma_batch(heading),   met when |ratio - 1| <= 5 %

``fg-window`` is what ``northfinder smooth LOG --window 120`` runs on a log, composed from the
graph functions the command uses (benchmarks sit below the CLI and northfinder.api layers).
"""
from __future__ import annotations

from typing import Any

#: the window's lag [s] (``smooth --window 120``)
WINDOW_S: float = 120.0
#: largest |window sigma / batch sigma - 1| accepted
MAX_WINDOW_SIGMA_DEV: float = 0.05


def window_method(log, window_s: float = WINDOW_S) -> dict[str, Any]:
    """What ``northfinder smooth LOG --window window_s`` runs on the log ``log`` (graph.inputs'
    rules as the batch; the noise levels and base model from the log's first
    graph.noise_fit.HEAD_S seconds, then the window: graph.noise_fit.window_adaptive), as its
    JSON dict with the head's notes first."""
    from northfinder.graph.inputs import latitude_rad, model_options, resolve_noise
    from northfinder.graph.noise_fit import window_of_log

    site_noise, _, _ = resolve_noise(None, log.site)
    opts = model_options(motion_log=log, tilt_log=log, rate_hz=log.rate_hz)
    res, _ = window_of_log(log, site_noise, opts, window_s=window_s,
                           lat_rad=latitude_rad(None, log.site))
    est = res.estimate
    return est.to_json_dict()


def add_sigma_ratio(records: list[dict[str, Any]]) -> None:
    """Set ``sigma_ratio`` = window heading sigma / batch (``fg-smooth``) heading sigma on the
    ``fg-window`` record of one log's ``records`` when both succeeded."""
    by = {r["method"]: r for r in records}
    w, b = by.get("fg-window"), by.get("fg-smooth")
    if w and b and w["ok"] and b["ok"]:
        w["sigma_ratio"] = w["heading_sigma_rad"] / b["heading_sigma_rad"]


def window_criteria(w: dict[str, Any], add: Any) -> None:
    """The window's two criteria (its row ``w``): heading sigma within
    :data:`MAX_WINDOW_SIGMA_DEV` of the batch's on every log, heading NEES in its band."""
    if not w.get("ok") or "sigma_dev_max" not in w:
        add("window σ within 5 %", False, "no window run with a batch run on the same log")
        add("window NEES in band", False, "no successful window run")
        return
    add("window σ within 5 %", w["sigma_dev_max"] <= MAX_WINDOW_SIGMA_DEV,
        f"|ratio - 1| median {w['sigma_dev_median']:.3f}, max {w['sigma_dev_max']:.3f} "
        f"(n {w['sigma_ratio_n']})")
    add("window NEES in band", w["nees_ok"],
        f"{w['nees']:.2f} in [{w['nees_lo']:.2f}, {w['nees_hi']:.2f}]")
