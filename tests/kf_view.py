"""The JSON contract of an Estimate as attributes (``res.heading_deg``, ``res.r1_m``, ...), so
the KF tests read the very numbers ``northfinder kf --json`` writes."""
from __future__ import annotations

from typing import Any

import numpy as np

from northfinder.graph.results import Estimate


class JsonView:
    """Attributes named as the JSON keys of ``est.to_json_dict()`` (lists as arrays)."""

    def __init__(self, est: Estimate) -> None:
        self.estimate = est
        for k, v in est.to_json_dict().items():
            setattr(self, k, np.array(v) if isinstance(v, list) and k != "notes" else v)

    def to_json_dict(self) -> dict[str, Any]:
        """The estimate's JSON dict."""
        return self.estimate.to_json_dict()

    def summary(self, truth: dict[str, Any] | None = None) -> str:
        """The estimate's summary table."""
        return self.estimate.summary(truth)


def run_kf_view(run_kf, *a: Any, **k: Any) -> JsonView:
    """``run_kf(*a, **k)`` seen through its JSON."""
    return JsonView(run_kf(*a, **k))


def assert_same_estimate(e: Estimate, ref: Estimate, rtol: float = 1e-12,
                         sigma_rtol: float = 1e-12) -> None:
    """Two KF estimates agree: values to ``rtol``, sigmas and the series to ``sigma_rtol``,
    and the same notes, flags, samples, duration and heading reference."""
    np.testing.assert_allclose(e.values, ref.values, rtol=rtol, atol=1e-15)
    np.testing.assert_allclose(e.sigmas, ref.sigmas, rtol=sigma_rtol, atol=1e-18)
    for k in ref.series:
        np.testing.assert_allclose(e.series[k], ref.series[k], rtol=sigma_rtol, atol=1e-15)
    assert (e.notes, e.observable, e.at_prior, e.samples, e.duration_s, e.heading_of) == \
        (ref.notes, ref.observable, ref.at_prior, ref.samples, ref.duration_s, ref.heading_of)
