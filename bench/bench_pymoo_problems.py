"""Benchmark: pymoo's own test problems through ``from_pymoo``: archipel's NSGA-III against
pymoo's NSGA-III on the same pymoo problem object, IGD and ms per generation side by side.

* archipel: ``make_algorithm("nsga3", as_problem(from_pymoo(name, ...)), AlgorithmSettings(
  partitions=p), N)``, i.e. what ``archipel.solve`` runs: every evaluation goes through the
  adapter (pymoo's ``evaluate``) and the user-problem checks (shapes, NaN, infinities).
* pymoo 0.6.2: ``NSGA3`` with ``das-dennis`` p, ``SBX(eta=30, prob=1.0)``, ``PM(eta=20)``,
  ``eliminate_duplicates=False``, on the same problem, stepped with ``next()`` after its
  initialisation.
* archipel native (DTLZ1 and DTLZ2 only): the same NSGA-III on archipel's own vectorised
  DTLZ (``make_dtlz``, pymoo's formulas), without the adapter: what the adapter costs.

Problems: ``dtlz2-m4`` (DTLZ2, 4 objectives, 13 variables, N = 100, p = 6: 84 directions),
``dtlz1-m3`` (DTLZ1, 3 objectives, 7 variables, N = 92, p = 12: 91 directions) and
``c1dtlz1-m3`` (C1-DTLZ1, 3 objectives, 12 variables, one constraint, N = 92, p = 12). Both
contenders get the same population and generations; the time is that of the G generations
after initialisation. IGD is that of the final population's feasible non-dominated set against
pymoo's ``pareto_front`` (at most 1000 Das-Dennis points beyond 3 objectives), the same
points for both. Repeats are interleaved (repeat r runs the contenders in an order rotated
by r). Run pinned to one core:
``taskset -c 0 python bench/bench_pymoo_problems.py [--json results/bench/pymoo_problems.json]``.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core (before numpy loads BLAS)

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from typing import Any  # noqa: E402

import moocore  # noqa: E402
import numpy as np  # noqa: E402
from _common import Machine, Summary, rotated, table, write_json  # noqa: E402

from archipel.island.identity import island_rng  # noqa: E402
from archipel.problems import from_pymoo  # noqa: E402
from archipel.shared.moea.indicators import igd  # noqa: E402
from archipel.shared.moea.registry import make_algorithm  # noqa: E402
from archipel.shared.problems.checked import as_problem, fix_hv_box  # noqa: E402
from archipel.shared.scenario.model import AlgorithmSettings  # noqa: E402

# name: (pymoo name, its arguments, population, Das-Dennis partitions)
PROBLEMS: dict[str, tuple[str, dict[str, int], int, int]] = {
    "dtlz2-m4": ("dtlz2", {"n_obj": 4}, 100, 6),
    "dtlz1-m3": ("dtlz1", {"n_obj": 3}, 92, 12),
    "c1dtlz1-m3": ("c1dtlz1", {"n_obj": 3}, 92, 12),
}
CONTENDERS = ("archipel-nsga3", "pymoo-nsga3", "archipel-native")
NATIVE = ("dtlz1", "dtlz2")  # problems archipel also has built in: the adapter's cost shows


def contenders(key: str) -> tuple[str, ...]:
    """Who runs on ``key``: the native DTLZ only where archipel has the problem."""
    native = PROBLEMS[key][0] in NATIVE
    return CONTENDERS if native else CONTENDERS[:2]


def feasible_igd(F: np.ndarray, CV: np.ndarray, Z: np.ndarray) -> tuple[float, int]:
    """IGD of the feasible non-dominated part of F (inf when none is feasible), its size."""
    F = np.ascontiguousarray(F[CV <= 0], dtype=np.float64)
    if F.shape[0] == 0:
        return float("inf"), 0
    front = F[moocore.is_nondominated(F)]
    return igd(front, Z), int(front.shape[0])


def timed_nsga3(
    problem: Any, n: int, partitions: int, generations: int, seed: int
) -> tuple[float, np.ndarray, np.ndarray]:
    """archipel's NSGA-III on ``problem``: seconds for ``generations`` steps after init, and
    the final F and CV."""
    algo = make_algorithm("nsga3", problem, AlgorithmSettings(partitions=partitions), n)
    state = algo.init(island_rng(seed))
    t0 = time.perf_counter()
    for _ in range(generations):
        state = algo.step(state)
    return time.perf_counter() - t0, state.pop.F, state.pop.CV


def run_archipel(key: str, generations: int, seed: int) -> tuple[float, np.ndarray, np.ndarray]:
    """Seconds for ``generations`` steps after init, and the final F and CV."""
    name, kw, n, p = PROBLEMS[key]
    problem = as_problem(from_pymoo(name, **kw))
    fix_hv_box(problem, n, seed)  # the statistics' box (none for C1-DTLZ1's front here)
    return timed_nsga3(problem, n, p, generations, seed)


def run_native(key: str, generations: int, seed: int) -> tuple[float, np.ndarray, np.ndarray]:
    """archipel's NSGA-III on its own DTLZ code (``make_dtlz``, pymoo's formulas), no
    adapter: seconds for ``generations`` steps after init, final F and CV."""
    from archipel.shared.problems.dtlz import make_dtlz

    name, kw, n, p = PROBLEMS[key]
    problem = make_dtlz(name, kw["n_obj"], from_pymoo(name, **kw).n_var)
    return timed_nsga3(problem, n, p, generations, seed)


def run_pymoo(key: str, generations: int, seed: int) -> tuple[float, np.ndarray, np.ndarray]:
    """Seconds for ``generations`` ``next()`` calls after initialisation, final F and CV."""
    from pymoo.algorithms.moo.nsga3 import NSGA3
    from pymoo.core.termination import NoTermination
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM
    from pymoo.problems import get_problem
    from pymoo.util.ref_dirs import get_reference_directions

    name, kw, n, p = PROBLEMS[key]
    problem = get_problem(name, **kw)
    algo = NSGA3(
        ref_dirs=get_reference_directions("das-dennis", problem.n_obj, n_partitions=p),
        pop_size=n,
        crossover=SBX(eta=30, prob=1.0),
        mutation=PM(eta=20),
        eliminate_duplicates=False,
    )
    algo.setup(problem, termination=NoTermination(), seed=seed, verbose=False)
    algo.next()  # initialisation
    t0 = time.perf_counter()
    for _ in range(generations):
        algo.next()
    return time.perf_counter() - t0, algo.pop.get("F"), algo.pop.get("CV").reshape(-1)


RUNNERS = {"archipel-nsga3": run_archipel, "pymoo-nsga3": run_pymoo, "archipel-native": run_native}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=" ".join(__doc__.split("\n\n")[0].split()),
        epilog="Run pinned to one core: taskset -c 0 python bench/bench_pymoo_problems.py",
    )
    ap.add_argument("-g", "--generations", type=int, default=200, help="generations [200]")
    ap.add_argument("-r", "--repeats", type=int, default=5, help="runs per contender [5]")
    ap.add_argument("--seed", type=int, default=1, help="seed of repeat 0 (repeat r: +r) [1]")
    ap.add_argument(
        "--problems", nargs="+", choices=list(PROBLEMS), default=list(PROBLEMS), help="[all]"
    )
    ap.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    machine = Machine()
    print(
        f"NSGA-III on pymoo problems, {args.generations} generations x {args.repeats} repeats "
        "(interleaved)",
        flush=True,
    )
    runs: dict[str, dict[str, list[dict[str, Any]]]] = {}
    fronts: dict[str, int] = {}
    for key in args.problems:
        name, kw, n, p = PROBLEMS[key]
        Z = from_pymoo(name, **kw).pareto_front()
        fronts[key] = int(Z.shape[0])
        runs[key] = {c: [] for c in contenders(key)}
        for r in range(args.repeats):
            seed = args.seed + r
            for c in rotated(contenders(key), r):
                seconds, F, CV = RUNNERS[c](key, args.generations, seed)
                value, size = feasible_igd(F, CV, Z)
                row = {
                    "seed": seed,
                    "ms_per_gen": 1e3 * seconds / args.generations,
                    "igd": value,
                    "front_size": size,
                }
                runs[key][c].append(row)
                print(
                    f"  {key} repeat {r} {c:<15} {row['ms_per_gen']:7.3f} ms/gen  IGD {value:.5f}",
                    flush=True,
                )
    keys = ("ms_per_gen", "igd", "front_size")
    summary = {
        key: {
            c: {k: Summary.of(row[k] for row in rows).as_dict() for k in keys}
            for c, rows in by.items()
        }
        for key, by in runs.items()
    }
    out = []
    for key, by in summary.items():
        a, b = by["archipel-nsga3"], by["pymoo-nsga3"]
        native = by.get("archipel-native")
        out.append(
            [
                key,
                PROBLEMS[key][2],
                a["ms_per_gen"]["median"],
                b["ms_per_gen"]["median"],
                native["ms_per_gen"]["median"] if native else "-",
                b["ms_per_gen"]["median"] / a["ms_per_gen"]["median"],
                f"{a['igd']['median']:.5f}",
                f"{b['igd']['median']:.5f}",
                f"{native['igd']['median']:.5f}" if native else "-",
                f"{a['igd']['min']:.4f}-{a['igd']['max']:.4f}",
                f"{b['igd']['min']:.4f}-{b['igd']['max']:.4f}",
            ]
        )
    print()
    print(
        table(
            [
                "problem",
                "N",
                "archipel ms/gen",
                "pymoo ms/gen",
                "native ms/gen",
                "pymoo/archipel",
                "archipel IGD",
                "pymoo IGD",
                "native IGD",
                "archipel IGD range",
                "pymoo IGD range",
            ],
            out,
            digits=2,
        )
    )
    print("(medians over the repeats, IGD ranges min-max; time ratio > 1: archipel faster)")
    print(machine.line())
    write_json(
        args.json,
        {
            "benchmark": "pymoo_problems",
            "command": sys.argv,
            "args": vars(args),
            "problems": {k: PROBLEMS[k] for k in args.problems},
            "front_points": fronts,
            "units": "ms per generation after initialisation; IGD of the final feasible "
            "non-dominated set against pymoo's pareto_front",
            "machine": machine.report(),
            "runs": runs,
            "summary": summary,
        },
    )


if __name__ == "__main__":
    main()
