"""The arguments of a test run and what it leaves in its run folder (fronts, events)."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from archipel.shared.log.reader import Log, LogError, read_log
from archipel.shared.moea.population import Population
from support.processes import WAIT

DTLZ = ["--problem", "dtlz2", "--objectives", "4"]


def run_args(endpoint: str, run: str, out: Path, *extra: str) -> list[str]:
    """The arguments of a quiet ``archipel run`` listening on ``endpoint``."""
    return ["run", "--listen", endpoint, "--run", run, "--out", str(out), "--quiet", *extra]


def gens(st: dict[str, Any]) -> dict[str, int]:
    """The generation of every live island of a status."""
    return {i["id"]: i["gen"] for i in st["islands"] if i["alive"]}


def load_front(path: Path) -> Population:
    """A ``front.json`` as a population (no constraint columns)."""
    d = json.loads(path.read_text())
    sols, names = d["solutions"], d["objectives"]
    X = np.array([s["x"] for s in sols], dtype=float).reshape(len(sols), -1)
    F = np.array([[s[n] for n in names] for s in sols], dtype=float).reshape(len(sols), -1)
    CV = np.array([s["cv"] for s in sols], dtype=float)
    return Population(X, F, np.zeros((len(sols), 0)), CV)


def events(out: Path) -> list[dict[str, Any]]:
    """A run folder's events.json."""
    return json.loads((out / "events.json").read_text())


def until_logged(path: Path, want: Callable[[Log], bool], what: str, timeout: float = WAIT) -> Log:
    """The growing log at ``path`` (read as a killed recorder would leave it) once ``want``
    holds of it: what a SIGKILL of its recorder keeps from then on (its flushed chunks)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if path.exists() and want(lg := read_log(path)):
                return lg
        except LogError:
            pass  # not even a header yet
        time.sleep(0.1)
    pytest.fail(f"{path.name} did not hold {what} within {timeout:.0f} s")


def logged(*topics: str) -> Callable[[Log], bool]:
    """A predicate for :func:`until_logged`: the log holds a message on each of ``topics``."""
    return lambda lg: all(lg.counts.get(t) for t in topics)
