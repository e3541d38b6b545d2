"""Estimate.to_dataframe: one row per parameter in the units of Estimate.summary, and a clear
ImportError naming the extra without pandas."""
from __future__ import annotations

import sys

import numpy as np
import pytest

from northfinder.factors.units import ARCSEC, DPH, MM, PPM, UG
from northfinder.graph import parameters as P
from northfinder.graph.results import Estimate


def _estimate() -> Estimate:
    """A hand-made estimate: heading -10 deg, known biases/arms, r2 not observable."""
    x = np.zeros(P.N_PARAMS)
    x[P.index("heading")] = np.deg2rad(-10.0)
    x[P.index("gyro_bias_x")] = 0.01 * DPH
    x[P.index("accel_bias_y")] = 50 * UG
    x[P.index("r1")] = 3 * MM
    x[P.index("gyro_z_scale")] = 10 * PPM
    s = np.full(P.N_PARAMS, 1e-6)
    s[P.index("heading")] = 20 * ARCSEC
    obs = {n: n != "r2" for n in P.NAMES}
    return Estimate(x, s, np.diag(s ** 2), obs, "fg-batch", 60.0, 12000, 1.0,
                    at_prior={"r2": "constant rate: merges with the x accelerometer bias"})


def test_rows_in_display_units() -> None:
    """Every parameter is one row, values and sigmas in summary()'s unit (attitude in degrees,
    heading wrapped), the SI value beside it."""
    pd = pytest.importorskip("pandas")
    df = _estimate().to_dataframe()
    assert list(df["name"]) == list(P.NAMES)
    assert list(df.columns) == ["name", "value", "sigma", "unit", "observable", "at_prior",
                                "value_si", "sigma_si", "si_unit"]
    row = df.set_index("name")
    assert row.loc["heading", "value"] == pytest.approx(350.0)
    assert row.loc["heading", "sigma"] == pytest.approx(20.0 / 3600.0)
    assert row.loc["heading", "unit"] == "deg"
    assert row.loc["gyro_bias_x", "value"] == pytest.approx(0.01)
    assert row.loc["gyro_bias_x", "unit"] == "deg/h"
    assert row.loc["accel_bias_y", "value"] == pytest.approx(50.0)
    assert row.loc["r1", "value"] == pytest.approx(3.0) and row.loc["r1", "unit"] == "mm"
    assert row.loc["gyro_z_scale", "value"] == pytest.approx(10.0)
    assert row.loc["r1", "value_si"] == pytest.approx(3e-3) and row.loc["r1", "si_unit"] == "m"
    assert not row.loc["r2", "observable"] and "constant rate" in row.loc["r2", "at_prior"]
    assert row.loc["r1", "observable"] and pd.isna(row.loc["r1", "at_prior"])


def test_rows_are_the_summary_table() -> None:
    """Each row's value, sigma and unit are the numbers and unit summary() prints for it."""
    pytest.importorskip("pandas")
    est = _estimate()
    lines = est.summary().splitlines()[2:2 + P.N_PARAMS]
    for p, line, (_, row) in zip(P.PARAMETERS, lines, est.to_dataframe().iterrows(),
                                 strict=True):
        assert line.startswith(p.label)
        assert f"{row['value']:>14.6g}{row['sigma']:>12.3g}  {row['unit']:<6}" in line


def test_without_pandas_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    """With pandas missing, the ImportError says which extra to install."""
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(ImportError, match=r"northfinder\[pandas\]"):
        _estimate().to_dataframe()
