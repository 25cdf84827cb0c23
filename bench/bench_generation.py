"""Benchmark: one generation of archipel's DSNSGA-III and NSGA-III against pymoo's NSGA-III.

All three run the paper scenario (N = 100) on the SAME evaluator, ``UAVProblem.evaluate``;
pymoo gets it through a thin ``pymoo.core.problem.Problem`` wrapper (F = the minimised
objectives, G = the per-constraint violations V divided by the scenario's ``cv_scales``, so
pymoo's CV = sum(max(G, 0)) equals archipel's CV and G <= 0 exactly when feasible), and the
same initial population as archipel's NSGA-III with the same seed.

Each run: initialisation, ``--warmup`` generations (not timed, so the population is a
realistic one: mostly feasible, clustered, the way it is for most of a solve), then
``--generations`` generations, each timed on its own. A run's figure is its mean ms per
generation; the table gives the median and min over ``--repeats`` runs. Repeats are
interleaved (repeat r runs the contenders in an order rotated by r) so a noisy spell on the
machine hits all of them alike. The time spent inside ``UAVProblem.evaluate`` is counted
during the timed generations (its share of a generation and its ms per call); after each
archipel run, ``evaluate`` is also timed on its own on the final population.

pymoo 0.6.2 is a comparator only; archipel never imports it. Run pinned to one core:
``taskset -c 0 python bench/bench_generation.py [--json results/bench/generation.json]``.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core (before numpy loads BLAS)

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from _common import PAPER, Machine, Summary, Timer, rotated, table, write_json  # noqa: E402

from archipel.island.identity import island_rng  # noqa: E402
from archipel.shared.moea.registry import make_algorithm  # noqa: E402
from archipel.shared.problems.uav import UAVProblem  # noqa: E402
from archipel.shared.scenario import load_scenario  # noqa: E402
from archipel.shared.scenario.model import AlgorithmSettings  # noqa: E402

CONTENDERS = ("dsnsga3", "nsga3", "pymoo-nsga3")


def make_pymoo_problem(problem: UAVProblem) -> Any:
    """``problem`` as a vectorised pymoo Problem: out["F"] = F, out["G"] = V / cv_scales."""
    from pymoo.core.problem import Problem as PymooProblem

    class PymooUAV(PymooProblem):
        """pymoo view of a UAVProblem (G <= 0 is feasible; V >= 0 is the violation)."""

        def __init__(self, inner: UAVProblem) -> None:
            super().__init__(
                n_var=inner.n_var,
                n_obj=inner.n_obj,
                n_ieq_constr=inner.n_constr,
                xl=inner.xl,
                xu=inner.xu,
            )
            self.inner = inner
            self.inv_scales = 1.0 / np.asarray(inner.cv_scales, dtype=np.float64)

        def _evaluate(self, x: np.ndarray, out: dict[str, Any], *args: Any, **kw: Any) -> None:
            ev = self.inner.evaluate(x)
            out["F"] = ev.F
            out["G"] = ev.V * self.inv_scales

    return PymooUAV(problem)


def check_pymoo_problem(problem: UAVProblem, X: np.ndarray) -> None:
    """The wrapper's sign convention: pymoo's CV equals archipel's CV, feasible alike."""
    from pymoo.core.evaluator import Evaluator
    from pymoo.core.population import Population as PymooPopulation

    ev = problem.evaluate(X)
    if not np.all(ev.V >= 0.0):
        raise AssertionError("UAVProblem.evaluate returned a negative violation")
    pop = PymooPopulation.new(X=X)
    Evaluator().eval(make_pymoo_problem(problem), pop)
    cv = pop.get("CV").reshape(-1)
    if not np.allclose(cv, ev.CV, rtol=1e-12, atol=0.0):
        raise AssertionError("pymoo CV differs from archipel CV")
    if not np.array_equal(pop.get("feasible").reshape(-1), ev.CV <= 0.0):
        raise AssertionError("pymoo feasibility differs from archipel's")


def time_generations(step: Any, generations: int) -> np.ndarray:
    """Call ``step()`` ``generations`` times; seconds per call."""
    out = np.empty(generations)
    clock = time.perf_counter
    for g in range(generations):
        t0 = clock()
        step()
        out[g] = clock() - t0
    return out


def run_archipel(
    name: str,
    problem: UAVProblem,
    settings: AlgorithmSettings,
    n: int,
    seed: int,
    args: argparse.Namespace,
    timer: Timer,
    evaluate: Any,
) -> dict[str, Any]:
    """One archipel run: init, warm-up, timed generations, then evaluate on its own."""
    algo = make_algorithm(name, problem, settings, n)
    box = [algo.init(island_rng(seed))]
    for _ in range(args.warmup):
        box[0] = algo.step(box[0])
    timer.reset()

    def step() -> None:
        box[0] = algo.step(box[0])

    per_gen = time_generations(step, args.generations)
    eval_s, eval_calls = timer.seconds, timer.calls
    state = box[0]
    standalone = time_evaluate_raw(evaluate, state.pop.X, args.eval_calls)
    Q, _ = algo.offspring(state)  # a realistic offspring population (advances state.rng)
    standalone_q = time_evaluate_raw(evaluate, Q, args.eval_calls)
    return {
        "ms_per_gen": 1e3 * float(per_gen.mean()),
        "gen_ms_median": 1e3 * float(np.median(per_gen)),
        "gen_ms_min": 1e3 * float(per_gen.min()),
        "eval_ms_per_call": 1e3 * eval_s / max(eval_calls, 1),
        "eval_share": eval_s / float(per_gen.sum()),
        "eval_standalone_ms_median": 1e3 * float(np.median(standalone)),
        "eval_standalone_ms_min": 1e3 * float(standalone.min()),
        "eval_offspring_ms_median": 1e3 * float(np.median(standalone_q)),
        "eval_offspring_ms_min": 1e3 * float(standalone_q.min()),
        "feasible_share": float(state.pop.feasible.mean()),
        "generation": state.gen,
    }


def time_evaluate_raw(evaluate: Any, X: np.ndarray, calls: int) -> np.ndarray:
    """Seconds per ``evaluate(X)`` call of the unwrapped method (after a warm-up call)."""
    evaluate(X)
    out = np.empty(calls)
    for k in range(calls):
        t0 = time.perf_counter()
        evaluate(X)
        out[k] = time.perf_counter() - t0
    return out


def run_pymoo(
    problem: UAVProblem,
    settings: AlgorithmSettings,
    n: int,
    seed: int,
    args: argparse.Namespace,
    timer: Timer,
) -> dict[str, Any]:
    """One pymoo NSGA-III run on the wrapped evaluator, from archipel NSGA-III's initial X."""
    from pymoo.algorithms.moo.nsga3 import NSGA3 as PymooNSGA3
    from pymoo.core.termination import NoTermination
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM
    from pymoo.util.ref_dirs import get_reference_directions

    X0 = make_algorithm("nsga3", problem, settings, n).sample(island_rng(seed))
    ref_dirs = get_reference_directions("das-dennis", problem.n_obj, n_partitions=6)
    algo = PymooNSGA3(
        ref_dirs=ref_dirs,
        pop_size=n,
        sampling=X0,
        crossover=SBX(eta=settings.eta_c, prob=1.0),
        mutation=PM(eta=settings.eta_m),
        eliminate_duplicates=False,
    )
    algo.setup(make_pymoo_problem(problem), termination=NoTermination(), seed=seed, verbose=False)
    algo.next()  # initialisation: evaluates X0
    for _ in range(args.warmup):
        algo.next()
    timer.reset()
    per_gen = time_generations(algo.next, args.generations)
    eval_s, eval_calls = timer.seconds, timer.calls
    feasible = algo.pop.get("feasible").reshape(-1)
    return {
        "ms_per_gen": 1e3 * float(per_gen.mean()),
        "gen_ms_median": 1e3 * float(np.median(per_gen)),
        "gen_ms_min": 1e3 * float(per_gen.min()),
        "eval_ms_per_call": 1e3 * eval_s / max(eval_calls, 1),
        "eval_share": eval_s / float(per_gen.sum()),
        "feasible_share": float(feasible.mean()),
        "generation": int(algo.n_iter) - 1,
    }


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=" ".join(__doc__.split("\n\n")[0].split()),
        epilog="Run pinned to one core: taskset -c 0 python bench/bench_generation.py",
    )
    ap.add_argument("--scenario", default=str(PAPER), help="scenario TOML [paper.toml]")
    ap.add_argument("-n", "--population", type=int, default=100, help="population N [100]")
    ap.add_argument("--warmup", type=int, default=50, help="untimed generations first [50]")
    ap.add_argument("-g", "--generations", type=int, default=200, help="timed generations [200]")
    ap.add_argument("-r", "--repeats", type=int, default=5, help="runs per contender [5]")
    ap.add_argument("--seed", type=int, default=1, help="seed of repeat 0 (repeat r: +r) [1]")
    ap.add_argument(
        "--eval-calls", type=int, default=100, help="standalone evaluate calls per run [100]"
    )
    ap.add_argument(
        "--contenders",
        nargs="+",
        choices=CONTENDERS,
        default=list(CONTENDERS),
        help="what to run [all]",
    )
    ap.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    machine = Machine()
    scenario = load_scenario(args.scenario)
    settings = scenario.algorithm
    problem = UAVProblem(scenario)
    n = args.population
    evaluate = problem.evaluate  # the bound method, unwrapped
    timer = Timer(evaluate)
    problem.evaluate = timer  # type: ignore[method-assign]  # counts in-loop evaluation
    if "pymoo-nsga3" in args.contenders:
        X0 = make_algorithm("nsga3", problem, settings, n).sample(island_rng(args.seed))
        check_pymoo_problem(problem, X0)
    print(
        f"scenario {scenario.name}: N = {n}, n_var = {problem.n_var}, warm-up {args.warmup}, "
        f"{args.generations} timed generations x {args.repeats} repeats (interleaved)",
        flush=True,
    )
    runs: dict[str, list[dict[str, Any]]] = {c: [] for c in args.contenders}
    for r in range(args.repeats):
        seed = args.seed + r
        for c in rotated(args.contenders, r):
            if c == "pymoo-nsga3":
                row = run_pymoo(problem, settings, n, seed, args, timer)
            else:
                row = run_archipel(c, problem, settings, n, seed, args, timer, evaluate)
            row["seed"] = seed
            runs[c].append(row)
            print(
                f"  repeat {r} {c:<12} {row['ms_per_gen']:8.3f} ms/gen  "
                f"eval {100 * row['eval_share']:4.1f}%  feasible {row['feasible_share']:.2f}",
                flush=True,
            )

    summary: dict[str, dict[str, Any]] = {}
    for c, rows in runs.items():
        summary[c] = {
            k: Summary.of(row[k] for row in rows).as_dict()
            for k in rows[0]
            if k not in ("seed", "generation")
        }

    rows_out = []
    for c in args.contenders:
        s = summary[c]
        rows_out.append(
            [
                c,
                s["ms_per_gen"]["median"],
                s["ms_per_gen"]["min"],
                s["eval_ms_per_call"]["median"],
                100 * s["eval_share"]["median"],
                s["feasible_share"]["median"],
            ]
        )
    print()
    print(
        table(
            [
                "contender",
                "ms/gen median",
                "ms/gen min",
                "eval ms/call",
                "eval share %",
                "feasible",
            ],
            rows_out,
        )
    )
    ev_rows = [
        [
            f"{c} {label}",
            summary[c][f"eval_{key}_ms_median"]["median"],
            summary[c][f"eval_{key}_ms_min"]["min"],
        ]
        for c in args.contenders
        if c != "pymoo-nsga3"
        for label, key in (("final population", "standalone"), ("its offspring", "offspring"))
    ]
    if ev_rows:
        print()
        print(
            f"UAVProblem.evaluate on its own, {n} individuals, {args.eval_calls} calls per "
            "run (the same X again and again: warm caches):"
        )
        print(table(["population", "ms/call median", "ms/call min"], ev_rows))
    ratios: dict[str, dict[str, float]] = {}
    if "pymoo-nsga3" in summary:
        pm = summary["pymoo-nsga3"]["ms_per_gen"]
        print()
        for c in args.contenders:
            if c == "pymoo-nsga3":
                continue
            a = summary[c]["ms_per_gen"]
            ratios[c] = {"median": pm["median"] / a["median"], "min": pm["min"] / a["min"]}
            print(
                f"pymoo NSGA-III / archipel {c}: {ratios[c]['median']:.2f}x (medians), "
                f"{ratios[c]['min']:.2f}x (mins); target >= 3x"
            )
    print(machine.line())
    write_json(
        args.json,
        {
            "benchmark": "generation",
            "command": sys.argv,
            "args": vars(args),
            "units": "ms per generation (mean over a run's timed generations); shares in [0,1]",
            "machine": machine.report(),
            "runs": runs,
            "summary": summary,
            "pymoo_over_archipel": ratios,
        },
    )


if __name__ == "__main__":
    main()
