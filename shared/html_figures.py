"""Interactive versions of a result's pictures as plotly figures, and the page holding them:
one HTML file that works offline (plotly.js inline, once), the figures' data in it.

plotly is the optional ``view`` extra: :func:`plotly_missing` says when it is absent, and a
caller then skips its page with a one-line note. Figures get fixed ids, so the same data
give the same bytes."""

from __future__ import annotations

import html
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from archipel.shared.atomic import replacing
from archipel.shared.plots import CAPTION, COLOURS, STYLES, UAV_CAPTION, UNITS
from archipel.shared.scenario.model import Scenario

DASH = {"-": "solid", "--": "dash", ":": "dot", "-.": "dashdot"}  # matplotlib -> plotly
STYLE = "body{font-family:sans-serif;margin:1.5em;max-width:1200px}table{border-collapse:collapse}"
STYLE += "td,th{border:1px solid #ccc;padding:2px 8px;text-align:right}.fig{margin:1em 0}"


def plotly_missing() -> str | None:
    """None when plotly is importable, else the one-line reason a page is not written."""
    try:
        import plotly  # noqa: F401
    except ImportError:
        return "plotly is not installed (pip install 'archipel[view]')"
    return None


def rgb(c: Sequence[float], a: float = 1.0) -> str:
    return f"rgba({round(c[0] * 255)},{round(c[1] * 255)},{round(c[2] * 255)},{a})"


def convergence(history: Sequence[Mapping[str, Any]], names: Sequence[str], title: str) -> Any:
    """The population mean of each objective, the feasible share and the hypervolume per
    generation (convergence.png), one panel each."""
    from plotly.subplots import make_subplots

    panels = [(f"mean_{n}", f"mean {n}" + (f" ({UNITS[n]})" if n in UNITS else "")) for n in names]
    panels += [("feasible_share", "feasible share"), ("hv", "hypervolume (normalised)")]
    cols = 3
    rows = -(-len(panels) // cols)
    fig = make_subplots(rows=rows, cols=cols, subplot_titles=[p[1] for p in panels])
    gens = [int(r["gen"]) for r in history]
    for i, (key, label) in enumerate(panels):
        fig.add_scatter(
            x=gens,
            y=[float(r[key]) for r in history],
            name=label,
            mode="lines",
            line={"color": rgb(COLOURS[0])},
            hovertemplate="generation %{x}<br>" + label + " %{y:.6g}<extra></extra>",
            row=i // cols + 1,
            col=i % cols + 1,
        )
    caption = "<br>".join(
        textwrap.wrap(CAPTION + (UAV_CAPTION if "distance" in names else ""), 150)
    )
    fig.update_layout(
        title=f"{title or 'convergence'}<br><sub>{caption}</sub>",
        showlegend=False,
        height=300 * rows + 120,
        margin={"t": 120},
    )
    fig.update_xaxes(title_text="generation")
    return fig


def front(
    F_reported: np.ndarray,
    feasible: np.ndarray,
    names: Sequence[str],
    signs: Sequence[float],
    title: str,
) -> list[tuple[str, Any]]:
    """(heading, figure) of the front in parallel coordinates (front_parallel.png; drag an
    axis to filter) and as a scatter matrix whose hover shows each member's values."""
    import plotly.graph_objects as go

    F = np.asarray(F_reported, dtype=float).reshape(-1, len(names))
    ok = np.asarray(feasible, dtype=bool)
    dims = [
        {
            "label": f"{n} ({'higher' if s < 0 else 'lower'} is better)",
            "values": F[:, k].tolist(),
        }
        for k, (n, s) in enumerate(zip(names, signs, strict=True))
    ]
    shade = ok.astype(float).tolist()
    scale = [[0, "rgb(214,39,40)"], [1, "rgb(44,160,44)"]]
    par = go.Figure(
        go.Parcoords(
            dimensions=dims, line={"color": shade, "colorscale": scale, "cmin": 0, "cmax": 1}
        )
    )
    par.update_layout(title=f"{title}: {len(F)} solutions (green feasible, red infeasible)")
    text = [
        f"member {i}<br>"
        + "<br>".join(f"{n}: {v:.6g}" for n, v in zip(names, row, strict=True))
        + f"<br>{'feasible' if o else 'infeasible'}"
        for i, (row, o) in enumerate(zip(F, ok, strict=True))
    ]
    splom = go.Figure(
        go.Splom(
            dimensions=[{"label": n, "values": F[:, k].tolist()} for k, n in enumerate(names)],
            text=text,
            hovertemplate="%{text}<extra></extra>",
            marker={"color": shade, "colorscale": scale, "cmin": 0, "cmax": 1, "size": 5},
            diagonal={"visible": False},
        )
    )
    splom.update_layout(title=f"{title}: scatter matrix (hover: a member's values)", height=700)
    return [(f"{title}: parallel coordinates", par), (f"{title}: scatter matrix", splom)]


def _sphere(centre: Sequence[float], radius: Sequence[float], n: int = 18) -> list[np.ndarray]:
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2))
    return [
        centre[0] + radius[0] * np.cos(u) * np.sin(v),
        centre[1] + radius[1] * np.sin(u) * np.sin(v),
        centre[2] + radius[2] * np.cos(v),
    ]


def _box_edges(lo: Sequence[float], hi: Sequence[float]) -> list[list[float | None]]:
    """x, y, z of the 12 edges of a box, each edge a segment ended by None."""
    xs, ys, zs = zip(lo, hi, strict=True)
    pts: list[list[float | None]] = [[], [], []]
    for a in (0, 1):
        for b in (0, 1):
            for seg in (
                ((xs[0], xs[1]), (ys[a],) * 2, (zs[b],) * 2),
                ((xs[a],) * 2, (ys[0], ys[1]), (zs[b],) * 2),
                ((xs[a],) * 2, (ys[b],) * 2, (zs[0], zs[1])),
            ):
                for k in range(3):
                    pts[k] += [*seg[k], None]
    return pts


def trajectories(
    scenario: Scenario,
    height: Any,
    plans: Sequence[tuple[str, np.ndarray]],
    title: str = "",
) -> list[tuple[str, Any]]:
    """(heading, figure) of trajectories_3d.png (rotatable) and top_view.png: each plan
    (label, points (q, n+1, 3) in grid coordinates) over the terrain, with the radar spheres
    and the weather box."""
    import plotly.graph_objects as go

    n = 61
    xs = np.linspace(*scenario.space.x, n)
    ys = np.linspace(*scenario.space.y, n)
    GX, GY = np.meshgrid(xs, ys, indexing="xy")
    H = np.round(np.asarray(height(GX, GY), dtype=float), 2)
    hs = scenario.space.horizontal_scale
    f3 = go.Figure()
    f3.add_surface(
        x=xs, y=ys, z=H, colorscale="earth", opacity=0.75, name="terrain",
        colorbar={"title": {"text": "terrain height (m)"}}, hoverinfo="skip",
    )  # fmt: skip
    top = go.Figure()
    top.add_contour(
        x=xs, y=ys, z=H, colorscale="earth", ncontours=14, name="terrain",
        colorbar={"title": {"text": "terrain height (m)"}},
    )  # fmt: skip
    for i, r in enumerate(scenario.radars):
        sx, sy, sz = _sphere(r.centre, (r.radius / hs, r.radius / hs, r.radius))
        f3.add_surface(
            x=sx, y=sy, z=sz, opacity=0.25, showscale=False, name=f"radar {i + 1}",
            colorscale=[[0, "red"], [1, "red"]], hoverinfo="name", showlegend=i == 0,
        )  # fmt: skip
        top.add_shape(
            type="circle", line={"color": "red"},
            x0=r.centre[0] - r.radius / hs, x1=r.centre[0] + r.radius / hs,
            y0=r.centre[1] - r.radius / hs, y1=r.centre[1] + r.radius / hs,
        )  # fmt: skip
    w = scenario.weather
    if w is not None:
        ex, ey, ez = _box_edges(w.box_min, w.box_max)
        f3.add_scatter3d(
            x=ex, y=ey, z=ez, mode="lines", name="weather box", line={"color": "steelblue"}
        )
        top.add_shape(
            type="rect", line={"color": "steelblue"}, fillcolor="rgba(70,130,180,0.15)",
            x0=w.box_min[0], x1=w.box_max[0], y0=w.box_min[1], y1=w.box_max[1],
        )  # fmt: skip
    for p, (label, pts) in enumerate(plans):
        dash = DASH[STYLES[p % len(STYLES)]]
        for u in range(pts.shape[0]):
            c = rgb(COLOURS[u % 10])
            name = f"{label}: UAV {u + 1}"
            f3.add_scatter3d(
                x=pts[u, :, 0], y=pts[u, :, 1], z=pts[u, :, 2], mode="lines", name=name,
                line={"color": c, "width": 5, "dash": dash},
            )  # fmt: skip
            top.add_scatter(
                x=pts[u, :, 0], y=pts[u, :, 1], mode="lines", name=name,
                line={"color": c, "width": 2, "dash": dash},
            )  # fmt: skip
    starts = np.array(scenario.uavs.starts, dtype=float)
    tgt = scenario.uavs.target
    f3.add_scatter3d(
        x=starts[:, 0], y=starts[:, 1], z=starts[:, 2], mode="markers", name="starts",
        marker={"color": [rgb(COLOURS[u % 10]) for u in range(len(starts))], "size": 4},
    )  # fmt: skip
    f3.add_scatter3d(
        x=[tgt[0]], y=[tgt[1]], z=[tgt[2]], mode="markers", name="target",
        marker={"color": "black", "symbol": "diamond", "size": 6},
    )  # fmt: skip
    top.add_scatter(
        x=[tgt[0]], y=[tgt[1]], mode="markers", name="target",
        marker={"color": "black", "symbol": "star", "size": 14},
    )  # fmt: skip
    f3.update_layout(
        title=f"{title or scenario.name}: planned trajectories (drag to rotate)",
        height=750,
        legend={"orientation": "h", "y": -0.05},
        scene={
            "xaxis": {"title": {"text": "x (grid)"}, "range": list(scenario.space.x)},
            "yaxis": {"title": {"text": "y (grid)"}, "range": list(scenario.space.y)},
            "zaxis": {"title": {"text": "z (m)"}, "range": list(scenario.space.z)},
        },
    )
    top.update_layout(
        title="top view (red: radar circles, blue: weather box)",
        height=750,
        legend={"orientation": "h", "y": -0.12},
        xaxis={
            "title": {"text": "x (grid)"},
            "range": list(scenario.space.x),
            "constrain": "domain",
        },
        yaxis={"title": {"text": "y (grid)"}, "range": list(scenario.space.y), "scaleanchor": "x"},
    )
    return [("trajectories in 3-D", f3), ("trajectories from above", top)]


def hypervolume(
    islands: Mapping[str, tuple[Sequence[float], Sequence[float]]],
    merged: tuple[Sequence[float], Sequence[float]],
    title: str = "",
) -> Any:
    """Each island's hypervolume over time and the merged archive's steps (hypervolume.png)."""
    import plotly.graph_objects as go

    fig = go.Figure()
    for c, (name, (t, hv)) in enumerate(islands.items()):
        fig.add_scatter(
            x=list(t), y=list(hv), mode="lines", name=f"island {name}",
            line={"color": rgb(COLOURS[c % 10]), "width": 1},
        )  # fmt: skip
    t, hv = merged
    fig.add_scatter(
        x=list(t), y=list(hv), mode="lines", name="merged archive",
        line={"color": "black", "width": 3, "shape": "hv"},
    )  # fmt: skip
    fig.update_layout(
        title=title or "hypervolume",
        xaxis={"title": {"text": "time (s)"}},
        yaxis={"title": {"text": "hypervolume (normalised)"}},
    )
    return fig


def write_page(
    path: Path, title: str, facts: Sequence[tuple[str, str]], sections: Sequence[tuple[str, Any]]
) -> Path:
    """One self-contained page: ``facts`` as a table, then each (heading, figure); plotly.js
    is inlined once, before the first figure."""
    import plotly.io as pio

    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{STYLE}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        "<table>"
        + "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in facts)
        + "</table>",
    ]
    for i, (heading, fig) in enumerate(sections):
        parts.append(f"<h2>{html.escape(heading)}</h2>")
        div = pio.to_html(
            fig,
            include_plotlyjs=i == 0,
            full_html=False,
            div_id=f"fig{i}",
            config={"displaylogo": False, "responsive": True},
        )
        parts.append(f'<div class="fig">{div}</div>')
    parts.append("</body></html>")
    with replacing(path) as tmp:
        Path(tmp).write_text("\n".join(parts), encoding="utf-8")
    return path
