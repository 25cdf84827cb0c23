"""Benchmark: the quality DSNSGA-III and NSGA-III reach on a scenario (default the paper's,
N = 100, 1100 generations), over several seeds, each run in a fresh process.

Per run (``island.solve.solve(algorithm, generations, seed)``, i.e. ``archipel solve``'s
island 0), from the final population:

* ``best_dist``: the smallest total distance (metres) among feasible solutions;
* ``best0``: the smallest total distance among feasible solutions with threat exactly 0, and
  ``ratio``: best0 over the best known plan's (``experiment/best_known.py``, 3392.51 on the
  paper scenario; NaN on a scenario without one);
* ``zero_thr``: the share of feasible solutions whose threat is exactly 0;
* ``hv``: ``history[-1]["hv"]``, the normalised hypervolume of the feasible first front in
  the scenario's fixed box (``[indicators]`` of the scenario file), a value in [0, 1];
* ``feasible``: the feasible share of the population;
* ``first_feas``: the first generation with a feasible solution (-1: none);
* ``wall_s``: the run's wall time (init included) and ``rss_mib``: the peak resident memory
  of its process (``ru_maxrss``, KiB on Linux, shown in MiB). Every run gets its own spawned
  process (``max_tasks_per_child=1``) so the peak is that run's alone.

Then, per algorithm, the median / min / max of each column. Runs are queued interleaved
(seed 1: dsnsga3, nsga3; seed 2: ...) so the algorithms share the machine's noise. An
algorithm name with ``+ls`` (``dsnsga3+ls``) runs it with ``local_search = "shorten"``.
``--plot PATH`` draws each run's ratio per algorithm (dots, the seed beside each) and the
median (bar), with the best known plan at 1.
``--set KEY=VALUE`` overrides a field of the scenario's ``[algorithm]`` table for every run
(VALUE is read as TOML, falling back to a plain string), e.g. ``--set mutation_scope=variable``,
``--set segment_sbx=variable`` or ``--set repair=false``, to re-measure the ablations of
docs/decisions.md. With ``--jobs 2`` on two cores the wall times include the contention.

Example: ``taskset -c 0,1 python bench/quality.py --seeds 1 2 3 --jobs 2 --json q.json``.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core per run (inherited by the workers)

import argparse  # noqa: E402
import math  # noqa: E402
import multiprocessing  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import tomllib  # noqa: E402
from concurrent.futures import ProcessPoolExecutor, as_completed  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

from _common import PAPER, Machine, Summary, table, write_json  # noqa: E402

from archipel.shared.scenario import (  # noqa: E402
    ScenarioError,
    load_scenario,
    scenario_from_dict,
    scenario_to_dict,
)
from archipel.shared.scenario.model import AlgorithmSettings, Scenario  # noqa: E402

BASE = ("dsnsga3", "nsga3", "rvea", "grea")
ALGORITHMS = BASE + tuple(f"{a}+ls" for a in BASE)
COLUMNS = (
    "best_dist",
    "best0",
    "ratio",
    "zero_thr",
    "hv",
    "feasible",
    "first_feas",
    "wall_s",
    "rss_mib",
)


def parse_override(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` -> (key, value); VALUE as TOML (``false``, ``0.2``, ``[0.1, 1.0]``),
    otherwise as a plain string (``variable``). The key must be an AlgorithmSettings field."""
    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    if key not in AlgorithmSettings.__dataclass_fields__:
        fields = ", ".join(AlgorithmSettings.__dataclass_fields__)
        raise argparse.ArgumentTypeError(f"unknown setting {key!r}; one of: {fields}")
    try:
        value: Any = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def with_overrides(scenario: Scenario, overrides: dict[str, Any]) -> Scenario:
    """The scenario with its [algorithm] fields replaced, validated like a scenario file."""
    if not overrides:
        return scenario
    data = scenario_to_dict(scenario)
    data.setdefault("algorithm", {}).update(overrides)
    base = Path(scenario.source).resolve().parent if scenario.source else None
    return scenario_from_dict(data, f"{scenario.source} + --set", base)


def run_one(job: dict[str, Any]) -> dict[str, Any]:
    """One solve in this (fresh) process; the row of figures for it."""
    import dataclasses

    from archipel.experiment.best_known import best_known_distance, zero_threat_distance
    from archipel.island.solve import solve
    from archipel.shared.moea.registry import make_algorithm
    from archipel.shared.problems.uav import UAVProblem

    t0 = time.perf_counter()
    scenario = with_overrides(load_scenario(job["scenario"]), job["overrides"])
    problem = UAVProblem(scenario)
    name, plus, _ = job["algorithm"].partition("+")
    settings = dataclasses.replace(scenario.algorithm, generations=job["generations"])
    if plus:
        settings = dataclasses.replace(settings, local_search="shorten")
    algo = make_algorithm(name, problem, settings, job["population"])
    result = solve(algo, job["generations"], job["seed"])
    wall = time.perf_counter() - t0
    pop = result.state.pop
    feasible = pop.feasible
    reported = pop.F * problem.signs
    names = problem.objective_names
    dist, threat = reported[:, names.index("distance")], reported[:, names.index("threat")]
    firsts = [row["gen"] for row in result.history if row["feasible_share"] > 0]
    rss_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {
        "algorithm": job["algorithm"],
        "seed": job["seed"],
        "generations": result.state.gen,
        "best_dist": float(dist[feasible].min()) if feasible.any() else math.nan,
        "best0": (best0 := zero_threat_distance(pop.F, pop.CV, names)),
        "ratio": best0 / best_known_distance(scenario.name),
        "zero_thr": float((threat[feasible] == 0.0).mean()) if feasible.any() else math.nan,
        "hv": float(result.history[-1]["hv"]),
        "feasible": float(feasible.mean()),
        "first_feas": int(firsts[0]) if firsts else -1,
        "wall_s": wall,
        "solve_wall_s": result.wall_time,
        "rss_mib": rss_kib / 1024.0,
        "front_size": int(result.history[-1]["front_size"]),
        "best_threat_feasible": float(threat[feasible].min()) if feasible.any() else math.nan,
        "pid": os.getpid(),
    }


def plot_ratios(rows: list[dict[str, Any]], algorithms: list[str], path: str) -> None:
    """Each run's ratio to the best known plan per algorithm, the median as a bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(5.0, 1.3 * len(algorithms) + 2), 4.0))
    for i, a in enumerate(algorithms):
        mine = [r for r in rows if r["algorithm"] == a and not math.isnan(r["ratio"])]
        ax.scatter([i] * len(mine), [r["ratio"] for r in mine], s=14, alpha=0.75)
        for r in mine:
            ax.annotate(
                str(r["seed"]),
                (i, r["ratio"]),
                xytext=(4, 0),
                fontsize=6,
                textcoords="offset points",
            )
        if mine:
            med = statistics.median(r["ratio"] for r in mine)
            ax.plot([i - 0.3, i + 0.3], [med, med], color="black", lw=1.6)
    ax.axhline(1.0, color="tab:green", ls="--", lw=1.0, label="best known plan")
    ax.axhline(1.02, color="grey", ls=":", lw=0.8, label="2% over")
    ax.set_xticks(range(len(algorithms)), algorithms)
    ax.set_ylabel("best zero-threat distance / best known")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=" ".join(__doc__.split("\n\n")[0].split()),
        epilog="Example: taskset -c 0,1 python bench/quality.py --seeds 1 2 3 --jobs 2",
    )
    ap.add_argument("--scenario", default=str(PAPER), help="scenario TOML [paper.toml]")
    ap.add_argument(
        "--algorithms",
        nargs="+",
        choices=ALGORITHMS,
        default=["dsnsga3", "nsga3"],
        help="[dsnsga3 nsga3]; NAME+ls: with local_search = shorten",
    )
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3, 4, 5], help="[1 2 3 4 5]")
    ap.add_argument("-g", "--generations", type=int, default=1100, help="[1100]")
    ap.add_argument(
        "-n", "--population", type=int, default=None, help="[the scenario's, 100 for paper]"
    )
    ap.add_argument("-j", "--jobs", type=int, default=2, help="parallel processes [2]")
    ap.add_argument(
        "--set",
        dest="overrides",
        action="append",
        type=parse_override,
        default=[],
        metavar="KEY=VALUE",
        help="override an [algorithm] setting for every run (repeatable)",
    )
    ap.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    ap.add_argument("--plot", metavar="PNG", help="also draw the ratio per run and algorithm")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    machine = Machine()
    overrides = dict(args.overrides)
    try:
        scenario = with_overrides(load_scenario(args.scenario), overrides)  # fail early
    except ScenarioError as exc:
        print(f"quality.py: {exc}", file=sys.stderr)
        sys.exit(2)
    n = args.population or scenario.algorithm.population
    jobs = [
        {
            "scenario": args.scenario,
            "overrides": overrides,
            "algorithm": a,
            "seed": s,
            "generations": args.generations,
            "population": n,
        }
        for s in args.seeds
        for a in args.algorithms
    ]
    print(
        f"scenario {scenario.name}: N = {n}, {args.generations} generations, seeds "
        f"{args.seeds}, {len(jobs)} runs on {args.jobs} processes"
        + (f", overrides {overrides}" if overrides else ""),
        flush=True,
    )
    rows: list[dict[str, Any]] = []
    ctx = multiprocessing.get_context("spawn")
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=ctx, max_tasks_per_child=1) as ex:
        futures = [ex.submit(run_one, job) for job in jobs]
        for fut in as_completed(futures):
            row = fut.result()
            rows.append(row)
            print(
                f"  done {row['algorithm']:<8} seed {row['seed']}: hv {row['hv']:.4f} "
                f"best0 {row['best0']:.1f} ratio {row['ratio']:.4f} "
                f"({row['wall_s']:.0f} s, {time.perf_counter() - t0:.0f} s elapsed)",
                flush=True,
            )
    rows.sort(key=lambda r: (args.algorithms.index(r["algorithm"]), r["seed"]))

    digits = {
        "best_dist": 1,
        "best0": 1,
        "ratio": 4,
        "zero_thr": 3,
        "hv": 4,
        "feasible": 3,
        "wall_s": 1,
        "rss_mib": 1,
    }

    def cell(col: str, v: float) -> str:
        if col == "first_feas":
            return str(int(v)) if not math.isnan(v) else "nan"
        return "nan" if math.isnan(v) else f"{v:.{digits[col]}f}"

    print()
    print(
        table(
            ["algorithm", "seed", *COLUMNS],
            [[r["algorithm"], str(r["seed"]), *(cell(c, r[c]) for c in COLUMNS)] for r in rows],
        )
    )
    summary: dict[str, dict[str, Any]] = {}
    out_rows = []
    for a in args.algorithms:
        mine = [r for r in rows if r["algorithm"] == a]
        summary[a] = {c: Summary.of(float(r[c]) for r in mine).as_dict() for c in COLUMNS}
        summary[a]["runs_with_feasible"] = sum(not math.isnan(r["best_dist"]) for r in mine)
        for stat in ("median", "min", "max"):
            out_rows.append([a, stat, *(cell(c, float(summary[a][c][stat])) for c in COLUMNS)])
    print()
    print(table(["algorithm", "stat", *COLUMNS], out_rows))
    print(
        "best_dist, zero_thr: over feasible solutions only (nan: a run with none); "
        "summary stats skip nan"
    )
    print(machine.line())
    if args.plot:
        plot_ratios(rows, args.algorithms, args.plot)
    write_json(
        args.json,
        {
            "benchmark": "quality",
            "command": sys.argv,
            "args": {**vars(args), "overrides": overrides},
            "scenario": scenario.name,
            "population": n,
            "settings": scenario_to_dict(scenario)["algorithm"],
            "hv_box": {
                "ideal": list(scenario.indicators.ideal),
                "reference": list(scenario.indicators.reference),
            },
            "units": {
                "best_dist": "metres",
                "wall_s": "seconds",
                "rss_mib": "MiB (ru_maxrss / 1024)",
                "zero_thr": "share of feasible",
                "feasible": "share of population",
            },
            "machine": machine.report(),
            "runs": rows,
            "summary": summary,
        },
    )


if __name__ == "__main__":
    main()
