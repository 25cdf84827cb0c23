"""The result folder of an island run: ``solve``'s files for the merged front, plus the run.

Top level: exactly what ``archipel solve`` writes (front.csv/json, best.json, history.csv/json,
summary.json/txt, convergence.png, front_parallel.png and, for a scenario, the trajectory
pictures), made from the merged archive and the merged per-generation history. Then
``islands/<id>/history.csv|json`` and ``islands/<id>/front.csv|json`` (each island's
statistics and its last published front, re-evaluated: rows whose claimed values the
coordinator's evaluation refutes are left out), ``archive.csv|json`` (the merged archive's size and
hypervolume at every change), ``events.json`` and ``hypervolume.png``; ``summary.html`` has the
pictures' interactive versions, the hypervolume over time among them.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from archipel.coordinator.node import Coordinator
from archipel.coordinator.topology import natural_key
from archipel.island.identity import island_index
from archipel.shared import html_figures, plots, results
from archipel.shared.moea.recheck import counts, recheck
from archipel.shared.report import write_result_folder

__all__ = ["RUN_FILES", "write_run_folder"]

log = logging.getLogger("archipel.coordinator")

RUN_FILES = ("archive.csv", "archive.json", "events.json", "hypervolume.png", "islands/")


def write_run_folder(
    out: Path, coord: Coordinator, summary: dict[str, Any], title: str = ""
) -> dict[str, Any]:
    """Write everything the run gathered (also after an interrupt; call
    ``coord.finalise()`` first), the merged front first; returns the summary."""
    out.mkdir(parents=True, exist_ok=True)
    problem = coord.problem
    islands = sorted(coord.islands.values(), key=lambda r: natural_key(r.id))
    islands = [r for r in islands if r.history or r.last_front is not None]
    summary = dict(summary)
    summary.update(
        islands={
            r.id: {
                "algorithm": coord.config.algorithm_for(island_index(r.id)),
                "state": r.state,
                "generations": r.gen,
                "evaluations": r.evaluations,
                "respawns": r.respawns,
                "batches_consumed": r.batches_in,
                "batches_sent": r.batches_out,
                "dropped": dict((r.last or {}).get("dropped") or {}),
            }
            for r in islands
        },
        evaluations=int(sum(r.evaluations for r in coord.islands.values())),
        termination=coord.stop_reason,
        archive={
            "size": len(coord.archive),
            "capacity": coord.archive.capacity,
            "version": coord.archive.version,
            "hv": coord.hv(),
            "contributors": coord.archive.contributors,
            "rechecked": coord.archive.rechecked,
            "refused": coord.state.archive_refused(),
        },
        dropped_by_coordinator=coord.coordinator_drops(),
        events=len(coord.events),
        run_files=list(RUN_FILES),
    )
    series = {r.id: (r.history.column("time_s"), r.history.column("hv")) for r in islands}
    merged = (
        [0.0] + [a["time_s"] for a in coord.archive_history],
        [0.0] + [a["hv"] for a in coord.archive_history],
    )
    summary = write_result_folder(
        out,
        problem,
        coord.archive.population,
        coord.merged_history(),
        summary,
        coord.scenario,
        title=title,
        extra=[("hypervolume over time", lambda: html_figures.hypervolume(series, merged, title))],
    )
    for r in islands:
        d = out / "islands" / r.id
        d.mkdir(parents=True, exist_ok=True)
        results.write_history(d, r.history)
        if r.last_front is not None:
            checked = recheck(problem, r.last_front)
            if not checked.ok.all():
                log.warning("island %s: front rows refused: %s", r.id, counts(checked.reason))
            results.write_front(d, problem, checked.pop)
    results.write_history(out, coord.archive_history, name="archive")
    results._json_dump(coord.events, out / "events.json")
    plots.plot_hypervolume(series, merged, out / "hypervolume.png", title=title)
    return summary
