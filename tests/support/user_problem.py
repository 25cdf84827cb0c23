"""A user problem module for the tests, written into a folder that goes on PYTHONPATH: three
objectives (one maximised), one constraint, named variables, no hypervolume box."""

from __future__ import annotations

import textwrap
from pathlib import Path

MODULE = "mine_problem"
SOURCE = textwrap.dedent(
    '''
    """A small constrained problem of three objectives, one of them maximised."""
    import numpy as np


    class Mine:
        name = "mine"
        n_obj = 3
        n_constr = 1
        objective_names = ("cost", "weight", "range")
        senses = ("min", "min", "max")

        def __init__(self, n_var=6, scale=1.0):
            self.n_var = n_var
            self.scale = scale
            self.xl = 0.0
            self.xu = [1.0] * n_var
            self.variable_names = tuple(f"v{i}" for i in range(n_var))

        def evaluate(self, X):
            cost = self.scale * np.sum(X**2, axis=1)
            weight = np.sum((X - 1.0) ** 2, axis=1)
            reach = 1.0 + X[:, 0] - 0.5 * np.sum((X[:, 1:] - 0.5) ** 2, axis=1)
            G = (0.1 - X.mean(axis=1))[:, None]  # feasible when the mean is >= 0.1
            return np.stack([cost, weight, reach], axis=1), G


    def make(n_var=6):
        return Mine(n_var=n_var)


    instance = Mine(n_var=4)
    '''
)


def write_module(folder: Path, source: str = SOURCE) -> Path:
    """Write the module into ``folder`` (created); its path."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{MODULE}.py"
    path.write_text(source)
    return path
