"""Absurd sizes are refused up front: a scenario field, a CLI option or a number of islands
that would need more memory than this machine has, or messages larger than the bus takes,
end in one line naming the field and the memory, exit 2, before anything is allocated."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import pytest
from click.testing import CliRunner
from support.processes import archipel

from archipel.cli.main import main
from archipel.shared.problems.capacity import check_cores
from archipel.shared.scenario import ScenarioError, load_scenario, scenario_from_dict
from archipel.shared.scenario.catalog import resolve_scenario
from archipel.shared.scenario.footprint import uav_footprint
from archipel.shared.scenario.load import dump_toml

PAPER = resolve_scenario("paper")


def _paper(**changes: dict) -> dict:
    """The paper scenario's TOML layout with some tables' fields replaced."""
    data = tomllib.loads(PAPER.read_text())
    for table, fields in changes.items():
        data.setdefault(table, {}).update(fields)
    return data


def _write(tmp_path: Path, data: dict, name: str = "big.toml") -> Path:
    path = tmp_path / name
    path.write_text(dump_toml(data))
    return path


def _one_error_line(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    assert "Traceback" not in stderr
    return lines[0]


@pytest.mark.parametrize(
    ("changes", "field", "holds"),
    [
        ({"uavs": {"starts": [[1, 20 + i % 30, 160] for i in range(10_000)]}}, "uavs.starts",
         "10000 UAVs"),
        ({"constraints": {"clearance_samples": 1_000_000}}, "constraints.clearance_samples",
         "1000000 samples"),
        ({"uavs": {"segments": 100_000}}, "uavs.segments", "100000 segments of 3 UAVs"),
    ],
)  # fmt: skip
def test_a_scenario_too_large_for_this_machine_names_its_file_field_and_memory(
    monkeypatch, tmp_path, changes, field, holds
):
    """Against 8 GiB available (pinned: the verdict must not depend on the machine's load)."""
    monkeypatch.setattr("archipel.shared.scenario.load.available_memory", lambda: 8 * 2**30)
    path = _write(tmp_path, _paper(**changes))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.field == field
    assert str(info.value).startswith(f"{path}: {field}: needs ")
    assert f"of memory for {holds}" in str(info.value)
    assert str(info.value).endswith("of the 8.0 GiB this machine has available")


def test_the_file_population_is_capped_like_the_option(tmp_path):
    with pytest.raises(ScenarioError, match=r"algorithm\.population: must be in \[4, 100000\]"):
        scenario_from_dict(_paper(algorithm={"population": 10**7}))


def test_the_estimate_grows_with_the_square_of_the_uav_count():
    sc = load_scenario(PAPER)
    many = dataclasses.replace(sc.uavs, starts=sc.uavs.starts * 20)  # 60 UAVs
    small = uav_footprint(sc, 100)["uavs.starts"]
    big = uav_footprint(dataclasses.replace(sc, uavs=many), 100)["uavs.starts"]
    assert big / small == pytest.approx(60 * 59 / (3 * 2))


def test_the_built_in_scenarios_need_tens_of_megabytes():
    for name in ("paper", "contested"):
        sc = load_scenario(resolve_scenario(name))
        assert 2**20 < sum(uav_footprint(sc, sc.algorithm.population).values()) < 64 * 2**20


def test_the_cli_refuses_a_scenario_file_too_large_in_one_line(tmp_path):
    path = _write(tmp_path, _paper(constraints={"clearance_samples": 1_000_000}))
    r = archipel("solve", str(path), "--generations", "1", "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    line = _one_error_line(r.stderr)
    assert line.startswith(f"error: {path}: constraints.clearance_samples: needs ")
    assert "GiB of memory" in line


def _invoke(*args: str):
    return CliRunner().invoke(main, list(args))


def test_too_many_islands_for_the_memory_at_hand_are_refused_unless_told(monkeypatch, tmp_path):
    """110 MiB of process and the problem's arrays per island, against what is available
    (pinned here to 2 GiB so the verdict does not depend on the machine's load)."""
    monkeypatch.setattr("archipel.shared.problems.capacity.available_memory", lambda: 2**31)
    monkeypatch.setattr("archipel.shared.problems.capacity.os.cpu_count", lambda: 64)
    out = tmp_path / "o"
    r = _invoke("run", "paper", "--islands", "20", "--generations", "0", "--out", str(out))
    assert r.exit_code == 2, r.output
    line = _one_error_line(r.output)
    assert line.startswith("error: --islands: needs ")
    assert "for 20 islands of " in line and "2.0 GiB this machine has available" in line
    assert "--ignore-limits" in line and not out.exists()


def test_more_islands_than_the_cores_start_in_time_are_refused_unless_told(monkeypatch, tmp_path):
    monkeypatch.setattr("archipel.shared.problems.capacity.os.cpu_count", lambda: 2)
    out = tmp_path / "o"
    r = _invoke("run", "paper", "--islands", "17", "--generations", "0", "--out", str(out))
    assert r.exit_code == 2, r.output
    line = _one_error_line(r.output)
    assert line == (
        "error: --islands: 17 island processes on 2 cores: at most 16 start in time (8 a core; "
        "beyond, they time out waiting for the coordinator) (--ignore-limits starts them anyway)"
    )
    assert not out.exists()
    check_cores(17, ignore=True, cores=2)
    check_cores(16, cores=2)


def test_a_population_whose_checkpoint_exceeds_the_bus_limit_is_refused(tmp_path):
    r = _invoke("run", "paper", "--population", "100000", "--out", str(tmp_path / "o"))
    assert r.exit_code == 2, r.output
    line = _one_error_line(r.output)
    assert line.startswith("error: --population: a checkpoint of 100000 members of 294 ")
    assert "MiB on the bus, above its 64.0 MiB message limit" in line


def test_a_population_and_variables_too_large_for_memory_name_the_option(tmp_path):
    args = ["--problem", "dtlz2", "--variables", "10000", "--population", "100000"]
    r = _invoke("solve", *args, "--out", str(tmp_path / "o"))
    assert r.exit_code == 2, r.output
    line = _one_error_line(r.output)
    assert line.startswith("error: --population: needs 59.6 GiB of memory for a population ")
