"""The arguments of a test run and what it leaves in its run folder (fronts, events)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from archipel.shared.moea.population import Population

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
