"""What the ablation and the variation parts say about DSNSGA-III's mechanism: how much the
dynamic probabilities move, and which component produces the advantage, in words."""

from __future__ import annotations

from typing import Any

import numpy as np

from archipel.experiment.analysis import ALPHA, BY_NAME, PROPOSED, Analysis, comparisons
from archipel.experiment.runner import RunRecord
from archipel.experiment.stats import holm

BASE_PC = 0.8
VARIATION_MEASURES = ["hv", "igd_plus", "best_distance", "best_threat", "best_coordination"]
# ablation label -> (the component it takes away, what it puts in its place)
COMPONENTS = {
    "dsnsga3-raw": ("normalised pc means", "raw instead of normalised pc means (formula (10))"),
    "dsnsga3-fixed": (
        "dynamic probability",
        "a fixed pc 0.8 instead of the dynamic probability",
    ),
    "dsnsga3-prose": ("formula rule", "the prose rule instead of the formula rule"),
    "dsnsga3-nosegments": (
        "threat / non-threat segmentation",
        "one segment per UAV instead of threat / non-threat segments",
    ),
    "dsnsga3-core": (
        "pair of the paper's mechanisms (segments and dynamic probability together)",
        "neither segments nor the dynamic probability",
    ),
    "dsnsga3-varmutation": ("per-child mutation", "mutation per variable instead of per child"),
    "dsnsga3-varsbx": ("block SBX", "per-variable SBX instead of block SBX"),
    "dsnsga3-norepair": ("repair", "no repair"),
    "dsnsga3-literal": (
        "pair of per-child mutation and block SBX",
        "the paper-literal mutation and SBX",
    ),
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
        what = COMPONENTS[r["b"]][1]
        stat = _stat(r)
        if r["better"] == "a":
            out.append(f"With {what}, {measure} is significantly worse ({stat}).")
        elif r["better"] == "b":
            out.append(f"With {what}, {measure} is significantly better ({stat}).")
        else:
            out.append(f"With {what}, {measure} shows no significant difference ({stat}).")
    return out


def _stat(r: dict[str, Any]) -> str:
    """A comparison row's test and numbers, for a sentence."""
    pairs = f", {r['pairs']} pairs" if r["test"] == "signed-rank" else ""
    return f"A12 {r['a12']:.2f}, p_holm {r['p_holm']:.2g}, {r['test']}{pairs}"


def advantage_component(rows: list[dict[str, Any]], measure: str = "hv") -> dict[str, Any] | None:
    """The ablation row whose change costs DSNSGA-III most on ``measure`` (largest drop of
    the median) among the significant losses; None when no change is significantly worse."""
    worse = [
        r for r in rows if r["measure"] == measure and r["b"] in COMPONENTS and r["better"] == "a"
    ]
    sign = 1.0 if BY_NAME[measure].better == "max" else -1.0
    return max(worse, key=lambda r: sign * (r["median_a"] - r["median_b"]), default=None)


def advantage_summary(rows: list[dict[str, Any]], measure: str = "hv") -> str:
    """Which component produces DSNSGA-III's advantage on ``measure``, in a sentence: the one
    whose change costs most (:func:`advantage_component`), with its numbers, the other
    significant losses after it; or "none" when no change is significantly worse."""
    tested = [r for r in rows if r["measure"] == measure and r["b"] in COMPONENTS]
    top = advantage_component(rows, measure)
    if top is None:
        return (
            f"None: no single change significantly worsens DSNSGA-III's {measure} "
            f"({len(tested)} changes tested, Holm over the table)."
        )
    component, change = COMPONENTS[top["b"]]
    moves = "falls" if BY_NAME[measure].better == "max" else "rises"
    text = (
        f"The {component} produces DSNSGA-III's advantage: with {change}, the median "
        f"{measure} {moves} from {top['median_a']:.4g} to {top['median_b']:.4g} "
        f"({_stat(top)}), the largest loss of the {len(tested)} changes."
    )
    others = [
        f"{COMPONENTS[r['b']][1]} ({measure} {r['median_b']:.4g}; {_stat(r)})"
        for r in tested
        if r is not top and r["better"] == "a"
    ]
    if others:
        text += " Also significantly worse: " + "; ".join(others) + "."
    return text


def variation_comparisons(an: Analysis, extra: list[str] | None = None) -> list[dict[str, Any]]:
    """Each baseline with DSNSGA-III's variation against its own variation (when the
    protocol ran it), then DSNSGA-III against it, on the variation measures and ``extra``;
    paired by seed, Holm over the table."""
    measures = VARIATION_MEASURES + (extra or [])
    labels = an.labels("variation")
    rows: list[dict[str, Any]] = []
    for lab in labels:
        if lab == PROPOSED:
            continue
        own = lab.removesuffix("-dsvar")
        if an.runs.get(own):
            rows += comparisons(an.values, lab, [own], measures, an.seeds)
        if an.runs.get(PROPOSED):
            rows += comparisons(an.values, PROPOSED, [lab], measures, an.seeds)
    if rows:
        for row, p in zip(rows, holm(np.array([r["p"] for r in rows])), strict=True):
            row["p_holm"] = float(p)
            won = p < ALPHA and row["a12"] != 0.5
            row["better"] = ("a" if row["a12"] > 0.5 else "b") if won else "-"
    return rows


def variation_findings(
    rows: list[dict[str, Any]], titles: dict[str, str], measure: str = "hv"
) -> list[str]:
    """Variation or survival, in one sentence per row of :func:`variation_comparisons` on
    ``measure``: a baseline with DSNSGA-III's variation against its own variation (what the
    variation does), DSNSGA-III against it (what NSGA-III's survival does)."""
    out = []
    for r in rows:
        if r["measure"] != measure:
            continue
        a, b = titles.get(r["a"], r["a"]), titles.get(r["b"], r["b"])
        winner = {"a": a, "b": b}.get(r["better"])
        verdict = f"{winner} is significantly better" if winner else "no significant difference"
        out.append(
            f"{a} against {b}: median {measure} {r['median_a']:.4g} against "
            f"{r['median_b']:.4g}, {verdict} ({_stat(r)})."
        )
    return out
