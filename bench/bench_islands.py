"""Benchmark: the island model on this machine -- throughput scaling, the bus's share of an
island's time, migration latency, quality at equal evaluations and memory.

Five measurements, one subcommand each (``all`` runs them in turn with their defaults):

* ``throughput``: evaluations per second of ``archipel run --islands 1`` and ``--islands 2``
  (N per island), from the run folder: the evaluations made after the coordinator's start
  (``events.json`` "started with N islands") over the time from that start to the last
  island's last statistics (``islands/<id>/history.json`` ``time_s``, the coordinator's
  receive clock). Process start-up, generation 0 and the writing of the folder are outside.
  Also the CPU the islands and the coordinator used in that window (``/proc/<pid>/stat``,
  sampled every 0.1 s), the cores other work took meanwhile, and an estimate of the scaling
  on an idle machine from those CPU costs.
* ``bus``: an instrumented :class:`island.process.Island` in this process, next to an
  ``archipel coordinator --islands 2`` and an ``archipel island`` subprocess, at the default
  migration (every 10 generations, 5 migrants, ring), front (10) and checkpoint (50) rates
  and a stats message every generation. Timers (wall and this thread's CPU) wrap the bus
  calls (``BusWriter.put`` per kind: encode + publish; ``Island.poll``: drain + decode of
  every inbox; ``immigrant_population``: the migrant rows' checks) and the computations
  around them; the window runs from the first generation after the start to the end of the
  loop. Shares of wall time, of the main thread's CPU and of the process's CPU (zenoh's
  threads included); the codec's cost per message kind. Cross-check: ``island.solve.solve``
  with the same configuration in this process right after, per generation in wall and CPU
  time (this process runs on core 0, the others on the remaining cores; ``--no-pin``).
* ``latency``: two spawned processes with their own zenoh sessions on loopback; one
  publishes migrant batches (5 emigrants of the paper scenario, 294 variables) with
  :class:`BusWriter`, the other receives them with an :class:`Inbox`. Latency = arrival in
  the receiver's subscriber callback minus the envelope's sender clock ``t`` (stamped at
  encode; one machine, one clock); ``drained`` = when the receiver's main thread decoded
  it. Receiver ``idle`` (drains every ms) or ``busy`` (evolves the paper scenario, N = 100,
  and drains between generations, as an island does).
* ``quality``: ``archipel run`` with 1 x 100, 2 x 50 and 4 x 25 islands x population (equal
  evaluations per generation; ``KxN:A,B`` gives the islands algorithms A, B, A, ...), G
  generations, several seeds (interleaved): the merged archive's final hypervolume (median,
  min, max, IQR) and the time from the start to the first archive sample at or above targets
  (default: 1.0 and 0.9 times the median final HV of 1 x 100). On a UAV scenario also the
  best zero-threat feasible distance over the recorded island fronts and the merged front,
  its ratio to the best known plan, and the generation and time it first came within 5% and
  2% of it; Wilcoxon signed-rank tests of each configuration against the first (paired by
  seed); ``--plot`` draws them.
* ``memory``: ``archipel run`` with 16 islands (small population), sampling
  ``/proc/<pid>/status`` (VmHWM, VmRSS) and ``smaps_rollup`` (Pss) of the coordinator (the
  ``archipel run`` process) and of each of its children while it runs; then a longer run
  whose coordinator RSS is sampled over time (growth per minute and per island-generation).

Every process started here runs in its own session and is killed (group SIGTERM, then
SIGKILL) and waited for in ``finally`` blocks.

Example: ``python bench/bench_islands.py all --json results/bench/islands.json``;
quick check: ``python bench/bench_islands.py all --quick``.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core per process (inherited by the children)

import argparse  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import resource  # noqa: E402
import shlex  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from collections import defaultdict, deque  # noqa: E402
from collections.abc import Callable, Iterator, Sequence  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from _common import (  # noqa: E402
    PAPER,
    Machine,
    Summary,
    cpu_times,
    rotated,
    table,
    write_json,
)
from _plan_distance import DistanceTrace, distance_trace  # noqa: E402
from _procs import (  # noqa: E402
    CLK_TCK,
    Child,
    archipel,
    children_of,
    proc_cpu_s,
    proc_kib,
    wait_listening,
)
from _samples import emigrant_arrays  # noqa: E402

from archipel.experiment.best_known import best_known_distance  # noqa: E402
from archipel.experiment.stats import signed_rank  # noqa: E402
from archipel.shared.problems.uav import UAVProblem  # noqa: E402
from archipel.shared.scenario import load_scenario  # noqa: E402

MIB = 1024.0  # kB per MiB (/proc reports kB)


# -- statistics -------------------------------------------------------------------------------
def spread(values: Sequence[float]) -> dict[str, float | int]:
    """Median, min, max, first and third quartile (NaNs left out)."""
    v = np.array([x for x in values if not math.isnan(x)], dtype=np.float64)
    if v.size == 0:
        return {**dict.fromkeys(("median", "min", "max", "q1", "q3", "iqr"), math.nan), "n": 0}
    q1, med, q3 = (float(x) for x in np.percentile(v, [25, 50, 75]))
    return {
        "median": med,
        "min": float(v.min()),
        "max": float(v.max()),
        "q1": q1,
        "q3": q3,
        "iqr": q3 - q1,
        "n": int(v.size),
    }


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (NaN for no values)."""
    return float(np.percentile(values, q)) if len(values) else math.nan


# -- run folders ------------------------------------------------------------------------------
@dataclass
class RunFolder:
    """What an ``archipel run`` left in its folder, and the figures derived from it.
    Times are the coordinator's seconds since its start (``time_s``)."""

    out: Path
    wall_s: float  # of the whole command, start-up and folder writing included
    summary: dict[str, Any]
    events: list[dict[str, Any]]
    islands: dict[str, list[dict[str, Any]]]
    merged: list[dict[str, Any]]
    archive: list[dict[str, Any]]
    tree_cpu_s: float = math.nan  # CPU of the command and its islands (user + system)
    others_cores: float = math.nan  # cores busy with other work meanwhile, on average

    @classmethod
    def read(cls, out: Path, wall_s: float) -> RunFolder:
        def load(p: Path) -> Any:
            return json.loads(p.read_text())

        islands = {
            d.name: load(d / "history.json")
            for d in sorted((out / "islands").iterdir())
            if (d / "history.json").exists()
        }
        return cls(
            out,
            wall_s,
            load(out / "summary.json"),
            load(out / "events.json"),
            islands,
            load(out / "history.json"),
            load(out / "archive.json"),
        )

    @property
    def costs_path(self) -> Path:
        """Beside the folder: the command's wall and CPU time, which the folder lacks."""
        return self.out.with_name(self.out.name + ".costs.json")

    def save_costs(self) -> None:
        keys = ("wall_s", "tree_cpu_s", "others_cores")
        self.costs_path.write_text(json.dumps({k: getattr(self, k) for k in keys}) + "\n")

    def load_costs(self) -> RunFolder:
        """The wall and CPU time a run of an earlier invocation saved (NaN if none)."""
        if self.costs_path.exists():
            for k, v in json.loads(self.costs_path.read_text()).items():
                setattr(self, k, float(v))
        return self

    @property
    def start_s(self) -> float:
        """When the coordinator started the run (the islands were paused until then)."""
        for e in self.events:
            if e["event"] == "note" and str(e["reason"]).startswith("started"):
                return float(e["time_s"])
        return max(float(e["time_s"]) for e in self.events if e["event"] == "joined")

    @property
    def stop_s(self) -> float:
        """When the coordinator decided to stop (then it waits for final fronts)."""
        for e in self.events:
            if e["event"] == "terminated":
                return float(e["time_s"])
        return self.end_s

    @property
    def end_s(self) -> float:
        """The last island's last statistics."""
        return max(rows[-1]["time_s"] for rows in self.islands.values())

    def evolved(self, rows: list[dict[str, Any]]) -> int:
        """Evaluations of one island after generation 0 (its last row minus its first)."""
        return int(rows[-1]["evaluations"] - rows[0]["evaluations"])

    @property
    def evolve_s(self) -> float:
        return self.end_s - self.start_s

    @property
    def evals_per_s(self) -> float:
        """All islands' evaluations after generation 0 over start -> last statistics."""
        return sum(self.evolved(r) for r in self.islands.values()) / self.evolve_s

    def island_rates(self) -> dict[str, float]:
        """Each island's evaluations per second over start -> its own last statistics."""
        return {
            i: self.evolved(r) / (r[-1]["time_s"] - self.start_s) for i, r in self.islands.items()
        }

    @property
    def hv(self) -> float:
        return float(self.summary["archive"]["hv"])

    def time_to_hv(self, target: float) -> float:
        """Seconds from the start to the first archive sample with hv >= target (NaN: never)."""
        for row in self.archive:
            if row["hv"] >= target:
                return max(0.0, row["time_s"] - self.start_s)
        return math.nan

    def gen_to_hv(self, target: float) -> float:
        """First merged-history generation whose archive hv >= target (NaN: never)."""
        for row in self.merged:
            if row["hv"] >= target:
                return float(row["gen"])
        return math.nan


def run_archipel(
    out: Path,
    args: Sequence[str],
    timeout: float,
    sample: Callable[[Child], None] | None = None,
    every: float = 0.5,
) -> RunFolder:
    """``archipel run ARGS --out OUT --quiet`` to completion (``sample(child)`` every
    ``every`` seconds meanwhile); the folder it wrote."""
    if out.exists():
        shutil.rmtree(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    ru0, cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN), cpu_times()
    child = Child(archipel("run", *args, "--out", str(out), "--quiet"), out.with_suffix(".log"))
    try:
        deadline = time.monotonic() + timeout
        while child.poll() is None:
            if time.monotonic() > deadline:
                raise TimeoutError(f"archipel run {' '.join(args)}: > {timeout:g} s")
            if sample is not None:
                sample(child)
            time.sleep(every)
        wall = time.perf_counter() - child.t0
        if child.poll() != 0:
            raise RuntimeError(f"archipel run exited with {child.poll()}:\n{child.tail()}")
    finally:
        child.close()
    folder = RunFolder.read(out, wall)
    ru1, cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN), cpu_times()
    folder.tree_cpu_s = ru1.ru_utime + ru1.ru_stime - ru0.ru_utime - ru0.ru_stime
    if cpu0 is not None and cpu1 is not None:  # user nice system idle iowait irq softirq
        d = [b - a for a, b in zip(cpu0, cpu1, strict=False)]
        busy = (sum(d[:8]) - d[3] - d[4]) / CLK_TCK
        folder.others_cores = max(0.0, busy - folder.tree_cpu_s) / wall
    folder.save_costs()
    return folder


def flags(**options: Any) -> list[str]:
    """``--name value`` pairs for a command line (``long_name`` -> ``--long-name``)."""
    return [x for k, v in options.items() for x in (f"--{k.replace('_', '-')}", str(v))]


def scenario_args(scenario: str) -> list[str]:
    """A scenario file, or ``dtlz2`` / ``dtlz2:M`` for a built-in problem."""
    if scenario.startswith("dtlz"):
        name, _, m = scenario.partition(":")
        return ["--problem", name, "--objectives", m or "4"]
    return [scenario]


# -- 1. throughput ----------------------------------------------------------------------------
def measure_throughput(a: argparse.Namespace, work: Path) -> dict[str, Any]:
    """Evaluations per second of 1 and 2 islands (N each), interleaved repeats."""
    runs: list[dict[str, Any]] = []
    for r in range(a.repeats):
        for k in rotated(a.islands, r):
            out = work / f"throughput-i{k}-r{r}"
            opts = flags(islands=k, population=a.population, generations=a.generations)
            args = [*scenario_args(a.scenario), *opts, "--seed", str(a.seed + r)]
            ps = ProcSampler()
            f = run_archipel(out, args, a.timeout, ps, every=0.1)
            rates = f.island_rates()
            t0, t1 = ps.window(f)
            island_cpu, coord_cpu = (
                ps.cpu_between("island", t0, t1),
                ps.cpu_between("coordinator", t0, t1),
            )
            evolved = sum(f.evolved(r) for r in f.islands.values())
            row = {
                "islands": k,
                "repeat": r,
                "evals_per_s": f.evals_per_s,
                "island_evals_per_s": rates,
                "evolve_s": f.evolve_s,
                "start_s": f.start_s,
                "wall_s": f.wall_s,
                "evaluations": f.summary["evaluations"],
                "ms_per_gen": {i: 1000 * a.population / v for i, v in rates.items()},
                "tree_cpu_s": f.tree_cpu_s,
                "others_cores": f.others_cores,
                "island_cpu_us_per_eval": 1e6 * island_cpu / evolved,
                "island_cores": island_cpu / (t1 - t0),
                "coordinator_cores": coord_cpu / (t1 - t0),
            }
            runs.append(row)
            print(
                f"  {k} island(s), repeat {r}: {row['evals_per_s']:.0f} evals/s over "
                f"{row['evolve_s']:.2f} s (wall {f.wall_s:.1f} s)",
                flush=True,
            )
    summary: dict[str, Any] = {}
    for k in a.islands:
        rs = [x for x in runs if x["islands"] == k]
        summary[str(k)] = {
            "evals_per_s": Summary.of(x["evals_per_s"] for x in rs).as_dict(),
            "island_evals_per_s": Summary.of(
                v for x in rs for v in x["island_evals_per_s"].values()
            ).as_dict(),
            "evolve_s": Summary.of(x["evolve_s"] for x in rs).as_dict(),
            "wall_s": Summary.of(x["wall_s"] for x in rs).as_dict(),
            "others_cores": Summary.of(x["others_cores"] for x in rs).as_dict(),
            "island_cpu_us_per_eval": Summary.of(x["island_cpu_us_per_eval"] for x in rs).as_dict(),
            "island_cores": Summary.of(x["island_cores"] for x in rs).as_dict(),
            "coordinator_cores": Summary.of(x["coordinator_cores"] for x in rs).as_dict(),
        }
    res: dict[str, Any] = {"settings": vars_of(a), "runs": runs, "summary": summary}
    lo, hi = str(min(a.islands)), str(max(a.islands))
    if lo != hi:
        s_lo, s_hi = summary[lo]["evals_per_s"], summary[hi]["evals_per_s"]
        res["ratio_median"] = s_hi["median"] / s_lo["median"]
        res["ratio_best"] = s_hi["max"] / s_lo["max"]
        # from CPU costs, for an idle machine with len(affinity) cores: k islands get
        # min(k, cores - the coordinator's cores) cores, each evaluation costs what it cost
        cores = len(os.sched_getaffinity(0))

        def estimate(k: str) -> float:
            c = summary[k]
            free = min(float(k), cores - c["coordinator_cores"]["median"])
            return free * 1e6 / c["island_cpu_us_per_eval"]["median"]

        res["cpu_estimate_evals_per_s"] = {k: estimate(k) for k in (lo, hi)}
        res["ratio_cpu_estimate"] = estimate(hi) / estimate(lo)
    return res


def print_throughput(res: dict[str, Any]) -> None:
    rows = []
    for k, s in res["summary"].items():
        e, i = s["evals_per_s"], s["island_evals_per_s"]
        rows.append([k, e["median"], e["min"], e["max"], i["median"]])
        cols = ("evolve_s", "wall_s", "others_cores", "island_cpu_us_per_eval", "island_cores")
        rows[-1] += [s[c]["median"] for c in (*cols, "coordinator_cores")]
    head = ["islands", "evals/s med", "min", "max", "per island med", "evolve s", "wall s"]
    head += ["other work cores", "island CPU us/eval", "island cores", "coord cores"]
    print(table(head, rows, 2))
    if "ratio_median" in res:
        print(
            f"scaling: {res['ratio_median']:.2f}x from medians, {res['ratio_best']:.2f}x from "
            "the best repeats (target >= 1.8x)"
        )
        est = res["cpu_estimate_evals_per_s"]
        print(
            "estimate from CPU costs on an idle machine (k islands get min(k, cores - "
            "coordinator cores) cores): "
            + ", ".join(f"{k}: {v:.0f} evals/s" for k, v in est.items())
            + f", ratio {res['ratio_cpu_estimate']:.2f}x"
        )


# -- 2. bus share -----------------------------------------------------------------------------
@dataclass
class Acc:
    """Accumulated wall and thread-CPU seconds and call count of one timed region."""

    wall: float = 0.0
    cpu: float = 0.0
    calls: int = 0


@dataclass
class BusTimers:
    """The timers of an instrumented island (see :func:`timed_island_class`)."""

    acc: dict[str, Acc] = field(default_factory=lambda: defaultdict(Acc))
    running: bool = False
    gen0: int = -1
    gen1: int = -1
    t0: tuple[float, float, float] = (0.0, 0.0, 0.0)  # wall, process CPU, thread CPU
    t1: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bodies: dict[str, Any] = field(default_factory=dict)  # the last body sent, per kind

    @staticmethod
    def now() -> tuple[float, float, float]:
        return time.perf_counter(), time.process_time(), time.thread_time()

    @contextlib.contextmanager
    def timed(self, name: str) -> Iterator[None]:
        w, c = time.perf_counter(), time.thread_time()
        try:
            yield
        finally:
            if self.running:
                a = self.acc[name]
                a.wall += time.perf_counter() - w
                a.cpu += time.thread_time() - c
                a.calls += 1

    def wrap(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed_fn(*args: Any, **kw: Any) -> Any:
            with self.timed(name):
                return fn(*args, **kw)

        return timed_fn


def timed_island_class() -> type:
    """An :class:`island.process.Island` subclass whose bus calls and computations are timed
    into ``self.timers`` from its first generation after the start to the end of its loop."""
    from archipel.island.process import Island

    class TimedIsland(Island):
        def __init__(self, *args: Any, **kw: Any) -> None:
            super().__init__(*args, **kw)
            self.timers = BusTimers()

        def setup(self) -> Any:
            state = super().setup()
            t = self.timers
            assert self.writer is not None
            put = self.writer.put

            def timed_put(key: str, kind: str, body: Any) -> int:
                t.bodies[kind] = body
                with t.timed(f"put {kind}"):
                    return put(key, kind, body)

            self.writer.put = timed_put  # type: ignore[method-assign]
            self.algo.step = t.wrap("step", self.algo.step)  # type: ignore[method-assign]
            return state

        def poll(self) -> None:
            with self.timers.timed("poll"):
                super().poll()

        def publish_stats(self, *args: Any) -> None:
            with self.timers.timed("publish_stats"):
                super().publish_stats(*args)

        def publish_front(self, state: Any) -> None:
            with self.timers.timed("publish_front"):
                super().publish_front(state)

        def publish_checkpoint(self, state: Any, reason: str) -> None:
            with self.timers.timed("publish_checkpoint"):
                super().publish_checkpoint(state, reason)

        def emigrate(self, state: Any) -> None:
            with self.timers.timed("emigrate"):
                super().emigrate(state)

        def generation(self, state: Any) -> Any:
            t = self.timers
            if not t.running:
                t.running, t.gen0, t.t0 = True, state.gen, t.now()
            with t.timed("generation"):
                return super().generation(state)

        def evolve(self, state: Any) -> Any:
            state = super().evolve(state)
            t = self.timers
            if t.running:
                t.t1, t.gen1, t.running = t.now(), state.gen, False
            return state

    return TimedIsland


@contextlib.contextmanager
def patched_island_functions(timers: BusTimers) -> Iterator[None]:
    """Time the module-level helpers island.step calls (restored on exit)."""
    import archipel.island.step as ip

    names = ("generation_stats", "select_emigrants", "immigrant_population", "front_mask")
    saved = {n: getattr(ip, n) for n in names}
    try:
        for n, fn in saved.items():
            setattr(ip, n, timers.wrap(n, fn))
        yield
    finally:
        for n, fn in saved.items():
            setattr(ip, n, fn)


def bus_once(a: argparse.Namespace, work: Path, r: int) -> dict[str, Any]:
    """One instrumented island next to a coordinator and a second island process."""
    from archipel.shared.bus.session import free_tcp_port, local_endpoint

    seed = a.seed + r
    port = free_tcp_port()
    endpoint, run = local_endpoint(port), f"bench-bus-{os.getpid()}-{r}"
    ncpu = len(os.sched_getaffinity(0))
    pin = a.pin and ncpu >= 2
    others = set(sorted(os.sched_getaffinity(0))[1:]) if pin else None
    saved_affinity = os.sched_getaffinity(0)
    coord = other = None
    TimedIsland = timed_island_class()
    try:
        if pin:
            os.sched_setaffinity(0, {min(saved_affinity)})
        coord = Child(
            archipel(
                "coordinator",
                *scenario_args(a.scenario),
                *flags(islands=2, listen=endpoint, run=run, population=a.population),
                *flags(generations=a.generations, seed=seed, out=work / f"bus-r{r}"),
                "--quiet",
            ),
            work / f"bus-coordinator-r{r}.log",
            others,
        )
        wait_listening(port, proc=coord)
        other = Child(
            archipel("island", "--connect", endpoint, "--run", run, "--timeout", "30"),
            work / f"bus-island-r{r}.log",
            others,
        )
        island = TimedIsland(endpoint, run, join_timeout=30.0)
        watchdog = threading.Timer(a.timeout, island.stop_event.set)
        watchdog.start()
        try:
            with patched_island_functions(island.timers):
                result = island.run()
        finally:
            watchdog.cancel()
        coord.wait(60.0)
        # the cross-check: solve with the same configuration, same core, right after (it
        # starts from island 0's stream, whichever id the instrumented island got)
        from archipel.island.solve import solve

        built = island.config.build()
        marks: dict[int, tuple[float, float]] = {}
        res = solve(
            built.algorithm,
            a.generations,
            seed,
            progress=lambda s, el: marks.__setitem__(s.gen, (el, time.thread_time())),
        )
        codec_costs = message_costs(island.timers.bodies, island.limits)
    finally:
        if pin:
            os.sched_setaffinity(0, saved_affinity)
        for c in (other, coord):
            if c is not None:
                c.close()
    t = island.timers
    if t.gen1 <= t.gen0:
        raise RuntimeError(f"the instrumented island did not evolve ({result})")
    gens = t.gen1 - t.gen0
    wall = t.t1[0] - t.t0[0]
    proc_cpu, main_cpu = t.t1[1] - t.t0[1], t.t1[2] - t.t0[2]
    acc = {k: {"wall": v.wall, "cpu": v.cpu, "calls": v.calls} for k, v in t.acc.items()}

    def w(name: str) -> float:
        return acc.get(name, {}).get("wall", 0.0)

    def c(name: str) -> float:
        return acc.get(name, {}).get("cpu", 0.0)

    puts = [k for k in acc if k.startswith("put ")]
    bus_wall = w("poll") + sum(w(k) for k in puts) + w("immigrant_population")
    bus_cpu = c("poll") + sum(c(k) for k in puts) + c("immigrant_population")
    g1, g2 = min(marks), max(marks)
    solve_ms = 1000 * (marks[g2][0] - marks[g1][0]) / max(1, g2 - g1)
    solve_cpu_ms = 1000 * (marks[g2][1] - marks[g1][1]) / max(1, g2 - g1)
    return {
        "repeat": r,
        "island": result.island,
        "pinned": pin,
        "generations": gens,
        "window_s": wall,
        "ms_per_gen": 1000 * wall / gens,
        "step_ms_per_gen": 1000 * w("step") / gens,
        "timers": acc,
        "bus_share_wall": bus_wall / wall,
        "bus_share_cpu_main": bus_cpu / main_cpu if main_cpu else math.nan,
        "other_threads_cpu_share": (proc_cpu - main_cpu) / proc_cpu if proc_cpu else math.nan,
        "bus_share_cpu_with_threads": (bus_cpu + proc_cpu - main_cpu) / proc_cpu
        if proc_cpu
        else math.nan,
        "not_in_solve_share": 1 - (w("step") + w("generation_stats")) / wall,
        "process_cpu_s": proc_cpu,
        "main_thread_cpu_s": main_cpu,
        "solve_ms_per_gen": solve_ms,
        "solve_wall_s": res.wall_time,
        "overhead_vs_solve": 1000 * wall / gens / solve_ms - 1 if solve_ms else math.nan,
        "island_cpu_ms_per_gen": 1000 * proc_cpu / gens,
        "solve_cpu_ms_per_gen": solve_cpu_ms,
        "cpu_overhead_vs_solve": proc_cpu / gens * 1000 / solve_cpu_ms - 1
        if solve_cpu_ms
        else math.nan,
        "codec": codec_costs,
    }


def message_costs(bodies: dict[str, Any], limits: Any, reps: int = 200) -> dict[str, Any]:
    """Per message kind: payload bytes and the thread-CPU microseconds of ``codec.encode``
    with and without validation (validation decodes the payload again) and of ``decode``
    (median of 5 rounds of ``reps`` calls)."""
    from archipel.shared.bus import codec

    def cost(fn: Callable[[], Any]) -> float:
        rounds = []
        for _ in range(5):
            c = time.thread_time()
            for _ in range(reps):
                fn()
            rounds.append((time.thread_time() - c) / reps * 1e6)
        return float(np.median(rounds))

    out = {}
    for kind, body in bodies.items():
        payload = codec.encode(kind, "0", 1, body, limits=limits)
        out[kind] = {
            "bytes": len(payload),
            "encode_us": cost(lambda k=kind, b=body: codec.encode(k, "0", 1, b, limits=limits)),
            "encode_unvalidated_us": cost(
                lambda k=kind, b=body: codec.encode(k, "0", 1, b, validate=False)
            ),
            "decode_us": cost(lambda p=payload: codec.decode(p, limits=limits)),
        }
    return out


def measure_bus(a: argparse.Namespace, work: Path) -> dict[str, Any]:
    """Repeat :func:`bus_once`; medians over the repeats."""
    runs = []
    for r in range(a.repeats):
        row = bus_once(a, work, r)
        runs.append(row)
        print(
            f"  repeat {r}: island {row['island']}, {row['generations']} generations, "
            f"{row['ms_per_gen']:.2f} ms/gen, bus {100 * row['bus_share_wall']:.2f}% of wall, "
            f"solve {row['solve_ms_per_gen']:.2f} ms/gen",
            flush=True,
        )
    keys = (
        "ms_per_gen",
        "step_ms_per_gen",
        "bus_share_wall",
        "bus_share_cpu_main",
        "other_threads_cpu_share",
        "bus_share_cpu_with_threads",
        "not_in_solve_share",
        "solve_ms_per_gen",
        "overhead_vs_solve",
        "island_cpu_ms_per_gen",
        "solve_cpu_ms_per_gen",
        "cpu_overhead_vs_solve",
    )
    summary = {k: Summary.of(x[k] for x in runs).as_dict() for k in keys}
    names = sorted({k for x in runs for k in x["timers"]})
    per_gen = {
        n: {
            "ms_per_gen": Summary.of(
                1000 * x["timers"].get(n, {}).get("wall", 0.0) / x["generations"] for x in runs
            ).as_dict(),
            "share": Summary.of(
                x["timers"].get(n, {}).get("wall", 0.0) / x["window_s"] for x in runs
            ).as_dict(),
            "calls_per_gen": Summary.of(
                x["timers"].get(n, {}).get("calls", 0) / x["generations"] for x in runs
            ).as_dict(),
        }
        for n in names
    }
    return {"settings": vars_of(a), "runs": runs, "summary": summary, "regions": per_gen}


BUS_REGIONS = {
    "generation": "whole generation (step + publish + emigrate)",
    "step": "algo.step: the evolution itself",
    "poll": "bus: drain + decode all inboxes",
    "put stats": "bus: encode + publish stats",
    "put front": "bus: encode + publish front",
    "put migrants": "bus: encode + publish migrants",
    "put checkpoint": "bus: encode + publish checkpoint",
    "immigrant_population": "bus: migrant rows checked into a Population",
    "publish_stats": "publish_stats (put)",
    "generation_stats": "generation_stats (in step; solve does it too)",
    "publish_front": "publish_front (front_mask + put)",
    "front_mask": "  front_mask",
    "emigrate": "emigrate (select_emigrants + put)",
    "select_emigrants": "  select_emigrants",
    "publish_checkpoint": "publish_checkpoint (state_to_body + put)",
}


def print_bus(res: dict[str, Any]) -> None:
    rows = []
    for n, text in BUS_REGIONS.items():
        if n in res["regions"]:
            g = res["regions"][n]
            rows.append(
                [
                    text,
                    g["ms_per_gen"]["median"],
                    100 * g["share"]["median"],
                    g["calls_per_gen"]["median"],
                ]
            )
    print(table(["region (medians over repeats)", "ms/gen", "% of window", "calls/gen"], rows))
    s = res["summary"]

    def pct(k: str) -> str:
        v = s[k]
        return f"{100 * v['median']:.2f}% (min {100 * v['min']:.2f}, max {100 * v['max']:.2f})"

    codec_rows = []
    for kind in ("stats", "front", "migrants", "checkpoint"):
        costs = [x["codec"][kind] for x in res["runs"] if kind in x.get("codec", {})]
        if costs:
            codec_rows.append([kind, int(np.median([c["bytes"] for c in costs]))])
            for k in ("encode_us", "encode_unvalidated_us", "decode_us"):
                codec_rows[-1].append(float(np.median([c[k] for c in costs])))
    if codec_rows:
        head = ["message (thread CPU)", "bytes", "encode us", "unvalidated us", "decode us"]
        print(table(head, codec_rows, 1))
    print(f"bus share of the island's wall time: {pct('bus_share_wall')} (target < 5%)")
    print(f"bus share of the main thread's CPU: {pct('bus_share_cpu_main')}")
    print(f"CPU of zenoh's (and other) threads / process CPU: {pct('other_threads_cpu_share')}")
    print(f"bus share of process CPU, zenoh threads included: {pct('bus_share_cpu_with_threads')}")
    print(
        f"share of the loop that solve does not do (1 - step - stats): {pct('not_in_solve_share')}"
    )
    print(
        f"cross-check, wall: island {s['ms_per_gen']['median']:.2f} ms/gen in the run vs solve "
        f"{s['solve_ms_per_gen']['median']:.2f} ms/gen right after on the same core: "
        f"{100 * s['overhead_vs_solve']['median']:+.1f}%"
    )
    print(
        f"cross-check, CPU: island process {s['island_cpu_ms_per_gen']['median']:.2f} ms/gen "
        f"(all threads) vs solve {s['solve_cpu_ms_per_gen']['median']:.2f} ms/gen: "
        f"{100 * s['cpu_overhead_vs_solve']['median']:+.1f}% (min "
        f"{100 * s['cpu_overhead_vs_solve']['min']:+.1f}, max "
        f"{100 * s['cpu_overhead_vs_solve']['max']:+.1f}; immigrants change the population, "
        "so this is bus + coordination + a different trajectory)"
    )


# -- 3. migration latency ---------------------------------------------------------------------
def _latency_receiver(
    endpoint: str,
    run: str,
    dims: tuple[int, int, int],
    mode: str,
    scenario: str,
    expected: int,
    ready: Any,
    results: Any,
    timeout: float,
) -> None:
    """Spawned: subscribe to migrants for island 1, record (t, arrival, drained, batch)."""
    from archipel.shared.bus import keys as bus_keys
    from archipel.shared.bus.schema import Limits
    from archipel.shared.bus.session import Inbox, close_session, make_config, open_session

    session = open_session(make_config("peer", listen=[endpoint]))
    try:
        n_var, n_obj, n_con = dims
        inbox = Inbox(
            "bench receiver",
            expect="migrants",
            limits=Limits(n_var=n_var, n_obj=n_obj, n_con=n_con),
        )
        arrivals: deque[int] = deque()

        def callback(sample: Any) -> None:
            arrivals.append(time.time_ns())  # before the inbox queues it: same order
            inbox.callback(sample)

        sub = session.declare_subscriber(bus_keys.migrants_to(run, "1"), callback)
        step = None
        if mode == "busy":
            from archipel.island.identity import island_rng
            from archipel.shared.moea.registry import make_algorithm
            from archipel.shared.problems.uav import UAVProblem
            from archipel.shared.scenario import load_scenario

            sc = load_scenario(scenario)
            algo = make_algorithm("dsnsga3", UAVProblem(sc), sc.algorithm, 100)
            state = algo.init(island_rng(1))
            for _ in range(20):  # a realistic population
                state = algo.step(state)

            def step() -> None:
                nonlocal state
                state = algo.step(state)

        ready.put("ready")
        records: list[tuple[int, int, int, int, float]] = []
        gen_s: list[float] = []
        deadline = time.monotonic() + timeout
        while len(records) < expected and time.monotonic() < deadline:
            if step is not None:
                t = time.perf_counter()
                step()
                gen_s.append(time.perf_counter() - t)
            else:
                time.sleep(0.001)
            t0 = time.perf_counter()
            msgs = inbox.drain()
            drained = time.time_ns()
            dt = (time.perf_counter() - t0) / max(1, len(msgs))
            for m in msgs:
                records.append((m.t, arrivals.popleft(), drained, int(m.body["batch"]), dt))
        sub.undeclare()
        results.put({"records": records, "dropped": dict(inbox.dropped), "gen_s": gen_s})
    finally:
        close_session(session)


def _latency_sender(
    endpoint: str,
    run: str,
    dims: tuple[int, int, int],
    arrays: dict[str, np.ndarray],
    count: int,
    period: float,
    done: Any,
) -> None:
    """Spawned: publish ``count`` migrant batches, one every ``period`` seconds."""
    from archipel.shared.bus import keys as bus_keys
    from archipel.shared.bus.schema import Limits
    from archipel.shared.bus.session import BusWriter, close_session, make_config, open_session

    session = open_session(make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[endpoint]))
    try:
        n_var, n_obj, n_con = dims
        writer = BusWriter(session, "0", limits=Limits(n_var=n_var, n_obj=n_obj, n_con=n_con))
        key = bus_keys.migrants(run, "0", "1")
        if not writer.wait_matching(key, 20.0):
            done.put("no subscriber")
            return
        time.sleep(0.2)
        nxt = time.perf_counter()
        for b in range(count):
            writer.put(key, "migrants", {"src": "0", "dst": "1", "batch": b, "gen": b, **arrays})
            nxt += period
            time.sleep(max(0.0, nxt - time.perf_counter()))
        time.sleep(0.5)  # let the last ones go out before the session closes
        writer.close()
        done.put("done")
    finally:
        close_session(session)


def latency_once(
    a: argparse.Namespace, mode: str, arrays: dict[str, np.ndarray], dims: tuple[int, ...]
) -> dict[str, Any]:
    """One sender and one receiver process; latencies of the batches after the warm-up."""
    from archipel.shared.bus.session import free_tcp_port, local_endpoint, mp_context

    ctx = mp_context()
    endpoint, run = local_endpoint(free_tcp_port()), f"bench-latency-{os.getpid()}-{mode}"
    total = a.warmup + a.batches
    ready, results, done = ctx.Queue(), ctx.Queue(), ctx.Queue()
    budget = 60.0 + total * a.period * 2
    recv = ctx.Process(
        target=_latency_receiver,
        args=(endpoint, run, dims, mode, a.scenario, total, ready, results, budget),
    )
    send = None
    try:
        recv.start()
        ready.get(timeout=120)
        send = ctx.Process(
            target=_latency_sender, args=(endpoint, run, dims, arrays, total, a.period, done)
        )
        send.start()
        out = results.get(timeout=budget + 30)
        status = done.get(timeout=30)
    finally:
        for p in (send, recv):
            if p is None:
                continue
            p.join(5.0)
            if p.is_alive():
                p.terminate()
                p.join(5.0)
            if p.is_alive():
                p.kill()
                p.join(5.0)
    recs = [r for r in out["records"] if r[3] >= a.warmup]
    arrive_ms = [(r[1] - r[0]) / 1e6 for r in recs]
    drained_ms = [(r[2] - r[0]) / 1e6 for r in recs]
    decode_ms = [1000 * r[4] for r in recs]
    return {
        "mode": mode,
        "sender": status,
        "received": len(recs),
        "dropped": out["dropped"],
        "arrival_ms": arrive_ms,
        "drained_ms": drained_ms,
        "decode_ms_per_batch": decode_ms,
        "receiver_gen_ms": Summary.of(1000 * g for g in out["gen_s"]).as_dict(),
    }


def measure_latency(a: argparse.Namespace, work: Path) -> dict[str, Any]:
    """Migrant batch latency between two processes for each receiver mode."""
    from archipel.shared.bus import codec

    arrays, dims = emigrant_arrays(a.scenario, a.size)
    payload = codec.encode(
        "migrants", "0", 0, {"src": "0", "dst": "1", "batch": 0, "gen": 0, **arrays}
    )
    res: dict[str, Any] = {
        "settings": vars_of(a),
        "payload_bytes": len(payload),
        "batch_shape": {k: list(v.shape) for k, v in arrays.items()},
        "modes": {},
    }
    for mode in a.modes:
        r = latency_once(a, mode, arrays, dims)
        for k in ("arrival_ms", "drained_ms", "decode_ms_per_batch"):
            v = r[k]
            r[k + "_stats"] = {
                "median": percentile(v, 50),
                "p95": percentile(v, 95),
                "min": min(v) if v else math.nan,
                "max": max(v) if v else math.nan,
            }
        res["modes"][mode] = r
        print(
            f"  {mode}: {r['received']} batches, arrival median "
            f"{r['arrival_ms_stats']['median']:.3f} ms",
            flush=True,
        )
    return res


def print_latency(res: dict[str, Any]) -> None:
    rows = []
    for mode, r in res["modes"].items():
        a, d, c = r["arrival_ms_stats"], r["drained_ms_stats"], r["decode_ms_per_batch_stats"]
        rows.append(
            [
                mode,
                r["received"],
                a["median"],
                a["p95"],
                a["max"],
                d["median"],
                d["p95"],
                c["median"],
                r["receiver_gen_ms"]["median"],
            ]
        )
    print(f"batch: {res['batch_shape']}, {res['payload_bytes']} bytes on the wire")
    print(
        table(
            [
                "receiver",
                "batches",
                "arrive med ms",
                "p95",
                "max",
                "drained med",
                "p95",
                "decode ms",
                "recv gen ms",
            ],
            rows,
        )
    )


# -- 4. quality at equal evaluations ----------------------------------------------------------
@dataclass(frozen=True)
class Config:
    """A quality configuration: ``KxN`` islands x population, ``:A,B`` island algorithms."""

    label: str
    islands: int
    population: int
    algorithms: str | None


def parse_config(text: str) -> Config:
    """``KxN`` or ``KxN:ALG[,ALG...]`` -> a :class:`Config`."""
    size, _, algs = text.partition(":")
    k, sep, n = size.lower().partition("x")
    if not sep or not k.isdigit() or not n.isdigit() or (_ and not algs):
        raise argparse.ArgumentTypeError(f"expected ISLANDSxPOPULATION[:ALG,...], got {text!r}")
    return Config(text, int(k), int(n), algs or None)


def uav_objectives(scenario: str) -> tuple[str, tuple[str, ...]] | None:
    """(name, objective names) of a UAV scenario file; None for a built-in problem."""
    if scenario.startswith("dtlz"):
        return None
    sc = load_scenario(scenario)
    return sc.name, UAVProblem(sc).objective_names


def finished(out: Path) -> bool:
    """A run folder that holds the summary of a run that was not interrupted."""
    p = out / "summary.json"
    return p.exists() and not json.loads(p.read_text()).get("interrupted", True)


def measure_quality(a: argparse.Namespace, work: Path) -> dict[str, Any]:
    """Final merged hypervolume, best zero-threat distance and time to targets, per
    configuration over the seeds."""
    configs = [parse_config(c) for c in a.configs]
    uav = uav_objectives(a.scenario)
    folders: dict[str, list[tuple[int, RunFolder]]] = defaultdict(list)
    traces: dict[str, list[DistanceTrace]] = defaultdict(list)
    for r, seed in enumerate(a.seeds):
        for c in rotated(configs, r):
            out = work / f"quality-{c.islands}x{c.population}-{c.algorithms or 'same'}-s{seed}"
            opts = flags(islands=c.islands, population=c.population, generations=a.generations)
            opts += ["--seed", str(seed), *shlex.split(a.run_args)]
            opts += ["--algorithm", c.algorithms] if c.algorithms else []
            if a.reuse and finished(out):
                f = RunFolder.read(out, math.nan).load_costs()
            else:
                f = run_archipel(out, [*scenario_args(a.scenario), *opts], a.timeout)
            folders[c.label].append((seed, f))
            line = f"  {c.label} seed {seed}: hv {f.hv:.4f}, evolve {f.evolve_s:.2f} s"
            if uav is not None:
                traces[c.label].append(distance_trace(out, uav[1], f.islands, f.start_s))
                line += f", best zero-threat distance {traces[c.label][-1].final:.2f}"
            print(f"{line}, {f.summary['evaluations']} evaluations", flush=True)
            if a.keep is None:  # a run folder holds a bus log of ~60 MB
                shutil.rmtree(out)
    res = {"settings": vars_of(a), **quality_figures(folders, a.target, a.target_fractions)}
    if uav is not None:
        res["distance"] = distance_figures(traces, uav[0], a.distance_fractions, a.generations)
        res["equal_cpu"] = equal_cpu_figures(folders, traces, a.generations, a.cpu_budget)
    res["wilcoxon"] = quality_tests(res, a.seeds)
    if a.plot:
        quality_plot(res, Path(a.plot))
    return res


def quality_figures(
    folders: dict[str, list[tuple[int, RunFolder]]],
    targets: list[float] | None,
    fractions: list[float],
) -> dict[str, Any]:
    """Hypervolume spread and time / generation to each target per configuration; without
    ``targets``, the given fractions of the first configuration's median final hv."""
    base = next(iter(folders))
    median = float(np.median([f.hv for _, f in folders[base]]))
    if targets:
        chosen = {f"{t:g}": float(t) for t in targets}
    else:
        chosen = {f"{q:g} x median hv of {base}": q * median for q in fractions}
    res: dict[str, Any] = {"targets": chosen, "configs": {}}
    for name, fs in folders.items():
        runs = [
            {
                "seed": s,
                "hv": f.hv,
                "evaluations": f.summary["evaluations"],
                "evolve_s": f.evolve_s,
                "wall_s": f.wall_s,
                "others_cores": f.others_cores,
                "archive_size": f.summary["archive"]["size"],
                "time_to_target_s": {t: f.time_to_hv(v) for t, v in chosen.items()},
                "gen_to_target": {t: f.gen_to_hv(v) for t, v in chosen.items()},
            }
            for s, f in fs
        ]
        per_target = {
            t: {
                "time_s": spread([x["time_to_target_s"][t] for x in runs]),
                "gen": spread([x["gen_to_target"][t] for x in runs]),
                "reached": sum(not math.isnan(x["time_to_target_s"][t]) for x in runs),
            }
            for t in chosen
        }
        res["configs"][name] = {
            "runs": runs,
            "hv": spread([x["hv"] for x in runs]),
            "to_target": per_target,
            "evolve_s": spread([x["evolve_s"] for x in runs]),
            "others_cores": spread([x["others_cores"] for x in runs]),
        }
    return res


def distance_figures(
    traces: dict[str, list[DistanceTrace]], scenario: str, fractions: list[float], gens: int
) -> dict[str, Any]:
    """Per configuration and run: the best zero-threat feasible distance, its ratio to the
    best known plan, the generation and time it first came within each fraction of that
    plan; and the median ratio over the generations (every 10)."""
    best = best_known_distance(scenario)
    targets = {f"{q:g}": (1.0 + q) * best for q in fractions}
    grid = np.arange(0, gens + 1, 10)
    res: dict[str, Any] = {"best_known": best, "targets": targets, "gens": grid.tolist()}
    res["configs"] = {}
    for name, ts in traces.items():
        runs = [
            {
                "distance": t.final,
                "ratio": t.final / best,
                "gen_to": {q: t.gen_to(v) for q, v in targets.items()},
                "time_to_s": {q: t.time_to(v) for q, v in targets.items()},
            }
            for t in ts
        ]
        curves = np.array([t.best_at(grid) for t in ts]) / best
        seen = np.isfinite(curves).any(axis=0)  # nanmedian of a NaN-only column warns
        median_curve = np.full(grid.shape, np.nan)
        median_curve[seen] = np.nanmedian(curves[:, seen], axis=0)
        res["configs"][name] = {
            "runs": runs,
            "distance": spread([x["distance"] for x in runs]),
            "ratio": spread([x["ratio"] for x in runs]),
            "to": {
                q: {
                    "reached": sum(not math.isnan(x["gen_to"][q]) for x in runs),
                    "gen": spread([x["gen_to"][q] for x in runs]),
                    "time_s": spread([x["time_to_s"][q] for x in runs]),
                }
                for q in targets
            },
            "median_ratio_curve": [None if math.isnan(v) else float(v) for v in median_curve],
        }
    return res


def equal_cpu_figures(
    folders: dict[str, list[tuple[int, RunFolder]]],
    traces: dict[str, list[DistanceTrace]],
    gens: int,
    budget: float | None = None,
) -> dict[str, Any]:
    """The best zero-threat distance each run had when its CPU time (command and islands)
    reached ``budget`` (default: the median CPU time of the first configuration's runs): at
    generation gens x
    budget / its CPU time, the CPU taken as spent evenly over the generations (a run that
    used less than the budget counts at its last generation: it was not run longer)."""
    base = next(iter(folders))
    if budget is None:
        budget = spread([f.tree_cpu_s for _, f in folders[base]])["median"]
    res: dict[str, Any] = {"budget_cpu_s": budget, "configs": {}}
    for name, fs in folders.items():
        runs = []
        for (seed, f), t in zip(fs, traces[name], strict=True):
            share = budget / f.tree_cpu_s  # NaN without a CPU time
            g = math.nan if math.isnan(share) else gens * min(1.0, share)
            if math.isnan(g):
                d = math.nan
            else:
                d = t.final if g >= gens else float(t.best_at(np.array([g]))[0])
            runs.append({"seed": seed, "cpu_s": f.tree_cpu_s, "gen": g, "distance": d})
        res["configs"][name] = {
            "runs": runs,
            "cpu_s": spread([x["cpu_s"] for x in runs]),
            "cpu_us_per_evaluation": spread(
                [1e6 * f.tree_cpu_s / f.summary["evaluations"] for _, f in fs]
            ),
            "gen": spread([x["gen"] for x in runs]),
            "distance": spread([x["distance"] for x in runs]),
        }
    return res


def paired_measures(res: dict[str, Any], name: str) -> dict[str, np.ndarray]:
    """The per-seed measures of one configuration the tests compare (never reached: +inf)."""
    runs = res["configs"][name]["runs"]
    out = {"hv": -np.array([x["hv"] for x in runs])}  # negated: every measure minimised
    if "distance" in res:
        druns = res["distance"]["configs"][name]["runs"]
        out["distance"] = np.array([x["distance"] for x in druns])
        for q in res["distance"]["targets"]:
            out[f"gen to {q}"] = np.array([x["gen_to"][q] for x in druns])
        cruns = res["equal_cpu"]["configs"][name]["runs"]
        out["distance at equal CPU"] = np.array([x["distance"] for x in cruns])
    # a target never reached counts as +inf; a missing figure (NaN) leaves its seed out
    return {
        k: np.where(np.isnan(v), np.inf, v) if k.startswith("gen") else v for k, v in out.items()
    }


def quality_tests(res: dict[str, Any], seeds: list[int]) -> dict[str, Any]:
    """Wilcoxon signed-rank tests of every configuration against the first, runs paired by
    seed: p (two-sided) and how many seeds each side won (lower distance / generations,
    higher hv)."""
    names = list(res["configs"])
    base = paired_measures(res, names[0])
    out: dict[str, Any] = {}
    for name in names[1:]:
        other = paired_measures(res, name)
        out[name] = {}
        for k, x in other.items():
            y = base[k]
            ok = ~(np.isnan(x) | np.isnan(y))
            x, y = x[ok], y[ok]
            out[name][k] = {
                "p": signed_rank(x, y).p if ok.any() else math.nan,
                "better": int((x < y).sum()),
                "worse": int((x > y).sum()),
                "seeds": int(ok.sum()),
            }
    return out


def print_quality(res: dict[str, Any]) -> None:
    rows = []
    for name, c in res["configs"].items():
        h = c["hv"]
        rows.append([name, h["n"], h["median"], h["min"], h["max"], h["q1"], h["q3"], h["iqr"]])
        rows[-1] += [c["evolve_s"]["median"], c["others_cores"]["median"]]
    head = ["islands x N", "seeds", "hv med", "min", "max", "q1", "q3", "IQR", "evolve s"]
    print(table([*head, "other work cores"], rows, 4))
    for t, v in res["targets"].items():
        rows = []
        for name, c in res["configs"].items():
            x = c["to_target"][t]
            rows.append([name, f"{x['reached']}/{c['hv']['n']}", x["time_s"]["median"]])
            rows[-1] += [x["time_s"]["min"], x["time_s"]["max"], x["gen"]["median"]]
        print(f"target hv {v:.4f} ({t}): time from the start to the first archive sample >= it")
        print(table(["islands x N", "reached", "t med s", "min", "max", "gen med"], rows, 2))
    if "distance" in res:
        d = res["distance"]
        print(f"best zero-threat feasible distance (best known plan {d['best_known']:.2f} m)")
        rows = []
        for name, c in d["configs"].items():
            r = [name, c["distance"]["median"], c["distance"]["min"], c["ratio"]["median"]]
            r.append(c["ratio"]["min"])
            for q in d["targets"]:
                x = c["to"][q]
                r += [f"{x['reached']}/{len(c['runs'])}", x["gen"]["median"]]
                r.append(x["time_s"]["median"])
            rows.append(r)
        head = ["islands x N", "dist med", "min", "ratio med", "min"]
        for q in d["targets"]:
            head += [f"<= +{q}", "gen med", "s med"]
        print(table(head, rows, 4))
        e = res["equal_cpu"]
        print(f"at equal CPU time ({e['budget_cpu_s']:.1f} s)")
        rows = []
        for name, c in e["configs"].items():
            r = [name, c["cpu_s"]["median"], c["cpu_s"]["min"], c["cpu_s"]["max"]]
            r += [c["cpu_us_per_evaluation"]["median"], c["gen"]["median"]]
            rows.append([*r, c["distance"]["median"], c["distance"]["min"]])
        head = ["islands x N", "CPU s med", "min", "max", "CPU us/eval", "gen med"]
        print(table([*head, "dist med", "min"], rows, 2))
    for name, tests in res["wilcoxon"].items():
        cells = ", ".join(
            f"{k} p={v['p']:.3f} ({v['better']} better, {v['worse']} worse)"
            for k, v in tests.items()
        )
        print(f"Wilcoxon signed-rank vs {next(iter(res['configs']))}: {name}: {cells}")


def quality_plot(res: dict[str, Any], path: Path) -> None:
    """Per configuration: every seed's merged hv and distance ratio (median as a bar), and
    the median ratio over the generations."""
    from archipel.shared.plots import COLOURS, PNG_META, plt

    names = list(res["configs"])
    panels = 3 if "distance" in res else 1
    fig, axes = plt.subplots(1, panels, figsize=(5.2 * panels, 4.4), squeeze=False)
    series = [("merged hypervolume", [[x["hv"] for x in res["configs"][n]["runs"]] for n in names])]
    if "distance" in res:
        d = res["distance"]
        series.append(
            (
                "best zero-threat distance / best known",
                [[x["ratio"] for x in d["configs"][n]["runs"]] for n in names],
            )
        )
    for ax, (title, values) in zip(axes[0], series, strict=False):
        for i, v in enumerate(values):
            v = np.array(v)
            ok = np.isfinite(v)
            ax.scatter(np.full(ok.sum(), i), v[ok], s=14, color=COLOURS[i % 10], alpha=0.75)
            if ok.any():
                med = float(np.median(v[ok]))
                ax.plot([i - 0.3, i + 0.3], [med, med], color="black", lw=1.6)
        ax.set_xticks(range(len(names)), names, rotation=25, fontsize=7, ha="right")
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    if "distance" in res:
        d = res["distance"]
        for q in d["targets"]:
            axes[0][1].axhline(1.0 + float(q), color="grey", lw=0.8, ls=":")
        axes[0][1].axhline(1.0, color="tab:green", lw=1.0, ls="--")
        ax = axes[0][2]
        gens = np.array(d["gens"])
        for i, n in enumerate(names):
            curve = np.array(
                [np.nan if v is None else v for v in d["configs"][n]["median_ratio_curve"]]
            )
            ax.plot(gens, curve, color=COLOURS[i % 10], lw=1.2, label=n)
        for q in d["targets"]:
            ax.axhline(1.0 + float(q), color="grey", lw=0.8, ls=":")
        ax.axhline(1.0, color="tab:green", lw=1.0, ls="--")
        ax.set_ylim(0.98, 1.3)
        ax.set_xlabel("generation (equal evaluations per generation)")
        ax.set_title("median over seeds of the best ratio so far", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, metadata=PNG_META)
    plt.close(fig)


# -- 5. memory --------------------------------------------------------------------------------
def kind_of(pid: int) -> str:
    """``island`` for a multiprocessing spawn child, ``resource_tracker``, or ``other``."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            cmd = f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return "gone"
    if "spawn_main" in cmd:
        return "island"
    return "resource_tracker" if "resource_tracker" in cmd else "other"


class ProcSampler:
    """Samples an ``archipel run`` tree (leader = coordinator, and its children): peak
    memory per process, a timeline of the leader's RSS and every process's CPU time.
    Times are seconds since construction (just before the command starts)."""

    def __init__(self) -> None:
        self.peak: dict[int, dict[str, int]] = {}
        self.kind: dict[int, str] = {}
        self.timeline: list[tuple[float, int]] = []  # (seconds, coordinator VmRSS kB)
        self.cpu: dict[int, list[tuple[float, float]]] = defaultdict(list)
        self.total_pss_peak = 0
        self.t0 = time.perf_counter()
        self.first_child_s: float | None = None  # ~ the coordinator's clock origin

    def __call__(self, child: Child) -> None:
        kids = children_of(child.pid)
        now = time.perf_counter() - self.t0
        if kids and self.first_child_s is None:
            self.first_child_s = now
        pids = [child.pid, *kids]
        total = 0
        for pid in pids:
            c = proc_cpu_s(pid)
            m = proc_kib(pid)
            if c is None or not m:
                continue
            self.cpu[pid].append((now, c))
            if pid == child.pid:
                self.kind[pid] = "coordinator"
            elif self.kind.get(pid, "other") == "other":  # just forked: not exec'd yet
                self.kind[pid] = kind_of(pid)
            p = self.peak.setdefault(pid, {})
            for k, v in m.items():
                p[k] = max(p.get(k, 0), v)
            total += m.get("Pss", 0)
            if pid == child.pid and "VmRSS" in m:
                self.timeline.append((time.perf_counter() - self.t0, m["VmRSS"]))
        self.total_pss_peak = max(self.total_pss_peak, total)

    def of(self, kind: str, key: str) -> list[float]:
        """A memory figure (MiB) of every process of a kind."""
        return [p[key] / MIB for pid, p in self.peak.items() if self.kind[pid] == kind and key in p]

    def cpu_between(self, kind: str, start: float, end: float) -> float:
        """CPU seconds the processes of a kind used between two sampler times (linear
        interpolation between samples; a process that exited keeps its last value)."""
        total = 0.0
        for pid, samples in self.cpu.items():
            if self.kind.get(pid) != kind or not samples:
                continue
            ts, cs = zip(*samples, strict=True)
            total += float(np.interp(end, ts, cs) - np.interp(start, ts, cs))
        return total

    def window(self, f: RunFolder) -> tuple[float, float]:
        """The run's evolve window (coordinator start -> last statistics) in sampler time."""
        offset = self.first_child_s or 0.0
        return offset + f.start_s, offset + f.end_s


def measure_memory(a: argparse.Namespace, work: Path) -> dict[str, Any]:
    """Peak memory with many islands; coordinator RSS over a longer run."""
    s = ProcSampler()
    opts = flags(islands=a.islands, population=a.population, generations=a.generations)
    args = [*scenario_args(a.scenario), *opts, *shlex.split(a.run_args)]
    f = run_archipel(work / "memory-many", args, a.timeout, s, every=0.1)
    stop = (s.first_child_s or 0.0) + f.stop_s
    until = [v for t, v in s.timeline if t <= stop]
    after = [v for t, v in s.timeline if t > stop]
    many = {
        "islands_sampled": len(s.of("island", "VmHWM")),
        "island_vmhwm_mib": Summary.of(s.of("island", "VmHWM")).as_dict(),
        "island_pss_mib": Summary.of(s.of("island", "Pss")).as_dict(),
        "island_anon_mib": Summary.of(s.of("island", "RssAnon")).as_dict(),
        "island_shmem_mib": Summary.of(s.of("island", "RssShmem")).as_dict(),
        "coordinator_vmhwm_mib": Summary.of(s.of("coordinator", "VmHWM")).as_dict(),
        "coordinator_pss_mib": Summary.of(s.of("coordinator", "Pss")).as_dict(),
        "coordinator_anon_mib": Summary.of(s.of("coordinator", "RssAnon")).as_dict(),
        "coordinator_shmem_mib": Summary.of(s.of("coordinator", "RssShmem")).as_dict(),
        "others": {
            str(pid): {"kind": s.kind[pid], **p}
            for pid, p in s.peak.items()
            if s.kind[pid] not in ("island", "coordinator")
        },
        "total_pss_peak_mib": s.total_pss_peak / MIB,
        # the coordinator's RSS until the run stopped, and after (merging the final fronts,
        # writing the folder and its pictures)
        "coordinator_rss_until_stop_mib": max(until, default=math.nan) / MIB,
        "coordinator_rss_after_stop_mib": max(after, default=math.nan) / MIB,
        "coordinator_timeline_s_kib": [[round(t, 2), int(v)] for t, v in s.timeline],
        "generations_done": f.summary["generations_done"],
        "evolve_s": f.evolve_s,
        "wall_s": f.wall_s,
    }
    print(f"  {a.islands} islands: done in {f.wall_s:.1f} s", flush=True)
    if a.long_seconds <= 0:
        return {"settings": vars_of(a), "many": many}
    long = ProcSampler()
    opts = flags(islands=a.long_islands, population=a.long_population, generations=10**7)
    largs = [*scenario_args(a.long_scenario), *opts, "--wall-time", str(a.long_seconds)]
    lf = run_archipel(work / "memory-long", largs, a.long_seconds + a.timeout, long, every=0.5)
    tl = np.array(long.timeline, dtype=np.float64).reshape(-1, 2)
    # the evolving part, in the sampler's clock: the coordinator's clock starts about when
    # its island processes appear; from 5 s after the start to the stop (then the folder is
    # written, which has its own peak)
    offset = long.first_child_s or 0.0
    t_start, t_stop = offset + lf.start_s + 5.0, offset + lf.stop_s
    ev = tl[(tl[:, 0] >= t_start) & (tl[:, 0] <= t_stop)]
    half = ev[ev[:, 0] >= ev[0, 0] + (ev[-1, 0] - ev[0, 0]) / 2] if len(ev) > 4 else ev
    slope = float(np.polyfit(half[:, 0], half[:, 1], 1)[0]) if len(half) > 2 else math.nan
    island_gens = sum(len(r) - 1 for r in lf.islands.values())
    growth_kib = float(ev[-1, 1] - ev[0, 1]) if len(ev) > 1 else math.nan
    longres = {
        "evolve_s": lf.evolve_s,
        "island_generations": island_gens,
        "rss_start_evolve_mib": float(ev[0, 1]) / MIB if len(ev) else math.nan,
        "rss_end_evolve_mib": float(ev[-1, 1]) / MIB if len(ev) else math.nan,
        "rss_max_mib": float(tl[:, 1].max()) / MIB if len(tl) else math.nan,
        "coordinator_vmhwm_mib": Summary.of(long.of("coordinator", "VmHWM")).as_dict()["max"],
        "slope_mib_per_min_second_half": slope * 60 / MIB,
        "growth_kib_per_1000_island_generations": 1000 * growth_kib / island_gens
        if island_gens
        else math.nan,
        "timeline_s_kib": [[round(t, 2), int(v)] for t, v in long.timeline],
        "wall_s": lf.wall_s,
    }
    return {"settings": vars_of(a), "many": many, "long": longres}


def print_memory(res: dict[str, Any]) -> None:
    m, st = res["many"], res["settings"]
    print(
        f"{st['islands']} islands x {st['population']} ({st['scenario']}, "
        f"{st['generations']} generations; peaks over the samples, MiB):"
    )
    rows = []
    for kind, target in (("island", 250), ("coordinator", 400)):
        hwm = m[f"{kind}_vmhwm_mib"]
        rows.append([kind, hwm["n"], hwm["median"], hwm["max"]])
        rows[-1] += [m[f"{kind}_{k}_mib"]["median"] for k in ("anon", "shmem", "pss")]
        rows[-1].append(str(target))
    head = ["process", "n", "VmHWM med", "max", "RssAnon med", "RssShmem med", "Pss med"]
    print(table([*head, "target"], rows, 1))
    print(
        f"peak total Pss of the tree: {m['total_pss_peak_mib']:.0f} MiB; coordinator RSS "
        f"until the stop {m['coordinator_rss_until_stop_mib']:.1f} MiB, after it (final "
        f"merge, folder and pictures) {m['coordinator_rss_after_stop_mib']:.1f} MiB"
    )
    if "long" not in res:
        return
    lg = res["long"]
    print(
        f"long run ({st['long_islands']} x {st['long_population']} {st['long_scenario']}, "
        f"{lg['evolve_s']:.0f} s evolving, {lg['island_generations']} island-generations): "
        f"coordinator RSS {lg['rss_start_evolve_mib']:.1f} -> {lg['rss_end_evolve_mib']:.1f} "
        f"MiB while evolving, max {lg['rss_max_mib']:.1f} MiB (VmHWM "
        f"{lg['coordinator_vmhwm_mib']:.1f}); second-half slope "
        f"{lg['slope_mib_per_min_second_half']:.2f} MiB/min; "
        f"{lg['growth_kib_per_1000_island_generations']:.0f} KiB per 1000 island-generations"
    )


# -- command line -----------------------------------------------------------------------------
def vars_of(a: argparse.Namespace) -> dict[str, Any]:
    """The settings of a measurement, for the JSON."""
    return {
        k: str(v) if isinstance(v, Path) else v
        for k, v in vars(a).items()
        if k not in ("func", "printer", "json")
    }


MEASUREMENTS: dict[str, tuple[Callable[..., dict[str, Any]], Callable[[dict[str, Any]], None]]]
MEASUREMENTS = {
    "throughput": (measure_throughput, print_throughput),
    "bus": (measure_bus, print_bus),
    "latency": (measure_latency, print_latency),
    "quality": (measure_quality, print_quality),
    "memory": (measure_memory, print_memory),
}

QUICK = {  # --quick: small sizes to check that everything works
    "throughput": {"generations": 40, "repeats": 1},
    "bus": {"generations": 60, "repeats": 1},
    "latency": {"batches": 40, "warmup": 5},
    "quality": {"generations": 40, "seeds": [1, 2]},
    "memory": {"islands": 4, "generations": 30, "long_seconds": 15.0},
}


def build_parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", metavar="PATH", help="write figures and raw repeats here")
    common.add_argument(
        "--keep",
        metavar="DIR",
        type=Path,
        help="keep run folders and logs here (default: a temporary folder)",
    )
    common.add_argument("--quick", action="store_true", help="small sizes, to check the script")
    common.add_argument(
        "--timeout", type=float, default=600.0, help="seconds one run may take [600]"
    )
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Each subcommand has --help. Figures on a shared machine are indicative.",
    )
    sub = p.add_subparsers(dest="command", required=True)

    def add(name: str, help_: str) -> argparse.ArgumentParser:
        q = sub.add_parser(name, parents=[common], help=help_, description=help_)
        q.add_argument(
            "--scenario",
            default=str(PAPER),
            help="scenario file, or dtlz2[:M] [scenarios/paper.toml]",
        )
        return q

    q = add("throughput", "evaluations/s of 1 and 2 islands (start-up excluded)")
    q.add_argument("--islands", type=int, nargs="+", default=[1, 2])
    q.add_argument("-n", "--population", type=int, default=100)
    q.add_argument("--generations", type=int, default=1000, help="per island [1000]")
    q.add_argument("--repeats", type=int, default=3)
    q.add_argument("--seed", type=int, default=1, help="repeat r uses seed + r [1]")
    q = add("bus", "share of an island's time spent on the bus (in-process timers)")
    q.add_argument("-n", "--population", type=int, default=100)
    q.add_argument("--generations", type=int, default=300)
    q.add_argument("--repeats", type=int, default=3)
    q.add_argument("--seed", type=int, default=1)
    q.add_argument(
        "--no-pin",
        dest="pin",
        action="store_false",
        help="do not pin this process to core 0 and the others to the rest",
    )
    q = add("latency", "migrant batch latency between two processes on loopback")
    q.add_argument("--batches", type=int, default=300, help="timed batches per mode [300]")
    q.add_argument("--warmup", type=int, default=20, help="untimed first batches [20]")
    q.add_argument("--period", type=float, default=0.05, help="seconds between batches [0.05]")
    q.add_argument("--size", type=int, default=5, help="emigrants per batch [5]")
    q.add_argument("--modes", nargs="+", choices=("idle", "busy"), default=["idle", "busy"])
    q = add("quality", "merged hypervolume and best distance at equal evaluations: 1x100, ...")
    q.add_argument(
        "--configs",
        nargs="+",
        default=["1x100", "2x50", "4x25"],
        help="ISLANDSxPOPULATION[:ALG,ALG...] (island i runs the (i mod k)-th algorithm); "
        "the first is the baseline of the targets and the tests [1x100 2x50 4x25]",
    )
    q.add_argument(
        "--run-args",
        default="",
        help="more `archipel run` options for every run, e.g. '--local-search shorten "
        "--migration-mode sync'",
    )
    q.add_argument(
        "--distance-fractions",
        type=float,
        nargs="+",
        default=[0.05, 0.02],
        help="UAV scenarios: distance targets, fractions over the best known plan [0.05 0.02]",
    )
    q.add_argument("--plot", metavar="PNG", help="draw hv, distance ratio and its median curve")
    q.add_argument(
        "--cpu-budget",
        type=float,
        metavar="S",
        help="CPU seconds of the equal-CPU comparison [the first configuration's median]",
    )
    q.add_argument(
        "--reuse",
        action="store_true",
        help="with --keep: read a run folder that holds a summary instead of running it again "
        "(runs split over several invocations, then one to report them all)",
    )
    q.add_argument("--generations", type=int, default=300)
    q.add_argument("--seeds", type=int, nargs="+", default=list(range(1, 11)))
    q.add_argument("--target", type=float, nargs="+", help="target hvs [see --target-fractions]")
    q.add_argument(
        "--target-fractions",
        type=float,
        nargs="+",
        default=[1.0, 0.9],
        help="targets as fractions of the first config's median final hv [1.0 0.9]",
    )
    q = add("memory", "peak memory with 16 islands; coordinator RSS over a longer run")
    q.add_argument("--islands", type=int, default=16)
    q.add_argument("-n", "--population", type=int, default=24)
    q.add_argument("--generations", type=int, default=200)
    q.add_argument("--long-scenario", default="dtlz2:4", help="of the long run [dtlz2:4]")
    q.add_argument("--long-islands", type=int, default=2)
    q.add_argument("--long-population", type=int, default=100)
    q.add_argument("--long-seconds", type=float, default=120.0, help="0: no long run [120]")
    q.add_argument(
        "--run-args", default="", help="more `archipel run` options for the many-island run"
    )
    sub.add_parser("all", parents=[common], help="every measurement with its defaults")
    return p


def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    a = parser.parse_args(argv)
    names = list(MEASUREMENTS) if a.command == "all" else [a.command]
    machine = Machine()
    work = a.keep or Path(tempfile.mkdtemp(prefix="bench-islands-"))
    work.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {"benchmark": "islands"}
    try:
        for name in names:
            sa = a
            if a.command == "all":
                common = ["--timeout", str(a.timeout)] + (["--quick"] if a.quick else [])
                sa = parser.parse_args([name, *common])
            if sa.quick:
                for k, v in QUICK[name].items():
                    setattr(sa, k, v)
            measure, show = MEASUREMENTS[name]
            print(f"== {name}", flush=True)
            t0 = time.perf_counter()
            res = measure(sa, work)
            res["seconds"] = time.perf_counter() - t0
            show(res)
            results[name] = res
    finally:
        if a.keep is None:
            shutil.rmtree(work, ignore_errors=True)
    results["machine"] = machine.report()
    write_json(a.json, results)
    print(machine.line())


if __name__ == "__main__":
    main()
