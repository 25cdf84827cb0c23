"""The island's pure step and its identity rules: seed indices, streams, one generation."""

from __future__ import annotations

import numpy as np

from archipel.island.identity import EMIGRATION, EVOLUTION, island_index, island_rng
from archipel.island.step import STATS_FIELDS, emigrants, first_front, state_stats, step
from archipel.shared.moea.registry import make_algorithm
from archipel.shared.problems.dtlz import make_dtlz


def _algo():
    problem = make_dtlz("dtlz2", 3, 7)
    return make_algorithm("dsnsga3", problem, population=12)


def _batch(pop, rows):
    """A migrant batch body holding ``rows`` of ``pop``."""
    part = pop.take(np.asarray(rows))
    return {"X": part.X, "F": part.F, "V": part.V, "CV": part.CV}


def test_island_index_rules():
    assert island_index("0") == 0 and island_index("17") == 17
    assert island_index("a") == island_index("a") != island_index("b")
    assert 0 <= island_index("-3") < 2**31 and island_index("-3") != 3


def test_streams_are_spawned_children_and_independent():
    spawned = np.random.SeedSequence(5).spawn(4)[2]
    assert island_rng(5, 2).random() == np.random.default_rng(spawned).random()
    assert island_rng(5, 2, EVOLUTION).random() == island_rng(5, 2).random()
    assert island_rng(5, 2, EMIGRATION).random() != island_rng(5, 2).random()
    assert island_rng(5, 0).random() == island_rng(5).random()


def test_step_without_batches_is_the_algorithm_step():
    algo = _algo()
    state = algo.init(island_rng(3))
    done = step(algo, state, [], None)
    plain = algo.step(algo.init(island_rng(3)))
    assert done.rejected == {} and done.state.gen == 1
    assert done.state.pop.X.tobytes() == plain.pop.X.tobytes()
    assert set(STATS_FIELDS) < set(done.stats) and done.stats["gen"] == 1
    assert done.stats["population"] == len(done.state.pop)


def test_step_offers_valid_immigrants_and_counts_rejected_rows():
    algo = _algo()
    donor = algo.step(algo.init(island_rng(9))).pop
    bad = _batch(donor, [0, 1, 5])
    bad["X"], bad["F"] = bad["X"].copy(), bad["F"].copy()
    bad["X"][1, 0] = 5.0  # outside the DTLZ bounds [0, 1]
    bad["F"][2] = -100.0  # objective values no evaluation gives
    batches = [_batch(donor, [2, 3, 4]), bad]
    done = step(algo, algo.step(algo.init(island_rng(4))), batches, None)
    assert done.rejected == {"out_of_bounds": 1, "mismatch": 1}
    assert done.state.immigrants == 4 == done.stats["immigrants"]
    assert (done.state.pop.F > -100.0).all()
    # the same inputs (state, generator included, and batches) give the same generation
    again = step(algo, algo.step(algo.init(island_rng(4))), batches, None)
    assert again.state.pop.X.tobytes() == done.state.pop.X.tobytes()
    assert again.stats["hv"] == done.stats["hv"]


def test_stats_front_and_emigrants_follow_the_state():
    algo = _algo()
    state = algo.step(algo.init(island_rng(2)))
    stats = state_stats(algo.problem, state)
    front = first_front(state)
    assert stats["front_size"] == len(front) > 0
    chosen = emigrants(algo, state, 3, island_rng(2, 0, EMIGRATION))
    same = emigrants(algo, state, 3, island_rng(2, 0, EMIGRATION))
    assert 0 < len(chosen) <= 3 and chosen.X.tobytes() == same.X.tobytes()
    assert all(any((row == f).all() for f in front.X) for row in chosen.X)
