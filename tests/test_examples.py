"""Every script of examples/ runs as a user runs it (its own interpreter, a small budget from
ARCHIPEL_EXAMPLE_GENERATIONS) and leaves the result folder it says."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _run(name: str, tmp_path: Path, generations: int = 8) -> tuple[str, Path]:
    out = tmp_path / name
    env = {**os.environ, "ARCHIPEL_EXAMPLE_GENERATIONS": str(generations)}
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / f"{name}.py"), str(out)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    return proc.stdout, out


@pytest.mark.parametrize(
    ("name", "says"),
    [
        ("function", "Result(kursawe: "),
        ("problem_class", "highest return"),
    ],
)
def test_example_runs_and_writes_its_folder(name, says, tmp_path):
    stdout, out = _run(name, tmp_path)
    assert says in stdout and f"in {out}" in stdout
    assert (out / "front.csv").is_file() and (out / "summary.json").is_file()


def test_the_welded_beam_is_pymoo_s_and_its_front_is_drawn(tmp_path):
    stdout, out = _run("welded_beam", tmp_path)
    assert "cheapest feasible design" in stdout and f"in {out}" in stdout
    assert (out / "front.png").stat().st_size > 10_000 and (out / "front.csv").is_file()
    sys.path.insert(0, str(EXAMPLES))
    try:
        from welded_beam import WeldedBeam
    finally:
        sys.path.remove(str(EXAMPLES))
    from pymoo.problems import get_problem

    ref = get_problem("welded_beam")
    X = ref.xl + np.random.default_rng(0).random((50, 4)) * (ref.xu - ref.xl)
    F, G = WeldedBeam().evaluate(X)
    out_ref = ref.evaluate(X, return_as_dictionary=True)
    np.testing.assert_allclose(F, out_ref["F"], rtol=1e-12)
    np.testing.assert_allclose(G, out_ref["G"], rtol=1e-12, atol=1e-15)


def test_pymoo_problem_on_four_islands(tmp_path):
    stdout, out = _run("pymoo_islands", tmp_path, generations=6)
    assert "stopped by generations: every island reached 6" in stdout and "IGD" in stdout
    assert sorted(p.name for p in (out / "islands").iterdir()) == ["0", "1", "2", "3"]
