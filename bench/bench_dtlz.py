"""Benchmark: NSGA-III per generation on DTLZ2 (4 objectives, 13 variables): archipel vs
pymoo vs pygmo (C++), with the final IGD of each so speed is compared at equal quality.
Also RVEA and GrEA (``--contenders archipel-rvea pymoo-rvea archipel-grea``) and DTLZ1-4
(``--problem``).

* archipel: ``make_algorithm("nsga3", make_dtlz("dtlz2", 4), AlgorithmSettings(), N)``
  (84 Das-Dennis reference points, p = 6; SBX eta 30 on every pair, PM eta 20 at 1/n).
* pymoo 0.6.2: ``NSGA3`` on its own ``get_problem("dtlz2", n_var=13, n_obj=4)`` with
  ``das-dennis`` p = 6, ``SBX(eta=30, prob=1.0)``, ``PM(eta=20)`` (per-variable 1/n),
  ``eliminate_duplicates=False``, stepped with ``next()`` after its initialisation.
* pygmo 2.20: ``nsga3(gen=G, cr=1.0, eta_c=30, mut=1/13, eta_mut=20, divisions=6,
  random_mating=True, use_memory=True)`` on ``dtlz(prob_id=2, dim=13, fdim=4)``; timed as one
  ``evolve`` of G generations (the initial population is built and evaluated outside the
  timing). pygmo needs N >= the number of reference directions (84); random mating is
  pygmo's default and is what archipel's and pymoo's tournament (by CV, then random) amounts
  to on an unconstrained problem; ``use_memory`` keeps ideal and extreme points across
  generations as archipel and pymoo do.

* archipel RVEA / GrEA: ``make_algorithm("rvea" | "grea", ...)`` with the same settings
  (RVEA: alpha 2, fr 0.1 of the G generations, 84 vectors; GrEA: div 10), N children per
  generation. pymoo RVEA: ``RVEA(ref_dirs, alpha=2, adapt_freq=0.1, pop_size=N,
  SBX(eta=30, prob=1.0), PM(eta=20), eliminate_duplicates=False)`` with an ``n_gen``
  termination of G + 1 (pymoo counts the initialisation as generation 1). Both RVEAs keep
  at most 84 survivors.

Each evaluates the problem with its own (vectorised or C++) code. The default population is 100
(84 reference points, as on the UAV problem); ``-n 84`` gives one individual per reference
point. IGD (and IGD+, normalised HV in [0, 1.1]^4) are those of the final population's
non-dominated set against ``make_dtlz("dtlz2", 4).pareto_front(5000)`` (4960 Das-Dennis
points on the front), by ``shared.moea.indicators``.

Repeats are interleaved (repeat r runs the contenders in an order rotated by r). Comparators
only; archipel never imports pymoo or pygmo. Run pinned to one core:
``taskset -c 0 python bench/bench_dtlz.py [--json results/bench/dtlz.json]``.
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
from archipel.shared.moea.indicators import igd, igd_plus, normalised_hypervolume  # noqa: E402
from archipel.shared.moea.registry import make_algorithm  # noqa: E402
from archipel.shared.problems.dtlz import DTLZ, make_dtlz  # noqa: E402
from archipel.shared.scenario.model import AlgorithmSettings  # noqa: E402

CONTENDERS = ("archipel-nsga3", "pymoo-nsga3", "pygmo-nsga3")
EXTRA = ("archipel-rvea", "pymoo-rvea", "archipel-grea")
PROBLEMS = ("dtlz1", "dtlz2", "dtlz3", "dtlz4")
M, PARTITIONS = 4, 6
PROBLEM = "dtlz2"  # set by main from --problem
N_VAR = 13  # M + k - 1: k = 10 (DTLZ2-4), 5 for DTLZ1 (set by main)


def quality(F: np.ndarray, problem: DTLZ, Z: np.ndarray) -> dict[str, float]:
    """IGD, IGD+ and normalised HV of the non-dominated part of F."""
    F = np.ascontiguousarray(F, dtype=np.float64)
    front = F[moocore.is_nondominated(F)]
    return {
        "igd": igd(front, Z),
        "igd_plus": igd_plus(front, Z),
        "hv": normalised_hypervolume(front, *problem.hv_box()),
        "front_size": float(front.shape[0]),
    }


def run_archipel(
    n: int, generations: int, seed: int, name: str = "nsga3"
) -> tuple[float, np.ndarray]:
    """Seconds for ``generations`` steps after init, and the final F."""
    problem = make_dtlz(PROBLEM, M)
    settings = AlgorithmSettings(partitions=PARTITIONS, generations=generations)
    algo = make_algorithm(name, problem, settings, n)
    state = algo.init(island_rng(seed))
    t0 = time.perf_counter()
    for _ in range(generations):
        state = algo.step(state)
    return time.perf_counter() - t0, state.pop.F


def run_pymoo(n: int, generations: int, seed: int) -> tuple[float, np.ndarray]:
    """Seconds for ``generations`` ``next()`` calls after initialisation, and the final F."""
    from pymoo.algorithms.moo.nsga3 import NSGA3
    from pymoo.core.termination import NoTermination
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM
    from pymoo.problems import get_problem
    from pymoo.util.ref_dirs import get_reference_directions

    problem = get_problem(PROBLEM, n_var=N_VAR, n_obj=M)
    algo = NSGA3(
        ref_dirs=get_reference_directions("das-dennis", M, n_partitions=PARTITIONS),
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
    return time.perf_counter() - t0, algo.pop.get("F")


def run_pygmo(n: int, generations: int, seed: int) -> tuple[float, np.ndarray]:
    """Seconds for one ``evolve`` of ``generations`` generations, and the final F."""
    import pygmo as pg

    prob = pg.problem(pg.dtlz(prob_id=int(PROBLEM[-1]), dim=N_VAR, fdim=M))
    pop = pg.population(prob, size=n, seed=seed)
    algo = pg.algorithm(
        pg.nsga3(
            gen=generations,
            cr=1.0,
            eta_c=30.0,
            mut=1.0 / N_VAR,
            eta_mut=20.0,
            divisions=PARTITIONS,
            random_mating=True,
            seed=seed,
            use_memory=True,
        )
    )
    t0 = time.perf_counter()
    pop = algo.evolve(pop)
    return time.perf_counter() - t0, pop.get_f()


def run_pymoo_rvea(n: int, generations: int, seed: int) -> tuple[float, np.ndarray]:
    """pymoo's RVEA: seconds for ``generations`` ``next()`` calls after init, final F."""
    from pymoo.algorithms.moo.rvea import RVEA
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM
    from pymoo.problems import get_problem
    from pymoo.termination import get_termination
    from pymoo.util.ref_dirs import get_reference_directions

    problem = get_problem(PROBLEM, n_var=N_VAR, n_obj=M)
    algo = RVEA(
        ref_dirs=get_reference_directions("das-dennis", M, n_partitions=PARTITIONS),
        alpha=2.0,
        adapt_freq=0.1,
        pop_size=n,
        crossover=SBX(eta=30, prob=1.0),
        mutation=PM(eta=20),
        eliminate_duplicates=False,
    )
    algo.setup(
        problem, termination=get_termination("n_gen", generations + 1), seed=seed, verbose=False
    )
    algo.next()  # initialisation
    t0 = time.perf_counter()
    for _ in range(generations):
        algo.next()
    return time.perf_counter() - t0, algo.pop.get("F")


RUNNERS = {
    "archipel-nsga3": run_archipel,
    "pymoo-nsga3": run_pymoo,
    "pygmo-nsga3": run_pygmo,
    "archipel-rvea": lambda n, g, s: run_archipel(n, g, s, "rvea"),
    "pymoo-rvea": run_pymoo_rvea,
    "archipel-grea": lambda n, g, s: run_archipel(n, g, s, "grea"),
}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=" ".join(__doc__.split("\n\n")[0].split()),
        epilog="Run pinned to one core: taskset -c 0 python bench/bench_dtlz.py",
    )
    ap.add_argument("-n", "--population", type=int, default=100, help="population N (>= 84) [100]")
    ap.add_argument("-g", "--generations", type=int, default=300, help="generations [300]")
    ap.add_argument("-r", "--repeats", type=int, default=5, help="runs per contender [5]")
    ap.add_argument("--seed", type=int, default=1, help="seed of repeat 0 (repeat r: +r) [1]")
    ap.add_argument(
        "--front-points", type=int, default=5000, help="at most this many IGD points [5000]"
    )
    ap.add_argument(
        "--contenders",
        nargs="+",
        choices=CONTENDERS + EXTRA,
        default=list(CONTENDERS),
        help="what to run [the three NSGA-IIIs]",
    )
    ap.add_argument("--problem", choices=PROBLEMS, default="dtlz2", help="problem [dtlz2]")
    ap.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    args = ap.parse_args(argv)
    if args.population < 84:
        ap.error("--population must be >= 84 (pygmo: N >= number of reference directions)")
    return args


def main(argv: list[str] | None = None) -> None:
    global PROBLEM, N_VAR
    args = parse_args(argv)
    machine = Machine()
    PROBLEM = args.problem
    problem = make_dtlz(PROBLEM, M)
    N_VAR = problem.n_var
    Z = problem.pareto_front(args.front_points)
    print(
        f"{PROBLEM.upper()}, M = {M}, n_var = {N_VAR}, N = {args.population}, 84 reference points, "
        f"{args.generations} generations x {args.repeats} repeats (interleaved); "
        f"IGD against {Z.shape[0]} front points",
        flush=True,
    )
    runs: dict[str, list[dict[str, Any]]] = {c: [] for c in args.contenders}
    for r in range(args.repeats):
        seed = args.seed + r
        for c in rotated(args.contenders, r):
            seconds, F = RUNNERS[c](args.population, args.generations, seed)
            row: dict[str, Any] = {"seed": seed, "ms_per_gen": 1e3 * seconds / args.generations}
            row.update(quality(F, problem, Z))
            runs[c].append(row)
            print(
                f"  repeat {r} {c:<15} {row['ms_per_gen']:7.3f} ms/gen  IGD {row['igd']:.5f}",
                flush=True,
            )

    keys = ("ms_per_gen", "igd", "igd_plus", "hv", "front_size")
    summary = {
        c: {k: Summary.of(row[k] for row in rows).as_dict() for k in keys}
        for c, rows in runs.items()
    }
    rows_out = [
        [
            c,
            s["ms_per_gen"]["median"],
            s["ms_per_gen"]["min"],
            f"{s['igd']['median']:.5f}",
            f"{s['igd']['min']:.5f}",
            f"{s['igd']['max']:.5f}",
            f"{s['hv']['median']:.4f}",
        ]
        for c, s in summary.items()
    ]
    print()
    print(
        table(
            [
                "contender",
                "ms/gen median",
                "ms/gen min",
                "IGD median",
                "IGD min",
                "IGD max",
                "HV median",
            ],
            rows_out,
        )
    )
    ratios: dict[str, dict[str, float]] = {}
    if "archipel-nsga3" in summary:
        a = summary["archipel-nsga3"]["ms_per_gen"]
        print()
        for c in args.contenders:
            if c == "archipel-nsga3":
                continue
            o = summary[c]["ms_per_gen"]
            ratios[c] = {"median": o["median"] / a["median"], "min": o["min"] / a["min"]}
            print(
                f"{c} / archipel-nsga3 time per generation: {ratios[c]['median']:.2f}x "
                f"(medians), {ratios[c]['min']:.2f}x (mins); > 1: archipel faster"
            )
    print(machine.line())
    write_json(
        args.json,
        {
            "benchmark": "dtlz",
            "command": sys.argv,
            "args": vars(args),
            "problem": {"name": PROBLEM, "n_obj": M, "n_var": N_VAR, "partitions": PARTITIONS},
            "front_points": int(Z.shape[0]),
            "units": "ms per generation; IGD/IGD+ of the final non-dominated set; HV in the "
            "box [0, 1.1]^4 normalised to [0, 1]",
            "machine": machine.report(),
            "runs": runs,
            "summary": summary,
            "other_over_archipel": ratios,
        },
    )


if __name__ == "__main__":
    main()
