"""The sliding window with the extended instrument model (mount tilt, x/y gyro z-sensitivity,
z asymmetry, encoder harmonics and latency) next to the batch on nav-fog-installed logs."""
from __future__ import annotations

import json

import numpy as np
import pytest

from northfinder.graph import parameters as P
from northfinder.graph.batch import smooth_batch
from northfinder.graph.model import ModelOptions
from northfinder.graph.window import iter_chunks, smooth_window
from tests.test_extended_model import _installed_log

EXTENDED = ModelOptions(instrument_model="extended")


@pytest.fixture(scope="module", params=[True, False], ids=["encoder", "no-encoder"])
def pair(request):
    """(window estimate, batch estimate) on a seeded 400 s nav-fog-installed log."""
    sc, log, noise = _installed_log(5, 400.0, encoder=request.param)
    b = smooth_batch(log, noise, EXTENDED, lat_rad=sc.latitude_rad)
    w = smooth_window(iter_chunks(log, 60.0), noise, EXTENDED, window_s=60.0,
                      lat_rad=sc.latitude_rad).estimate
    return w, b, request.param


def test_window_extended_agrees_with_the_batch(pair):
    """Window and batch with the extended model: heading within 0.02 sigma, every sigma within
    5 % (measured: 3e-3 / 1e-3 sigma, sigmas within 0.16 %, with and without an encoder),
    chi2/dof of both in [0.8, 1.3]."""
    w, b, _ = pair
    assert abs(w.values[0] - b.values[0]) < 0.02 * b.sigmas[0]
    np.testing.assert_allclose(w.sigmas, b.sigmas, rtol=0.05)
    for est in (w, b):
        assert 0.8 < est.extra["chi2_per_dof"] < 1.3
        assert est.values.shape == (P.N_PARAMS,)


def test_window_extended_reports_the_batch_instrument_block(pair):
    """The window's ``extra["instrument"]`` has the batch's entries, verdicts, values within
    0.5 sigma and sigmas within 5 %."""
    w, b, _ = pair
    assert w.extra["instrument_model"] == "extended"
    assert list(w.extra["instrument"]) == list(P.INSTRUMENT_NAMES)
    for name, bi in b.extra["instrument"].items():
        wi = w.extra["instrument"][name]
        assert wi["observable"] == bi["observable"], name
        assert abs(wi["value"] - bi["value"]) < 0.5 * bi["sigma"], name
        assert wi["sigma"] == pytest.approx(bi["sigma"], rel=0.05), name
        assert ("at_prior" in wi) == ("at_prior" in bi), name


def test_window_basic_model_has_no_instrument_block():
    """The basic window reports no instrument terms and the 14 parameters only."""
    sc, log, noise = _installed_log(5, 120.0)
    w = smooth_window(iter_chunks(log, 60.0), noise, ModelOptions(instrument_model="basic"),
                      window_s=60.0,
                      lat_rad=sc.latitude_rad).estimate
    assert "instrument" not in w.extra and w.values.shape == (P.N_PARAMS,)


def test_cli_window_extended_model(tmp_path):
    """``smooth --window 60 --extended-model`` exits 0 and writes the instrument block with
    positive sigmas to its JSON."""
    from northfinder.graph.cli.main import main

    log = tmp_path / "i.mcap"
    assert main(["simulate", "-o", str(log), "--duration", "120", "--quiet", "--seed", "2",
                 "--instrument", "nav-fog-installed"]) == 0
    out = tmp_path / "w.json"
    assert main(["smooth", str(log), "--window", "60", "--extended-model", "--json", str(out),
                 "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert d["instrument_model"] == "extended"
    assert list(d["instrument"]) == list(P.INSTRUMENT_NAMES)
    assert all(e["sigma"] > 0 for e in d["instrument"].values())
