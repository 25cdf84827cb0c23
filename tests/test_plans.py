"""`archipel plans` on real result folders, and `archipel evaluate` reading its files and
best.json back: the same members, the decision layout of docs/problems.md, the same
objectives (within 1e-12 relative)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from support.processes import finish
from support.runs import run_args

from archipel.cli.main import main
from archipel.shared.bus.session import free_tcp_port, local_endpoint
from archipel.shared.scenario import dump_toml, load_scenario, scenario_to_dict

ROOT = Path(__file__).resolve().parents[1]
NAMES = ["distance", "time", "threat", "coordination"]
REL = 1e-12


def cli(*args: object) -> tuple[int, str, str]:
    res = CliRunner().invoke(main, [str(a) for a in args])
    return res.exit_code, res.stdout, res.stderr


def _solve(out: Path, scenario: str, *extra: str) -> Path:
    code, _, err = cli("solve", scenario, "--population", "16", "--out", out, "--quiet", *extra)
    assert code == 0, err
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A small paper run (fixed speed) and a contested run (variable speeds, weather)."""
    base = tmp_path_factory.mktemp("runs")
    out = {}
    for name, seed, gens in (("paper", "3", "6"), ("contested", "1", "40")):
        out[name] = _solve(base / name, name, "--seed", seed, "--generations", gens)
    return out


def front_csv(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """front.csv's reported objectives and decision vectors."""
    with (folder / "front.csv").open() as fh:
        rows = list(csv.reader(fh))
    data = np.array([[float(v) for v in r] for r in rows[1:]])
    return data[:, :4], data[:, 6:]


def plans(tmp_path: Path, folder: Path, *select: str) -> tuple[Path, dict]:
    path = tmp_path / "plans.json"
    code, out, err = cli("plans", folder, *select, "--out", path)
    assert code == 0, err
    assert out.startswith(f"{path}: ")
    return path, json.loads(path.read_text())


def evaluated(scenario: str, path: Path) -> list[dict]:
    code, out, err = cli("evaluate", scenario, path)
    assert code == 0, err
    return json.loads(out)


def objectives(rows: list[dict]) -> np.ndarray:
    return np.array([[r["objectives"][k] for k in NAMES] for r in rows])


@pytest.mark.parametrize("name", ["paper", "contested"])
def test_plans_of_the_whole_front_evaluate_back_to_the_front(runs, tmp_path, name):
    folder = runs[name]
    F, X = front_csv(folder)
    path, doc = plans(tmp_path, folder, "--all")
    assert doc["format"] == "archipel-plans/1" and doc["front_size"] == len(F) > 1
    assert [m["row"] for m in doc["members"]] == list(range(len(F)))
    assert np.array_equal(objectives(doc["members"]), F)
    assert np.array_equal(np.array([m["x"] for m in doc["members"]]), X)
    back = evaluated(name, path)
    assert [r["row"] for r in back] == list(range(len(F)))
    np.testing.assert_allclose(objectives(back), F, rtol=REL, atol=0)
    assert all(r["feasible"] == m["feasible"] for r, m in zip(back, doc["members"], strict=True))


@pytest.mark.parametrize("name", ["paper", "contested"])
def test_the_decision_vector_layout_is_the_documented_one(runs, tmp_path, name):
    """x[2((n-1) u + j - 1) + c] is (y, z)[c] of point j of UAV u, then the speed of segment
    l of UAV u at x[2 q (n-1) + n u + l - 1]; metric points are (hs x, hs y, z)."""
    _, doc = plans(tmp_path, runs[name], "--rows", "1")
    q, n, hs = doc["uavs"], doc["segments"], doc["horizontal_scale"]
    sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    assert (q, n, hs) == (sc.uavs.count, sc.uavs.segments, sc.space.horizontal_scale)
    m = doc["members"][0]
    x = m["x"]
    assert len(x) == 2 * q * (n - 1) + (q * n if doc["speed_variables"] else 0)
    for u, one in enumerate(m["uavs"]):
        assert one["uav"] == u and len(one["grid"]) == n + 1
        assert one["grid"][0] == list(sc.uavs.starts[u]) and one["grid"][n] == list(sc.uavs.target)
        for j in range(1, n):
            assert one["grid"][j][1:] == x[2 * ((n - 1) * u + j - 1) : 2 * ((n - 1) * u + j)]
        np.testing.assert_array_equal(
            np.array(one["metric"]), np.array(one["grid"]) * [hs, hs, 1.0]
        )
        if doc["speed_variables"]:
            start = 2 * q * (n - 1) + n * u
            assert one["speeds"] == x[start : start + n]
        else:
            assert "speeds" not in one
    assert doc["speed_variables"] == (name == "contested")


@pytest.mark.parametrize("name", ["paper", "contested"])
def test_best_picks_best_json_s_member_and_best_json_evaluates_back(runs, tmp_path, name):
    folder = runs[name]
    best = json.loads((folder / "best.json").read_text())
    for row in best:
        _, doc = plans(tmp_path, folder, "--best", row["best_for"])
        (m,) = doc["members"]
        assert m["best_for"] == row["best_for"] and m["objectives"] == row["objectives"]
        assert [u["grid"] for u in m["uavs"]] == row["trajectories"]
        if name == "contested":
            assert [u["speeds"] for u in m["uavs"]] == row["speeds"]
    back = evaluated(name, folder / "best.json")
    assert [r["best_for"] for r in back] == NAMES
    np.testing.assert_allclose(objectives(back), objectives(best), rtol=REL, atol=0)
    V = [[r["violations"][k] for k in sorted(r["violations"])] for r in (*back, *best)]
    np.testing.assert_allclose(V[: len(back)], V[len(back) :], rtol=REL, atol=1e-9)


def test_rows_quiet_and_stdout(runs, tmp_path):
    folder = runs["paper"]
    F, _ = front_csv(folder)
    rows = [len(F) - 1, 0, 2]
    path = tmp_path / "p.json"
    code, out, err = cli("plans", folder, "--rows", ",".join(map(str, rows)), "-q", "-o", path)
    assert code == 0 and out == "" and err == ""
    doc = json.loads(path.read_text())
    assert [m["row"] for m in doc["members"]] == rows
    assert np.array_equal(objectives(doc["members"]), F[rows])
    np.testing.assert_allclose(objectives(evaluated("paper", path)), F[rows], rtol=REL, atol=0)
    code, out, _ = cli("plans", folder, "--rows", "1", "-o", "-")
    assert code == 0 and json.loads(out)["members"][0]["row"] == 1


def _error(*args: object) -> str:
    code, out, err = cli(*args)
    assert code == 2, (out, err)
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err
    return err.strip()


def test_clear_errors(runs, tmp_path):
    folder = runs["paper"]
    size = len(front_csv(folder)[0])
    out = tmp_path / "x.json"
    assert _error("plans", tmp_path / "nope", "-o", out) == (
        f"error: {tmp_path / 'nope'}: no such folder"
    )
    assert "no front.csv: not a result folder" in _error("plans", tmp_path, "-o", out)
    assert _error("plans", folder, "--rows", f"0,{size}", "-o", out) == (
        f"error: --rows: row {size} is out of range: the front of {folder} has {size} "
        f"members (rows 0..{size - 1})"
    )
    assert "'x' is not a row number" in _error("plans", folder, "--rows", "1,x", "-o", out)
    assert "not --rows and --best" in _error(
        "plans", folder, "--rows", "1", "--best", "threat", "-o", out
    )
    assert "is uav:contested" in _error("plans", folder, "--scenario", "contested", "-o", out)
    assert not out.exists()


def test_a_run_of_another_problem_or_a_changed_scenario_is_refused(runs, tmp_path):
    dtlz = tmp_path / "dtlz"
    code, _, err = cli(
        "solve", "--problem", "dtlz2", "--generations", "2", "--out", dtlz, "--quiet"
    )
    assert code == 0, err
    assert "a run of DTLZ2, which has no trajectories" in _error(
        "plans", dtlz, "-o", tmp_path / "x.json"
    )
    data = scenario_to_dict(load_scenario(ROOT / "scenarios" / "paper.toml"))
    data["uavs"]["speed"] = 180.0
    slow = tmp_path / "slow.toml"
    slow.write_text(dump_toml(data))
    msg = _error("plans", runs["paper"], "--scenario", slow, "-o", tmp_path / "x.json")
    assert "row 0: time is" in msg and "the scenario changed since the run" in msg


def test_evaluate_refuses_a_plans_file_edited_in_one_place_only(runs, tmp_path):
    path, doc = plans(tmp_path, runs["contested"], "--rows", "0")
    one = doc["members"][0]["uavs"][1]
    one["grid"][4][2] += 1.0
    path.write_text(json.dumps(doc))
    assert "members[0].uavs[1].metric[4]: " in _error("evaluate", "contested", path)
    del one["metric"]
    path.write_text(json.dumps(doc))
    msg = _error("evaluate", "contested", path)
    assert f"members[0].x: x{2 * 49 + 2 * 3 + 1} = " in msg and "disagrees" in msg
    del doc["members"][0]["x"]
    path.write_text(json.dumps(doc))
    code, out, err = cli("evaluate", "contested", path)
    assert code == 0, err
    moved = json.loads(out)[0]["objectives"]["distance"]  # the edited plan is evaluated
    assert moved != doc["members"][0]["objectives"]["distance"]
    del one["speeds"]
    path.write_text(json.dumps(doc))
    assert "members[0].uavs[1].speeds: required" in _error("evaluate", "contested", path)
    doc["format"] = "archipel-plans/9"
    path.write_text(json.dumps(doc))
    assert "format: \"archipel-plans/9\" is not 'archipel-plans/1'" in _error(
        "evaluate", "contested", path
    )


def test_an_island_run_s_merged_front_evaluates_back(procs, tmp_path):
    """An `archipel run` of 2 island processes over zenoh: its merged front (re-evaluated by
    the coordinator) comes back through plans and evaluate."""
    e, out = local_endpoint(free_tcp_port()), tmp_path / "run"
    args = run_args(e, "plans", out, "paper", "--islands", "2", "--population", "12")
    p = procs.start([*args, "--generations", "8", "--no-record"], "run")
    assert finish(procs, p) == 0, procs.output(p)
    F, _ = front_csv(out)
    path, doc = plans(tmp_path, out, "--all")
    assert doc["front_size"] == len(F) > 0
    np.testing.assert_allclose(objectives(evaluated("paper", path)), F, rtol=REL, atol=0)
