"""RVEA and GrEA: selection on hand-made cases, the references (pymoo's APD survival,
PlatEMO's GrEA loop transcribed), determinism, checkpoints, IGD on DTLZ1-4, constraints,
immigrants and the CLI."""

import dataclasses
from math import atan2, hypot, pi
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from archipel.cli.main import main
from archipel.island.checkpoint import state_from_body, state_to_body
from archipel.island.identity import island_rng
from archipel.island.solve import solve
from archipel.shared.moea.grea import (
    grea_mating,
    grea_survival,
    grid_crowding,
    grid_difference,
    grid_dominance,
    grid_locations,
    grid_point_distance,
    last_front_selection,
)
from archipel.shared.moea.indicators import igd
from archipel.shared.moea.population import Population
from archipel.shared.moea.refpoints import das_dennis
from archipel.shared.moea.registry import ALGORITHMS, make_algorithm
from archipel.shared.moea.rvea import RVEA, adapted_vectors, apd_survival, vector_gamma
from archipel.shared.problems.base import Evaluation
from archipel.shared.problems.dtlz import make_dtlz
from archipel.shared.scenario.model import AlgorithmSettings

ROOT = Path(__file__).resolve().parents[1]
S2 = 2.0**-0.5


def test_registered():
    assert {"rvea", "grea"} <= set(ALGORITHMS)
    problem = make_dtlz("dtlz2", 4)
    for name in ("rvea", "grea"):
        algo = make_algorithm(name, problem)
        assert algo.name == name and algo.ref_dirs.n_points == 84
    # RVEA keeps |P| <= N: fewer partitions when 84 vectors outnumber N (PlatEMO UniformPoint)
    assert make_algorithm("rvea", problem, population=40).ref_dirs.n_points == 35
    assert make_algorithm("grea", problem, population=40).ref_dirs.n_points == 84


# -- RVEA ---------------------------------------------------------------------------------
V2 = np.array([[1.0, 0.0], [S2, S2], [0.0, 1.0]])  # unit vectors at 0, 45 and 90 degrees


def test_gamma_is_the_nearest_other_vector():
    assert np.allclose(vector_gamma(V2), pi / 4)
    assert np.allclose(vector_gamma(np.array([[1.0, 0.0]])), pi / 2)  # PlatEMO: diag cos 0
    assert vector_gamma(np.array([[1.0, 0.0], [1.0, 0.0]])).min() > 0.0  # duplicates: floor


def test_apd_picks_the_smaller_angle_penalised_distance():
    # a and c fix the origin at (0, 0). p = (1.4, 1.4) lies on the 45-degree vector,
    # |p| = 1.9799; r = (1, 0.5) is 26.57 degrees up, 18.43 degrees = 0.32175 rad off the
    # 45-degree vector (its nearest), |r| = 1.1180. gamma = pi/4, M = 2.
    # theta = 0: APD = |.|, r wins.  theta = 1: APD(r) = (1 + 2 * 0.32175 / 0.7854) * 1.1180
    # = 2.0341 > APD(p) = 1.9799, p wins.
    F = np.array([[1.0, 0.0], [1.4, 1.4], [1.0, 0.5], [0.0, 1.0]])
    g = vector_gamma(V2)
    angle = pi / 4 - atan2(0.5, 1.0)
    assert (1 + 2 * angle / (pi / 4)) * hypot(1.0, 0.5) == pytest.approx(2.0341, abs=1e-4)
    assert apd_survival(F, None, V2, g, 0.0).tolist() == [0, 2, 3]
    assert apd_survival(F, None, V2, g, 1.0).tolist() == [0, 1, 3]


def test_apd_constraints_per_vector():
    F = np.array(
        [
            [1.0, 0.0],  # 0 feasible, vector 0
            [0.5, 0.0],  # 1 infeasible, vector 0, smaller |F'|: loses to 0 anyway
            [1.0, 1.0],  # 2 infeasible CV 3, vector 1
            [2.0, 2.0],  # 3 infeasible CV 0.5, vector 1: no feasible member -> least CV
            [0.0, 1.0],  # 4 feasible, vector 2
            [-5.0, -5.0],  # 5 infeasible far below: must not move the origin
        ]
    )
    CV = np.array([0.0, 1.0, 3.0, 0.5, 0.0, 4.0])
    assert apd_survival(F, CV, V2, vector_gamma(V2), 0.5).tolist() == [0, 3, 4]
    # nothing feasible: every vector keeps its least-CV member, origin from all rows
    out = apd_survival(F[1:4], CV[1:4], V2, vector_gamma(V2), 0.5)
    assert out.tolist() == [0, 2]


def test_apd_matches_pymoo():
    pytest.importorskip("pymoo")
    from pymoo.algorithms.moo.rvea import APDSurvival
    from pymoo.core.population import Population as PymooPopulation

    class _P:
        n_obj = 4

    W = das_dennis(4, 6)
    rng = np.random.default_rng(0)
    for t in range(40):
        F = rng.random((200, 4)) ** 2 + rng.random(4)
        ref = APDSurvival(W, alpha=2.0)
        if t % 2:  # an adapted set of vectors
            ref.ideal, ref.nadir = F.min(axis=0), F.max(axis=0) + rng.random(4)
            ref.adapt()
            unit = adapted_vectors(W, ref.ideal, ref.nadir)
            assert np.allclose(unit, ref.V, rtol=0, atol=1e-14)
            ref.ideal = np.full(4, np.inf)
        else:
            unit = adapted_vectors(W, np.full(4, np.inf), None)
        pop = PymooPopulation.new(F=F, index=np.arange(200))
        n_gen = t % 10
        kept = ref._do(_P(), pop, 100, n_gen=n_gen, n_max_gen=10).get("index")
        mine = apd_survival(F, None, unit, vector_gamma(unit), (n_gen / 10) ** 2)
        assert np.array_equal(np.sort(kept), mine), t


def test_adaptation_schedule_and_memory():
    problem = make_dtlz("dtlz2", 3)
    algo = make_algorithm("rvea", problem, AlgorithmSettings(generations=30), 40)
    assert algo.adapt_every == 3 and algo.theta(15) == pytest.approx(0.25)
    assert algo.theta(60) == 1.0  # beyond the budget: the last value
    state = algo.init(island_rng(2))
    state = algo.step(algo.step(state))
    assert state.memory.nadir is None  # no adaptation before generation 3
    state = algo.step(state)
    m = state.memory
    assert np.array_equal(m.ideal, state.pop.F.min(axis=0))
    assert np.array_equal(m.nadir, state.pop.F.max(axis=0))
    assert len(state.pop) <= algo.ref_dirs.n_points


def test_flat_objective_does_not_break_the_vectors():
    W = das_dennis(4, 3)
    unit = adapted_vectors(W, np.zeros(4), np.array([5.0, 1.0, 0.0, 2.0]))
    assert np.isfinite(unit).all() and np.allclose(np.linalg.norm(unit, axis=1), 1.0)
    assert np.isfinite(vector_gamma(unit)).all() and vector_gamma(unit).min() > 0


# -- GrEA ---------------------------------------------------------------------------------
# Four points, M = 2, div = 4: min 0, max 8 in both objectives, so lb = -1, ub = 9, d = 2.5.
HAND = np.array([[0.0, 8.0], [2.0, 6.0], [2.6, 5.2], [8.0, 0.0]])


def test_grid_quantities_by_hand():
    G, lb, d = grid_locations(HAND, 4)
    assert lb.tolist() == [-1.0, -1.0] and d.tolist() == [2.5, 2.5]
    # floor((F + 1) / 2.5): (0.4, 3.6) (1.2, 2.8) (1.44, 2.48) (3.6, 0.4)
    assert G.tolist() == [[0, 3], [1, 2], [1, 2], [3, 0]]
    assert G.sum(axis=1).tolist() == [3, 3, 3, 3]  # GR
    # GCPD: offsets from the cell corner in widths: (0.4, 0.6) (0.2, 0.8) (0.44, 0.48) (0.6, 0.4)
    gcpd = grid_point_distance(HAND, G, lb, d)
    assert gcpd == pytest.approx(np.sqrt([0.52, 0.68, 0.424, 0.52]))
    GD = grid_difference(G)
    assert GD[0, 1:].tolist() == [2, 2, 6] and GD[1, 2:].tolist() == [0, 4]
    assert np.isinf(np.diag(GD)).all() and np.array_equal(GD, GD.T)
    # GCD = sum of max(M - GD, 0): only 1 and 2 (same cell, GD 0) are neighbours
    assert grid_crowding(GD, 2).tolist() == [0, 2, 2, 0]
    assert not grid_dominance(G).any()  # no grid dominance among these
    G3 = np.array([[0, 0], [0, 1], [1, 1], [1, 0]], dtype=float)
    dom = grid_dominance(G3)
    assert dom[0, 1:].all() and dom[1, 2] and dom[3, 2] and not dom[1, 3] and not dom[2].any()


def test_grid_flat_objective_is_cell_zero():
    F = np.array([[0.0, 1.0], [1.0, 1.0], [0.5, 1.0]])
    G, lb, d = grid_locations(F, 10)
    assert G[:, 1].tolist() == [0, 0, 0]
    assert np.isfinite(grid_point_distance(F, G, lb, d)).all()


def test_last_front_selection_by_hand():
    # Pick 1: GR ties at 3, GCD at 0, least GCPD is row 2 (0.651). Row 1 shares its cell:
    # GR += M + 2 = 4 and GCD += 2. Pick 2: rows 0 and 3 tie on (3, 0, 0.7211): row 0.
    # Pick 3: row 3 (GR 3) before row 1 (GR 7).
    assert last_front_selection(HAND, 1, 4).tolist() == [2]
    assert last_front_selection(HAND, 2, 4).tolist() == [0, 2]
    assert last_front_selection(HAND, 3, 4).tolist() == [0, 2, 3]


def _platemo_last_selection(F: np.ndarray, K: int, div: int) -> np.ndarray:
    """PlatEMO's GrEA ``LastSelection``, transcribed loop for loop (the reference)."""
    N, M = F.shape
    fmax, fmin = F.max(0), F.min(0)
    lb = fmin - (fmax - fmin) / 2 / div
    d = (fmax + (fmax - fmin) / 2 / div - lb) / div
    with np.errstate(all="ignore"):
        GLoc = np.floor((F - lb) / d)
        R = (F - (lb + np.nan_to_num(GLoc) * d)) / d
    GLoc[np.isnan(GLoc)] = 0
    R[np.isnan(R)] = 0  # our reading of a flat objective's GCPD term
    GR, GCD, GCPD = GLoc.sum(1), np.zeros(N), np.sqrt((R**2).sum(1))
    GD = np.full((N, N), np.inf)
    G = np.zeros((N, N), dtype=bool)
    for i in range(N - 1):
        for j in range(i + 1, N):
            GD[i, j] = GD[j, i] = np.abs(GLoc[i] - GLoc[j]).sum()
            k = int(np.any(GLoc[i] < GLoc[j])) - int(np.any(GLoc[i] > GLoc[j]))
            if k == 1:
                G[i, j] = True
            elif k == -1:
                G[j, i] = True
    Remain = np.ones(N, dtype=bool)
    while Remain.sum() > N - K:
        C = np.flatnonzero(Remain)
        t = C[GR[C] == GR[C].min()]
        t = t[GCD[t] == GCD[t].min()]
        q = t[np.argmin(GCPD[t])]
        Remain[q] = False
        GCD = GCD + np.maximum(M - GD[q], 0)
        Eq = (GD[q] == 0) & Remain
        Gq = G[q] & Remain
        NGq = Remain & ~Gq
        Nq = (GD[q] < M) & Remain
        GR[Eq] += M + 2
        GR[Gq] += M
        PD = np.zeros(N)
        for p in np.flatnonzero(Nq & NGq & ~Eq):
            if PD[p] < M - GD[q, p]:
                PD[p] = M - GD[q, p]
                for r in np.flatnonzero(G[p] & Remain & ~(Gq | Eq)):
                    PD[r] = max(PD[r], PD[p])
        GR[NGq & ~Eq] += PD[NGq & ~Eq]
    return np.flatnonzero(~Remain)


def test_last_front_selection_equals_platemo_loop():
    rng = np.random.default_rng(5)
    for t in range(120):
        n, M, div = int(rng.integers(2, 45)), int(rng.integers(2, 6)), int(rng.integers(2, 8))
        if t % 3 == 0:
            F = rng.random((n, M))
        elif t % 3 == 1:
            F = rng.integers(0, 4, (n, M)).astype(float)  # shared cells, ties everywhere
        else:
            X = rng.random((n, M))
            F = X / X.sum(1, keepdims=True)
        if t % 7 == 0:
            F[:, 0] = 0.3  # a flat objective
        K = int(rng.integers(1, n + 1))
        assert np.array_equal(last_front_selection(F, K, div), _platemo_last_selection(F, K, div))


def test_grea_survival_fronts_then_grid_then_cv():
    F = np.array(
        [
            [5.0, 5.0],  # 0 feasible, front 2
            [0.0, 8.0],  # 1..4: HAND, feasible front 1
            [2.0, 6.0],
            [2.6, 5.2],
            [8.0, 0.0],
            [0.0, 0.0],  # 5 infeasible CV 2 (dominates all: must not count)
            [0.0, 0.0],  # 6 infeasible CV 1
        ]
    )
    CV = np.array([0, 0, 0, 0, 0, 2.0, 1.0])
    assert sorted(grea_survival(F, CV, 3, 4).tolist()) == [1, 3, 4]  # grid picks in front 1
    assert grea_survival(F, CV, 5, 4).tolist() == [0, 1, 2, 3, 4]
    assert grea_survival(F, CV, 7, 4).tolist() == [0, 1, 2, 3, 4, 6, 5]  # then by CV
    assert grea_survival(F[5:], CV[5:], 1, 4).tolist() == [1]


class _FixedDraws:
    """A Generator stand-in for grea_mating's one draw."""

    def __init__(self, p1, p2):
        self.pairs = np.array([p1, p2])

    def integers(self, low, high, size):
        assert size == self.pairs.shape
        return self.pairs


def test_grea_mating_rules():
    F = np.array(
        [
            [0.0, 8.0],  # 0
            [2.0, 6.0],  # 1 same cell as 2
            [2.6, 5.2],  # 2
            [8.0, 0.0],  # 3
            [8.0, 8.0],  # 4 dominated by all (Pareto)
            [2.1, 6.1],  # 5 Pareto-incomparable with 2, same cell (no grid dominance)
        ]
    )
    CV = np.zeros(6)
    p1 = [4, 0, 3, 1, 5, 0]
    p2 = [0, 4, 0, 2, 0, 0]
    won = grea_mating(F, CV, 4, 6, _FixedDraws(p1, p2)).tolist()
    # 4 vs 0: 0 dominates; 0 vs 4: 0; 3 vs 0: incomparable, GCD 0 each -> p1 (tie) = 3;
    # 1 vs 2: GCD(1) = GCD(2) -> p1; 5 vs 0: GCD(5) > GCD(0) -> 0; 0 vs 0 -> 0.
    assert won == [0, 0, 3, 1, 0, 0]
    CV = np.array([0, 0, 0, 0, 0.0, 1.0])
    CV[0] = 2.0  # infeasible: loses on CV whatever its objectives
    won = grea_mating(F, CV, 4, 6, _FixedDraws(p1, p2)).tolist()
    assert won[:3] == [4, 4, 3] and won[4] == 5  # 5 (CV 1) beats 0 (CV 2)


# -- both ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["rvea", "grea"])
def test_same_seed_same_bits(name):
    problem = make_dtlz("dtlz2", 4)
    settings = AlgorithmSettings(generations=15)
    runs = [solve(make_algorithm(name, problem, settings, 40), 15, seed=3) for _ in range(2)]
    a, b = (r.state.pop for r in runs)
    assert np.array_equal(a.X, b.X) and np.array_equal(a.F, b.F)
    other = solve(make_algorithm(name, problem, settings, 40), 15, seed=4).state.pop
    assert a.X.shape != other.X.shape or not np.array_equal(a.X, other.X)


@pytest.mark.parametrize("name", ["rvea", "grea"])
def test_checkpoint_resumes_bit_for_bit(name):
    problem = make_dtlz("dtlz2", 4)
    algo = make_algorithm(name, problem, AlgorithmSettings(generations=20), 40)
    state = algo.init(island_rng(7))
    for _ in range(5):  # RVEA adapts at generations 2 and 4
        state = algo.step(state)
    resumed = state_from_body(state_to_body(state), problem.signs)
    for _ in range(5):
        state, resumed = algo.step(state), algo.step(resumed)
    assert np.array_equal(state.pop.X, resumed.pop.X)
    assert np.array_equal(state.memory.ideal, resumed.memory.ideal)


# IGD against 4960 front points; the 84 reference directions projected on the front score
# 0.1387 (DTLZ2-4) and 0.049 (DTLZ1); a random population scores 10-500 on DTLZ1/3 and
# about 0.6 on DTLZ2. Seed 1; five seeds gave (RVEA) DTLZ1 0.048-0.058, DTLZ2/4 <= 0.1401,
# DTLZ3 0.141-0.146 on four of them; (GrEA) DTLZ1 0.046-0.051, DTLZ2 0.137-0.147, DTLZ3
# 0.151-0.37 on four, DTLZ4 0.138-0.142 on four.
IGD_CASES = [
    ("rvea", "dtlz1", 200, 0.065),
    ("rvea", "dtlz2", 100, 0.15),
    ("rvea", "dtlz3", 400, 0.17),
    ("rvea", "dtlz4", 100, 0.15),
    ("grea", "dtlz1", 600, 0.065),
    ("grea", "dtlz2", 100, 0.16),
    ("grea", "dtlz3", 900, 0.3),
    ("grea", "dtlz4", 150, 0.16),
]


@pytest.mark.parametrize(("name", "problem_name", "generations", "bound"), IGD_CASES)
def test_igd_dtlz_four_objectives(name, problem_name, generations, bound):
    problem = make_dtlz(problem_name, 4)
    algo = make_algorithm(name, problem, AlgorithmSettings(generations=generations), 100)
    state = algo.init(island_rng(1))
    for _ in range(generations):
        state = algo.step(state)
    value = igd(state.pop.F, problem.pareto_front(5000))
    assert value < bound, value


class _ConstrainedDTLZ2:
    """DTLZ2 (3 objectives) with g(x) <= 0.01 and f1 >= 0.2: random points are infeasible."""

    def __init__(self):
        self.inner = make_dtlz("dtlz2", 3)
        for attr in ("n_var", "n_obj", "xl", "xu", "objective_names", "signs"):
            setattr(self, attr, getattr(self.inner, attr))
        self.name = "cdtlz2"
        self.constraint_names = ("g", "f1")

    def evaluate(self, X):
        F = self.inner.evaluate(X).F
        g = ((X[:, 2:] - 0.5) ** 2).sum(axis=1)
        V = np.stack([np.maximum(g - 0.01, 0.0), np.maximum(0.2 - F[:, 0], 0.0)], axis=1)
        return Evaluation(F, V, V.sum(axis=1))


@pytest.mark.parametrize("name", ["rvea", "grea"])
def test_constrained_problem_reaches_feasibility(name):
    problem = _ConstrainedDTLZ2()
    algo = make_algorithm(name, problem, AlgorithmSettings(generations=80), 60)
    state = algo.init(island_rng(1))
    assert not state.pop.feasible.any()
    for _ in range(80):
        state = algo.step(state)
    pop = state.pop
    assert pop.feasible.all()
    assert (pop.F[:, 0] >= 0.2).all()
    radius = np.linalg.norm(pop.F, axis=1)
    assert (radius <= 1.01).all() and len(pop) >= 10  # on or near the feasible front


@pytest.mark.parametrize("name", ["rvea", "grea"])
def test_immigrant_on_the_front_is_accepted(name):
    problem = make_dtlz("dtlz2", 3)
    algo = make_algorithm(name, problem, AlgorithmSettings(generations=50), 20)
    state = algo.init(island_rng(0))
    for _ in range(3):
        state = algo.step(state)
    x = np.full((1, problem.n_var), 0.5)  # distance variables at 0.5: on the true front
    x[0, :2] = [0.5, 0.5]
    imm = Population.evaluated(problem, x)
    n_eval = state.n_eval
    state = algo.step(state, imm)
    assert state.immigrants == 1 and state.n_eval == n_eval + 20
    assert any(np.array_equal(row, x[0]) for row in state.pop.X)


def test_rvea_population_may_shrink_but_is_never_empty():
    problem = make_dtlz("dtlz2", 4)
    algo = make_algorithm("rvea", problem, AlgorithmSettings(generations=10), 100)
    assert isinstance(algo, RVEA)
    state = algo.init(island_rng(1))
    for _ in range(10):
        state = algo.step(state)
        assert 1 <= len(state.pop) <= 84
        assert state.n_eval == 100 * (state.gen + 1)  # N children per generation


@pytest.mark.parametrize("name", ["rvea", "grea"])
def test_solve_cli_paper_scenario(name, tmp_path):
    out = tmp_path / name
    args = ["solve", str(ROOT / "scenarios" / "paper.toml"), "--algorithm", name]
    args += ["--generations", "3", "--seed", "2", "--out", str(out), "--quiet"]
    res = CliRunner().invoke(main, args, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    summary = (out / "summary.json").read_text()
    assert f'"algorithm": "{name}"' in summary
    assert (out / "front.csv").exists() and (out / "history.csv").exists()


def test_settings_drive_the_parameters():
    problem = make_dtlz("dtlz2", 4)
    s = dataclasses.replace(AlgorithmSettings(), rvea_alpha=3.0, rvea_fr=0.5, grea_div=7)
    s = dataclasses.replace(s, generations=100)
    rvea, grea = make_algorithm("rvea", problem, s), make_algorithm("grea", problem, s)
    assert rvea.alpha == 3.0 and rvea.adapt_every == 50 and grea.div == 7
