"""The deg/s units check does not mistake a turning table for a gyro in deg/s: a constant-rate
run (6 deg/s after the simulator's default 2 s ramp, with and without encoder) passes, while the
same gyro readings in deg/s are still refused."""
from __future__ import annotations

from pathlib import Path

import pytest

from northfinder.factors.units import DEG
from northfinder.graph.cli.main import main
from northfinder.graph.errors import NorthfinderError
from northfinder.graph.io import check_log, read_log


@pytest.fixture(scope="module", params=[True, False], ids=["encoder", "no-encoder"])
def turning_log(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`simulate --profile continuous --table-rate-dps 6` (default ramp), 60 s, seeded."""
    p = tmp_path_factory.mktemp("turn") / "c.mcap"
    argv = ["simulate", "-o", str(p), "--profile", "continuous", "--table-rate-dps", "6",
            "--duration", "60", "--seed", "4", "--quiet"]
    assert main(argv + ([] if request.param else ["--no-encoder"])) == 0
    return p


def test_turning_table_is_not_deg_per_s(turning_log: Path) -> None:
    """check_log accepts the constant-rate log: no deg/s refusal, no 'very large gyro bias'."""
    _, msgs = check_log(read_log(turning_log))
    assert not any("earth rate" in m for m in msgs), msgs


def test_deg_per_s_still_refused(turning_log: Path, tmp_path: Path) -> None:
    """The same readings with the gyro in deg/s are refused as deg/s (without an encoder the
    evidence is a stretch at rest: a table at rest for 20 s, the same log kind)."""
    from dataclasses import replace

    log = read_log(turning_log)
    if not log.has_encoder:
        rest = tmp_path / "rest.mcap"
        assert main(["simulate", "-o", str(rest), "--profile", "dwell", "--duration", "20",
                     "--no-encoder", "--seed", "4", "--quiet"]) == 0
        log = read_log(rest)
    with pytest.raises(NorthfinderError, match="deg/s"):
        check_log(replace(log, omega_ib_b=log.omega_ib_b / DEG))
