"""Pictures of a result: trajectories in 3D and from above, convergence, the final front.

Matplotlib with the Agg backend and fixed metadata, so the same data give the same bytes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import FancyArrowPatch  # noqa: E402

from archipel.shared.atomic import replacing  # noqa: E402
from archipel.shared.scenario.model import Scenario  # noqa: E402

PNG_META = {"Software": None}  # no version string: same bytes across matplotlib builds
COLOURS = plt.get_cmap("tab10").colors
# Trajectory line styles per 'best for' objective, so several plans are told apart.
STYLES = ("-", "--", ":", "-.")
# Units of the UAV problem's objectives (docs/scenario.md, "Objectives").
UNITS = {"distance": "m", "time": "s", "threat": "m in radar spheres", "coordination": "m"}
CAPTION = "Means over the whole population, not its best solution."
UAV_CAPTION = (
    " As the population spreads along the front (long, spread-out plans for coordination, "
    "detours round the radars), the mean distance can rise while the best distance falls."
)


def _save(fig: plt.Figure, path: Path) -> None:
    try:
        with replacing(path) as tmp:
            fig.savefig(tmp, dpi=110, metadata=PNG_META)
    finally:
        plt.close(fig)


def _terrain_grid(
    scenario: Scenario, height: Callable[[np.ndarray, np.ndarray], np.ndarray], n: int = 81
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xs = np.linspace(*scenario.space.x, n)
    ys = np.linspace(*scenario.space.y, n)
    GX, GY = np.meshgrid(xs, ys, indexing="ij")
    return GX, GY, height(GX, GY)


def _sphere(centre: np.ndarray, radius_grid: np.ndarray, n: int = 18):
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2))
    return (
        centre[0] + radius_grid[0] * np.cos(u) * np.sin(v),
        centre[1] + radius_grid[1] * np.sin(u) * np.sin(v),
        centre[2] + radius_grid[2] * np.cos(v),
    )


def plot_trajectories(
    scenario: Scenario,
    height: Callable[[np.ndarray, np.ndarray], np.ndarray],
    plans: Sequence[tuple[str, np.ndarray]],
    path_3d: Path,
    path_top: Path,
) -> None:
    """Fig. 6 and 7: each plan is (label, points (q, n+1, 3) in grid coordinates).

    Colours name the UAVs, line styles the plans."""
    GX, GY, H = _terrain_grid(scenario, height)
    hs = scenario.space.horizontal_scale
    legend = _legend(plans, scenario.uavs.count) + _obstacles(scenario)
    # -- 3D view ---------------------------------------------------------------------------
    fig = plt.figure(figsize=(10, 7))
    # drawn in call order (terrain first), so the terrain never hides a path
    ax = fig.add_subplot(projection="3d", computed_zorder=False)
    alpha = 0.55 if scenario.uavs.count <= 3 else 0.3  # many UAVs: let the paths show
    surf = ax.plot_surface(GX, GY, H, cmap="terrain", alpha=alpha, linewidth=0, antialiased=False)
    fig.colorbar(surf, ax=ax, shrink=0.6, pad=0.1, label="terrain height (m)")
    for r in scenario.radars:
        radii = np.array([r.radius / hs, r.radius / hs, r.radius])
        sx, sy, sz = _sphere(np.array(r.centre), radii)
        ax.plot_wireframe(sx, sy, sz, color="red", alpha=0.25, linewidth=0.5)
    if scenario.weather is not None:
        _box_3d(ax, scenario.weather.box_min, scenario.weather.box_max)
    for p, (_, pts) in enumerate(plans):
        for u in range(pts.shape[0]):
            ax.plot(
                pts[u, :, 0],
                pts[u, :, 1],
                pts[u, :, 2],
                STYLES[p % len(STYLES)],
                color=COLOURS[u % 10],
                linewidth=1.6,
            )
    for u, s in enumerate(scenario.uavs.starts):
        ax.scatter(*s, color=COLOURS[u % 10], marker="o", s=30)
    ax.scatter(*scenario.uavs.target, color="black", marker="*", s=120)
    ax.set(
        xlabel="x (grid)",
        ylabel="y (grid)",
        xlim=scenario.space.x,
        ylim=scenario.space.y,
        zlim=scenario.space.z,
        title=f"{scenario.name}: planned trajectories ({_obstacle_words(scenario)})",
    )
    ax.zaxis.set_rotate_label(False)  # else it reads "(m) z", bottom to top
    ax.set_zlabel("z (m)", rotation=90)
    ax.view_init(elev=28, azim=-125)
    fig.legend(handles=legend, loc="upper right", fontsize=7)  # clear of the z axis
    _save(fig, path_3d)
    # -- top view --------------------------------------------------------------------------
    fig, ax = plt.subplots(figsize=(8, 7))
    cs = ax.contourf(GX, GY, H, levels=14, cmap="terrain")
    fig.colorbar(cs, ax=ax, label="terrain height (m)")
    for r in scenario.radars:
        ax.add_patch(plt.Circle(r.centre[:2], r.radius / hs, color="red", fill=False, lw=1.5))
        ax.plot(*r.centre[:2], "r+", markersize=8)
    if scenario.weather is not None:
        w = scenario.weather
        ax.add_patch(
            plt.Rectangle(
                w.box_min[:2],
                w.box_max[0] - w.box_min[0],
                w.box_max[1] - w.box_min[1],
                fill=False,
                hatch="//",
                edgecolor="steelblue",
                lw=0.8,
            )
        )
    for p, (_, pts) in enumerate(plans):
        for u in range(pts.shape[0]):
            ax.plot(
                pts[u, :, 0],
                pts[u, :, 1],
                STYLES[p % len(STYLES)],
                color=COLOURS[u % 10],
                linewidth=1.6,
            )
    ax.plot(*scenario.uavs.target[:2], "k*", markersize=14)
    ax.set(
        xlabel="x (grid)",
        ylabel="y (grid)",
        xlim=scenario.space.x,
        ylim=scenario.space.y,
        aspect="equal",
        title=f"top view ({_obstacle_words(scenario).replace('blue box', 'hatched')})",
    )
    ax.legend(handles=legend, loc="lower right", fontsize=7)
    _save(fig, path_top)


def _legend(plans: Sequence[tuple[str, np.ndarray]], q: int) -> list[Line2D]:
    """Legend handles: one colour per UAV, one line style per plan."""
    handles = [Line2D([], [], color=COLOURS[u % 10], lw=2, label=f"UAV {u + 1}") for u in range(q)]
    handles += [
        Line2D([], [], color="black", ls=STYLES[p % len(STYLES)], label=label)
        for p, (label, _) in enumerate(plans)
    ]
    return handles


def _obstacle_words(scenario: Scenario) -> str:
    """What the red and blue shapes are, for a title."""
    words = ["red: radar spheres"] if scenario.radars else []
    w = scenario.weather
    if w is not None:
        slows = f", speed x {w.speed_factor:g}" if w.speed_factor != 1.0 else ""
        words.append(f"blue box: weather{slows}")
    return ", ".join(words) or "no radars, no weather"


def _obstacles(scenario: Scenario) -> list[Line2D]:
    """Legend handles for the radar spheres and the weather box."""
    handles = []
    if scenario.radars:
        handles.append(Line2D([], [], color="red", lw=1, alpha=0.6, label="radar sphere"))
    if scenario.weather is not None:
        handles.append(Line2D([], [], color="steelblue", lw=1, label="weather box"))
    return handles


def _box_3d(ax: Any, lo: Sequence[float], hi: Sequence[float]) -> None:
    xs, ys, zs = zip(lo, hi, strict=True)
    for a in (0, 1):
        for b in (0, 1):
            ax.plot([xs[0], xs[1]], [ys[a]] * 2, [zs[b]] * 2, color="steelblue", lw=0.7)
            ax.plot([xs[a]] * 2, [ys[0], ys[1]], [zs[b]] * 2, color="steelblue", lw=0.7)
            ax.plot([xs[a]] * 2, [ys[b]] * 2, [zs[0], zs[1]], color="steelblue", lw=0.7)


def plot_convergence(
    history: Sequence[dict[str, Any]], names: Sequence[str], path: Path, title: str = ""
) -> None:
    """Fig. 3 style: the population mean of each objective per generation, plus the
    feasible share and the hypervolume."""
    gens = np.array([r["gen"] for r in history])
    panels = [(f"mean_{n}", f"mean {n}" + (f" ({UNITS[n]})" if n in UNITS else "")) for n in names]
    panels += [("feasible_share", "feasible share"), ("hv", "hypervolume (normalised)")]
    cols = 3
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False)
    for ax, (key, label) in zip(axes.flat, panels, strict=False):
        ax.plot(gens, [r[key] for r in history], color="tab:blue", lw=1.2)
        ax.set(xlabel="generation", title=label)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(panels) :]:
        ax.axis("off")
    fig.suptitle(title or "convergence")
    caption = CAPTION + (UAV_CAPTION if "distance" in names else "")
    fig.text(0.5, 0.005, caption, ha="center", va="bottom", fontsize=8, wrap=True)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    _save(fig, path)


def plot_parallel(
    F_reported: np.ndarray,
    feasible: np.ndarray,
    names: Sequence[str],
    path: Path,
    title: str = "",
    signs: Sequence[float] | None = None,
    derived: Mapping[str, Mapping[str, str]] | None = None,
) -> None:
    """The final front in parallel coordinates, each objective scaled to [0, 1] over the
    front; each axis says whether higher is better (``signs``: -1 for a maximised one). An
    objective in ``derived`` (a multiple of another) gets no axis of its own: the axis
    label says why."""
    derived = derived or {}
    keep = [k for k, n in enumerate(names) if n not in derived]
    sense = list(signs) if signs is not None else [1.0] * len(names)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    if len(F_reported):
        F = F_reported[:, keep]
        lo, hi = F.min(axis=0), F.max(axis=0)
        span = np.where(hi > lo, hi - lo, 1.0)
        G = (F - lo) / span
        xs = np.arange(len(keep))
        for g, ok in zip(G, feasible, strict=True):
            ax.plot(xs, g, color="tab:green" if ok else "tab:red", alpha=0.45, lw=0.9)
        labels = [
            f"{names[k]}\n[{a:.4g}, {b:.4g}]\n{'higher' if sense[k] < 0 else 'lower'} is better"
            for k, a, b in zip(keep, lo, hi, strict=True)
        ]
        ax.set_xticks(xs, labels)
    note = "; ".join(f"no {n} axis: {d['why']}" for n, d in derived.items())
    ax.set(
        ylabel="scaled over the front (0 = lowest, 1 = highest)",
        title=(title or "final front (green: feasible, red: infeasible)")
        + (f"\n{note}" if note else ""),
    )
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path)


def plot_hypervolume(
    islands: Mapping[str, tuple[Sequence[float], Sequence[float]]],
    merged: tuple[Sequence[float], Sequence[float]],
    path: Path,
    title: str = "",
    xlabel: str = "time (s)",
) -> None:
    """Hypervolume over time of each island's own front (thin lines) and of the merged
    archive (thick black steps): island runs are asynchronous, so the clock is shared time,
    not generations."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for c, (name, (t, hv)) in enumerate(islands.items()):
        if len(t):
            ax.plot(t, hv, color=COLOURS[c % 10], lw=1.0, alpha=0.8, label=f"island {name}")
    t, hv = merged
    if len(t):
        ax.step(t, hv, where="post", color="black", lw=2.0, label="merged archive")
    ax.set(xlabel=xlabel, ylabel="hypervolume (normalised)", title=title or "hypervolume")
    ax.grid(alpha=0.3)
    if islands or len(t):
        ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    _save(fig, path)


# -- a recorded run (archipel replay) -----------------------------------------------------
REPLAY_PICTURES = ("migration_graph.png", "hypervolume.png", "front.png")


def plot_migration_graph(summary: dict[str, Any], path: Path) -> None:
    """Islands as nodes on a circle, one arrow per src -> dst pair, labelled and thickened
    by its batch count (pairs in both directions bend apart)."""
    islands = list(summary["islands"])
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    n = len(islands)
    pos = {
        isl: (
            math.cos(math.pi / 2 - 2 * math.pi * i / n),
            math.sin(math.pi / 2 - 2 * math.pi * i / n),
        )
        for i, isl in enumerate(islands)
    }
    migs = summary["migrations"]
    top = max((m["batches"] for m in migs), default=1)
    for m in migs:
        if m["src"] not in pos or m["dst"] not in pos or m["src"] == m["dst"]:
            continue
        (x0, y0), (x1, y1) = pos[m["src"]], pos[m["dst"]]
        arrow = FancyArrowPatch(
            (x0, y0),
            (x1, y1),
            connectionstyle="arc3,rad=0.15",
            arrowstyle="-|>",
            mutation_scale=14,
            lw=0.8 + 3.0 * m["batches"] / top,
            color="tab:blue",
            alpha=0.7,
            shrinkA=16,
            shrinkB=16,
        )
        ax.add_patch(arrow)
        # label at the bent midpoint: offset to the right of the src -> dst direction
        mx, my, dx, dy = (x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0
        ax.text(
            mx + 0.075 * dy,
            my - 0.075 * dx,
            str(m["batches"]),
            fontsize=8,
            ha="center",
            va="center",
            bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8},
        )
    for i, isl in enumerate(islands):
        x, y = pos[isl]
        ax.scatter([x], [y], s=600, color=COLOURS[i % 10], zorder=3, edgecolors="black")
        ax.text(x, y, isl, ha="center", va="center", fontsize=9, zorder=4, color="white")
    if not islands:
        ax.text(0, 0, "no islands in the log", ha="center", va="center")
    elif not migs:
        ax.text(0, 0, "no migrations recorded", ha="center", va="center")
    total = sum(m["batches"] for m in migs)
    ax.set(xlim=(-1.35, 1.35), ylim=(-1.35, 1.35), aspect="equal")
    ax.axis("off")
    ax.set_title(f"migrations: {total} batches (arrow labels: batches src -> dst)")
    fig.tight_layout()
    _save(fig, path)


def write_replay_pictures(summary: dict[str, Any], out: Path) -> list[Path]:
    """The three pictures of a recorded run's summary (:func:`shared.log.reader.summarise`)
    in ``out`` (created): migration graph, hypervolume over time, final front."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / p for p in REPLAY_PICTURES]
    plot_migration_graph(summary, paths[0])
    hv = summary["hypervolume"]
    islands = {k: (v["t"], v["hv"]) for k, v in hv["islands"].items()}
    merged = hv["merged"]
    m = (merged["t"], merged["hv"]) if merged["source"] == "coordinator/front" else ([], [])
    title = f"hypervolume (box from {hv['box']['source']}; merged from {merged['source']})"
    plot_hypervolume(islands, m, paths[1], title=title, xlabel="time since the first message (s)")
    f = summary["final_front"]
    names = summary["objectives"]["names"]
    if f and f["size"]:
        F = np.asarray(f["F"], dtype=float)
        signs = np.asarray(summary["objectives"]["signs"], dtype=float)
        derived = summary["objectives"].get("derived")
        if signs.shape[0] != F.shape[1]:
            signs = np.ones(F.shape[1])
            names = [f"f{i + 1}" for i in range(F.shape[1])]
            derived = None
        feasible = np.asarray(f["CV"], dtype=float) <= 0
        title = f"final merged front: {f['size']} solutions (green feasible, red infeasible)"
        plot_parallel(
            F * signs, feasible, names, paths[2], title=title, signs=signs, derived=derived
        )
    else:
        plot_parallel(np.zeros((0, len(names))), np.zeros(0, bool), names, paths[2],
                      title="final merged front: none recorded")  # fmt: skip
    return paths
