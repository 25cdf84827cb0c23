"""The Python API: archipel.solve and archipel.run return a Result whose arrays are the front
the result folder holds; algorithms and parameters by name; bad input said in one line."""

from __future__ import annotations

import csv
import subprocess
import sys

import numpy as np
import pytest
from support import api_problems
from support.api_problems import Broken, Lens

import archipel
from archipel.problems import from_function
from archipel.shared.errors import InputError
from archipel.shared.problems.checked import ProblemError


def test_solve_gives_the_front_in_reported_signs():
    rows = []
    r = archipel.solve(Lens(), population=40, generations=15, seed=3, callback=rows.append)
    ev = Lens().evaluate(r.X)
    np.testing.assert_array_equal(r.F, ev[0])  # "light" maximised: reported as it is
    np.testing.assert_array_equal(r.CV, np.maximum(ev[1][:, 0], 0))
    np.testing.assert_array_equal(r.feasible, r.CV <= 0)
    assert r.feasible.any() and r.objective_names == ("cost", "light")
    assert r.history["gen"].tolist() == list(range(16))
    assert len(rows) == 15 and rows[-1]["gen"] == 15 and rows[-1]["hv"] == r.history["hv"][-1]
    cheap, bright = r.best("cost"), r.best(1)
    assert cheap.f[0] == r.F[r.feasible, 0].min() and bright.f[1] == r.F[r.feasible, 1].max()
    again = archipel.solve(Lens(), population=40, generations=15, seed=3)
    np.testing.assert_array_equal(again.F, r.F)
    with pytest.raises(InputError, match="no objective 'speed'"):
        r.best("speed")


def test_save_writes_the_folder_of_archipel_solve(tmp_path):
    r = archipel.solve(api_problems.function_problem, population=20, generations=5, seed=1)
    out = r.save(tmp_path / "res")
    with (out / "front.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    np.testing.assert_array_equal([[float(x[n]) for n in ("f1", "f2")] for x in rows], r.F)
    assert {"summary.json", "history.csv", "best.json", "convergence.png"} <= {
        p.name for p in out.iterdir()
    }
    assert r.summary["command"] == "solve" and r.summary["generations_done"] == 5
    assert r.summary["reference_points"] == 20  # the largest Das-Dennis set <= population


@pytest.mark.parametrize("algorithm", ["rvea", "grea"])
def test_other_algorithms_and_parameters_by_name(algorithm):
    r = archipel.solve(Lens(), algorithm, population=30, generations=5, eta_c=15.0)
    assert r.summary["algorithm"] == algorithm and r.summary["settings"]["eta_c"] == 15.0


def test_bad_requests_are_said_in_one_line():
    with pytest.raises(InputError, match="unknown 'nsga9'; choose from dsnsga3, grea"):
        archipel.solve(Lens(), "nsga9")
    with pytest.raises(InputError, match="unknown parameter 'eta'; the algorithm parameters"):
        archipel.solve(Lens(), eta=3)
    with pytest.raises(InputError, match="dsnsga3 needs a problem with variable blocks"):
        archipel.solve(Lens(), "dsnsga3")
    with pytest.raises(InputError, match="settings.eta_c: expected a number"):
        archipel.solve(Lens(), eta_c="big")
    with pytest.raises(ProblemError, match="problem 'broken': F row 3 is nan"):
        archipel.solve(Broken(), population=10, generations=1)
    with pytest.raises(InputError, match="is not MODULE:ATTR"):
        archipel.solve("lens")


def test_run_merges_the_islands_into_one_result(tmp_path):
    seen = []
    r = archipel.run(
        api_problems.lens,
        islands=2,
        algorithm=["nsga3", "rvea"],
        population=24,
        generations=12,
        seed=5,
        callback=seen.append,
    )
    assert r.summary["command"] == "run" and r.summary["termination"].startswith("generations")
    assert {i: x["algorithm"] for i, x in r.summary["islands"].items()} == {
        "0": "nsga3",
        "1": "rvea",
    }
    ev = Lens().evaluate(r.X)
    np.testing.assert_array_equal(r.F, ev[0])
    assert r.feasible.any() and r.history["gen"][-1] == 12
    assert seen and seen[-1]["islands"] == {"0": 12, "1": 12}
    out = r.save(tmp_path / "run")
    assert (out / "islands" / "0" / "history.csv").is_file() and (out / "front.csv").is_file()


def test_run_needs_a_problem_islands_can_import():
    local = from_function(api_problems.schaffer, [-3.0], [3.0], n_obj=2)
    with pytest.raises(InputError, match="island processes cannot rebuild this problem"):
        archipel.run(local, islands=1, generations=1)
    r = archipel.run("support.api_problems:Lens", islands=1, population=12, generations=3)
    assert r.summary["islands"]["0"]["generations"] == 3 and r.objective_names == ("cost", "light")


SCRIPT = """
import numpy as np
import archipel
from archipel.problems import from_function


def sphere2(x):
    return np.sum(x**2), np.sum((x - 1) ** 2)


problem = from_function(sphere2, [0] * 3, [1] * 3, n_obj=2)

if __name__ == "__main__":
    r = archipel.run(problem, islands=2, population=16, generations=4, seed=1)
    print("islands", sorted(r.summary["islands"]), "gen", int(r.history["gen"][-1]))
"""


def test_run_from_a_script_reaches_its_top_level_problem(tmp_path):
    """Spawned islands re-run the script as __mp_main__ and find `problem` there."""
    (tmp_path / "script.py").write_text(SCRIPT)
    proc = subprocess.run(
        [sys.executable, "script.py"], cwd=tmp_path, capture_output=True, text=True, timeout=240
    )
    assert proc.returncode == 0, proc.stderr
    assert "islands ['0', '1'] gen 4" in proc.stdout
