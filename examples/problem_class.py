"""A problem class of your own: names, a maximised objective, a constraint, vectorised.

A portfolio of 8 assets: maximise the expected return, minimise the risk (variance), the
weights summing to at most 1 and at least 0.95 (two constraints, g <= 0 feasible).

    python examples/problem_class.py [OUT]   # default results/examples/problem_class

ARCHIPEL_EXAMPLE_GENERATIONS sets the number of generations (default 200).
"""

import os
import sys

import numpy as np

import archipel


class Portfolio:
    """The user protocol: sizes, bounds, names, senses and evaluate(X) -> (F, G)."""

    n_obj, n_constr = 2, 2
    objective_names = ("return", "risk")
    senses = ("max", "min")
    constraint_names = ("at_most_all", "at_least_95pc")

    def __init__(self, assets=8, seed=0):
        rng = np.random.default_rng(seed)
        self.n_var = assets
        self.xl, self.xu = 0.0, 1.0
        self.variable_names = tuple(f"w{i}" for i in range(assets))
        self.mean = rng.uniform(0.01, 0.12, assets)
        A = rng.normal(size=(assets, assets)) * 0.05
        self.cov = A @ A.T + np.diag(self.mean**2)

    def evaluate(self, X):
        """A whole population X (n, assets) at once."""
        ret = X @ self.mean
        risk = np.einsum("ij,jk,ik->i", X, self.cov, X)
        total = X.sum(axis=1)
        return np.stack([ret, risk], axis=1), np.stack([total - 1.0, 0.95 - total], axis=1)


if __name__ == "__main__":
    generations = int(os.environ.get("ARCHIPEL_EXAMPLE_GENERATIONS", 200))
    result = archipel.solve(Portfolio(), population=100, generations=generations, seed=2)
    print(result)
    top = result.best("return")
    print(f"highest return {top.f[0]:.4f} at risk {top.f[1]:.4f}, weights {np.round(top.x, 3)}")
    out = result.save(sys.argv[1] if len(sys.argv) > 1 else "results/examples/problem_class")
    print("results in", out)
