"""Run jobs in parallel, store each result as soon as it finishes, skip what is stored.

A result is ``<out>/runs/<contender>/N<pop>-G<gens>/s<seed>.npz``, written to a temporary
name and renamed, so a file that exists is complete. It is reused only when its fingerprint
(the scenario, the settings and the job) matches the job's. Runs go to ``--jobs`` spawned
worker processes, one run at a time each; an island run starts ``archipel run`` in a
subprocess and counts one slot per island (at most ``--jobs``). Ctrl-C stops the runs in
flight and keeps what finished.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import wait
from pathlib import Path
from typing import Any

import numpy as np

from archipel.experiment.protocol import Job
from archipel.island.evolve import GenerationStats, evolve, generation_stats
from archipel.island.identity import island_rng
from archipel.shared.bus.session import mp_context
from archipel.shared.moea.base import State
from archipel.shared.moea.ranking import constrained_nondominated
from archipel.shared.moea.registry import make_algorithm
from archipel.shared.problems.uav import UAVProblem
from archipel.shared.scenario import load_scenario, scenario_to_dict
from archipel.shared.scenario.model import Scenario

HISTORY_BASE = ("gen", "evaluations", "hv", "feasible_share", "pc1", "pc2")
FORMAT = 1  # bump when the stored arrays change meaning


@dataclass(frozen=True)
class RunRecord:
    """One stored run: the final first front (X, F minimised, CV), the final population's
    F and CV (an island run: the union of its islands' last fronts), the per-generation
    history and the meta data (job, fingerprint, evaluations, wall and CPU seconds)."""

    meta: dict[str, Any]
    X: np.ndarray
    F: np.ndarray
    CV: np.ndarray
    pop_F: np.ndarray
    pop_CV: np.ndarray
    history: np.ndarray

    def column(self, name: str) -> np.ndarray:
        """One history column by name (``gen``, ``hv``, ``mean_<objective>``, ``best_<..>``)."""
        return self.history[:, self.meta["history_columns"].index(name)]


def history_columns(objective_names: Sequence[str]) -> list[str]:
    """gen, evaluations, hv, feasible_share, pc1, pc2, mean_<k>..., best_<k>...
    (best: the best feasible value in the population, reported units; NaN if none)."""
    names = list(objective_names)
    return [*HISTORY_BASE, *(f"mean_{n}" for n in names), *(f"best_{n}" for n in names)]


def fingerprint(scenario: Scenario, job: Job) -> str:
    """A digest of everything a run's result depends on."""
    c = job.contender
    settings = c.settings(scenario.algorithm, job.population, job.generations)
    data = scenario_to_dict(scenario)
    data.pop("algorithm", None)
    blob = {
        "format": FORMAT,
        "scenario": data,
        "settings": dataclasses.asdict(settings),
        "algorithm": c.algorithm,
        "islands": c.islands,
        "population": job.population,
        "generations": job.generations,
        "seed": job.seed,
    }
    return hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()


def run_path(out: Path, job: Job) -> Path:
    return out / "runs" / f"{job.key}.npz"


ARRAYS = ("X", "F", "CV", "pop_F", "pop_CV", "history")


def load_run(path: Path, expected: str, arrays: bool = True) -> RunRecord | None:
    """The stored run at ``path``, or None if it is missing, unreadable or of another
    fingerprint than ``expected``; ``arrays=False`` reads the meta data only (empty arrays)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("fingerprint") != expected or set(ARRAYS) - set(z.files):
                return None
            data = {k: z[k] if arrays else np.empty(0) for k in ARRAYS}
    except (OSError, ValueError, KeyError):
        return None
    return RunRecord(meta, **data)


def _save(path: Path, meta: dict[str, Any], **arrays: np.ndarray) -> None:
    """Write atomically: a temporary file in the same folder, then rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez_compressed(fh, meta=np.array(json.dumps(meta)), **arrays)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# -- one run, in a worker process ------------------------------------------------------------
def _history_row(problem: UAVProblem, state: State, stats: GenerationStats) -> list[float]:
    pop = state.pop
    feasible = pop.feasible
    if feasible.any():
        best = pop.F[feasible].min(axis=0) * problem.signs
    else:
        best = np.full(problem.n_obj, np.nan)
    head = [stats.gen, stats.evaluations, stats.hv, stats.feasible_share, stats.pc1, stats.pc2]
    return [*head, *stats.means, *best.tolist()]


def _solve(job: Job, scenario: Scenario, problem: UAVProblem) -> dict[str, np.ndarray]:
    """A single-population run: init, then ``job.generations`` generations."""
    c = job.contender
    settings = c.settings(scenario.algorithm, job.population, job.generations)
    algo = make_algorithm(c.algorithm, problem, settings, job.population)
    rows: list[list[float]] = []

    def record(state: State, stats: GenerationStats) -> None:
        rows.append(_history_row(problem, state, stats))

    state = algo.init(island_rng(job.seed))
    record(state, generation_stats(problem, state))
    state = evolve(algo, state, job.generations, record)
    pop = state.pop
    front = constrained_nondominated(pop.F, pop.CV)
    return {
        "X": pop.X[front],
        "F": pop.F[front],
        "CV": pop.CV[front],
        "pop_F": pop.F,
        "pop_CV": pop.CV,
        "history": np.array(rows, dtype=np.float64),
    }


def _islands(job: Job, scenario_path: str, problem: UAVProblem) -> dict[str, np.ndarray]:
    """An island run: ``archipel run`` with sync migration (reproducible from the seed);
    the result is the non-dominated union of the islands' last fronts."""
    c = job.contender
    with tempfile.TemporaryDirectory(prefix="islands-") as tmp:
        cmd = [
            sys.executable,
            "-m",
            "archipel",
            "run",
            scenario_path,
            "--algorithm",
            c.algorithm,
            "--islands",
            str(c.islands),
            "--population",
            str(job.population),
            "--generations",
            str(job.generations),
            "--seed",
            str(job.seed),
            "--migration-mode",
            "sync",
            "--out",
            tmp,
            "--quiet",
            "--no-record",
        ]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(
                f"archipel run exited with {done.returncode}: {done.stderr.strip()[-500:]}"
            )
        parts = []
        for island in sorted(Path(tmp, "islands").iterdir()):
            sols = json.loads((island / "front.json").read_text())["solutions"]
            parts += sols
        history = json.loads(Path(tmp, "history.json").read_text())
    names = problem.objective_names
    X = np.array([s["x"] for s in parts], dtype=np.float64).reshape(-1, problem.n_var)
    F = np.array([[s[n] for n in names] for s in parts], dtype=np.float64).reshape(-1, len(names))
    F = F * problem.signs
    CV = np.array([s["cv"] for s in parts], dtype=np.float64)
    front = constrained_nondominated(F, CV)
    cols = history_columns(names)
    H = np.full((len(history), len(cols)), np.nan)
    for j, col in enumerate(cols):
        if col in history[0]:
            H[:, j] = [row[col] for row in history]
    return {"X": X[front], "F": F[front], "CV": CV[front], "pop_F": F, "pop_CV": CV, "history": H}


def _worker_init() -> None:
    """Idle workers ignore Ctrl-C (the parent decides); SIGTERM ends a run cleanly."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))


def run_job(job: Job, scenario_path: str, path: str, digest: str) -> dict[str, Any] | None:
    """Run one job and store it; its meta data, or None when interrupted (nothing stored).
    Ctrl-C interrupts the run even in a worker that otherwise ignores it."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        scenario = load_scenario(scenario_path)
        problem = UAVProblem(scenario)
        t0, c0 = time.perf_counter(), time.process_time()
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        if job.contender.islands > 1:
            arrays = _islands(job, scenario_path, problem)
        else:
            arrays = _solve(job, scenario, problem)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = time.process_time() - c0 + (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
        meta = {
            "format": FORMAT,
            "key": job.key,
            "fingerprint": digest,
            "contender": job.contender.label,
            "algorithm": job.contender.algorithm,
            "islands": job.contender.islands,
            "population": job.population,
            "generations": job.generations,
            "seed": job.seed,
            "evaluations": int(arrays["history"][-1, 1]),
            "wall_s": time.perf_counter() - t0,
            "cpu_s": cpu,
            "history_columns": history_columns(problem.objective_names),
        }
        _save(Path(path), meta, **arrays)
        return meta
    except KeyboardInterrupt:
        return None
    finally:
        signal.signal(signal.SIGINT, previous)


# -- many runs -----------------------------------------------------------------------------
class Interrupted(Exception):
    """Ctrl-C: the runs that finished are stored; ``timings`` has the parts that completed."""

    def __init__(self, timings: dict[str, dict[str, Any]]) -> None:
        super().__init__("interrupted")
        self.timings = timings


@dataclass
class Progress:
    """Runs done / total and the time left, on stderr (one line rewritten on a terminal)."""

    total: int
    total_evaluations: int
    quiet: bool = False
    done: int = 0
    done_evaluations: int = 0
    started: float = dataclasses.field(default_factory=time.perf_counter)
    shown: int = -1  # runs done when the last line was printed (not on a terminal)

    def line(self, part: str, running: int) -> str:
        elapsed = time.perf_counter() - self.started
        left = self.total_evaluations - self.done_evaluations
        eta = f"{_clock(left * elapsed / self.done_evaluations)}" if self.done_evaluations else "?"
        return (
            f"[{part}] runs {self.done}/{self.total} done, {running} running, "
            f"{_clock(elapsed)} elapsed, eta {eta}"
        )

    def show(self, part: str, running: int, final: bool = False) -> None:
        if self.quiet:
            return
        text = self.line(part, running)
        if sys.stderr.isatty():
            sys.stderr.write("\r" + text + "\x1b[K" + ("\n" if final else ""))
        elif self.done != self.shown or final:
            self.shown = self.done
            sys.stderr.write(text + "\n")
        sys.stderr.flush()


def _clock(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    return f"{m}m{s:02d}s"


def pending_jobs(
    jobs: Sequence[Job], out: Path, scenario: Scenario
) -> tuple[list[tuple[Job, str]], int]:
    """The jobs without a valid stored result (with their fingerprints), and how many have one."""
    todo = []
    for job in jobs:
        digest = fingerprint(scenario, job)
        if load_run(run_path(out, job), digest, arrays=False) is None:
            todo.append((job, digest))
    return todo, len(jobs) - len(todo)


class Worker:
    """A spawned process that runs one job at a time, sent over its own pipe.

    (Not ``multiprocessing.Pool``: its ``terminate()`` can hang while an idle worker holds
    the task queue's lock, which is exactly the moment Ctrl-C may come.)"""

    def __init__(self) -> None:
        self.conn, child = mp_context().Pipe()
        self.process = mp_context().Process(target=_worker_loop, args=(child,), daemon=True)
        self.process.start()
        child.close()
        self.job: Job | None = None

    def submit(self, job: Job, args: tuple[Any, ...]) -> None:
        self.job = job
        self.conn.send(args)

    def result(self) -> tuple[str, Any]:
        """("ok", meta or None) or ("error", message); the job is cleared."""
        self.job = None
        try:
            return self.conn.recv()
        except (EOFError, OSError):
            return "error", f"the worker process died (exit code {self.process.exitcode})"

    def stop(self, now: bool) -> None:
        """Ask it to finish (or, ``now``, terminate it: the run in flight is not stored)."""
        if now or not self.process.is_alive():
            self.process.terminate()
        else:
            self.conn.send(None)
        self.process.join(10)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


def _worker_loop(conn: Any) -> None:
    """A worker's life: run the jobs it is sent until it is sent None."""
    _worker_init()
    while (task := conn.recv()) is not None:
        try:
            conn.send(("ok", run_job(*task)))
        except Exception as exc:  # reported by the parent; the worker goes on
            conn.send(("error", f"{type(exc).__name__}: {exc}"))


def run_jobs(
    parts: Sequence[tuple[str, list[tuple[Job, str]]]],
    out: Path,
    scenario_path: Path,
    jobs: int,
    progress: Progress,
    on_error: Callable[[Job, str], None],
) -> dict[str, dict[str, Any]]:
    """Run every part's pending jobs, part after part, on ``jobs`` worker processes; a job
    starts when a worker is idle and its processes fit in ``jobs`` beside the running ones.

    Returns per part: runs computed, jobs, wall seconds, summed run CPU and wall seconds,
    the 1-minute load average at its start and end and when it started. Raises
    :class:`Interrupted` on Ctrl-C, after the running runs have stopped."""
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")  # one core per run, inherited by the workers
    timings: dict[str, dict[str, Any]] = {}
    workers: list[Worker] = []
    try:
        workers = [Worker() for _ in range(jobs)]
        for part, todo in parts:
            if not todo:
                continue
            t0 = time.perf_counter()
            stats: dict[str, Any] = {
                "runs": 0,
                "jobs": jobs,
                "wall_s": 0.0,
                "run_cpu_s": 0.0,
                "run_wall_s": 0.0,
                "load_start": os.getloadavg()[0],
                "when": time.strftime("%Y-%m-%d %H:%M:%S"),
            }
            queue = list(todo)
            while queue or any(w.job for w in workers):
                busy = sum(min(w.job.processes, jobs) for w in workers if w.job)
                for w in workers:
                    if (
                        w.job is None
                        and queue
                        and (not busy or busy + min(queue[0][0].processes, jobs) <= jobs)
                    ):
                        job, digest = queue.pop(0)
                        w.submit(job, (job, str(scenario_path), str(run_path(out, job)), digest))
                        busy += min(job.processes, jobs)
                running = [w for w in workers if w.job]
                progress.show(part, len(running))
                ready = wait([w.conn for w in running], timeout=1.0)
                for i, w in enumerate(workers):
                    if w.job is None or w.conn not in ready:
                        continue
                    job = w.job
                    status, value = w.result()
                    progress.done += 1
                    progress.done_evaluations += job.evaluations
                    if status == "error":  # a failed run is reported, the others go on
                        on_error(job, value)
                        if not w.process.is_alive():
                            w.stop(now=True)
                            workers[i] = Worker()
                        continue
                    if value is None:  # the worker saw Ctrl-C
                        raise KeyboardInterrupt
                    stats["runs"] += 1
                    stats["run_cpu_s"] += value["cpu_s"]
                    stats["run_wall_s"] += value["wall_s"]
            stats["wall_s"] = time.perf_counter() - t0
            stats["load_end"] = os.getloadavg()[0]
            timings[part] = stats
            progress.show(part, 0, final=True)
    except KeyboardInterrupt:
        for w in workers:
            w.stop(now=True)
        raise Interrupted(timings) from None
    for w in workers:
        w.stop(now=False)
    return timings
