"""Benchmarks: Cramer-Rao bound, the paper's closed forms, Monte Carlo plumbing, quick runs."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from northfinder.benchmarks import common as C
from northfinder.benchmarks import crb as CRB
from northfinder.benchmarks import mc as MC
from northfinder.benchmarks import paper as PAPER
from northfinder.factors.imu_noise import NAVGRADE
from northfinder.factors.units import DEG, MG, MM
from northfinder.graph.cli.main import main as cli


def test_crb_matches_gyrocompass_bound_on_continuous_rotation():
    """On a full-turn continuous profile the heading CRB is within 10 % of N/(Ω cos φ √T)."""
    sc = C.make_scenario("constant", 0, 120.0)
    r = CRB.crb(sc, NAVGRADE, block=4)
    assert r.get("heading") == pytest.approx(r.gyrocompass, rel=0.10)
    assert r.get("heading") >= 0.98 * r.gyrocompass  # a bound can only be approached


def test_crb_of_a_linear_parameter_is_exact():
    """With only the x-accelerometer bias free, the CRB is N_a / sqrt(T) (differences exact)."""
    sc = C.make_scenario("reciprocating", 0, 30.0)
    r = CRB.crb(sc, NAVGRADE, priors=False, free=["accel_bias_x"])
    T = (sc.n_samples - 1) / sc.rate_hz
    assert r.get("accel_bias_x") == pytest.approx(NAVGRADE.accelerometer_noise_density
                                                  / math.sqrt(T), rel=1e-6)


def test_crb_constant_rate_leaves_r1_to_the_bias_prior_but_reciprocating_pins_it():
    """Constant rate merges r1 with the bias (large CRB); varying rate makes r1 observable."""
    free = ["accel_bias_x", "r1", "heading", "gyro_bias_x", "gyro_bias_y"]
    rc = CRB.crb(C.make_scenario("constant", 0, 60.0), NAVGRADE, block=4, free=free)
    rr = CRB.crb(C.make_scenario("indexed-4", 0, 60.0), NAVGRADE, block=4, free=free)
    assert rr.get("r1") < 0.2 * rc.get("r1")


def test_crb_rejects_bad_block():
    """A non-positive block size is refused with a clear message."""
    with pytest.raises(ValueError, match="block"):
        CRB.crb(C.make_scenario("constant", 0, 10.0), NAVGRADE, block=0)


def test_eq18_paper_example_closed_form_and_simulation():
    """Eq. 18's example is 1.53 mg (paper: about 1.5) and the simulator rectifies exactly that."""
    cf = PAPER.eq18_bias(0.1 * DEG, 50.0, 0.1)
    assert cf / MG == pytest.approx(1.533, abs=2e-3)
    sm = PAPER.simulated_eq18_bias(0.1 * DEG, 50.0, 0.1, periods=2)
    assert sm == pytest.approx(cf, rel=1e-6)


def test_eq9_velocity_increment_independent_of_rotation_centre():
    """Eq. 9/13: per-period Δv = -4 r W f1(φ0) on each axis, for any outer arm."""
    phi0, f = 10.0 * DEG, 1.0
    cx, cy = PAPER.eq9_dv(phi0, f, 0.05), PAPER.eq9_dv(phi0, f, 0.03)
    for d in [(0.0, 0.0), (0.04, -0.03)]:
        dv = PAPER.simulated_eq9_dv(phi0, f, 0.05, 0.03, d, n_grid=4001)
        assert dv[0] == pytest.approx(cx, rel=1e-5)
        assert dv[1] == pytest.approx(cy, rel=1e-5)


def test_f1_small_argument():
    """f1(x, 0, π/2) ≈ π x² / 4 for small x (series of eq. 7)."""
    x = 1e-3
    assert PAPER.f1(x, 0.0, math.pi / 2) == pytest.approx(math.pi * x * x / 4, rel=1e-6)


def test_free_inertial_arms_bounded_and_compensation_shrinks_oscillation():
    """Fig. 5: arms ignored -> bounded position, big velocity oscillation; compensated -> tiny."""
    from northfinder.sim import ImuErrors, Scenario, reciprocate, simulate

    sc = Scenario.with_arms(C.LATITUDE_RAD, 80.0, 0.5, 0.0, 0.0,
                            reciprocate(10 * DEG, 1.0, 90.0), ImuErrors.preset("ideal"),
                            0.03, 0.03, (0.01, -0.008), encoder=None)
    log = simulate(sc)
    ign = PAPER.free_inertial(log, None)
    comp = PAPER.free_inertial(log, np.array([0.03, 0.03, 0.01, -0.008]))
    v_ign = np.max(np.abs(ign["v"]))
    v_comp = np.max(np.abs(comp["v"]))
    assert v_ign > 5e-3                 # r w ~ 5 mm/s
    assert v_comp < 0.01 * v_ign
    p = np.linalg.norm(ign["p"], axis=1)
    assert np.max(p) < 2.0 * v_ign * 60.0   # bounded: no growth beyond one leg's excursion


def test_nees_band_contains_one_and_narrows():
    """The chi2(n)/n 95 % band contains 1 and narrows with n."""
    lo10, hi10 = C.nees_band(10)
    lo100, hi100 = C.nees_band(100)
    assert lo10 < 1 < hi10 and lo100 < 1 < hi100
    assert hi100 - lo100 < hi10 - lo10
    assert C.nees_band(20) == pytest.approx((0.4795, 1.7085), abs=1e-3)


def _rec(profile, method, seed, err, sig, ok=True):
    if not ok:
        return {"profile": profile, "method": method, "seed": seed, "ok": False,
                "error": "ValueError: boom", "runtime_s": 0.1}
    return {"profile": profile, "method": method, "seed": seed, "ok": True, "error": None,
            "heading_err_rad": err, "heading_sigma_rad": sig, "r1_err_m": 1e-4,
            "r2_err_m": math.nan, "accel_bias_err_mps2": [1e-6, 0.0, 0.0], "runtime_s": 2.0,
            "duration_s": 600.0}


def test_summarise_counts_failures_and_flags_nees():
    """Failed runs are counted with their reason; an overconfident sigma puts NEES out of band."""
    rng = np.random.default_rng(3)
    recs = [_rec("reciprocating", "fg-batch", s, float(e), 1e-4)
            for s, e in enumerate(rng.normal(0, 1e-4, 30))]
    recs += [_rec("reciprocating", "kf-none", s, float(e), 1e-5)   # sigma 10x too small
             for s, e in enumerate(rng.normal(5e-4, 1e-4, 30))]
    recs.append(_rec("reciprocating", "kf-none", 99, 0, 0, ok=False))
    recs += [_rec("reciprocating", "kf-comp", s, float(e), 1e-4)
             for s, e in enumerate(rng.normal(0, 1e-4, 30))]
    crbs = {"reciprocating": {"heading": 1e-4, "heading_observable": True}}
    rows = {r["method"]: r for r in MC.summarise(recs, crbs)}
    fg, kn = rows["fg-batch"], rows["kf-none"]
    assert fg["nees_ok"] and not kn["nees_ok"]
    assert kn["failed"] == 1 and kn["ok"] == 30 and "boom" in kn["fail_reasons"][0]
    assert fg["rmse_over_crb"] == pytest.approx(1.0, abs=0.35)
    checks = MC.goal_checks(list(rows.values()), crbs)
    assert any("1 of 31 runs FAILED" in c for c in checks)
    assert any("visibly biased" in c for c in checks)


def test_run_task_records_a_failing_method_instead_of_raising(monkeypatch):
    """A method that raises is recorded as failed with a one-line reason; the others still run."""
    real = C.run_method

    def fake(method, log, noise, **kw):
        if method == "kf-aug":
            raise RuntimeError("diverged")
        return real(method, log, noise, **kw)

    monkeypatch.setattr(C, "run_method", fake)
    recs = MC.run_task("reciprocating", 0, 40.0, ("kf-none", "kf-aug"))
    by = {r["method"]: r for r in recs}
    assert by["kf-none"]["ok"] and not by["kf-aug"]["ok"]
    assert "diverged" in by["kf-aug"]["error"]


def test_mc_quick_cli_writes_table_json_and_plots(tmp_path):
    """`northfinder bench mc` (small) writes mc.md, mc.json with every record, and PNGs."""
    out = tmp_path / "mc"
    rc = cli(["bench", "mc", "--quick", "--seeds", "2", "--minutes", "1", "--profiles",
              "reciprocating", "--methods", "kf-none,kf-comp,fg-batch", "--keyframe-s", "5",
              "--out", str(out)])
    assert rc == 0
    d = json.loads((out / "mc.json").read_text())
    assert len(d["records"]) == 6 and d["machine"]["cores"] >= 1
    assert {r["method"] for r in d["summary"]} == {"kf-none", "kf-comp", "fg-batch"}
    text = (out / "mc.md").read_text()
    assert "RMSE/CRB" in text and "date:" in text and "machine:" in text
    assert (out / "mc_heading_rmse.png").stat().st_size > 1000
    # and the summarise path reproduces the table from the JSON (CRB reused, not recomputed)
    assert cli(["bench", "mc", "--summarise", str(out / "mc.json"), "--crb-from",
                str(out / "mc.json"), "--out", str(tmp_path / "again")]) == 0
    d2 = json.loads((tmp_path / "again" / "mc.json").read_text())
    assert d2["summary"] == d["summary"]


def test_mc_on_dask_local_cluster():
    """--dask runs the tasks on a dask.distributed cluster and returns the same records."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, processes=False, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        recs = MC.execute([("reciprocating", 0, 30.0, ("kf-none",), "navgrade", 5.0)], 1,
                          cluster.scheduler_address)
    local = MC.run_task("reciprocating", 0, 30.0, ("kf-none",))
    assert len(recs) == 1 and recs[0]["ok"]
    assert recs[0]["heading_err_rad"] == pytest.approx(local[0]["heading_err_rad"], abs=1e-12)


@pytest.mark.parametrize("argv, msg", [
    (["bench", "mc", "--minutes", "0"], "--minutes"),
    (["bench", "mc", "--profiles", "wobbly"], "unknown profile"),
    (["bench", "speed", "--sizes", "ten"], "--sizes"),
    (["bench", "mc", "--seeds", "x"], "invalid int"),
    (["bench", "mc", "--summarise", "/nonexistent/mc.json"], "cannot read"),
])
def test_bench_bad_input_is_one_line_error(argv, msg, capsys, tmp_path):
    """Bad benchmark options end as one line `northfinder: error: ...` and exit 2."""
    rc = cli(argv + ["--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("northfinder: error:") and msg in err and err.count("\n") == 1


def test_crb_paper_convergence_quick_runs(tmp_path):
    """Each remaining benchmark runs in quick mode and writes its markdown, JSON and PNG."""
    runs = {
        "crb": ["--quick", "--minutes", "0.5", "--profiles", "reciprocating", "--block", "4"],
        "paper": ["--quick", "--minutes", "0.5"],
        "convergence": ["--quick", "--minutes", "1", "--prefixes", "1"],
    }
    pngs = {"crb": "crb_heading", "paper": "paper_fig5", "convergence": "convergence"}
    for name, args in runs.items():
        out = tmp_path / name
        assert cli(["bench", name, *args, "--out", str(out)]) == 0, name
        assert (out / f"{name}.md").read_text().startswith(f"# benchmark {name}")
        d = json.loads((out / f"{name}.json").read_text())
        assert d["benchmark"] == name and "settings" in d
        assert (out / f"{pngs[name]}.png").stat().st_size > 1000


def test_arm_offset_and_defaults_are_in_si():
    """Defaults are SI: 3 cm arms, outer arm (10, -8) mm, 5 mm offset."""
    assert C.R1_M == pytest.approx(30 * MM) and C.OUTER_ARM_M == pytest.approx((0.01, -0.008))
    assert C.ARM_OFFSET_M == pytest.approx(0.005)
