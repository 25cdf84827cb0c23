"""The experiment's tables (CSV), results.json, report.md (Markdown with the pictures) and
report.html (the pictures, interactive)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from archipel.experiment.analysis import (
    ALPHA,
    MEASURES,
    PAPER_TABLE2,
    PROPOSED,
    Analysis,
    claims,
    comparisons,
    convergence,
    sweep_table,
    table1,
    table2,
    time_repeats_distance,
)
from archipel.experiment.figures import all_figures
from archipel.experiment.gap import gap_figure, gap_markdown, gap_rows, gap_summary
from archipel.experiment.mechanism import (
    advantage_summary,
    component_findings,
    pc_motion,
    variation_comparisons,
    variation_findings,
)
from archipel.experiment.report_html import write_report_html
from archipel.experiment.stats import Summary
from archipel.experiment.tables import fmt, md_table

COMPARED = ["best_distance", "best_time", "best_threat", "best_coordination", "hv", "igd_plus"]
ABLATION_MEASURES = ["hv", "hv_quarter", "igd_plus", "best_distance", "best_threat"]
ISLAND_MEASURES = ["hv", "igd_plus", "best_distance", "best_threat", "best_coordination"]


def clean(obj: Any) -> Any:
    """JSON-able copy: numpy scalars and arrays to Python, NaN and inf to None."""
    if isinstance(obj, dict):
        return {str(k): clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean(obj.tolist())
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    return obj


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """One row per dict; columns in first-seen order; floats with repr."""
    header: list[str] = []
    for r in rows:
        header += [k for k in r if k not in header]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        for r in rows:
            cells = [r.get(h, "") for h in header]
            w.writerow([repr(c) if isinstance(c, float) else c for c in cells])


def _summary_rows(an: Analysis, labels: list[str]) -> list[dict[str, Any]]:
    rows = []
    for lab in labels:
        for m in MEASURES:
            s = Summary.of(an.values[lab][m.name])
            rows.append({"contender": lab, "measure": m.name, **s.__dict__})
    return rows


def _median_iqr(an: Analysis, lab: str, name: str) -> str:
    s = Summary.of(an.values[lab][name])
    return f"{fmt(s.median)} [{fmt(s.q1)}, {fmt(s.q3)}]"


def _test(r: dict[str, Any]) -> str:
    """The test of a comparison row: signed-rank with its pairs (runs sharing seeds), or
    rank-sum (unpaired)."""
    return f"signed-rank, {r['pairs']} pairs" if r["test"] == "signed-rank" else "rank-sum"


def _comparison_md(an: Analysis, rows: list[dict[str, Any]]) -> str:
    body = [
        [
            r["measure"],
            an.titles[r["b"]],
            _test(r),
            fmt(r["median_a"]),
            fmt(r["median_b"]),
            fmt(r["p"], p=True),
            fmt(r["p_holm"], p=True),
            fmt(r["a12"]),
            r["magnitude"],
            {"a": an.titles[r["a"]], "b": an.titles[r["b"]], "-": "no difference"}[r["better"]],
        ]
        for r in rows
    ]
    head = [
        "measure",
        f"vs (B; A = {an.titles[rows[0]['a']]})",
        "test",
        "median A",
        "median B",
        "p",
        "p (Holm)",
        "A12 (A better)",
        "effect",
        f"better (alpha {ALPHA})",
    ]
    return md_table(head, body)


def _comparison_md_any(an: Analysis, rows: list[dict[str, Any]]) -> str:
    """A comparison table whose A differs from row to row."""
    body = [
        [
            r["measure"],
            an.titles[r["a"]],
            an.titles[r["b"]],
            _test(r),
            fmt(r["median_a"]),
            fmt(r["median_b"]),
            fmt(r["p_holm"], p=True),
            fmt(r["a12"]),
            {"a": an.titles[r["a"]], "b": an.titles[r["b"]], "-": "no difference"}[r["better"]],
        ]
        for r in rows
    ]
    head = [
        "measure",
        "A",
        "B",
        "test",
        "median A",
        "median B",
        "p (Holm)",
        "A12 (A better)",
        "better",
    ]
    return md_table(head, body)


def _contender_table(an: Analysis, labels: list[str], measures: list[str]) -> str:
    head = ["contender", "runs"] + measures
    body = [
        [an.titles[lab], len(an.runs[lab])] + [_median_iqr(an, lab, m) for m in measures]
        for lab in labels
    ]
    return md_table(head, body) + "\n\nMedian [first quartile, third quartile] over runs."


def _img(paths: list[Path], out: Path) -> str:
    return "\n".join(f"![{p.stem}]({p.relative_to(out).as_posix()})" for p in paths)


def write_report(an: Analysis, out: Path, timings: dict[str, Any]) -> dict[str, Any]:
    """Write tables/, figures/, results.json and report.md under ``out``; returns the
    results (as written to results.json)."""
    tables, figures = out / "tables", out / "figures"
    tables.mkdir(parents=True, exist_ok=True)
    proto = an.labels("protocol")
    baselines = [b for b in proto if b != PROPOSED]
    once = time_repeats_distance(an)  # then best_time is best_distance / speed: one test
    compared = [m for m in COMPARED if not (once and m == "best_time")]
    comp_protocol = (
        comparisons(an.values, PROPOSED, baselines, compared, an.seeds) if PROPOSED in proto else []
    )
    abl = an.labels("ablation")
    timed = [] if once else ["best_time"]  # time tested apart where it is not distance / v
    comp_ablation = (
        comparisons(
            an.values,
            PROPOSED,
            [x for x in abl if x != PROPOSED],
            ABLATION_MEASURES + timed,
            an.seeds,
        )
        if PROPOSED in abl
        else []
    )
    comp_variation = variation_comparisons(an, timed)
    isl = an.labels("islands")
    comp_islands = (
        comparisons(an.values, PROPOSED, [x for x in isl if x != PROPOSED], ISLAND_MEASURES)
        if PROPOSED in isl
        else []
    )
    motion = {lab: pc_motion(recs) for lab, recs in an.runs.items() if pc_motion(recs)}
    t1, t2 = table1(an), table2(an)
    verdicts = claims(an, comp_ablation, t2)
    figs = all_figures(an, t2, figures)
    gap_png = gap_figure(an, figures)
    figs["gap"] = [gap_png] if gap_png is not None else []
    names = an.objectives
    fig3_rows = sweep_table(list(an.plan.fig3_generations), an.fig3) if an.fig3 else []
    fig4_rows = sweep_table(an.fig4_populations, an.fig4) if an.fig4 else []

    run_rows = []
    for lab, recs in an.runs.items():
        for i, r in enumerate(recs):
            run_rows.append(
                {"contender": lab, "seed": r.meta["seed"]}
                | {m.name: float(an.values[lab][m.name][i]) for m in MEASURES}
                | {"wall_s": r.meta["wall_s"], "cpu_s": r.meta["cpu_s"]}
            )
    ideal, ref = an.problem.hv_box()
    Z = an.reference if an.reference is not None else np.empty((0, len(names)))
    ref_rows = [
        dict(zip(names, (z * (ref - ideal) + ideal) * an.problem.signs, strict=True)) for z in Z
    ]
    all_comp = (
        [{"part": "protocol", **r} for r in comp_protocol]
        + [{"part": "ablation", **r} for r in comp_ablation]
        + [{"part": "variation", **r} for r in comp_variation]
        + [{"part": "islands", **r} for r in comp_islands]
    )
    write_csv(tables / "runs.csv", run_rows)
    write_csv(tables / "summary.csv", _summary_rows(an, list(an.values)))
    write_csv(tables / "comparisons.csv", all_comp)
    write_csv(tables / "table1_threat.csv", t1)
    write_csv(
        tables / "table2_best.csv",
        [
            {
                "best_for": r["best_for"],
                "seed": r["seed"],
                **r["objectives"],
                **{f"violation_{k}": v for k, v in r["violations"].items()},
                "min_separation": r["min_separation"],
                "track_distance": r["track_distance"],
                "top_view_crossings": r["top_view_crossings"],
            }
            for r in t2
        ],
    )
    write_csv(tables / "fig3_generations.csv", fig3_rows)
    write_csv(tables / "fig4_population.csv", fig4_rows)
    write_csv(tables / "claims.csv", verdicts)
    write_csv(tables / "reference_front.csv", ref_rows)
    write_csv(tables / "gap.csv", gap_rows(an))

    results = clean(
        {
            "scenario": an.scenario.name,
            "population": an.plan.population,
            "generations": an.plan.generations,
            "runs": an.plan.runs,
            "parts": list(an.plan.parts),
            "missing_algorithms": list(an.plan.missing),
            "missing_runs": an.missing_runs,
            "reference_front_size": int(len(Z)),
            "reference_front_from": an.reference_from,
            "time_counted_with_distance": once,
            "pc_motion": motion,
            "components": component_findings(comp_ablation),
            "advantage": advantage_summary(comp_ablation) if comp_ablation else None,
            "variation_findings": variation_findings(comp_variation, an.titles),
            "claims": verdicts,
            "summary": _summary_rows(an, list(an.values)),
            "comparisons": all_comp,
            "table1": t1,
            "table2": t2,
            "fig3": {
                "generations": list(an.plan.fig3_generations),
                "rows": fig3_rows,
                "converged": convergence(list(an.plan.fig3_generations), an.fig3, names)
                if an.fig3
                else None,
            },
            "fig4": {
                "populations": an.fig4_populations,
                "rows": fig4_rows,
                "converged": convergence(an.fig4_populations, an.fig4, names) if an.fig4 else None,
            },
            "timings": timings,
            "gap": gap_summary(an),
        }
    )
    (out / "results.json").write_text(json.dumps(results, indent=2, allow_nan=False) + "\n")
    page = write_report_html(an, t2, out)
    (out / "report.md").write_text(
        _markdown(
            an,
            out,
            figs,
            verdicts,
            comp_protocol,
            comp_ablation,
            comp_islands,
            comp_variation,
            motion,
            t1,
            t2,
            fig3_rows,
            fig4_rows,
            timings,
            interactive=page is not None,
        )
    )
    return results


def _markdown(
    an: Analysis,
    out: Path,
    figs: dict[str, list[Path]],
    verdicts: list[dict[str, str]],
    comp_protocol: list[dict],
    comp_ablation: list[dict],
    comp_islands: list[dict],
    comp_variation: list[dict],
    motion: dict[str, dict[str, float]],
    t1: list[dict],
    t2: list[dict],
    fig3_rows: list[dict],
    fig4_rows: list[dict],
    timings: dict[str, Any],
    *,
    interactive: bool,
) -> str:
    plan = an.plan
    names = an.objectives
    s: list[str] = [
        f"# Experiment: {an.scenario.name}, N = {plan.population}, {plan.generations} "
        f"generations, {plan.runs} runs per contender",
        "",
        f"Parts: {', '.join(plan.parts)}. Seeds 1..{plan.runs}. Measures, tests and verdict "
        "rules: docs/experiment.md. Tables as CSV in tables/, all numbers in results.json."
        + (" The figures, interactive (hover, zoom, rotate): report.html." if interactive else ""),
    ]
    if plan.missing:
        s.append(f"\nNot registered, left out: {', '.join(plan.missing)}.")
    if an.missing_runs:
        s.append(
            f"\nRuns missing (failed or not run): {len(an.missing_runs)}: "
            + ", ".join(an.missing_runs[:10])
            + (" ..." if len(an.missing_runs) > 10 else "")
        )
    s += ["", "## The paper's claims on this reconstruction", ""]
    s.append(
        md_table(
            ["id", "source", "claim", "measured here", "verdict"],
            [
                [c["id"], c["source"], c["claim"], c["measured"], f"**{c['verdict']}**"]
                for c in verdicts
            ],
        )
    )
    if "fig5" in figs:
        labels = an.labels("protocol")
        s += [
            "",
            "## Fig. 5: the four algorithms (Section 5.2)",
            "",
            "Per run, the best feasible value of each objective in the final front.",
            "",
            _img(figs["fig5"], out),
            "",
            _contender_table(
                an,
                labels,
                [
                    "best_distance",
                    "best_time",
                    "best_threat",
                    "best_coordination",
                    "hv",
                    "igd_plus",
                ],
            ),
        ]
        if comp_protocol:
            s += [
                "",
                "Wilcoxon signed-rank tests on runs paired by seed (a seed gives every "
                "contender the same initial sample; the test column names each row's test), "
                "DSNSGA-III (A) against each baseline "
                "(B); A12 is the probability that a DSNSGA-III run is better than a baseline "
                "run (Holm over the table):",
                "",
                _comparison_md(an, comp_protocol),
            ]
    if t1:
        s += [
            "",
            "## Table 1: threat cost",
            "",
            'The paper\'s Table 1 survives only as "GrEA 458.32". Here, per run: the best '
            "feasible threat, the mean threat of the feasible front, and the zero-threat "
            "share of the feasible final population.",
            "",
        ]
        s.append(
            md_table(
                [
                    "algorithm",
                    "runs",
                    "best: min",
                    "best: median",
                    "best: max",
                    "front mean: median",
                    "front mean: mean",
                    "zero-threat share (median)",
                    "runs with a zero-threat plan",
                ],
                [
                    [
                        r["title"],
                        r["runs"],
                        r["best_min"],
                        r["best_median"],
                        r["best_max"],
                        r["front_mean_median"],
                        r["front_mean_mean"],
                        r["zero_threat_share_median"],
                        r["runs_with_zero_threat_plan"],
                    ]
                    for r in t1
                ],
            )
        )
    if t2:
        s += ["", "## Table 2: the best plan per objective (DSNSGA-III, all runs)", ""]
        rows = []
        for r in t2:
            o, paper = r["objectives"], PAPER_TABLE2.get(r["best_for"])
            rows.append(
                [
                    r["best_for"],
                    r["seed"],
                    o["distance"],
                    o["coordination"],
                    o["time"],
                    o["threat"],
                    r["min_separation"],
                    r["track_distance"],
                    r["top_view_crossings"],
                    " / ".join(fmt(paper[k]) for k in ("distance", "coordination", "time"))
                    if paper
                    else "-",
                ]
            )
        s.append(
            md_table(
                [
                    "best for",
                    "seed",
                    "distance",
                    "coordination",
                    "time",
                    "threat",
                    "min separation (m)",
                    "closest tracks (m)",
                    "top-view crossings",
                    "paper: distance / coordination / time",
                ],
                rows,
            )
        )
    if "trajectories" in figs:
        s += [
            "",
            "## Figs. 6 and 7: DSNSGA-III's best-distance and best-threat plans",
            "",
            _img(figs["trajectories"], out),
        ]
    for key, rows, what, xlabel in (
        ("fig3", fig3_rows, "Fig. 3: generations (Section 5.1)", "generations"),
        ("fig4", fig4_rows, "Fig. 4: population size (Section 5.1)", "population"),
    ):
        if key in figs:
            s += ["", f"## {what}", "", _img(figs[key], out), ""]
            s.append(
                md_table(
                    [xlabel] + [f"best {n}" for n in names] + ["hv"],
                    [
                        [r["x"]]
                        + [
                            f"{fmt(r[f'best_{n}_mean'])} +- {fmt(r[f'best_{n}_std'])}"
                            for n in names
                        ]
                        + [fmt(r["hv_mean"])]
                        for r in rows
                    ],
                )
            )
    if "indicators" in figs:
        s += [
            "",
            "## Hypervolume and IGD+, every contender at the protocol's budget",
            "",
            "Reference front for IGD+: the non-dominated union of the feasible fronts of one "
            "run set per algorithm family ("
            + ", ".join(an.titles[lab] for lab in an.reference_from)
            + f"; {0 if an.reference is None else len(an.reference)} points, "
            "tables/reference_front.csv), so a part with many variants of one family does "
            "not weigh more in it.",
            "",
            _img(figs["indicators"], out),
            "",
            _contender_table(an, list(an.values), ["hv", "igd_plus", "hv_quarter"]),
        ]
    if comp_ablation:
        s += [
            "",
            "## Ablation grid: which component produces the advantage",
            "",
            "DSNSGA-III as configured (normalised formula (10), formula rule, segments, block "
            "SBX, per-child mutation, repair) against itself with one component changed; "
            "'core' drops both of the paper's mechanisms (segments and the dynamic "
            "probability) and keeps block SBX, per-child mutation and repair. Signed-rank "
            "tests paired by seed (the test column), Holm over the table. The component "
            "named below is the one whose change costs the most hypervolume among the "
            "significant losses (none if no loss is significant).",
            "",
            "**" + advantage_summary(comp_ablation) + "**",
            "",
            *[f"- {line}" for line in component_findings(comp_ablation)],
            "",
        ]
        if "ablation" in figs:
            s += [_img(figs["ablation"], out), ""]
        s.append(_comparison_md(an, comp_ablation))
    if motion:
        s += [
            "",
            "## How much pc1 and pc2 move",
            "",
            "Per run from generation 1 on (generation 0 breeds with 0.8): the standard "
            "deviation, the 5-95% range and the share of generations whose pc is not 0.8; "
            "medians over runs.",
            "",
            md_table(
                [
                    "contender",
                    "runs",
                    "pc1 sd",
                    "pc1 range",
                    "pc1 moved",
                    "pc2 sd",
                    "pc2 range",
                    "pc2 moved",
                ],
                [
                    [an.titles[lab], int(m["runs"])]
                    + [m[f"{k}_{w}"] for k in ("pc1", "pc2") for w in ("sd", "range", "moved")]
                    for lab, m in motion.items()
                ],
            ),
        ]
        if "pc" in figs:
            s += ["", _img(figs["pc"], out)]
    if comp_variation:
        s += [
            "",
            "## The baselines with DSNSGA-III's variation",
            "",
            "RVEA and GrEA breeding with DSNSGA-III's variation (segments, dynamic pc, block "
            "SBX, per-child mutation, repair) against their own variation, and DSNSGA-III "
            "against them: only the survival differs in the second comparison (NSGA-III with "
            "this variation is DSNSGA-III, bit for bit). Signed-rank by seed (the test "
            "column), Holm over the table.",
            "",
            *[f"- {line}" for line in variation_findings(comp_variation, an.titles)],
            "",
            _comparison_md_any(an, comp_variation),
        ]
    if time_repeats_distance(an):
        s += [
            "",
            "Time is exactly distance / speed in every front here, so best_time is not tested "
            "apart from best_distance (one test in each Holm family).",
        ]
    if comp_islands:
        s += [
            "",
            "## Island model at equal evaluations",
            "",
            "DSNSGA-III on K islands of N/K individuals (`archipel run`, ring, 5 migrants every "
            "10 generations, sync mode); its result is the non-dominated union of the islands' "
            "last fronts.",
            "",
            _comparison_md(an, comp_islands),
        ]
    s += gap_markdown(an, out, figs["gap"][0] if figs.get("gap") else None)
    s += ["", "## Timings", ""]
    s.append(_timings_md(an, timings))
    return "\n".join(s) + "\n"


def _timings_md(an: Analysis, timings: dict[str, Any]) -> str:
    rows = []
    for part, t in timings.items():
        rows.append(
            [
                part,
                t["runs"],
                t["jobs"],
                f"{t['wall_s']:.0f}",
                f"{t['run_cpu_s']:.0f}",
                f"{t['load_start']:.2f} / {t['load_end']:.2f}",
                t["when"],
            ]
        )
    per = []
    for lab, recs in an.runs.items():
        if recs:
            per.append(
                [
                    an.titles[lab],
                    len(recs),
                    fmt(float(np.mean([r.meta["wall_s"] for r in recs]))),
                    fmt(float(np.mean([r.meta["cpu_s"] for r in recs]))),
                ]
            )
    text = (
        md_table(
            [
                "part",
                "runs computed",
                "jobs",
                "wall s",
                "CPU s (runs)",
                "load average start / end",
                "when",
            ],
            rows,
        )
        if rows
        else "No run was computed by the invocations recorded in timings.json."
    )
    return (
        text + "\n\nThe last invocation that computed runs of each part; wall time of the part, "
        "summed CPU of its runs, 1-minute load average (the machine is shared, so the figures "
        "are as noisy as the load says).\n\n"
        + md_table(["contender", "runs", "mean run wall s", "mean run CPU s"], per)
    )
