"""A pymoo test problem on 4 island processes: DTLZ2 with 4 objectives, archipel.run.

The islands are fresh interpreters that rebuild the problem from its recipe (a pymoo problem
by name); the run itself sits under ``if __name__ == "__main__":`` because every island
re-runs this script's top level. Needs pymoo (pip install 'pymoo==0.6.2').

    python examples/pymoo_islands.py [OUT]   # default results/examples/pymoo_islands

ARCHIPEL_EXAMPLE_GENERATIONS sets the generations per island (default 200).
"""

import os
import sys

import archipel
from archipel.problems import from_pymoo
from archipel.shared.moea.indicators import igd

problem = from_pymoo("dtlz2", n_obj=4)

if __name__ == "__main__":
    generations = int(os.environ.get("ARCHIPEL_EXAMPLE_GENERATIONS", 200))

    shown = set()

    def progress(status):
        """Called whenever the run moves on; prints every 50th generation of the slowest."""
        if status["gen"] % 50 == 0 and status["gen"] not in shown:
            shown.add(status["gen"])
            print(f"  gen {status['gen']}: archive {status['archive_size']}, hv {status['hv']:.4f}")

    result = archipel.run(
        problem, islands=4, population=84, generations=generations, seed=3, callback=progress
    )
    front = problem.pareto_front()  # pymoo's samples of the true front
    print(result)
    print(f"stopped by {result.summary['termination']}; IGD {igd(result.F, front):.4f}")
    print(
        "results in",
        result.save(sys.argv[1] if len(sys.argv) > 1 else "results/examples/pymoo_islands"),
    )
