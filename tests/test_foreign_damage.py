"""Damaged and odd foreign logs: a ROS 1 bag cut short keeps every message of the chunks it
still holds with one warning (as our MCAP reader does); `info` on a rosbag2 MCAP with flipped
bytes runs the estimators' checks and exits 2 saying what is wrong; a folder with a .bag and a
.mcap is refused as ambiguous; other files beside bags are named; rosbag2 custom_data that is not
JSON is a warning. Random cuts and flips of both kinds: exit 0 or 2, never a traceback."""
from __future__ import annotations

import json
import random
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from northfinder.graph.cli.main import main
from northfinder.graph.io import LogWarning, read_log
from tests.test_foreign import write_ros1, write_ros2


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 30 s seeded run as a ROS 1 bag (plain and lz4) and a rosbag2 MCAP folder."""
    from rosbags.rosbag2 import StoragePlugin

    from northfinder.sim import ImuErrors, simulate
    from tests.sim_cases import scenario

    log = simulate(scenario("reciprocate", 30.0, ImuErrors.preset("navgrade", seed=5)))
    d = tmp_path_factory.mktemp("dmg")
    out = {"ros1": d / "run.bag", "lz4": d / "lz4.bag", "ros2": d / "r2"}
    write_ros1(log, out["ros1"])
    write_ros1(log, out["lz4"], compression="LZ4")
    write_ros2(log, out["ros2"], StoragePlugin.MCAP)
    return out


def _one_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("northfinder: error: "), err
    return err[0]


@pytest.mark.parametrize("kind,keep", [("ros1", 0.999), ("ros1", 0.5), ("lz4", 0.7)])
def test_cut_ros1_bag_keeps_what_is_readable(kind: str, keep: float, bags: dict[str, Path],
                                             tmp_path: Path) -> None:
    """A ROS 1 bag cut to a fraction of its bytes: one LogWarning naming the damage, and the
    messages read are exactly the whole bag's first ones (none invented, none reordered)."""
    src = bags[kind]
    whole = read_log(src)
    cut = tmp_path / "cut.bag"
    data = src.read_bytes()
    cut.write_bytes(data[:int(len(data) * keep)])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", LogWarning)
        part = read_log(cut)
    msgs = [str(w.message) for w in caught if issubclass(w.category, LogWarning)]
    assert len(msgs) == 1 and "index is damaged or missing" in msgs[0], msgs
    assert 0 < part.n <= whole.n
    if keep > 0.99:
        assert part.n == whole.n     # only the index is lost: every message is kept
    np.testing.assert_array_equal(part.omega_ib_b, whole.omega_ib_b[:part.n])
    np.testing.assert_allclose(part.t, whole.t[:part.n], atol=1e-9)


def test_tiny_ros1_bag_is_one_line(bags: dict[str, Path], tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    """A bag cut before its first chunk has nothing readable: one error line naming it."""
    cut = tmp_path / "tiny.bag"
    cut.write_bytes(bags["ros1"].read_bytes()[:100])
    assert main(["info", str(cut)]) == 2
    assert "tiny.bag" in _one_error(capsys)


def test_info_on_flipped_rosbag2_says_what_is_wrong(bags: dict[str, Path], tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """200 flipped bytes in a rosbag2 MCAP: info names the damage, and its verdict is the
    estimators': where they refuse the log it still summarises it but exits 2 with their
    reason (and smooth refuses it the same way); where the damage leaves a usable log (skipped
    records, gaps) it exits 0 with the damage in its warnings."""
    d = tmp_path / "flip"
    shutil.copytree(bags["ros2"], d)
    f = next(d.glob("*.mcap"))
    data = bytearray(f.read_bytes())
    rnd = random.Random(1)
    for _ in range(200):
        data[rnd.randrange(len(data) // 10, len(data))] ^= 0xFF
    f.write_bytes(bytes(data))
    js = tmp_path / "i.json"
    rc = main(["info", str(d), "--json", str(js)])
    if rc == 0:   # where the flips fell, the checks could repair: the damage is said
        out = capsys.readouterr().out
        assert "malformed record" in out or "undecodable" in out, out
        assert json.loads(js.read_text()).get("problem") is None
        return
    assert rc == 2
    line = _one_error(capsys)
    assert "the estimators refuse this log" in line
    problem = json.loads(js.read_text())["problem"]
    assert problem in line
    assert main(["smooth", str(d), "--quiet"]) == 2
    assert problem in _one_error(capsys)


def test_folder_with_bag_and_mcap_is_ambiguous(bags: dict[str, Path], tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    """A folder holding a .bag, a .mcap and a text file is refused as ambiguous; without the
    .mcap the bag is read and the text file named in a warning."""
    d = tmp_path / "mix"
    d.mkdir()
    shutil.copy(bags["ros1"], d / "a.bag")
    shutil.copy(next(bags["ros2"].glob("*.mcap")), d / "b.mcap")
    (d / "notes.txt").write_text("hello\n")
    assert main(["info", str(d)]) == 2
    assert "ambiguous" in _one_error(capsys)
    (d / "b.mcap").unlink()
    assert main(["info", str(d), "--quiet"]) == 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", LogWarning)
        read_log(d)
    assert any("ignoring notes.txt" in str(w.message) for w in caught)


def test_custom_data_not_json_is_a_warning(bags: dict[str, Path], tmp_path: Path) -> None:
    """rosbag2 custom_data northfinder.site that is not JSON: a warning saying so (and to pass
    --lat), the site left empty; valid custom_data is read for the plain MCAP folder too."""
    assert read_log(bags["ros2"]).site.get("latitude_deg") == 45.0
    d = tmp_path / "cust"
    shutil.copytree(bags["ros2"], d)
    y = yaml.safe_load((d / "metadata.yaml").read_text())
    y["rosbag2_bagfile_information"]["custom_data"]["northfinder.site"] = "{latitude_deg: 45"
    (d / "metadata.yaml").write_text(yaml.safe_dump(y))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", LogWarning)
        log = read_log(d)
    msgs = [str(w.message) for w in caught if issubclass(w.category, LogWarning)]
    assert any("custom_data northfinder.site is not a JSON object" in m for m in msgs), msgs
    assert "latitude_deg" not in log.site


@pytest.fixture(scope="module")
def small_bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """An 8 s seeded run in the same three layouts, for the fuzz (a damaged batch is decoded
    message by message)."""
    from rosbags.rosbag2 import StoragePlugin

    from northfinder.sim import ImuErrors, simulate
    from tests.sim_cases import scenario

    log = simulate(scenario("reciprocate", 8.0, ImuErrors.preset("navgrade", seed=5)))
    d = tmp_path_factory.mktemp("small")
    out = {"ros1": d / "run.bag", "lz4": d / "lz4.bag", "ros2": d / "r2"}
    write_ros1(log, out["ros1"])
    write_ros1(log, out["lz4"], compression="LZ4")
    write_ros2(log, out["ros2"], StoragePlugin.MCAP)
    return out


_DAMAGE = settings(max_examples=60, deadline=None, database=None,
                   suppress_health_check=[HealthCheck.function_scoped_fixture])


@_DAMAGE
@given(cut=st.floats(0.0, 1.0), flips=st.lists(st.tuples(st.floats(0.0, 1.0),
                                                         st.integers(1, 255)), max_size=20),
       kind=st.sampled_from(["ros1", "lz4", "ros2"]))
def test_fuzz_damaged_foreign_logs(cut: float, flips: list[tuple[float, int]], kind: str,
                                   small_bags: dict[str, Path],
                                   tmp_path_factory: pytest.TempPathFactory,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    """A foreign log cut anywhere and with random bytes flipped: info exits 0 or 2 (one error
    line), never a traceback or an internal error."""
    d = tmp_path_factory.mktemp("fz")
    if kind == "ros2":
        target_dir = d / "r2"
        shutil.copytree(small_bags["ros2"], target_dir)
        f, arg = next(target_dir.glob("*.mcap")), target_dir
    else:
        f = d / "x.bag"
        shutil.copy(small_bags[kind], f)
        arg = f
    data = bytearray(f.read_bytes())
    for pos, x in flips:
        data[int(pos * (len(data) - 1))] ^= x
    f.write_bytes(bytes(data[:max(1, int(cut * len(data)))]))
    rc = main(["info", str(arg), "--quiet"])
    err = capsys.readouterr().err
    assert rc in (0, 2), err
    assert "Traceback" not in err and "internal error" not in err, err
    if rc == 2:
        assert len(err.strip().splitlines()) == 1, err
