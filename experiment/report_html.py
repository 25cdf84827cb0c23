"""report.html beside report.md: the experiment's pictures as interactive plotly figures
(boxes with each run's seed on hover, the gap to the best known plan, the sweeps, the
ablation's and the dynamic crossover's curves, the rotatable trajectories), in one page
that works offline (:func:`shared.html_figures.write_page`). Left out with a one-line note
without plotly."""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from archipel.experiment.analysis import BY_NAME, Analysis, converged_at
from archipel.experiment.best_known import best_known_distance
from archipel.experiment.figures import PC_CONTENDERS, best_plans
from archipel.shared import html_figures
from archipel.shared.plots import COLOURS

log = logging.getLogger("archipel.experiment")


def _boxes(an: Analysis, labels: list[str], measure: str, title: str) -> Any:
    """One box per contender over its finite values, every run a dot (hover: its seed)."""
    import plotly.graph_objects as go

    fig = go.Figure()
    m = BY_NAME[measure]
    for i, lab in enumerate(labels):
        v = np.asarray(an.values[lab][measure], dtype=float)
        seeds = np.asarray(an.seeds.get(lab, np.arange(len(v))))
        ok = np.isfinite(v)
        fig.add_box(
            y=v[ok].tolist(),
            name=an.titles[lab],
            boxpoints="all",
            jitter=0.4,
            marker={"color": html_figures.rgb(COLOURS[i % 10])},
            text=[f"seed {s}" for s in seeds[ok]],
            hovertemplate="%{text}<br>%{y:.6g}<extra>" + an.titles[lab] + "</extra>",
        )
    better = "larger" if m.better == "max" else "smaller"
    fig.update_layout(title=f"{title} ({better} is better)", yaxis={"title": {"text": m.label}},
                      showlegend=False)  # fmt: skip
    return fig


def _sweep(an: Analysis, xs: list[int], data: dict[str, np.ndarray], xlabel: str, title: str):
    """Figs. 3 and 4: the mean over runs of each best value and the hypervolume, +-1 sd."""
    from plotly.subplots import make_subplots

    names = [f"best_{n}" for n in an.objectives] + ["hv"]
    fig = make_subplots(rows=2, cols=3, subplot_titles=[BY_NAME[n].label for n in names])
    for k, name in enumerate(names):
        arr = np.asarray(data[name], dtype=float)
        ok = np.isfinite(arr).any(axis=0)
        mean = [float(np.nanmean(arr[:, j])) if ok[j] else None for j in range(len(xs))]
        sd = [float(np.nanstd(arr[:, j])) if ok[j] else None for j in range(len(xs))]
        row, col = k // 3 + 1, k % 3 + 1
        fig.add_scatter(
            x=xs, y=mean, mode="lines+markers", name=BY_NAME[name].label,
            error_y={"type": "data", "array": sd, "visible": True},
            hovertemplate=xlabel + " %{x}<br>mean %{y:.6g}<extra></extra>", row=row, col=col,
        )  # fmt: skip
        at = converged_at(xs, np.array([np.nan if v is None else v for v in mean]))
        if name != "hv" and at is not None:
            fig.add_vline(x=at, line={"dash": "dot", "color": "grey"}, row=row, col=col)
        fig.update_xaxes(title_text=xlabel, row=row, col=col)
    runs = np.asarray(data[names[0]]).shape[0]
    fig.update_layout(title=f"{title} (DSNSGA-III, mean of {runs} runs +- 1 sd)",
                      showlegend=False, height=700)  # fmt: skip
    return fig


def _curves(an: Analysis, labels: list[str], keys: tuple[str, ...], title: str, ylabel: str):
    """Median per generation over the runs, with the interquartile band, per contender."""
    from plotly.subplots import make_subplots

    fig = make_subplots(rows=1, cols=len(keys), subplot_titles=list(keys), shared_yaxes=True)
    for c, key in enumerate(keys):
        for i, lab in enumerate(labels):
            recs = an.runs[lab]
            gens = np.asarray(recs[0].column("gen")).tolist()
            V = np.array([r.column(key) for r in recs], dtype=float)
            q1, med, q3 = np.quantile(V, [0.25, 0.5, 0.75], axis=0)
            colour = COLOURS[i % 10]
            fig.add_scatter(
                x=gens + gens[::-1], y=q3.tolist() + q1[::-1].tolist(), fill="toself",
                fillcolor=html_figures.rgb(colour, 0.15), line={"width": 0}, hoverinfo="skip",
                showlegend=False, legendgroup=lab, row=1, col=c + 1,
            )  # fmt: skip
            fig.add_scatter(
                x=gens, y=med.tolist(), mode="lines", name=an.titles[lab], legendgroup=lab,
                line={"color": html_figures.rgb(colour)}, showlegend=c == 0, row=1, col=c + 1,
            )  # fmt: skip
        fig.update_xaxes(title_text="generation", row=1, col=c + 1)
    fig.update_yaxes(title_text=ylabel, row=1, col=1)
    fig.update_layout(title=title, height=450)
    return fig


def write_report_html(an: Analysis, t2: list[dict], out: Path) -> Path | None:
    """Write ``out``/report.html with every figure the analysed parts allow; its path, or
    None (with a one-line note) without plotly."""
    missing = html_figures.plotly_missing()
    if missing:
        log.warning("report.html not written: %s", missing)
        return None
    sections: list[tuple[str, Any]] = []
    proto = an.labels("protocol")
    for name in an.objectives if proto else ():
        sections.append((f"Fig. 5: {name}", _boxes(an, proto, f"best_{name}", f"Fig. 5: {name}")))
    labels = list(an.values)
    for name in ("hv", "igd_plus") if labels else ():
        sections.append((f"indicators: {name}", _boxes(an, labels, name, BY_NAME[name].label)))
    best = best_known_distance(an.scenario.name)
    if labels and not math.isnan(best):
        title = f"gap to the best known plan ({best:.1f} m)"
        sections.append(("gap to the best known plan", _boxes(an, labels, "distance_ratio", title)))
    if an.fig3:
        xs = list(an.plan.fig3_generations)
        sections.append(("Fig. 3", _sweep(an, xs, an.fig3, "generations", "Fig. 3")))
    if an.fig4:
        sections.append(("Fig. 4", _sweep(an, an.fig4_populations, an.fig4, "population",
                                          "Fig. 4")))  # fmt: skip
    ablation = an.labels("ablation")
    if ablation:
        fig = _curves(an, ablation, ("hv",), "ablation: median HV", "hypervolume (normalised)")
        sections.append(("ablation", fig))
        dynamic = [lab for lab in ablation if lab in PC_CONTENDERS]
        if dynamic:
            fig = _curves(an, dynamic, ("pc1", "pc2"), "pc1 and pc2: median over runs",
                          "crossover probability")  # fmt: skip
            sections.append(("dynamic crossover", fig))
    if t2:
        sections += html_figures.trajectories(
            an.scenario, an.problem.terrain_height, best_plans(t2), "Figs. 6-7"
        )
    facts = [
        ("scenario", an.scenario.name),
        ("population", str(an.plan.population)),
        ("generations", str(an.plan.generations)),
        ("runs per contender", str(an.plan.runs)),
        ("parts", ", ".join(an.plan.parts)),
        ("contenders", ", ".join(an.titles[lab] for lab in labels)),
    ]
    title = f"Experiment on {an.scenario.name}: figures"
    return html_figures.write_page(out / "report.html", title, facts, sections)
