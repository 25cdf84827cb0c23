"""What the ablation and the variation parts say about DSNSGA-III's mechanism: how much the
dynamic probabilities move, and which component produces the advantage, in words."""

from __future__ import annotations

from typing import Any

import numpy as np

from archipel.experiment.analysis import ALPHA, PROPOSED, Analysis, comparisons
from archipel.experiment.runner import RunRecord
from archipel.experiment.stats import holm

BASE_PC = 0.8
VARIATION_MEASURES = ["hv", "igd_plus", "best_distance", "best_threat", "best_coordination"]
# ablation label -> what that contender changes (the report's sentences)
COMPONENTS = {
    "dsnsga3-raw": "raw instead of normalised pc means (formula (10))",
    "dsnsga3-fixed": "a fixed pc 0.8 instead of the dynamic probability",
    "dsnsga3-prose": "the prose rule instead of the formula rule",
    "dsnsga3-nosegments": "one segment per UAV instead of threat / non-threat segments",
    "dsnsga3-core": "neither segments nor the dynamic probability (the paper's mechanisms)",
    "dsnsga3-varmutation": "mutation per variable instead of per child",
    "dsnsga3-varsbx": "per-variable SBX instead of block SBX",
    "dsnsga3-norepair": "no repair",
    "dsnsga3-literal": "the paper-literal mutation and SBX",
}


def pc_motion(recs: list[RunRecord]) -> dict[str, float]:
    """How pc1 and pc2 move over single-population runs (generation 1 on, which breed with
    the rule): the median over runs of each run's standard deviation and 5-95% range, and
    the share of generations whose pc is not the base 0.8."""
    out: dict[str, float] = {"runs": float(len(recs))}
    for k in ("pc1", "pc2"):
        cols = [r.column(k)[2:] for r in recs if r.meta["islands"] == 1 and len(r.history) > 2]
        if not cols:
            return {}
        out[f"{k}_sd"] = float(np.median([c.std() for c in cols]))
        out[f"{k}_range"] = float(
            np.median([np.subtract(*np.quantile(c, [0.95, 0.05])) for c in cols])
        )
        out[f"{k}_moved"] = float(np.median([(np.abs(c - BASE_PC) > 1e-12).mean() for c in cols]))
    return out


def component_findings(rows: list[dict[str, Any]], measure: str = "hv") -> list[str]:
    """One sentence per ablation contender from the DSNSGA-III-vs-variant comparisons on
    ``measure``: whether taking the component away makes the result worse, better or not
    significantly different."""
    out = []
    for r in rows:
        if r["measure"] != measure or r["b"] not in COMPONENTS:
            continue
        what = COMPONENTS[r["b"]]
        stat = f"A12 {r['a12']:.2f}, p_holm {r['p_holm']:.2g}"
        if r["better"] == "a":
            out.append(f"With {what}, {measure} is significantly worse ({stat}).")
        elif r["better"] == "b":
            out.append(f"With {what}, {measure} is significantly better ({stat}).")
        else:
            out.append(f"With {what}, {measure} shows no significant difference ({stat}).")
    return out


def advantage_summary(rows: list[dict[str, Any]], measure: str = "hv") -> str:
    """Which changes cost DSNSGA-III its result on ``measure`` (so what they replace
    produces the advantage), in a sentence; or that none does."""
    worse = [
        COMPONENTS[r["b"]]
        for r in rows
        if r["measure"] == measure and r["b"] in COMPONENTS and r["better"] == "a"
    ]
    if not worse:
        return f"No single change significantly worsens DSNSGA-III's {measure} at this budget."
    return (
        f"DSNSGA-III's {measure} is significantly worse with: "
        + "; ".join(worse)
        + ". What these replace produces the advantage; every other change makes no "
        "significant difference or helps."
    )


def variation_comparisons(an: Analysis) -> list[dict[str, Any]]:
    """Each baseline with DSNSGA-III's variation against its own variation (when the
    protocol ran it), then DSNSGA-III against it; paired by seed, Holm over the table."""
    labels = an.labels("variation")
    rows: list[dict[str, Any]] = []
    for lab in labels:
        if lab == PROPOSED:
            continue
        own = lab.removesuffix("-dsvar")
        if an.runs.get(own):
            rows += comparisons(an.values, lab, [own], VARIATION_MEASURES, an.seeds)
        if an.runs.get(PROPOSED):
            rows += comparisons(an.values, PROPOSED, [lab], VARIATION_MEASURES, an.seeds)
    if rows:
        for row, p in zip(rows, holm(np.array([r["p"] for r in rows])), strict=True):
            row["p_holm"] = float(p)
            won = p < ALPHA and row["a12"] != 0.5
            row["better"] = ("a" if row["a12"] > 0.5 else "b") if won else "-"
    return rows
