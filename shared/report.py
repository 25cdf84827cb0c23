"""Write a whole result folder (files, pictures and summary.html) from a final population
and history."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from archipel.shared import html_figures, plots, results
from archipel.shared.moea.population import Population
from archipel.shared.moea.ranking import constrained_nondominated
from archipel.shared.problems.base import Problem
from archipel.shared.problems.checked import hv_box_note
from archipel.shared.scenario.model import Scenario

log = logging.getLogger("archipel.report")


def final_front(pop: Population) -> Population:
    """The first constrained front of a population, in index order."""
    return pop.take(np.flatnonzero(constrained_nondominated(pop.F, pop.CV)))


def write_result_folder(
    out: Path,
    problem: Problem,
    pop: Population,
    history: Sequence[dict[str, Any]],
    summary: dict[str, Any],
    scenario: Scenario | None = None,
    title: str = "",
    extra: Sequence[tuple[str, Any]] = (),
) -> dict[str, Any]:
    """front.csv/json, best.json, history.csv/json, summary.json/txt, the pictures and
    summary.html (their interactive versions, with ``extra`` (heading, figure builder)
    sections after them; left out with a one-line note without plotly).

    Returns the completed summary (with the best-per-objective table)."""
    out.mkdir(parents=True, exist_ok=True)
    missing = html_figures.plotly_missing()
    front = final_front(pop)
    results.write_front(out, problem, front)
    best = results.best_per_objective(problem, front)
    results._json_dump(best, out / "best.json")
    results.write_history(out, history)
    names = problem.objective_names
    summary = dict(summary)
    summary.update(
        front_size=len(front),
        feasible_in_front=int(front.feasible.sum()),
        best=best,
        final=history[-1] if history else None,
        files=sorted(
            [
                "front.csv",
                "front.json",
                "best.json",
                "history.csv",
                "history.json",
                "summary.json",
                "summary.txt",
                "convergence.png",
                "front_parallel.png",
            ]
            + (["trajectories_3d.png", "top_view.png"] if scenario is not None else [])
            + ([] if missing else ["summary.html"])
        ),
    )
    text = [title or f"{summary.get('algorithm', '')} on {problem.name}", ""]
    text.append(f"front: {len(front)} solutions, {summary['feasible_in_front']} feasible")
    if history:
        h = history[-1]
        text.append(
            f"generation {h['gen']}, {h['evaluations']} evaluations, feasible share "
            f"{h['feasible_share']:.2f}, hypervolume {h['hv']:.6f}"
        )
    derived = results.derived_objectives(problem)
    if derived:
        summary["derived_objectives"] = derived
    text.append(results.senses(problem))
    if (note := hv_box_note(problem)) is not None:
        text.append(note)
    text += ["", "best solution for each objective:"]
    text.append(results.table(best, names, derived))
    results.write_summary(out, summary, "\n".join(text))
    if history:
        plots.plot_convergence(history, names, out / "convergence.png", title=title)
    plots.plot_parallel(
        front.F * problem.signs,
        front.feasible,
        names,
        out / "front_parallel.png",
        title=title,
        signs=problem.signs,
        derived=derived,
    )
    plans = []
    if scenario is not None and best:
        plans = [
            (f"best {row['best_for']}", np.array(row["trajectories"]))
            for row in best
            if row["best_for"] in ("distance", "threat")
        ]
        plots.plot_trajectories(
            scenario,
            problem.terrain_height,
            plans,
            out / "trajectories_3d.png",
            out / "top_view.png",
        )
    if missing:
        log.warning("summary.html not written: %s", missing)
        return summary
    h = "convergence"
    sections = [(h, html_figures.convergence(history, names, title))] if history else []
    F = front.F * problem.signs
    sections += html_figures.front(F, front.feasible, names, problem.signs, "final front")
    if scenario is not None and plans:
        sections += html_figures.trajectories(scenario, problem.terrain_height, plans, title)
    sections += [(heading, build()) for heading, build in extra]
    facts = [
        ("problem", str(problem.name)),
        ("front", f"{len(front)} solutions, {summary['feasible_in_front']} feasible"),
    ]
    if history:
        hl = history[-1]
        facts += [
            ("generations", str(hl["gen"])),
            ("evaluations", str(hl["evaluations"])),
            ("hypervolume", f"{hl['hv']:.6f}"),
        ]
    page_title = title or f"{summary.get('algorithm', '')} on {problem.name}"
    html_figures.write_page(out / "summary.html", page_title, facts, sections)
    return summary
