"""Sample data of the paper scenario for the benchmark scripts: migrant rows as an island
sends them.

Not part of the archipel package; the scripts import it as ``_samples`` (see _common.py).
"""

from __future__ import annotations

import numpy as np


def emigrant_arrays(scenario: str, size: int) -> tuple[dict[str, np.ndarray], tuple[int, ...]]:
    """``size`` emigrants of a scenario's population after 20 generations (as an island
    selects them), and the problem's (n_var, n_obj, n_con)."""
    from archipel.island.identity import island_rng
    from archipel.island.migration import select_emigrants
    from archipel.shared.moea.registry import make_algorithm
    from archipel.shared.problems.uav import UAVProblem
    from archipel.shared.scenario import load_scenario

    sc = load_scenario(scenario)
    problem = UAVProblem(sc)
    algo = make_algorithm("dsnsga3", problem, sc.algorithm, 100)
    state = algo.init(island_rng(1))
    for _ in range(20):
        state = algo.step(state)
    idx = select_emigrants(state.pop, size, algo.ref_dirs, state.memory, island_rng(1, 1))
    p = state.pop.take(np.asarray(idx))
    arrays = {k: np.ascontiguousarray(getattr(p, k), dtype=np.float64) for k in "XFV"}
    arrays["CV"] = np.ascontiguousarray(p.CV, dtype=np.float64)
    dims = (problem.n_var, problem.n_obj, len(problem.constraint_names))
    return arrays, dims
