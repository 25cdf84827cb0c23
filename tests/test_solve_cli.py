"""`archipel solve` as a user runs it: files, columns, bit-for-bit reproducibility, Ctrl-C."""

import csv
import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from archipel.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
FILES = {
    "front.csv",
    "front.json",
    "best.json",
    "history.csv",
    "history.json",
    "summary.json",
    "summary.txt",
    "convergence.png",
    "front_parallel.png",
    "summary.html",
}


def _solve(args: list[str]) -> None:
    res = CliRunner().invoke(main, ["solve", *args, "--quiet"], catch_exceptions=False)
    assert res.exit_code == 0, res.output


def test_paper_scenario_files_columns_and_same_bits(tmp_path):
    outs = [tmp_path / "a", tmp_path / "b"]
    for out in outs:
        _solve(
            [
                str(ROOT / "scenarios" / "paper.toml"),
                "--generations",
                "12",
                "--seed",
                "5",
                "--out",
                str(out),
            ]
        )
    names = {p.name for p in outs[0].iterdir()}
    assert names == FILES | {"trajectories_3d.png", "top_view.png"}
    for name in names:
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name
    with (outs[0] / "front.csv").open() as fh:
        header = next(csv.reader(fh))
    assert header[:6] == ["distance", "time", "threat", "coordination", "cv", "feasible"]
    assert header[6:] == [f"x{j}" for j in range(294)]
    summary = json.loads((outs[0] / "summary.json").read_text())
    assert [row["best_for"] for row in summary["best"]] == [
        "distance",
        "time",
        "threat",
        "coordination",
    ]
    assert len(summary["best"][0]["trajectories"]) == 3  # one per UAV
    assert len(summary["best"][0]["trajectories"][0]) == 51
    history = json.loads((outs[0] / "history.json").read_text())
    assert [h["gen"] for h in history] == list(range(13))
    assert {"pc1", "pc2", "feasible_share", "hv", "mean_threat"} <= set(history[0])


def test_dtlz_columns_and_other_seed_differs(tmp_path):
    _solve(
        [
            "--problem",
            "dtlz2",
            "--objectives",
            "3",
            "--population",
            "24",
            "--generations",
            "10",
            "--algorithm",
            "nsga3",
            "--out",
            str(tmp_path / "a"),
        ]
    )
    _solve(
        [
            "--problem",
            "dtlz2",
            "--objectives",
            "3",
            "--population",
            "24",
            "--generations",
            "10",
            "--algorithm",
            "nsga3",
            "--seed",
            "2",
            "--out",
            str(tmp_path / "b"),
        ]
    )
    header = (tmp_path / "a" / "front.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["f1", "f2", "f3", "cv", "feasible"]
    assert {p.name for p in (tmp_path / "a").iterdir()} == FILES
    assert (tmp_path / "a" / "front.csv").read_bytes() != (
        tmp_path / "b" / "front.csv"
    ).read_bytes()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["scenarios/missing.toml"], "scenarios/missing.toml: file not found"),
        (["--problem", "zdt1"], "unknown DTLZ problem"),
        ([], "give either a SCENARIO file or --problem NAME"),
        (["scenarios/paper.toml", "--objectives", "3"], "apply to --problem only"),
        (["--problem", "dtlz2", "--local-search", "shorten"], "needs a UAV scenario"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, message):
    res = CliRunner().invoke(main, ["solve", *args])
    assert res.exit_code == 2
    assert message in res.output
    assert "Traceback" not in res.output


@pytest.mark.timeout(120)
def _first_line_starting(stream, prefix: str, timeout: float) -> str | None:
    """The first line of a text pipe that starts with ``prefix``, or None after ``timeout``."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        ready, _, _ = select.select([stream], [], [], left)
        if not ready:
            break
        line = stream.readline()
        if not line:  # the process ended
            break
        if line.startswith(prefix):
            return line
    return None


def test_ctrl_c_writes_what_was_computed(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "archipel",
            "solve",
            "--problem",
            "dtlz2",
            "--generations",
            "1000000",
            "--out",
            str(out),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        first = _first_line_starting(proc.stderr, "gen ", timeout=120)
        assert first is not None, "no progress line within 120 s"
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True
    assert summary["generations_done"] > 0
    assert (out / "front.csv").exists()
