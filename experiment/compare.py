"""`archipel experiment compare`: several algorithms on one problem (a scenario, a built-in
or a user's own), seeds 1..runs each, compared by the final normalised hypervolume.

Every run is one island without a bus (`archipel solve` with that seed); all runs share one
hypervolume box, the problem's or, for a problem without one, the generation-0 box of seed
1, so their hypervolumes compare. ``results.json``, ``runs.csv`` and ``report.md`` hold no
wall-clock times: the same command gives the same files.
"""

from __future__ import annotations

import csv
import dataclasses
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from archipel.experiment.stats import a12, rank_sum
from archipel.experiment.tables import md_table
from archipel.island.solve import solve
from archipel.shared.atomic import write_text
from archipel.shared.errors import InputError
from archipel.shared.moea.registry import make_algorithm
from archipel.shared.problems.checked import fix_hv_box, hv_box_note, hv_box_source
from archipel.shared.problems.spec import ProblemSpec, check_algorithms

__all__ = ["compare"]

RUN_FIELDS = ("algorithm", "seed", "hv", "front_size", "feasible_share", "evaluations")


def compare(
    spec: ProblemSpec,
    algorithms: Sequence[str],
    runs: int,
    population: int,
    generations: int,
    out: Path,
    on_run: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Run every algorithm on seeds 1..runs, write OUT/runs.csv, results.json, report.md;
    the results (per algorithm: hypervolume mean, sd, median, and against the best by
    median, the rank-sum p and A12)."""
    check_algorithms(spec, ",".join(algorithms))
    settings = dataclasses.replace(spec.settings, generations=generations)
    fix_hv_box(spec.problem, population, seed=1)  # one box for every run
    rows: list[dict[str, Any]] = []
    for name in algorithms:
        for seed in range(1, runs + 1):
            try:
                algo = make_algorithm(name, spec.problem, settings, population)
            except ValueError as e:
                raise InputError(str(e)) from None
            last = solve(algo, generations, seed).history[-1]
            row = {
                "algorithm": name,
                "seed": seed,
                "hv": float(last["hv"]),
                "front_size": int(last["front_size"]),
                "feasible_share": float(last["feasible_share"]),
                "evaluations": int(last["evaluations"]),
            }
            rows.append(row)
            if on_run is not None:
                on_run(row)
    results = _summarise(spec, algorithms, rows, runs, population, generations)
    _write(out, rows, results)
    return results


def _summarise(
    spec: ProblemSpec,
    algorithms: Sequence[str],
    rows: list[dict[str, Any]],
    runs: int,
    population: int,
    generations: int,
) -> dict[str, Any]:
    hv = {a: np.array([r["hv"] for r in rows if r["algorithm"] == a]) for a in algorithms}
    best = max(algorithms, key=lambda a: (float(np.median(hv[a])), -algorithms.index(a)))
    table = {}
    for a in algorithms:
        x = hv[a]
        table[a] = {
            "mean": float(x.mean()),
            "sd": float(x.std(ddof=1)) if len(x) > 1 else 0.0,
            "median": float(np.median(x)),
            "min": float(x.min()),
            "max": float(x.max()),
            "p_vs_best": None if a == best else float(rank_sum(hv[best], x).p),
            "a12_best_over": None if a == best else a12(hv[best], x),
        }
    ideal, ref = spec.problem.hv_box()
    return {
        "problem": spec.problem.name,
        "label": spec.label,
        "runs": runs,
        "population": population,
        "generations": generations,
        "algorithms": list(algorithms),
        "best_by_median": best,
        "hypervolume": table,
        "hypervolume_box": {
            "ideal": ideal.tolist(),
            "reference": ref.tolist(),
            "source": hv_box_source(spec.problem),
            "note": hv_box_note(spec.problem),
        },
    }


def _write(out: Path, rows: list[dict[str, Any]], results: dict[str, Any]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    with (out / "runs.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=RUN_FIELDS, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: repr(v) if isinstance(v, float) else v for k, v in r.items()})
    write_text(out / "results.json", json.dumps(results, indent=2, allow_nan=False) + "\n")
    table = [
        [a, s["mean"], s["sd"], s["median"], s["min"], s["max"], s["p_vs_best"], s["a12_best_over"]]
        for a, s in results["hypervolume"].items()
    ]
    box = results["hypervolume_box"]
    text = [
        f"# {', '.join(results['algorithms'])} on {results['label']}",
        "",
        f"{results['runs']} runs each (seeds 1..{results['runs']}), N = "
        f"{results['population']}, {results['generations']} generations; final normalised "
        "hypervolume of the feasible first front.",
        "",
        md_table(
            ["algorithm", "mean", "sd", "median", "min", "max", "p vs best", "A12 best over"],
            table,
        ),
        "",
        f"Best by median: {results['best_by_median']} (p: two-sided rank-sum against it; "
        "A12: the probability that a run of the best beats a run of this one).",
        "",
        box["note"] or f"Hypervolume box from {box['source']}.",
        "",
    ]
    write_text(out / "report.md", "\n".join(text))
