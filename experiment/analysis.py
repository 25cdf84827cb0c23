"""From stored runs to numbers: per-run measures, the common reference front, rank-sum
comparisons, the sweeps of Figs. 3 and 4, Tables 1 and 2, and a verdict on each claim.

Measures are taken on a run's final first front (feasible members only) in reported units
(coordination positive, larger is better). ``best_<objective>`` is the best feasible value
of that objective (NaN when the run has no feasible solution; comparisons then rank it as
the worst). The hypervolume uses the scenario's fixed box (normalised, in [0, 1]); IGD+ is
taken in the same normalised space against the reference front: the non-dominated union of
the feasible fronts of every run at the protocol's budget (all contenders, all seeds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from archipel.experiment.best_known import best_known_distance, zero_threat_distance
from archipel.experiment.geometry import TrackGeometry, track_geometry
from archipel.experiment.protocol import PROPOSED, Contender, Job, Plan
from archipel.experiment.runner import RunRecord, fingerprint, load_run, run_path
from archipel.experiment.stats import Summary, a12, a12_magnitude, holm, rank_sum, signed_rank
from archipel.experiment.verdicts import Found, c6_verdict, c7_verdict, share_verdict
from archipel.shared.moea.indicators import igd_plus, normalised_hypervolume
from archipel.shared.moea.ranking import nondominated_mask
from archipel.shared.problems.uav import UAVProblem
from archipel.shared.scenario.model import Scenario

ALPHA = 0.05  # significance level (Holm-adjusted where a claim covers several tests)
CONVERGENCE_TOL = 0.05  # converged: within 5% of the sweep's span of the last point's value
# The paper's numbers (Section 5): Table 2 rows, and where Figs. 3 and 4 say each objective
# converges; Table 1 survives only as "GrEA 458.32" in the text we have.
PAPER_TABLE2 = {
    "distance": {"distance": 5786.12, "coordination": 17636.93, "time": 28.93},
    "time": {"distance": 5893.42, "coordination": 17054.76, "time": 29.46},
    "coordination": {"distance": 8075.54, "coordination": 23683.71, "time": 40.37},
}
PAPER_FIG3 = {"distance": 900, "time": 900, "threat": 1000, "coordination": 1100}  # of 1100
PAPER_FIG4 = {"distance": 100, "time": 100, "threat": 125, "coordination": 100}  # of N = 100
PAPER_TABLE1_GREA = 458.32
FIG5_OBJECTIVES = ("distance", "time", "coordination")


@dataclass(frozen=True)
class Measure:
    name: str
    better: str  # "min" or "max"
    label: str


MEASURES = (
    Measure("best_distance", "min", "best feasible distance (m)"),
    Measure("best_time", "min", "best feasible time (s)"),
    Measure("best_threat", "min", "best feasible threat (m)"),
    Measure("best_coordination", "max", "best feasible coordination (m)"),
    Measure("hv", "max", "hypervolume (normalised box)"),
    Measure("igd_plus", "min", "IGD+ to the reference front (normalised)"),
    Measure("hv_quarter", "max", "hypervolume at generation G/4"),
    Measure("front_threat", "min", "mean threat of the feasible front (m)"),
    Measure("zero_threat", "max", "zero-threat share of the feasible population"),
    Measure("zero_threat_distance", "min", "best zero-threat feasible distance (m)"),
    Measure("distance_ratio", "min", "zero-threat distance / best known plan's"),
)
BY_NAME = {m.name: m for m in MEASURES}


def normalised(problem: UAVProblem, F: np.ndarray) -> np.ndarray:
    """Minimised objectives mapped to (F - ideal) / (reference - ideal) of the scenario box."""
    ideal, ref = problem.hv_box()
    return (np.asarray(F, dtype=np.float64) - ideal) / (ref - ideal)


def reference_front(problem: UAVProblem, runs: list[RunRecord]) -> np.ndarray:
    """The non-dominated union of the runs' feasible fronts, normalised, duplicates dropped."""
    parts = [normalised(problem, r.F[r.CV <= 0.0]) for r in runs]
    P = np.unique(np.concatenate(parts), axis=0) if parts else np.empty((0, problem.n_obj))
    return P[nondominated_mask(P)] if len(P) else P


def run_measures(
    problem: UAVProblem, rec: RunRecord, reference: np.ndarray | None
) -> dict[str, float]:
    """Every measure of :data:`MEASURES` for one run (IGD+ NaN without a reference front;
    ``hv_quarter`` NaN for island runs, whose history is the merged archive's)."""
    names = problem.objective_names
    feasible = rec.CV <= 0.0
    Ff = rec.F[feasible]
    best = Ff.min(axis=0) * problem.signs if len(Ff) else np.full(problem.n_obj, np.nan)
    out = {f"best_{n}": float(b) for n, b in zip(names, best, strict=True)}
    ideal, ref = problem.hv_box()
    out["hv"] = normalised_hypervolume(Ff, ideal, ref) if len(Ff) else 0.0
    if reference is None or not len(reference):
        out["igd_plus"] = math.nan
    else:
        out["igd_plus"] = igd_plus(normalised(problem, Ff), reference)
    quarter = round(rec.meta["generations"] / 4)
    single = rec.meta["islands"] == 1
    out["hv_quarter"] = float(rec.column("hv")[quarter]) if single else math.nan
    k = names.index("threat")
    out["front_threat"] = float(Ff[:, k].mean()) if len(Ff) else math.nan
    pop_ok = rec.pop_CV <= 0.0
    zero = rec.pop_F[pop_ok, k] == 0.0
    out["zero_threat"] = float(zero.mean()) if pop_ok.any() else math.nan
    out["zero_threat_distance"] = zero_threat_distance(rec.F, rec.CV, names)
    out["distance_ratio"] = out["zero_threat_distance"] / best_known_distance(problem.scenario.name)
    return out


def oriented(values: np.ndarray, better: str) -> np.ndarray:
    """Values turned so that larger is better; NaN (no feasible solution) becomes -inf."""
    v = np.asarray(values, dtype=np.float64) * (1.0 if better == "max" else -1.0)
    return np.where(np.isnan(v), -np.inf, v)


def compare(x: np.ndarray, y: np.ndarray, measure: Measure, paired: bool = False) -> dict[str, Any]:
    """x against y: the signed-rank test when ``paired`` (x[i] and y[i] share a seed, so an
    initial population), else the rank-sum test; A12 = P(a run of x is better than one of
    y) either way."""
    ox, oy = oriented(x, measure.better), oriented(y, measure.better)
    p = signed_rank(ox, oy).p if paired else rank_sum(ox, oy).p
    a = a12(ox, oy)
    return {
        "measure": measure.name,
        "test": "signed-rank" if paired else "rank-sum",
        "pairs": len(ox) if paired else 0,
        "median_a": Summary.of(x).median,
        "median_b": Summary.of(y).median,
        "p": p,
        "a12": a,
        "cliffs_delta": 2.0 * a - 1.0,
        "magnitude": a12_magnitude(a),
    }


def paired_by_seed(
    seeds: dict[str, np.ndarray], a: str, b: str
) -> tuple[np.ndarray, np.ndarray] | None:
    """Indices into a's and b's runs of the seeds both have, in seed order (None without
    seeds, or when the two share fewer than two)."""
    if a not in seeds or b not in seeds:
        return None
    common, ia, ib = np.intersect1d(seeds[a], seeds[b], return_indices=True)
    return (ia, ib) if len(common) >= 2 else None


def comparisons(
    values: dict[str, dict[str, np.ndarray]],
    reference: str,
    others: list[str],
    measures: list[str],
    seeds: dict[str, np.ndarray] | None = None,
) -> list[dict[str, Any]]:
    """``reference`` against each other contender on each measure, paired by seed (runs of
    one seed share the initial population) when ``seeds`` are given; Holm-adjusted p over
    the whole table; ``better`` names who wins when the adjusted p is below ALPHA."""
    rows = []
    for other in others:
        pairs = paired_by_seed(seeds or {}, reference, other)
        for name in measures:
            x, y = values[reference][name], values[other][name]
            if pairs is not None:
                x, y = x[pairs[0]], y[pairs[1]]
            row = compare(x, y, BY_NAME[name], paired=pairs is not None)
            rows.append({"a": reference, "b": other, **row})
    if rows:
        for row, p in zip(rows, holm(np.array([r["p"] for r in rows])), strict=True):
            row["p_holm"] = float(p)
            row["better"] = (
                ("a" if row["a12"] > 0.5 else "b") if p < ALPHA and row["a12"] != 0.5 else "-"
            )
    return rows


def converged_at(xs: list[int], means: np.ndarray, tol: float = CONVERGENCE_TOL) -> int | None:
    """The first x from which every later mean is within ``tol`` x span of the last mean
    (span: the largest distance of any mean from the last); None if a mean is NaN."""
    m = np.asarray(means, dtype=np.float64)
    if np.isnan(m).any():
        return None
    dev = np.abs(m - m[-1])
    span = dev.max()
    ok = dev <= tol * span if span > 0 else np.ones_like(dev, dtype=bool)
    tail = np.flatnonzero(~ok)
    return int(xs[tail[-1] + 1]) if len(tail) else int(xs[0])


@dataclass
class Analysis:
    """Everything the figures and the report need."""

    plan: Plan
    problem: UAVProblem
    scenario: Scenario
    runs: dict[str, list[RunRecord]] = field(default_factory=dict)  # label -> runs at (N, G)
    values: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    seeds: dict[str, np.ndarray] = field(default_factory=dict)  # label -> seed of each run
    reference_from: list[str] = field(default_factory=list)  # the run sets of the reference
    titles: dict[str, str] = field(default_factory=dict)
    reference: np.ndarray | None = None
    fig3: dict[str, np.ndarray] = field(default_factory=dict)  # measure -> (runs, points)
    fig4: dict[str, np.ndarray] = field(default_factory=dict)  # measure -> (runs, points)
    fig4_populations: list[int] = field(default_factory=list)
    missing_runs: list[str] = field(default_factory=list)

    @property
    def objectives(self) -> tuple[str, ...]:
        return self.problem.objective_names

    def labels(self, part: str) -> list[str]:
        """The contenders of a part that have runs."""
        if part not in self.plan.parts:
            return []
        return [c.label for c in self.plan.contenders(part) if self.runs.get(c.label)]


def _load(out: Path, scenario: Scenario, jobs: list[Job], missing: list[str]) -> list[RunRecord]:
    found = []
    for job in jobs:
        rec = load_run(run_path(out, job), fingerprint(scenario, job))
        if rec is None:
            missing.append(job.key)
        else:
            found.append(rec)
    return found


def analyse(out: Path, plan: Plan, scenario: Scenario) -> Analysis:
    """Load every stored run the plan names and compute all measures and sweeps."""
    problem = UAVProblem(scenario)
    an = Analysis(plan, problem, scenario)
    seeds = range(1, plan.runs + 1)
    contenders: list[Contender] = list(plan.budget_contenders())
    for c in contenders:
        jobs = [Job(c, plan.population // c.islands, plan.generations, s) for s in seeds]
        an.runs[c.label] = _load(out, scenario, jobs, an.missing_runs)
        an.titles[c.label] = c.title
    # one run set per algorithm family (the first contender of each: the paper's algorithm
    # when the protocol ran), so a part with many variants of one family does not weigh more
    families: dict[str, str] = {}
    for c in contenders:
        if an.runs.get(c.label):
            families.setdefault(c.algorithm, c.label)
    an.reference_from = list(families.values())
    an.reference = reference_front(problem, [r for lab in an.reference_from for r in an.runs[lab]])
    for label, recs in an.runs.items():
        an.seeds[label] = np.array([int(r.meta["seed"]) for r in recs], dtype=np.int64)
        rows = [run_measures(problem, r, an.reference) for r in recs]
        an.values[label] = {m.name: np.array([row[m.name] for row in rows]) for m in MEASURES}
    proposed = plan.proposed
    if "fig3" in plan.parts:
        gmax = plan.fig3_generations[-1]
        recs = _load(
            out, scenario, [Job(proposed, plan.population, gmax, s) for s in seeds], an.missing_runs
        )
        for name in [f"best_{n}" for n in an.objectives] + ["hv"]:
            rows = [
                r.column(name)[np.searchsorted(r.column("gen"), plan.fig3_generations)]
                for r in recs
            ]
            an.fig3[name] = np.array(rows).reshape(len(recs), len(plan.fig3_generations))
    if "fig4" in plan.parts:
        an.fig4_populations = list(plan.fig4_populations)
        cols: list[list[dict[str, float]]] = []
        for p in an.fig4_populations:
            jobs = [Job(proposed, p, plan.generations, s) for s in seeds]
            cols.append(
                [
                    run_measures(problem, r, None)
                    for r in _load(out, scenario, jobs, an.missing_runs)
                ]
            )
        n_runs = min(len(c) for c in cols)
        for name in [f"best_{n}" for n in an.objectives] + ["hv"]:
            an.fig4[name] = np.array([[c[i][name] for c in cols] for i in range(n_runs)]).reshape(
                n_runs, len(cols)
            )
    return an


# -- tables ----------------------------------------------------------------------------------
def table1(an: Analysis) -> list[dict[str, Any]]:
    """Threat per contender: the per-run best and front-mean threat, the zero-threat share of
    the feasible population, and in how many runs a zero-threat feasible plan exists."""
    rows = []
    for label in an.labels("protocol"):
        v = an.values[label]
        best, front = Summary.of(v["best_threat"]), Summary.of(v["front_threat"])
        rows.append(
            {
                "contender": label,
                "title": an.titles[label],
                "runs": len(v["best_threat"]),
                "best_min": best.min,
                "best_median": best.median,
                "best_mean": best.mean,
                "best_max": best.max,
                "front_mean_median": front.median,
                "front_mean_mean": front.mean,
                "zero_threat_share_median": Summary.of(v["zero_threat"]).median,
                "runs_with_zero_threat_plan": int((v["best_threat"] == 0.0).sum()),
            }
        )
    return rows


def table2(an: Analysis) -> list[dict[str, Any]]:
    """The best feasible plan for each objective over all of DSNSGA-III's protocol runs,
    with its objectives, violations, smallest UAV separation and trajectories."""
    recs = an.runs.get(PROPOSED, []) if "protocol" in an.plan.parts else []
    p = an.problem
    rows = []
    for k, name in enumerate(an.objectives):
        cand = [
            (float(r.F[i, k]), *r.F[i].tolist(), r.meta["seed"], i, r.X[i])
            for r in recs
            for i in np.flatnonzero(r.CV <= 0)
        ]
        if not cand:
            continue
        # ties (many plans have threat 0) go to the best in the objectives' order
        *_, seed, _, x = min(cand, key=lambda c: c[:-1])
        ev = p.evaluate(x[None, :])
        pts = p.points(x[None, :])[0]
        geo = track_geometry(pts * np.array([p.hs, p.hs, 1.0]))
        rows.append(
            {
                "best_for": name,
                "seed": int(seed),
                "objectives": dict(zip(an.objectives, (ev.F[0] * p.signs).tolist(), strict=True)),
                "violations": dict(zip(p.constraint_names, ev.V[0].tolist(), strict=True)),
                "min_separation": min_separation(p, pts),
                "track_distance": geo.min_distance,
                "top_view_crossings": geo.crossings,
                "paper": PAPER_TABLE2.get(name),
                "trajectories": pts.tolist(),
            }
        )
    return rows


def min_separation(problem: UAVProblem, pts: np.ndarray) -> float:
    """The smallest metric distance between two UAVs at the same interior point index."""
    hs = problem.hs
    M = pts[:, 1:-1, :] * np.array([hs, hs, 1.0])
    d = np.linalg.norm(M[:, None] - M[None, :], axis=-1)
    q = M.shape[0]
    iu = np.triu_indices(q, 1)
    return float(d[iu].min()) if len(iu[0]) else math.inf


def sweep_table(xs: list[int], data: dict[str, np.ndarray]) -> list[dict]:
    """Per sweep point: the mean and standard deviation over runs of each measure."""
    rows = []
    for j, x in enumerate(xs):
        row: dict[str, Any] = {"x": int(x)}
        for name, arr in data.items():
            col = arr[:, j]
            row[f"{name}_mean"] = float(np.nanmean(col)) if np.isfinite(col).any() else math.nan
            row[f"{name}_std"] = float(np.nanstd(col)) if np.isfinite(col).any() else math.nan
        rows.append(row)
    return rows


def convergence(xs: list[int], data: dict[str, np.ndarray], names: tuple[str, ...]) -> dict:
    """Where the mean best value of each objective converges (:func:`converged_at`)."""
    out = {}
    for n in names:
        arr = data[f"best_{n}"]
        means = np.nanmean(arr, axis=0) if np.isfinite(arr).any() else np.full(arr.shape[1], np.nan)
        out[n] = converged_at(xs, means)
    return out


# -- claims ----------------------------------------------------------------------------------
def time_repeats_distance(an: Analysis) -> bool:
    """Whether time is exactly distance / speed in every DSNSGA-III protocol run's front
    (the paper scenario: constant speed, no weather factor), so the two are one test."""
    recs = an.runs.get(PROPOSED, [])
    names, v = list(an.objectives), an.scenario.uavs.speed
    if not recs or "time" not in names or "distance" not in names:
        return False
    d, t = names.index("distance"), names.index("time")
    F = np.concatenate([r.F for r in recs])
    return bool(np.allclose(F[:, t], F[:, d] / v, rtol=1e-9, atol=0.0))


def c7_rows(an: Analysis, t2: list[dict]) -> list[Found]:
    """C7's objectives (distance, coordination, and time unless it repeats distance): the
    best found, the paper's, and per DSNSGA-III run the final and the generation-0 best."""
    best = {r["best_for"]: r["objectives"] for r in t2}
    recs = [r for r in an.runs.get(PROPOSED, []) if r.meta["islands"] == 1]
    names = ["distance", "coordination"] + ([] if time_repeats_distance(an) else ["time"])
    rows = []
    for n in names:
        if n not in best or n not in PAPER_TABLE2 or not recs:
            continue
        rows.append(
            Found(
                n,
                float(best[n][n]),
                float(PAPER_TABLE2[n][n]),
                BY_NAME[f"best_{n}"].better == "min",
                np.array([float(r.column(f"best_{n}")[-1]) for r in recs]),
                np.array([float(r.column(f"best_{n}")[0]) for r in recs]),
            )
        )
    return rows


def _claim(cid: str, source: str, text: str, measured: str, verdict: str) -> dict[str, str]:
    return {"id": cid, "source": source, "claim": text, "measured": measured, "verdict": verdict}


def claims(an: Analysis, comparisons_ablation: list[dict], t2: list[dict]) -> list[dict[str, str]]:
    """The paper's claims of Section 5 (and its conclusion on the dynamic probability), each
    with what this reconstruction measured and a verdict: held, partly, not held, not run."""
    out = []
    names = an.objectives
    titles = an.titles
    proto = an.labels("protocol")
    baselines = [b for b in proto if b != PROPOSED]
    # C1 -- Fig. 5; time is one test with distance when it is distance / speed
    if PROPOSED in proto and baselines:
        c1 = ("distance", "coordination") if time_repeats_distance(an) else FIG5_OBJECTIVES
        rows = []
        for b in baselines:
            pairs = paired_by_seed(an.seeds, PROPOSED, b)
            for n in c1:
                x, y = an.values[PROPOSED][f"best_{n}"], an.values[b][f"best_{n}"]
                if pairs is not None:
                    x, y = x[pairs[0]], y[pairs[1]]
                row = compare(x, y, BY_NAME[f"best_{n}"], paired=pairs is not None)
                rows.append(row | {"b": b, "objective": n})
        ps = holm(np.array([r["p"] for r in rows]))
        won = [r for r, p in zip(rows, ps, strict=True) if p < ALPHA and r["a12"] > 0.5]
        lost = [
            f"{titles[r['b']]} {r['objective']} (A12 {r['a12']:.2f}, p {p:.2g})"
            for r, p in zip(rows, ps, strict=True)
            if not (p < ALPHA and r["a12"] > 0.5)
        ]
        once = "" if "time" in c1 else "; time = distance / speed, counted with distance"
        measured = (
            f"{len(won)}/{len(rows)} comparisons of the per-run best value significant in "
            f"DSNSGA-III's favour ({rows[0]['test']} by seed, Holm over {len(rows)}, alpha "
            f"{ALPHA}{once})" + (f"; not: {'; '.join(lost)}" if lost else "")
        )
        verdict = share_verdict(len(won), len(rows))
    else:
        measured, verdict = "needs DSNSGA-III and a baseline in the protocol part", "not run"
    out.append(
        _claim(
            "C1",
            "Sec. 5.2, Fig. 5",
            "DSNSGA-III significantly surpasses NSGA-III, RVEA and GrEA in distance, time and "
            "coordination",
            measured,
            verdict,
        )
    )
    # C2 -- threat 0 for most individuals
    if PROPOSED in proto:
        share = Summary.of(an.values[PROPOSED]["zero_threat"])
        measured = (
            f"zero-threat share of DSNSGA-III's feasible final population: median "
            f"{share.median:.2f} (min {share.min:.2f}, max {share.max:.2f}) over {share.n} runs"
        )
        verdict = "held" if share.median > 0.5 else "not held"
    else:
        measured, verdict = "needs the protocol part", "not run"
    out.append(
        _claim("C2", "Sec. 5.2", "The threat cost is 0 for most individuals", measured, verdict)
    )
    # C3 -- Table 1 (implied): DSNSGA-III has the lowest threat; which statistic the table
    # holds is lost, so both the per-run best and the front's mean threat are tested
    if PROPOSED in proto and baselines:
        tested = ("best_threat", "front_threat")
        rows = [
            r | {"b": r["b"]}
            for r in comparisons(an.values, PROPOSED, baselines, list(tested), an.seeds)
        ]
        ps = holm(np.array([r["p"] for r in rows]))
        wins = [p < ALPHA and r["a12"] > 0.5 for r, p in zip(rows, ps, strict=True)]
        parts = []
        for m in tested:
            medians = ", ".join(
                f"{titles[lab]} {Summary.of(an.values[lab][m]).median:.1f}" for lab in proto
            )
            won = sum(w for w, r in zip(wins, rows, strict=True) if r["measure"] == m)
            parts.append(
                f"{BY_NAME[m].label}, medians {medians}: DSNSGA-III significantly lower than "
                f"{won}/{len(baselines)}"
            )
        measured = "; ".join(parts) + f" (Holm over {len(rows)}; the paper's GrEA cell: "
        measured += f"{PAPER_TABLE1_GREA})"
        verdict = share_verdict(sum(wins), len(rows))
    else:
        measured, verdict = "needs DSNSGA-III and a baseline in the protocol part", "not run"
    out.append(
        _claim(
            "C3",
            "Table 1 (implied; its cells are lost but GrEA's 458.32)",
            "DSNSGA-III has the lowest threat cost",
            measured,
            verdict,
        )
    )
    # C4 -- Fig. 3
    if an.fig3:
        xs = list(an.plan.fig3_generations)
        conv = convergence(xs, an.fig3, names)
        g = an.plan.generations
        paper = {n: round(v * g / 1100) for n, v in PAPER_FIG3.items()}
        ok = all(conv[n] is not None and conv[n] <= g for n in names)
        measured = (
            "converged at "
            + ", ".join(f"{n} {conv[n]} (paper {paper[n]})" for n in names)
            + f" (within {CONVERGENCE_TOL:.0%} of the sweep's span of the value at {xs[-1]})"
        )
        verdict = "held" if ok else "not held"
    else:
        measured, verdict = "needs the fig3 part", "not run"
    out.append(
        _claim(
            "C4",
            "Sec. 5.1, Fig. 3",
            f"Every objective has converged by generation {an.plan.generations}",
            measured,
            verdict,
        )
    )
    # C5 -- Fig. 4
    if an.fig4:
        xs = an.fig4_populations
        conv = convergence(xs, an.fig4, names)
        n0 = an.plan.population
        paper = {n: round(v * n0 / 100) for n, v in PAPER_FIG4.items()}
        limit = round(1.25 * n0)
        ok = all(conv[n] is not None and conv[n] <= limit for n in names)
        measured = "converged at " + ", ".join(f"{n} {conv[n]} (paper {paper[n]})" for n in names)
        verdict = "held" if ok else "not held"
    else:
        measured, verdict = "needs the fig4 part", "not run"
    out.append(
        _claim(
            "C5",
            "Sec. 5.1, Fig. 4",
            f"Every objective has converged at {round(1.25 * an.plan.population)} individuals",
            measured,
            verdict,
        )
    )
    # C6 -- Sec. 5.3: tracks do not intersect, as geometry (feasibility already implies
    # the pointwise separation)
    if t2:
        plans = [
            (
                f"best {r['best_for']}",
                max(r["violations"].values()) <= 0.0,
                TrackGeometry(r["track_distance"], r["top_view_crossings"]),
            )
            for r in t2
        ]
        measured, verdict = c6_verdict(plans, an.scenario.constraints.safe_distance)
    else:
        measured, verdict = "needs the protocol part with a feasible DSNSGA-III run", "not run"
    out.append(
        _claim(
            "C6",
            "Sec. 5.3, Figs. 6-7",
            "The UAV tracks do not intersect and satisfy the constraints",
            measured,
            verdict,
        )
    )
    # C7 -- Table 2 values, and better than generation 0 (every contender shares the sampler)
    measured, verdict = c7_verdict(c7_rows(an, t2), ALPHA)
    out.append(
        _claim(
            "C7",
            "Table 2",
            "Plans as good as the paper's best per objective are found (distance 5786.12,"
            " coordination 23683.71), improving on the initial population",
            measured,
            verdict,
        )
    )
    # C8 -- dynamic probability accelerates convergence
    fixed = [r for r in comparisons_ablation if r["b"] == "dsnsga3-fixed"]
    if fixed:
        parts = [
            f"{r['measure']}: A12 {r['a12']:.2f}, p_holm {r['p_holm']:.2g}"
            for r in fixed
            if r["measure"] in ("hv_quarter", "hv")
        ]
        won = [r for r in fixed if r["measure"] in ("hv_quarter", "hv") and r["better"] == "a"]
        lost = [r for r in fixed if r["measure"] in ("hv_quarter", "hv") and r["better"] == "b"]
        measured = "formula rule vs fixed pc 0.8, " + "; ".join(parts)
        verdict = "not held" if lost or not won else "held"
    else:
        measured, verdict = "needs the ablation part", "not run"
    out.append(
        _claim(
            "C8",
            "Sec. 4 and 6",
            "The dynamic crossover probability accelerates convergence (vs a fixed 0.8)",
            measured,
            verdict,
        )
    )
    return out
