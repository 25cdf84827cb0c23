"""Benchmark: what re-evaluating what arrives over the bus costs, on the paper scenario.

The coordinator's archive re-evaluates the incoming front rows that would become members,
all rows of one merge round in one call; an island re-evaluates the immigrants it consumes
before its survival step. This script builds the streams a run produces -- ``--islands``
islands evolved in-process in lock-step with archipel's own step (DSNSGA-III, N = 100, ring
migration every 10 generations, 5 per batch, a front every 10 generations) -- and times:

* the coordinator: every ``--merge-every`` generations (5: about the coordinator's 50 ms
  merge period at ~100 generations/s per island) the fronts sent since the last round are
  merged, one population per island, into a checked archive (the run's problem) and into an
  unchecked one (values believed, as before); both must end identical, nothing refused.
  Per round: the median time of each and of their difference; per island-generation: the
  summed difference over islands x generations. ``--repeats`` timings of each stream;
* the island: the immigrant check (shapes, bounds, one re-evaluation of the consumed rows)
  per generation that consumes batches, and per island-generation.

Times are CPU seconds of this process (``time.process_time``: a loaded machine's waits left
out); figures are medians over ``--seeds`` streams x ``--repeats``. Run pinned to one core:
``taskset -c 0 python bench/bench_recheck.py --islands 2 8 --json results/bench/recheck.json``.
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
from _common import PAPER, Machine, Summary, table, write_json  # noqa: E402

from archipel.coordinator.archive import Archive  # noqa: E402
from archipel.island.identity import EMIGRATION, island_rng  # noqa: E402
from archipel.island.migration import immigrant_population  # noqa: E402
from archipel.island.step import emigrants, first_front, step  # noqa: E402
from archipel.shared.moea.population import Population  # noqa: E402
from archipel.shared.moea.registry import make_algorithm  # noqa: E402
from archipel.shared.problems.uav import UAVProblem  # noqa: E402
from archipel.shared.scenario import load_scenario  # noqa: E402

INTERVAL, SIZE, FRONT_EVERY = 10, 5, 10  # archipel's defaults

Round = list[tuple[Population, str]]  # one merge round: a population per island, in order


def stream(
    problem: UAVProblem, settings: Any, islands: int, generations: int, merge_every: int, seed: int
) -> tuple[list[Round], list[float]]:
    """Evolve ``islands`` ring-connected islands in lock-step; the coordinator's merge rounds
    and the time of each island's immigrant check (one per generation that consumed)."""
    algos = [make_algorithm("dsnsga3", problem, settings, 100) for _ in range(islands)]
    states = [a.init(island_rng(seed, i)) for i, a in enumerate(algos)]
    mig = [island_rng(seed, i, EMIGRATION) for i in range(islands)]
    inbox: list[list[dict[str, np.ndarray]]] = [[] for _ in range(islands)]
    rounds: list[Round] = []
    held: dict[str, list[Population]] = {}
    checks: list[float] = []
    for i, s in enumerate(states):
        held.setdefault(str(i), []).append(first_front(s))
    for g in range(1, generations + 1):
        for i, a in enumerate(algos):
            batches, inbox[i] = inbox[i], []
            if batches:
                pops = [Population(*(b[k] for k in "XFV"), b["CV"]) for b in batches]
                t = time.process_time()
                immigrant_population(pops, problem)
                checks.append(time.process_time() - t)
            states[i] = step(a, states[i], batches, None).state
            if g % FRONT_EVERY == 0 or g == generations:
                held.setdefault(str(i), []).append(first_front(states[i]))
            if g % INTERVAL == 0 and islands > 1:
                e = emigrants(a, states[i], SIZE, mig[i])
                inbox[(i + 1) % islands].append({k: getattr(e, k) for k in ("X", "F", "V", "CV")})
        if g % merge_every == 0 or g == generations:
            if held:
                rounds.append([(Population.concat(*p), i) for i, p in held.items()])
            held = {}
    return rounds, checks


def time_merges(problem: UAVProblem, refs: Any, capacity: int, rounds: list[Round]) -> dict:
    """Each round into an unchecked and a checked archive: per-round seconds of each."""
    n_con = len(problem.constraint_names)
    plain = Archive(capacity, refs, problem.n_var, problem.n_obj, n_con)
    checked = Archive(capacity, refs, problem.n_var, problem.n_obj, n_con, problem=problem)
    t_plain, t_checked, rows = [], [], []
    for items in rounds:
        t = time.process_time()
        plain.add_many(items)
        t_plain.append(time.process_time() - t)
        before = checked.rechecked
        t = time.process_time()
        checked.add_many(items)
        t_checked.append(time.process_time() - t)
        rows.append(checked.rechecked - before)
    if checked.refused or plain.population.X.tobytes() != checked.population.X.tobytes():
        raise AssertionError(f"the checked archive differs (refused {checked.refused})")
    return {"plain": t_plain, "checked": t_checked, "rows": rows}


def measure(
    islands: int, generations: int, merge_every: int, seeds: int, repeats: int
) -> dict[str, Any]:
    """Coordinator and island figures for ``islands`` islands (medians)."""
    sc = load_scenario(PAPER)
    problem = UAVProblem(sc)
    refs = make_algorithm("dsnsga3", problem, sc.algorithm, 100).ref_dirs
    capacity = max(200, 100 * islands)  # archipel run's default
    per_round, plain_round, checked_round, per_ig, rows, evaluated = [], [], [], [], [], []
    checks, check_ig = [], []
    for seed in range(1, seeds + 1):
        rounds, island_checks = stream(
            problem, sc.algorithm, islands, generations, merge_every, seed
        )
        checks += island_checks
        check_ig.append(sum(island_checks) / (islands * generations))
        for _ in range(repeats):
            m = time_merges(problem, refs, capacity, rounds)
            diff = np.subtract(m["checked"], m["plain"])
            plain_round.append(float(np.median(m["plain"])))
            checked_round.append(float(np.median(m["checked"])))
            per_round.append(float(np.median(diff)))
            per_ig.append(float(diff.sum()) / (islands * generations))
            rows.append(float(np.mean(m["rows"])))
            evaluated.append(float(np.mean(np.asarray(m["rows"]) > 0)))
    return {
        "islands": islands,
        "generations": generations,
        "merge_every": merge_every,
        "archive_capacity": capacity,
        "rounds": len(rounds),
        "round_plain_s": Summary.of(plain_round).as_dict(),
        "round_checked_s": Summary.of(checked_round).as_dict(),
        "round_extra_s": Summary.of(per_round).as_dict(),
        "island_generation_extra_s": Summary.of(per_ig).as_dict(),
        "rows_rechecked_per_round": Summary.of(rows).as_dict(),
        "rounds_with_an_evaluation": Summary.of(evaluated).as_dict(),
        "island_check_s": Summary.of(checks).as_dict(),
        "island_check_per_generation_s": Summary.of(check_ig).as_dict(),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--islands", type=int, nargs="+", default=[2, 8])
    ap.add_argument("--generations", type=int, default=1100)
    ap.add_argument("--merge-every", type=int, default=5)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    machine = Machine()
    results = [measure(n, a.generations, a.merge_every, a.seeds, a.repeats) for n in a.islands]
    us = 1e6
    rows = [
        [
            str(r["islands"]),
            r["rounds"],
            us * r["round_plain_s"]["median"],
            us * r["round_checked_s"]["median"],
            us * r["round_extra_s"]["median"],
            r["rows_rechecked_per_round"]["median"],
            us * r["island_generation_extra_s"]["median"],
            us * r["island_check_s"]["median"],
            us * r["island_check_per_generation_s"]["median"],
        ]
        for r in results
    ]
    print(
        table(
            [
                "islands",
                "rounds",
                "merge us",
                "checked us",
                "extra us",
                "rows/round",
                "coord us/isl-gen",
                "island check us",
                "island us/gen",
            ],
            rows,
            digits=1,
        )
    )
    print(machine.line())
    write_json(a.json, {"machine": machine.report(), "args": vars(a), "results": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
