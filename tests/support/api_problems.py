"""Problems for the Python API's tests, at the top level of an importable module so island
processes can rebuild them by reference."""

from __future__ import annotations

import numpy as np

from archipel.problems import from_function


class Lens:
    """Two objectives, one maximised, and one constraint (the mean of x at least 0.2)."""

    name = "lens"
    n_var, n_obj, n_constr = 4, 2, 1
    xl, xu = 0.0, 1.0
    objective_names = ("cost", "light")
    senses = ("min", "max")

    def evaluate(self, X):
        cost = np.sum(X**2, axis=1)
        light = 2.0 - np.sum((X - 1.0) ** 2, axis=1) / 2
        return np.stack([cost, light], axis=1), (0.2 - X.mean(axis=1))[:, None]


class Broken(Lens):
    """Lens whose evaluate returns a NaN objective in row 3."""

    name = "broken"

    def evaluate(self, X):
        F, G = super().evaluate(X)
        F[3, 1] = np.nan
        return F, G


def schaffer(x):
    """A row-wise function of two objectives."""
    return [x[0] ** 2, (x[0] - 2.0) ** 2]


lens = Lens()
function_problem = from_function(schaffer, [-3.0], [3.0], n_obj=2)
