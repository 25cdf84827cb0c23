"""A plain Python function of one decision vector, optimised with archipel.solve.

Kursawe's problem: three variables in [-5, 5], two objectives, both minimised.

    python examples/function.py [OUT]      # OUT: result folder, default results/examples/function

ARCHIPEL_EXAMPLE_GENERATIONS sets the number of generations (default 200).
"""

import os
import sys

import numpy as np

import archipel
from archipel.problems import from_function


def kursawe(x):
    """Objectives of one decision vector x (3 values)."""
    f1 = np.sum(-10 * np.exp(-0.2 * np.sqrt(x[:-1] ** 2 + x[1:] ** 2)))
    f2 = np.sum(np.abs(x) ** 0.8 + 5 * np.sin(x**3))
    return f1, f2


problem = from_function(kursawe, xl=[-5, -5, -5], xu=[5, 5, 5], n_obj=2)

if __name__ == "__main__":
    generations = int(os.environ.get("ARCHIPEL_EXAMPLE_GENERATIONS", 200))
    result = archipel.solve(problem, "nsga3", population=100, generations=generations, seed=1)
    print(result)
    print("best f1:", result.best("f1").f, "at x =", result.best("f1").x)
    print(
        "results in", result.save(sys.argv[1] if len(sys.argv) > 1 else "results/examples/function")
    )
