"""The pictures explain themselves: read from the drawn artists (each figure caught before
it is saved), not from the pixels."""

from __future__ import annotations

import numpy as np
import pytest

from archipel.shared import plots, results
from archipel.shared.problems.uav import UAVProblem
from archipel.shared.scenario import load_scenario
from archipel.shared.scenario.catalog import resolve_scenario


@pytest.fixture
def figures(monkeypatch):
    """Every figure the plots module saves, by file name, left open for reading."""
    caught: dict[str, object] = {}
    monkeypatch.setattr(plots, "_save", lambda fig, path: caught.__setitem__(path.name, fig))
    yield caught
    for fig in caught.values():
        plots.plt.close(fig)


def _plans(problem: UAVProblem, n: int = 2) -> list[tuple[str, np.ndarray]]:
    rng = np.random.default_rng(3)
    X = problem.xl + rng.random((n, problem.n_var)) * (problem.xu - problem.xl)
    return [(f"best {k}", problem.points(X)[k]) for k in range(n)]


@pytest.mark.parametrize("name", ["paper", "contested"])
def test_trajectories_3d_names_the_weather_box_shows_the_terrain_scale_and_the_paths(
    figures, tmp_path, name
):
    scenario = load_scenario(resolve_scenario(name))
    problem = UAVProblem(scenario)
    plots.plot_trajectories(
        scenario, problem.terrain_height, _plans(problem), tmp_path / "t3.png", tmp_path / "tv.png"
    )
    fig = figures["t3.png"]
    ax = fig.axes[0]
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "radar sphere" in labels
    if scenario.weather is not None:
        assert "weather box" in labels and "blue box: weather" in ax.get_title()
    assert ax.get_zlabel() == "z (m)" and not ax.zaxis.get_rotate_label(ax.get_zlabel())
    assert any(a.get_ylabel() == "terrain height (m)" for a in fig.axes[1:])  # the colour bar
    assert ax.computed_zorder is False  # drawn in order: the terrain first, paths above it
    surface = ax.collections[0]
    assert surface.get_alpha() <= (0.55 if scenario.uavs.count <= 3 else 0.3)
    paths = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == problem.points(
        problem.xl[None, :])[0].shape[1]]  # fmt: skip
    assert len(paths) == 2 * scenario.uavs.count


def test_convergence_gives_units_and_says_the_means_are_of_the_population(figures, tmp_path):
    names = ("distance", "time", "threat", "coordination")
    row = {f"mean_{n}": 1.0 for n in names} | {"feasible_share": 1.0, "hv": 0.1}
    plots.plot_convergence([{"gen": g, **row} for g in range(3)], names, tmp_path / "c.png")
    fig = figures["c.png"]
    titles = [a.get_title() for a in fig.axes]
    assert "mean distance (m)" in titles and "mean time (s)" in titles
    caption = " ".join(t.get_text() for t in fig.texts)
    assert "whole population" in caption and "mean distance can rise" in caption


def test_parallel_axes_say_which_way_is_better_and_drop_a_derived_objective(figures, tmp_path):
    problem = UAVProblem(load_scenario(resolve_scenario("paper")))
    derived = results.derived_objectives(problem)
    assert derived == {
        "time": {"as": "distance", "why": "time = distance / 200 (one speed, no slowing weather)"}
    }
    F = np.array([[1.0, 0.005, 3.0, 9.0], [2.0, 0.01, 1.0, 4.0]])
    plots.plot_parallel(
        F, np.ones(2, bool), problem.objective_names, tmp_path / "p.png",
        signs=problem.signs, derived=derived,
    )  # fmt: skip
    ax = figures["p.png"].axes[0]
    ticks = [t.get_text() for t in ax.get_xticklabels()]
    assert [t.split("\n")[0] for t in ticks] == ["distance", "threat", "coordination"]
    assert ticks[0].endswith("lower is better") and ticks[2].endswith("higher is better")
    assert (
        "no time axis: time = distance / 200" in ax.get_title() and "1 = max" not in ax.get_ylabel()
    )


def test_the_table_says_why_a_row_would_repeat_and_which_objectives_are_maximised():
    problem = UAVProblem(load_scenario(resolve_scenario("paper")))
    best = [
        {"best_for": n, "objectives": dict(zip(problem.objective_names, v, strict=True)), "cv": 0}
        for n, v in zip(problem.objective_names, np.eye(4) + 1, strict=True)
    ]
    text = results.table(best, problem.objective_names, results.derived_objectives(problem))
    lines = text.splitlines()
    assert [ln.split()[0] for ln in lines[1:]] == ["distance", "time", "threat", "coordination"]
    assert "as best for distance: time = distance / 200" in lines[2] and "2.00" not in lines[2]
    assert results.senses(problem) == (
        "objectives: distance, time, threat minimised; coordination maximised"
    )
    contested = UAVProblem(load_scenario(resolve_scenario("contested")))
    assert results.derived_objectives(contested) == {}  # variable speed: time is its own
