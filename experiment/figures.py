"""The experiment's pictures: Fig. 5 box plots, the indicator boxes, the Fig. 3 and Fig. 4
sweeps, the ablation's hypervolume curves and Figs. 6-7 (shared/plots.py's trajectories)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from archipel.experiment.analysis import BY_NAME, Analysis, converged_at
from archipel.shared import plots
from archipel.shared.plots import COLOURS, PNG_META, plt

PC_CONTENDERS = ("dsnsga3", "dsnsga3-raw", "dsnsga3-prose")  # the pc figure's contenders


def _save(fig: plt.Figure, path: Path) -> None:
    fig.savefig(path, dpi=110, metadata=PNG_META)
    plt.close(fig)


def _boxes(ax: plt.Axes, data: list[np.ndarray], labels: list[str], ylabel: str) -> None:
    """One box per contender over its finite values, the runs as jittered dots."""
    finite = [d[np.isfinite(d)] for d in data]
    ax.boxplot(finite, tick_labels=labels, widths=0.55, showfliers=False)
    rng = np.random.default_rng(0)  # fixed jitter: same data, same picture
    for i, d in enumerate(finite):
        ax.scatter(
            i + 1 + rng.uniform(-0.15, 0.15, len(d)), d, s=9, color=COLOURS[i % 10], alpha=0.7
        )
    ax.set_ylabel(ylabel)
    ax.tick_params(axis="x", labelrotation=20, labelsize=8)
    ax.grid(alpha=0.3, axis="y")


def fig5(an: Analysis, folder: Path) -> list[Path]:
    """Fig. 5: per objective, a box of the per-run best feasible value per algorithm."""
    labels = an.labels("protocol")
    paths = []
    for name in an.objectives:
        m = BY_NAME[f"best_{name}"]
        fig, ax = plt.subplots(figsize=(6.5, 4.2))
        _boxes(
            ax, [an.values[lab][m.name] for lab in labels], [an.titles[x] for x in labels], m.label
        )
        ax.set_title(f"Fig. 5: {name} ({'smaller' if m.better == 'min' else 'larger'} is better)")
        fig.tight_layout()
        path = folder / f"fig5_{name}.png"
        _save(fig, path)
        paths.append(path)
    return paths


def indicator_boxes(an: Analysis, folder: Path) -> Path:
    """Hypervolume and IGD+ of every contender at the protocol's budget."""
    labels = list(an.values)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, name in zip(axes, ("hv", "igd_plus"), strict=True):
        m = BY_NAME[name]
        _boxes(
            ax, [an.values[lab][name] for lab in labels], [an.titles[x] for x in labels], m.label
        )
        ax.set_title(f"{m.label} ({'larger' if m.better == 'max' else 'smaller'} is better)")
    fig.tight_layout()
    path = folder / "indicators.png"
    _save(fig, path)
    return path


def sweep(
    an: Analysis, xs: list[int], data: dict[str, np.ndarray], xlabel: str, title: str, path: Path
) -> Path:
    """Figs. 3 and 4: per objective (and the hypervolume), the mean over runs of the best
    feasible value with a +-1 standard deviation band; a dotted line where it converges."""
    names = [f"best_{n}" for n in an.objectives] + ["hv"]
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.4))
    axes.flat[-1].axis("off")
    for ax, name in zip(axes.flat, names, strict=False):
        arr = data[name]
        ok = np.isfinite(arr).any(axis=0)
        mean = np.array([np.nanmean(arr[:, j]) if ok[j] else np.nan for j in range(len(xs))])
        std = np.array([np.nanstd(arr[:, j]) if ok[j] else np.nan for j in range(len(xs))])
        ax.plot(xs, mean, "o-", color="tab:blue", ms=4)
        ax.fill_between(xs, mean - std, mean + std, color="tab:blue", alpha=0.2, lw=0)
        at = converged_at(xs, mean) if name != "hv" else None
        if at is not None:
            ax.axvline(at, color="grey", ls=":", lw=1.2)
        ax.set(xlabel=xlabel, title=BY_NAME[name].label)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{title} (DSNSGA-III, mean of {data[names[0]].shape[0]} runs +- 1 sd)")
    fig.tight_layout()
    _save(fig, path)
    return path


def hv_curves(an: Analysis, labels: list[str], path: Path) -> Path:
    """Median hypervolume per generation (interquartile band) of single-population contenders."""
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for i, lab in enumerate(labels):
        recs = an.runs[lab]
        gens = recs[0].column("gen")
        H = np.array([r.column("hv") for r in recs])
        q1, med, q3 = np.quantile(H, [0.25, 0.5, 0.75], axis=0)
        ax.plot(gens, med, color=COLOURS[i % 10], lw=1.4, label=an.titles[lab])
        ax.fill_between(gens, q1, q3, color=COLOURS[i % 10], alpha=0.15, lw=0)
    ax.axvline(round(an.plan.generations / 4), color="grey", ls=":", lw=1.0)
    ax.set(xlabel="generation", ylabel="hypervolume (normalised box)", title="ablation: median HV")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    _save(fig, path)
    return path


def pc_curves(an: Analysis, labels: list[str], path: Path) -> Path:
    """Median pc1 and pc2 per generation (interquartile band) of the dynamic contenders."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, k in zip(axes, ("pc1", "pc2"), strict=True):
        for i, lab in enumerate(labels):
            recs = an.runs[lab]
            gens = recs[0].column("gen")
            P = np.array([r.column(k) for r in recs])
            q1, med, q3 = np.quantile(P, [0.25, 0.5, 0.75], axis=0)
            ax.plot(gens, med, color=COLOURS[i % 10], lw=1.0, label=an.titles[lab])
            ax.fill_between(gens, q1, q3, color=COLOURS[i % 10], alpha=0.15, lw=0)
        ax.set(xlabel="generation", title=f"{k}: median over runs")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("crossover probability")
    axes[0].legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    _save(fig, path)
    return path


def best_plans(t2: list[dict]) -> list[tuple[str, np.ndarray]]:
    """Figs. 6 and 7's plans: DSNSGA-III's best-distance and best-threat plans (label,
    points), a plan best for both drawn once."""
    plans: dict[bytes, tuple[list[str], int, np.ndarray]] = {}
    for r in t2:
        if r["best_for"] in ("distance", "threat"):
            pts = np.array(r["trajectories"])
            plans.setdefault(pts.tobytes(), ([], r["seed"], pts))[0].append(r["best_for"])
    return [
        (f"best {' and '.join(names)} (seed {seed})", pts) for names, seed, pts in plans.values()
    ]


def trajectories(an: Analysis, t2: list[dict], folder: Path) -> list[Path]:
    """Figs. 6 and 7: DSNSGA-III's best-distance and best-threat plans over the terrain."""
    paths = [folder / "fig6_trajectories_3d.png", folder / "fig7_top_view.png"]
    plots.plot_trajectories(an.scenario, an.problem.terrain_height, best_plans(t2), *paths)
    return paths


def all_figures(an: Analysis, t2: list[dict], folder: Path) -> dict[str, list[Path]]:
    """Every picture the analysed parts allow, by report section."""
    folder.mkdir(parents=True, exist_ok=True)
    out: dict[str, list[Path]] = {}
    if an.labels("protocol"):
        out["fig5"] = fig5(an, folder)
    if an.values:
        out["indicators"] = [indicator_boxes(an, folder)]
    if an.fig3:
        out["fig3"] = [
            sweep(
                an,
                list(an.plan.fig3_generations),
                an.fig3,
                "generations",
                "Fig. 3",
                folder / "fig3_generations.png",
            )
        ]
    if an.fig4:
        out["fig4"] = [
            sweep(
                an,
                an.fig4_populations,
                an.fig4,
                "population",
                "Fig. 4",
                folder / "fig4_population.png",
            )
        ]
    ablation = an.labels("ablation")
    if ablation:
        out["ablation"] = [hv_curves(an, ablation, folder / "ablation_hv.png")]
        dynamic = [lab for lab in ablation if lab in PC_CONTENDERS]
        if dynamic:
            out["pc"] = [pc_curves(an, dynamic, folder / "pc_motion.png")]
    if t2:
        out["trajectories"] = trajectories(an, t2, folder)
    return out
