"""The verdict rules of claims C6 and C7 as functions of plain numbers, so each outcome (held,
partly, not held) can be produced from crafted data and tested."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from archipel.experiment.geometry import TrackGeometry
from archipel.experiment.stats import holm, signed_rank


def share_verdict(won: int, total: int) -> str:
    """held when every test won, partly when some did, not held when none did."""
    if total == 0:
        return "not judged"
    return "held" if won == total else ("partly" if won else "not held")


def c6_verdict(plans: list[tuple[str, bool, TrackGeometry]], safe: float) -> tuple[str, str]:
    """C6 over the plans (name, feasible, geometry): not held if a plan is infeasible or two
    tracks come closer than ``safe`` anywhere along their segments; partly if they keep the
    distance but their top views cross (the tracks pass over each other at other
    altitudes); held otherwise."""
    if not plans:
        return "no plan to judge", "not run"
    parts = [
        f"{name}: {'feasible' if ok else 'infeasible'}, closest tracks {g.min_distance:.1f} m, "
        f"{g.crossings} top-view crossing(s)"
        for name, ok, g in plans
    ]
    measured = "; ".join(parts) + (
        f" (3-D distance between any two UAVs' segments, the segment into the shared target "
        f"left out; safety distance {safe:g} m)"
    )
    if not all(ok for _, ok, _ in plans) or min(g.min_distance for *_, g in plans) < safe:
        return measured, "not held"
    if any(g.crossings for *_, g in plans):
        return measured, "partly"
    return measured, "held"


@dataclass(frozen=True)
class Found:
    """One objective of C7: the best value found over all runs, the paper's, whether lower
    is better, and per run (paired by seed) the best at the end and at generation 0."""

    objective: str
    found: float
    paper: float
    minimise: bool
    final: np.ndarray
    initial: np.ndarray


def c7_verdict(rows: list[Found], alpha: float) -> tuple[str, str]:
    """C7, per objective: the best plan is at least as good as the paper's and the runs'
    best improved on generation 0's best (signed-rank over runs, Holm over the objectives);
    held if every objective passes both, partly if some, not held if none."""
    if not rows:
        return "needs the protocol part with a feasible DSNSGA-III run", "not run"
    sign = [1.0 if r.minimise else -1.0 for r in rows]
    tests = []
    for r, s in zip(rows, sign, strict=True):
        fin, ini = -s * np.asarray(r.final, float), -s * np.asarray(r.initial, float)
        fin, ini = np.where(np.isnan(fin), -np.inf, fin), np.where(np.isnan(ini), -np.inf, ini)
        tests.append(signed_rank(fin, ini))  # larger is better after orientation
    ps = holm(np.array([t.p for t in tests]))
    passed, parts = 0, []
    for r, s, t, p in zip(rows, sign, tests, ps, strict=True):
        meets = s * r.found <= s * r.paper
        improved = bool(p < alpha and t.z > 0)
        passed += meets and improved
        parts.append(
            f"{r.objective} {r.found:.2f} (paper {r.paper:g}, "
            f"{'as good' if meets else 'worse'}); median per-run best "
            f"{np.nanmedian(r.final):.2f} vs generation 0 {np.nanmedian(r.initial):.2f} "
            f"(signed-rank p_holm {p:.2g}: {'improved' if improved else 'not improved'})"
        )
    return "; ".join(parts), share_verdict(passed, len(rows))
