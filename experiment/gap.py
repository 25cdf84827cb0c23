"""The gap to the best known plan: per contender and seed, the best zero-threat feasible
distance over the best known plan's (``experiment/best_known.py``), a table and a picture."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from archipel.experiment.analysis import Analysis
from archipel.experiment.best_known import best_known_distance
from archipel.experiment.stats import Summary
from archipel.experiment.tables import fmt, md_table
from archipel.shared.plots import COLOURS, PNG_META, plt


def gap_rows(an: Analysis) -> list[dict[str, Any]]:
    """One row per contender and run at the protocol's budget: seed, distance, ratio, hv."""
    rows = []
    for lab, recs in an.runs.items():
        v = an.values[lab]
        for i, r in enumerate(recs):
            rows.append(
                {
                    "contender": lab,
                    "seed": r.meta["seed"],
                    "zero_threat_distance": float(v["zero_threat_distance"][i]),
                    "distance_ratio": float(v["distance_ratio"][i]),
                    "hv": float(v["hv"][i]),
                }
            )
    return rows


def gap_summary(an: Analysis) -> list[dict[str, Any]]:
    """Per contender: best and median ratio, median distance and hypervolume, runs with a
    zero-threat feasible plan."""
    out = []
    for lab in an.values:
        v = an.values[lab]
        ratio, dist = Summary.of(v["distance_ratio"]), Summary.of(v["zero_threat_distance"])
        out.append(
            {
                "contender": lab,
                "title": an.titles[lab],
                "runs": len(v["hv"]),
                "with_plan": int(np.isfinite(v["zero_threat_distance"]).sum()),
                "best_ratio": ratio.min,
                "median_ratio": ratio.median,
                "best_distance": dist.min,
                "median_distance": dist.median,
                "median_hv": Summary.of(v["hv"]).median,
            }
        )
    return out


def gap_figure(an: Analysis, folder: Path) -> Path | None:
    """Per contender, each seed's ratio (dots) and the median (bar); None without a known plan."""
    if math.isnan(best_known_distance(an.scenario.name)) or not an.values:
        return None
    labels = list(an.values)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(labels) + 2), 4.2))
    for i, lab in enumerate(labels):
        seeds = np.array([r.meta["seed"] for r in an.runs[lab]])
        ratio = an.values[lab]["distance_ratio"]
        ok = np.isfinite(ratio)
        ax.scatter(np.full(ok.sum(), i), ratio[ok], s=14, color=COLOURS[i % 10], alpha=0.75)
        for s, y in zip(seeds[ok], ratio[ok], strict=True):
            ax.annotate(str(s), (i, y), xytext=(4, 0), textcoords="offset points", fontsize=6)
        if ok.any():
            med = float(np.median(ratio[ok]))
            ax.plot([i - 0.3, i + 0.3], [med, med], color="black", lw=1.6)
    ax.axhline(1.0, color="tab:green", lw=1.0, ls="--", label="best known plan")
    ax.axhline(1.02, color="grey", lw=0.8, ls=":", label="2% over")
    ax.set_xticks(range(len(labels)), [an.titles[x] for x in labels], rotation=20, fontsize=8)
    ax.set_ylabel("best zero-threat distance / best known")
    ax.set_title(f"gap to the best known plan ({best_known_distance(an.scenario.name):.1f} m)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = folder / "gap.png"
    fig.savefig(path, dpi=110, metadata=PNG_META)
    plt.close(fig)
    return path


def gap_markdown(an: Analysis, out: Path, figure: Path | None) -> list[str]:
    """The report's section on the gap (empty for a scenario without a best known plan)."""
    best = best_known_distance(an.scenario.name)
    if math.isnan(best) or not an.values:
        return []

    s = [
        "",
        "## Gap to the best known plan",
        "",
        f"Best zero-threat feasible distance per run over the best known plan's {best:.2f} m "
        "(experiment/best_known.py); 1 is as good, "
        "1.02 is 2% longer. Per seed: tables/gap.csv.",
        "",
    ]
    if figure is not None:
        s += [f"![gap]({figure.relative_to(out).as_posix()})", ""]
    s.append(
        md_table(
            [
                "contender",
                "runs (with a plan)",
                "best ratio",
                "median ratio",
                "best distance",
                "median distance",
                "median hv",
            ],
            [
                [
                    r["title"],
                    f"{r['runs']} ({r['with_plan']})",
                    fmt(r["best_ratio"]),
                    fmt(r["median_ratio"]),
                    fmt(r["best_distance"]),
                    fmt(r["median_distance"]),
                    fmt(r["median_hv"]),
                ]
                for r in gap_summary(an)
            ],
        )
    )
    return s
