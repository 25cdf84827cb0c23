"""Benchmark: what a user should expect at 10, 100 and 1,000 islands -- message rates per key,
the coordinator's CPU and merge cost -- measured at the sizes this machine allows and
extrapolated with a stated model.

Four measurements, then the model:

* ``procs``: ``archipel run --problem dtlz2 --islands K`` (N = 20, recording on, default
  cadence: stats every generation, a front every 10, 5 migrants every 10 on a ring, a
  checkpoint every 50) for K in ``--sizes`` (default 2 4 8 16), ``--seconds`` of wall time
  each. From the run's own bus log (``bus.mcap``) over the steady window (1 s after the
  first generation to 0.5 s before the stop): messages/s and bytes/s per key kind, and
  generations/s per island; from ``/proc``: the coordinator's CPU (the ``archipel run``
  process: its tick loop, the recorder thread, zenoh's threads) and the islands'.
* ``sim``: simulated islands against a real ``archipel coordinator`` process: one process
  (``sim-worker``) declares K liveliness tokens and publishes, for each island, valid
  stats, fronts (new points on the DTLZ2 front), migrants and checkpoints at the default
  cadence and G generations/s, for each ``--sim`` run ``K:G[:vVARIABLES][:nROWS][:norec]``
  (default 16:50 64:15 256:4 1024:1 64:60, 64:60 without recording, and 16:20 with paper
  sized messages: 294 variables, 100 rows). Measured: the coordinator's CPU and RSS growth,
  how far its status lags behind what was sent, and its drops.
* ``merge``: ``Archive.add`` (the coordinator's merge of one island's front) in this
  process, archive at capacity A (``--archive-sizes``, default 200 1000 5000 20000), k
  incoming points (20 and 100), DTLZ2 front points (mutually non-dominated: every add
  truncates by NSGA-III niching).
* ``sizes``: the encoded size of each message kind for the paper scenario at N = 100, and
  the paper scenario's generations/s on one core (DSNSGA-III, N = 100, the best of three
  stretches of 20 generations), for the extrapolation.

Model (fitted here, printed with its coefficients):

* rates per key at I islands of g generations/s each: stats I g, front I g / front_every,
  migrants I g d / interval (d = out-degree, 1 on a ring), checkpoint I g / checkpoint_every,
  coordinator/front <= 1/s; bytes/s = rate x the measured size of that kind.
* coordinator CPU (cores) = a + b I + c I g + d B, B = MB/s it receives (stats, fronts,
  migrants, checkpoints), non-negative least squares over the recording ``sim`` and
  ``procs`` runs (a stalled run left out): c is the cost of one island-generation at the
  default cadence, b the per-island cost of the 50 Hz status snapshot, d the cost per MB
  (decoding, the recorder's compression). It keeps up while this is below 0.8 of a core;
  ``--no-record`` saves the recorder's share (the 64:60 pair).
* merge: t(A, k) = alpha + beta n log2 n, n = A + k (least squares over ``merge``). The
  coordinator merges every pending island front at most every max(50 ms, 5 x the last
  merge's cost), so merging takes at most 1/6 of its time; what grows is the merge period P
  = max(0.05, 6 C) with C = I t(A, k_batch): the archive is P seconds behind the islands.
  The default capacity is max(200, N I).
* coordinator memory grows by m KiB per island-generation (per-island history rows; the
  median RSS slope over the second half of the ``sim`` runs).

For 10, 100 and 1,000 islands of two workloads (the paper scenario at N = 100 at its
measured one-core rate; DTLZ2 at N = 20 at the 2-island rate) it prints the rates per key,
MB/s, the coordinator's cores, the archive's merge lag and memory growth, whether one
coordinator keeps up, and if not the first lighter setting that does (front_every,
checkpoint_every, recording off, archive 2000) or else the generations/s per island one
coordinator can take.

Example: ``python bench/bench_scale.py --json results/bench/scale.json`` (about 4 minutes on
2 cores); quick check: ``python bench/bench_scale.py --quick``.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core per process (inherited by the children)

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from collections import Counter, defaultdict  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from _common import PAPER, ROOT, Machine, table, write_json  # noqa: E402
from _procs import Child, archipel, children_of, proc_cpu_s, proc_kib, wait_listening  # noqa: E402

KINDS = ("stats", "front", "migrants", "checkpoint", "coordinator_front", "topology", "control",
         "events")  # fmt: skip
CADENCE = {"front_every": 10, "interval": 10, "checkpoint_every": 50, "out_degree": 1}
FRONT_CHURN = 0.1  # the simulator's share of a front's members replaced between two fronts
N_OBJ, N_VAR, POP = 4, 13, 20  # DTLZ2 with 4 objectives, the measured islands' population
KEEP_UP_CORES = 0.8  # a coordinator above this share of one core falls behind


# -- sampling a process tree ------------------------------------------------------------------
class CpuSampler:
    """A thread sampling (unix time, coordinator CPU s, islands' CPU s, coordinator RSS kB)
    of a process and its children every ``every`` seconds until :meth:`stop`."""

    def __init__(self, pid: int, every: float = 0.2) -> None:
        self.pid, self.every = pid, every
        self.samples: list[tuple[float, float, float, float]] = []
        self._island_cpu: dict[int, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            c = proc_cpu_s(self.pid)
            if c is None:
                return
            for kid in children_of(self.pid):
                k = proc_cpu_s(kid)
                if k is not None:
                    self._island_cpu[kid] = k
            rss = proc_kib(self.pid).get("VmRSS", math.nan)
            self.samples.append((time.time(), c, sum(self._island_cpu.values()), rss))
            self._stop.wait(self.every)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)

    def between(self, t0: float, t1: float) -> dict[str, float]:
        """Cores used by the coordinator and the islands between two unix times, and the
        coordinator's RSS slope (kB/s) over the second half."""
        if len(self.samples) < 2 or t1 <= t0:
            return {"coordinator_cores": math.nan, "island_cores": math.nan, "rss_kb_s": math.nan}
        ts, cc, ic, rss = (np.array(x) for x in zip(*self.samples, strict=True))
        span = t1 - t0
        inside = (ts >= (t0 + t1) / 2) & (ts <= t1) & np.isfinite(rss)  # past start-up
        slope = float(np.polyfit(ts[inside], rss[inside], 1)[0]) if inside.sum() > 3 else math.nan
        return {
            "coordinator_cores": float(np.interp(t1, ts, cc) - np.interp(t0, ts, cc)) / span,
            "island_cores": float(np.interp(t1, ts, ic) - np.interp(t0, ts, ic)) / span,
            "rss_kb_s": slope,
        }


# -- 1. real island processes -----------------------------------------------------------------
def log_rates(path: Path) -> dict[str, Any]:
    """Messages/s and bytes/s per key kind and generations/s per island, over the steady
    window of a run's bus log; the mean size of each kind."""
    from archipel.shared.bus import codec
    from archipel.shared.bus import keys as bus_keys
    from archipel.shared.log.reader import read_log

    records = []
    first_gen = {}
    last_stats = 0
    started = stopped = None  # the coordinator's start note and its terminated event
    for r in read_log(path).records(decode=False):
        m = bus_keys.parse(r.topic)
        kind = m.kind if m is not None else "liveliness"
        gen = None
        if kind == "events":
            b = codec.decode(r.data).body
            if b["event"] == "note" and b["reason"].startswith("started"):
                started = r.log_time
            elif b["event"] == "terminated" and stopped is None:
                stopped = r.log_time
        elif kind == "stats":
            b = codec.decode(r.data).body
            gen = (b["island"], int(b["gen"][-1]))
            if gen[1] >= 1:
                first_gen.setdefault(b["island"], r.log_time)
            last_stats = r.log_time
        records.append((r.log_time, kind, len(r.data), gen))
    t0 = max(first_gen.values()) + 1e9  # every island evolving, plus 1 s
    t1 = last_stats - 0.5e9
    span = (t1 - t0) / 1e9
    count: Counter[str] = Counter()
    size: Counter[str] = Counter()
    total: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    gens: dict[str, list[int]] = defaultdict(list)
    for t, kind, n, gen in records:
        total[kind][0] += 1
        total[kind][1] += n
        if t0 <= t <= t1:
            count[kind] += 1
            size[kind] += n
            if gen is not None:
                gens[gen[0]].append(gen[1])
    per_island = [(max(g) - min(g)) / span for g in gens.values() if len(g) > 1]
    return {
        "window": (t0 / 1e9, t1 / 1e9),
        "window_s": span,
        "msgs_per_s": {k: count[k] / span for k in count},
        "bytes_per_s": {k: size[k] / span for k in size},
        "mean_bytes": {k: n / c for k, (c, n) in total.items() if c},
        "gens_per_s_per_island": float(np.mean(per_island)) if per_island else math.nan,
        "islands_seen": len(gens),
        "run_s": (stopped - started) / 1e9 if started and stopped else math.nan,
    }


def measure_procs(a: argparse.Namespace, work: Path) -> list[dict[str, Any]]:
    """One ``archipel run`` per size; rates from its log, CPU from /proc."""
    out = []
    for k in a.sizes:
        folder = work / f"procs-{k}"
        args = ["--problem", "dtlz2", "--objectives", str(N_OBJ), "--islands", str(k),
                "--population", str(POP), "--generations", "10000000", "--wall-time",
                str(a.seconds), "--out", str(folder), "--quiet"]  # fmt: skip
        print(f"procs: {k} island processes, {a.seconds:g} s ...", flush=True)
        child = Child(archipel("run", *args), work / f"procs-{k}.log")
        sampler = CpuSampler(child.pid)
        stalled = False
        try:
            code = child.wait(a.seconds + 40)  # start-up of k processes, the folder
        except TimeoutError:  # the wall-time rule did not fire: the coordinator's tick stalled
            stalled, code = True, 0
        finally:
            sampler.stop()
            child.close()  # SIGTERM to the group: the islands stop, the coordinator finishes
        if code != 0:
            raise RuntimeError(f"archipel run --islands {k} exited with {code}:\n{child.tail()}")
        rates = log_rates(folder / "bus.mcap")
        cpu = sampler.between(*rates["window"])
        g = rates["gens_per_s_per_island"]
        row = {"islands": k, **rates, **cpu, "island_gens_per_s": g * k, "stalled": stalled}
        out.append(row)
    return out


def print_procs(rows: list[dict[str, Any]]) -> None:
    head = ["islands", "gen/s each", *(f"{k} /s" for k in KINDS[:5]), "kB/s all",
            "coord cores", "island cores", "ran s"]  # fmt: skip
    body = [
        [str(r["islands"]), r["gens_per_s_per_island"],
         *(r["msgs_per_s"].get(k, 0.0) for k in KINDS[:5]),
         sum(r["bytes_per_s"].values()) / 1e3, r["coordinator_cores"], r["island_cores"],
         "stalled" if r["stalled"] else r["run_s"]]
        for r in rows
    ]  # fmt: skip
    print("\nReal island processes (DTLZ2, N = 20, default cadence, recording on; ran s: start"
          " to the wall-time stop, asked for --seconds):")  # fmt: skip
    print(table(head, body, digits=2))
    sizes = rows[-1]["mean_bytes"]
    print("mean message size (bytes): " + ", ".join(f"{k} {sizes[k]:.0f}" for k in sizes))


# -- 2. simulated islands ---------------------------------------------------------------------
def dtlz_state(n_var: int, population: int) -> Any:
    """A DSNSGA-III state on DTLZ2 after a few generations."""
    from archipel.island.identity import island_rng
    from archipel.shared.moea.registry import make_algorithm
    from archipel.shared.problems.dtlz import make_dtlz

    algo = make_algorithm("dsnsga3", make_dtlz("dtlz2", N_OBJ, n_var), population=population)
    state = algo.init(island_rng(1))
    for _ in range(3):
        state = algo.step(state)
    return state


def dtlz_blocks(n_var: int, rng: np.random.Generator) -> Callable[[int], dict[str, np.ndarray]]:
    """k new points of the DTLZ2 front (distance variables 0.5) with their true F, so the
    coordinator's re-evaluation of a front keeps them."""
    from archipel.shared.problems.dtlz import make_dtlz

    dtlz2 = make_dtlz("dtlz2", N_OBJ, n_var)

    def block(k: int) -> dict[str, np.ndarray]:
        X = rng.random((k, n_var))
        X[:, N_OBJ - 1 :] = 0.5
        ev = dtlz2.evaluate(X)
        return {"X": X, "F": ev.F, "V": ev.V, "CV": ev.CV}

    return block


def uav_blocks(scenario: str, rng: np.random.Generator) -> Callable[[int], dict[str, np.ndarray]]:
    """k plans of a UAV scenario with their true F: the paper's best known plan (so
    ``paper`` only) with its variables moved by noise of a scale drawn per plan up to 0.05%
    of their range. About a third are feasible, and their non-dominated share is small: the
    merged archive they make holds a few tens of members."""
    from archipel.experiment.best_known import PLAN
    from archipel.shared.problems.uav import UAVProblem
    from archipel.shared.scenario.catalog import resolve_scenario
    from archipel.shared.scenario.load import load_scenario

    pb = UAVProblem(load_scenario(resolve_scenario(scenario)))
    x0 = pb.encode(np.asarray(json.loads(PLAN.read_text())["trajectories"], dtype=float))

    def block(k: int) -> dict[str, np.ndarray]:
        step = rng.uniform(0.0, 0.0005, (k, 1)) * (pb.xu - pb.xl)
        X = np.clip(x0 + step * rng.standard_normal((k, pb.n_var)), pb.xl, pb.xu)
        ev = pb.evaluate(X)
        return {"X": X, "F": ev.F, "V": ev.V, "CV": ev.CV}

    return block


def sim_worker(a: argparse.Namespace) -> None:
    """Publish as K islands at G generations/s for S seconds; JSON of what was sent."""
    from archipel.island.checkpoint import state_to_body
    from archipel.shared.bus import codec
    from archipel.shared.bus import keys as bus_keys
    from archipel.shared.bus.session import close_session, make_config, open_session, query

    rng = np.random.default_rng(a.islands)
    n_var, rows = a.variables, a.population
    # a scenario's islands send no checkpoints: their algorithm state is not simulated
    ckpt_state = None if a.scenario else state_to_body(dtlz_state(n_var, rows))
    s = open_session(make_config("peer", connect=[a.endpoint]))
    while not list(s.info.peers_zid()):
        time.sleep(0.05)
    run, k_isl = a.run, a.islands
    ids = [str(i) for i in range(k_isl)]
    for i in ids:  # the config query with its id admits an island, as a real one's does
        query(s, f"{bus_keys.config(run)}?island={i}", expect=("config", "checkpoint"),
              timeout=30, all_replies=True)  # fmt: skip
    tokens = [s.liveliness().declare_token(bus_keys.alive_island(run, i)) for i in ids]
    from archipel.island.process import STATS_FLUSH_S
    from archipel.shared.bus.fronts import FrontSender
    from archipel.shared.bus.session import BusWriter
    from archipel.shared.bus.stats import StatsRows
    from archipel.shared.moea.population import Population

    writers = [BusWriter(s, i, validate=False) for i in ids]
    time.sleep(1.0)  # let the coordinator see the tokens and publish its topology
    sent: Counter[str] = Counter()
    nbytes: Counter[str] = Counter()

    block = uav_blocks(a.scenario, rng) if a.scenario else dtlz_blocks(n_var, rng)

    def put(w: BusWriter, key: str, kind: str, body: dict[str, Any]) -> None:
        w.put(key, kind, body)
        sent[kind] += 1
        nbytes[kind] += len(codec.encode(kind, w.sender, 0, body, validate=False))

    buffers = [StatsRows() for _ in ids]  # the islands' statistics rows, sent as islands do
    fronts = [block(rows) for _ in ids]  # each island's front: a share changes between fronts
    senders = [FrontSender(i) for i in range(k_isl)]
    flushed = np.zeros(k_isl)

    def flush(i: int) -> None:
        if len(buffers[i]):
            body = buffers[i].body(ids[i], False, {})
            put(writers[i], bus_keys.stats(run, ids[i]), "stats", body)
        flushed[i] = time.time()

    done = np.full(k_isl, -1)
    phase = np.arange(k_isl) / k_isl
    t0 = time.time()
    while (now := time.time()) < t0 + a.seconds:
        due = np.floor((now - t0) * a.rate + phase).astype(int)
        for i in np.flatnonzero(due > done):
            w, isl = writers[i], ids[i]
            rows_i = buffers[i]
            for gen in range(done[i] + 1, due[i] + 1):
                rows_i.add({
                    "gen": gen, "evaluations": rows * (gen + 1), "means": np.full(N_OBJ, 0.5),
                    "pc1": 0.8, "pc2": 0.8, "feasible_share": 1.0, "front_size": rows,
                    "hv": 0.4, "population": rows, "immigrants": 0,
                }, [])  # fmt: skip
                if gen % CADENCE["front_every"] == 0:
                    flush(i)
                    f, new = fronts[i], block(rows)
                    changed = rng.random(rows) < FRONT_CHURN
                    for c in f:
                        f[c][changed] = new[c][changed]
                    front = Population(f["X"], f["F"], f["V"], f["CV"])
                    put(w, bus_keys.front(run, isl), "front", senders[i].body(isl, gen, front))
                if gen % CADENCE["interval"] == 0 and k_isl > 1:
                    dst = ids[(i + 1) % k_isl]
                    body = {"src": isl, "dst": dst, "batch": gen, "gen": gen, **block(5)}
                    put(w, bus_keys.migrants(run, isl, dst), "migrants", body)
                if gen % CADENCE["checkpoint_every"] == 0 and gen and ckpt_state is not None:
                    flush(i)
                    body = {"island": isl, "gen": gen, "reason": "periodic", "state": ckpt_state}
                    put(w, bus_keys.checkpoint(run, isl), "checkpoint", body)
            if now - flushed[i] >= STATS_FLUSH_S:
                flush(i)
            done[i] = due[i]
        time.sleep(0.005)
    t1 = time.time()
    result = {"start": t0, "end": t1, "sent": dict(sent), "bytes": dict(nbytes),
              "gens": done.tolist()}  # fmt: skip
    Path(a.result).write_text(json.dumps(result))
    for t in tokens:
        t.undeclare()
    for w in writers:
        w.close()
    close_session(s)


def status_of(endpoint: str, run: str) -> dict[str, Any]:
    """The coordinator's status through ``archipel ctl status --json``."""
    r = subprocess.run(
        archipel("ctl", "--connect", endpoint, "--run", run, "--timeout", "30", "status",
                 "--json"),
        cwd=ROOT, capture_output=True, text=True, timeout=90,
    )  # fmt: skip
    if r.returncode != 0:
        raise RuntimeError(f"ctl status: {r.stderr}")
    return json.loads(r.stdout)


def measure_sim(a: argparse.Namespace, work: Path) -> list[dict[str, Any]]:
    """A coordinator process and a simulator process per (K, G)."""
    from archipel.shared.bus.session import free_tcp_port, local_endpoint

    out = []
    for n, spec in enumerate(a.sim):
        k, g, n_var, rows, record = parse_sim(spec)
        port = free_tcp_port()
        e, run = local_endpoint(port), f"sim-{n}-{k}"
        print(f"sim: {spec}: {k} simulated islands at {g:g} generations/s, {n_var} variables, "
              f"{rows} rows, {'recording' if record else 'no recording'}, {a.seconds:g} s ...",
              flush=True)  # fmt: skip
        coord = Child(
            archipel("coordinator", "--problem", "dtlz2", "--objectives", str(N_OBJ),
                     "--variables", str(n_var), "--population", str(rows), "--generations",
                     "10000000", "--listen", e, "--run", run, "--out", str(work / run),
                     "--quiet", "--insecure", *([] if record else ["--no-record"])),
            work / f"{run}-coordinator.log",
        )  # fmt: skip
        sim = None
        try:
            wait_listening(port, 60, coord)
            sampler = CpuSampler(coord.pid)
            result = work / f"{run}.json"
            sim = Child(
                [sys.executable, __file__, "sim-worker", "--endpoint", e, "--run", run,
                 "--islands", str(k), "--rate", str(g), "--seconds", str(a.seconds),
                 "--variables", str(n_var), "--population", str(rows), "--result",
                 str(result)],
                work / f"{run}-sim.log",
            )  # fmt: skip
            code = sim.wait(a.seconds + 120)
            if code != 0:
                raise RuntimeError(f"sim-worker exited with {code}:\n{sim.tail()}")
            time.sleep(1.0)  # the coordinator drains what is in flight
            st = status_of(e, run)
            sampler.stop()
        finally:
            if sim is not None:
                sim.close()
            coord.close()
        sent = json.loads(result.read_text())
        t0, t1 = sent["start"] + 2.0, sent["end"]
        cpu = sampler.between(t0, t1)
        seen = {i["id"]: i["gen"] for i in st["islands"]}
        lag = [gen - seen.get(str(i), -1) for i, gen in enumerate(sent["gens"])]
        span = sent["end"] - sent["start"]
        isl_gens = sum(x + 1 for x in sent["gens"]) / span
        out.append({
            "spec": spec, "islands": k, "rate": g, "variables": n_var, "rows": rows,
            "record": record, "island_gens_per_s": isl_gens,
            "msgs_per_s": {kk: v / span for kk, v in sent["sent"].items()},
            "bytes_per_s": {kk: v / span for kk, v in sent["bytes"].items()},
            **cpu,
            "kib_per_island_gen": cpu["rss_kb_s"] / isl_gens if isl_gens else math.nan,
            "lag_gens_max": int(max(lag)), "lag_s": max(lag) / g,
            "dropped": st["dropped"]["coordinator"],
            "archive": st["archive"]["size"],
        })  # fmt: skip
    return out


def parse_sim(spec: str) -> tuple[int, float, int, int, bool]:
    """``ISLANDS:GEN_PER_S[:vN_VAR][:nROWS][:norec]`` -> (islands, rate, n_var, rows, record)."""
    k, g, *flags = spec.split(":")
    n_var, rows, record = N_VAR, POP, True
    for f in flags:
        if f == "norec":
            record = False
        elif f[:1] == "v":
            n_var = int(f[1:])
        elif f[:1] == "n":
            rows = int(f[1:])
        else:
            raise SystemExit(f"--sim {spec}: unknown part {f!r}")
    return int(k), float(g), n_var, rows, record


def print_sim(rows: list[dict[str, Any]]) -> None:
    head = ["run", "isl-gen/s", "msgs/s", "MB/s in", "coord cores", "KiB/isl-gen", "lag s",
            "drops"]  # fmt: skip
    body = [
        [r["spec"], r["island_gens_per_s"], sum(r["msgs_per_s"].values()),
         sum(r["bytes_per_s"].values()) / 1e6, r["coordinator_cores"], r["kib_per_island_gen"],
         r["lag_s"], str(sum(r["dropped"].values()))]
        for r in rows
    ]  # fmt: skip
    print("\nSimulated islands against one coordinator (default cadence; run = islands:gen/s"
          "[:vVARIABLES][:nROWS][:norec]):")  # fmt: skip
    print(table(head, body, digits=2))


# -- 3. merge cost ----------------------------------------------------------------------------
def measure_merge(a: argparse.Namespace) -> list[dict[str, Any]]:
    """Median time of Archive.add at capacity A with k incoming DTLZ2 front points."""
    from archipel.coordinator.archive import Archive
    from archipel.shared.moea.population import Population
    from archipel.shared.moea.refpoints import RefDirs, das_dennis

    rng = np.random.default_rng(0)
    refs = RefDirs(das_dennis(N_OBJ, 6))

    def front(k: int) -> Population:
        F = np.abs(rng.normal(size=(k, N_OBJ)))
        F /= np.linalg.norm(F, axis=1, keepdims=True)
        return Population(rng.random((k, N_VAR)), F, np.zeros((k, 0)), np.zeros(k))

    out = []
    for cap in a.archive_sizes:
        for k in (20, 100):
            arc = Archive(cap, refs, N_VAR, N_OBJ, 0)
            while len(arc) < cap:
                arc.add(front(max(k, cap // 4)))
            times = []
            for _ in range(a.repeats):
                p = front(k)
                t = time.perf_counter()
                arc.add(p, source="0")
                times.append(time.perf_counter() - t)
            out.append({"archive": cap, "incoming": k, "seconds": float(np.median(times)),
                        "min_s": float(np.min(times))})  # fmt: skip
    return out


# -- 4. message sizes and generation rate of the paper scenario -------------------------------
def measure_sizes() -> dict[str, Any]:
    """Encoded bytes per kind for the paper scenario at N = 100; generations/s on one core."""
    from archipel.island.checkpoint import state_to_body
    from archipel.island.evolve import front_mask, generation_stats
    from archipel.island.identity import island_rng
    from archipel.island.migration import select_emigrants
    from archipel.shared.bus import codec
    from archipel.shared.bus.fronts import full_front
    from archipel.shared.moea.registry import make_algorithm
    from archipel.shared.problems.uav import UAVProblem
    from archipel.shared.scenario import load_scenario

    problem = UAVProblem(load_scenario(PAPER))
    algo = make_algorithm("dsnsga3", problem, population=100)
    state = algo.init(island_rng(1))
    for _ in range(10):
        state = algo.step(state)
    best = math.inf  # the least disturbed of three stretches: one core to itself
    for _ in range(3):
        t = time.perf_counter()
        for _ in range(20):
            state = algo.step(state)
        best = min(best, time.perf_counter() - t)
    gen_rate = 20 / best

    def arrays(idx: np.ndarray) -> dict[str, np.ndarray]:
        p = state.pop.take(idx)
        return {"X": p.X, "F": p.F, "V": p.V, "CV": p.CV}

    s = generation_stats(problem, state)
    stats = {"island": "12", "gen": s.gen, "evaluations": s.evaluations,
             "means": np.asarray(s.means), "pc1": s.pc1, "pc2": s.pc2,
             "feasible_share": s.feasible_share, "front_size": s.front_size, "hv": s.hv,
             "population": 100, "immigrants": 5, "consumed": [["11", 3]], "paused": False,
             "dropped": {}}  # fmt: skip
    front = np.flatnonzero(front_mask(state))
    mig = select_emigrants(state.pop, 5, algo.ref_dirs, state.memory, island_rng(2))
    bodies = {
        "stats": stats,
        "front": full_front("12", s.gen, arrays(front)),
        "migrants": {"src": "12", "dst": "13", "batch": 4, "gen": s.gen, **arrays(mig)},
        "checkpoint": {"island": "12", "gen": s.gen, "reason": "periodic",
                       "state": state_to_body(state)},
    }  # fmt: skip
    sizes = {k: len(codec.encode(k, "12", 1, b, validate=False)) for k, b in bodies.items()}
    row = sum(a.shape[1] if a.ndim > 1 else 1 for a in arrays(front[:1]).values()) * 8
    return {"gens_per_s": gen_rate, "bytes": sizes, "front_rows": int(front.size),
            "row_bytes": row, "n_var": problem.n_var}  # fmt: skip


# -- the model --------------------------------------------------------------------------------
ISLAND_KINDS = ("stats", "front", "migrants", "checkpoint")  # what the coordinator receives


def received(r: dict[str, Any]) -> float:
    """Bytes/s the coordinator received from the islands in a measured run."""
    return sum(r["bytes_per_s"].get(k, 0.0) for k in ISLAND_KINDS)


def fit(procs: list[dict[str, Any]], sim: list[dict[str, Any]],
        merge: list[dict[str, Any]]) -> dict[str, Any]:  # fmt: skip
    """The coordinator CPU model (a, b, c, d) over the recording runs, the recorder's share,
    the merge model (alpha, beta) and the memory growth."""
    from scipy.optimize import nnls

    pts = [r for r in [*sim, *procs] if r.get("record", True) and not r.get("stalled")]
    pts = [r for r in pts if math.isfinite(r["coordinator_cores"])]
    A = np.array([[1.0, r["islands"], r["island_gens_per_s"], received(r) / 1e6] for r in pts])
    y = np.array([r["coordinator_cores"] for r in pts])
    coef, _ = nnls(A, y)
    resid = A @ coef - y
    a, b, c, d = (float(x) for x in coef)
    share = math.nan
    for r in sim:
        if not r["record"]:
            twin = [q for q in sim if q["record"] and q["islands"] == r["islands"]
                    and q["rate"] == r["rate"] and q["variables"] == r["variables"]]  # fmt: skip
            if twin:
                share = 1 - r["coordinator_cores"] / twin[0]["coordinator_cores"]
    n = np.array([m["archive"] + m["incoming"] for m in merge], dtype=float)
    B = np.stack([np.ones_like(n), n * np.log2(n)], axis=1)
    (alpha, beta), _ = nnls(B, np.array([m["seconds"] for m in merge]))
    mem = [r["kib_per_island_gen"] for r in sim if math.isfinite(r["kib_per_island_gen"])]
    return {
        "cpu": {"a": a, "b": b, "c": c, "d_per_mb": d, "points": len(pts),
                "max_abs_residual": float(np.max(np.abs(resid))) if len(y) else math.nan},
        "recorder_share": share,
        "merge": {"alpha": float(alpha), "beta": float(beta)},
        "kib_per_island_gen": float(np.median(mem)) if mem else math.nan,
    }  # fmt: skip


def merge_period(
    model: dict[str, Any], islands: int, g: float, capacity: int, w: dict[str, Any]
) -> float:
    """Seconds between archive merges, i.e. how far the archive lags behind the islands: the
    fixed point of P = max(0.05, 6 C), C = merges per cycle x t(A + rows per merge); inf
    when there is none (each cycle's backlog makes the next one longer: it falls behind)."""
    al, be = model["merge"]["alpha"], model["merge"]["beta"]
    k = w["front_k"]
    p = 0.05
    for _ in range(200):
        fronts = islands * g * p / w["front_every"]  # arriving per cycle
        merges = min(islands, max(fronts, 1.0))
        n = capacity + k * fronts / merges
        q = max(0.05, 6 * merges * (al + be * n * math.log2(n)))
        if q > 1e7:
            return math.inf
        if abs(q - p) < 1e-6 * p:
            return q
        p = q
    return p


def load(model: dict[str, Any], w: dict[str, Any], islands: int, g: float, front_every: int,
         checkpoint_every: int, record: bool) -> dict[str, Any]:  # fmt: skip
    """Rates per key, coordinator cores and the merge lag at one setting."""
    cpu, size = model["cpu"], w["bytes"]
    ig = islands * g
    rates = {
        "stats": ig,
        "front": ig / front_every,
        "migrants": ig * CADENCE["out_degree"] / CADENCE["interval"],
        "checkpoint": ig / checkpoint_every,
    }
    bps = {k: v * size[k] for k, v in rates.items()}
    cores = (
        cpu["a"] + cpu["b"] * islands + cpu["c"] * ig + cpu["d_per_mb"] * sum(bps.values()) / 1e6
    )
    if not record:
        cores *= 1 - model["recorder_share"]
    cap = max(200, w["population"] * islands)
    wk = {**w, "front_every": front_every}
    return {
        "msgs_per_s": {**rates, "coordinator_front": 1.0},  # at most, while the archive changes
        "bytes_per_s": {**bps, "coordinator_front": w["row_bytes"] * cap},
        "coordinator_cores": cores,
        "archive_default": cap,
        "merge_lag_s": merge_period(model, islands, g, cap, wk),
        "merge_lag_s_2000": merge_period(model, islands, g, min(cap, 2000), wk),
    }


LIGHTER = [(fe, ce, rec) for rec in (True, False) for ce in (50, 500) for fe in (10, 50, 100, 500)]


def keeps_up(x: dict[str, Any]) -> bool:
    return x["coordinator_cores"] <= KEEP_UP_CORES and math.isfinite(x["merge_lag_s_2000"])


def extrapolate(model: dict[str, Any], workloads: dict[str, dict[str, Any]]) -> list[dict]:
    """At 10, 100 and 1,000 islands: the default settings' load; the first lighter setting
    (front_every, checkpoint_every, recording, archive 2000) that keeps up, or else the
    generations/s per island one coordinator can take with the lightest one."""
    rows = []
    for name, w in workloads.items():
        g = w["gens_per_s"]
        for islands in (10, 100, 1000):
            base = load(model, w, islands, g, CADENCE["front_every"], CADENCE["checkpoint_every"],
                        True)  # fmt: skip
            fix = next((s for s in LIGHTER if keeps_up(load(model, w, islands, g, *s))), None)
            lightest = LIGHTER[-1]
            lo, hi = 0.0, g
            for _ in range(40):  # the largest g that keeps up with the lightest settings
                mid = (lo + hi) / 2
                lo, hi = (
                    (mid, hi) if keeps_up(load(model, w, islands, mid, *lightest)) else (lo, mid)
                )
            rows.append({
                "workload": name, "islands": islands, "gens_per_s": g, **base,
                "keeps_up": keeps_up(base),
                "fix": None if fix is None else {"front_every": fix[0],
                                                 "checkpoint_every": fix[1], "record": fix[2],
                                                 "archive": min(base["archive_default"], 2000)},
                "max_gens_per_s_lightest": lo,
                "memory_mib_per_min": model["kib_per_island_gen"] * islands * g * 60 / 1024,
            })  # fmt: skip
    return rows


def human(x: float, unit: str = "") -> str:
    """1.2k, 3.4M, ...; ``never`` for inf."""
    if not math.isfinite(x):
        return "never"
    for scale, suffix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(x) >= scale:
            return f"{x / scale:.1f}{suffix}{unit}"
    return f"{x:.0f}{unit}" if abs(x) >= 10 else f"{x:.2g}{unit}"


def print_model(model: dict[str, Any], merge: list[dict[str, Any]], rows: list[dict]) -> None:
    cpu, mm = model["cpu"], model["merge"]
    print("\nArchive.add (one island front into the archive at capacity):")
    print(table(["archive", "incoming", "ms median", "ms min"],
                [[str(m["archive"]), str(m["incoming"]), 1e3 * m["seconds"], 1e3 * m["min_s"]]
                 for m in merge], digits=2))  # fmt: skip
    print(
        f"\nmodel: coordinator cores = {cpu['a']:.3f} + {cpu['b'] * 1e3:.3f}e-3 x islands + "
        f"{cpu['c'] * 1e6:.1f}e-6 x island-generations/s + {cpu['d_per_mb']:.4f} x MB/s "
        f"received ({cpu['points']} runs, max residual {cpu['max_abs_residual']:.2f} cores); "
        f"recording is {100 * model['recorder_share']:.0f}% of it\n"
        f"       merge t(A, k) = {mm['alpha'] * 1e3:.2f} ms + {mm['beta'] * 1e9:.1f} ns x "
        f"n log2 n, n = A + k; memory +{model['kib_per_island_gen']:.2f} KiB per "
        "island-generation"
    )
    limit = 1 / (6 * mm["beta"] * math.log2(2000)) if mm["beta"] > 0 else math.inf
    print(f"       merging takes <= 1/6 of the coordinator: at most ~{human(limit)} front rows/s "
          "into a 2000-member archive")  # fmt: skip
    head = ["workload", "islands", "gen/s", "stats/s", "front/s", "migr/s", "ckpt/s", "MB/s",
            "coord cores", "archive", "merge lag s", "MiB/min", "keeps up",
            "else change"]  # fmt: skip
    body = []
    for r in rows:
        fix = r["fix"]
        if r["keeps_up"]:
            change = "-"
        elif fix is not None:
            parts = [f"front_every {fix['front_every']}", f"checkpoint_every "
                     f"{fix['checkpoint_every']}", f"archive {fix['archive']}"]  # fmt: skip
            change = ", ".join(parts + ([] if fix["record"] else ["--no-record"]))
        else:
            change = f"none: <= {r['max_gens_per_s_lightest']:.2g} gen/s per island"
        m = r["msgs_per_s"]
        body.append([
            r["workload"], str(r["islands"]), human(r["gens_per_s"]), human(m["stats"]),
            human(m["front"]), human(m["migrants"]), human(m["checkpoint"]),
            human(sum(r["bytes_per_s"].values()) / 1e6), r["coordinator_cores"],
            human(r["archive_default"]), human(r["merge_lag_s"]),
            human(r["memory_mib_per_min"]), "yes" if r["keeps_up"] else "no", change,
        ])  # fmt: skip
    print("\nWhat to expect (one island per core at the workload's generations/s; default "
          "cadence: front_every 10, checkpoint_every 50, migrants every 10 on a ring; "
          "recording on; archive max(200, N x islands)):")  # fmt: skip
    print(table(head, body, digits=2))
    print(
        "else change: the first of front_every 10/50/100/500, checkpoint_every 50/500, "
        "recording on/off (archive 2000) that keeps up; none: the generations/s per island "
        "one coordinator takes with the lightest (stats go out every generation, no setting "
        "thins them)"
    )


# -- main -------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="command")
    w = sub.add_parser("sim-worker", help="internal: the simulated islands")
    w.add_argument("--endpoint", required=True)
    w.add_argument("--run", required=True)
    w.add_argument("--islands", type=int, required=True)
    w.add_argument("--rate", type=float, required=True)
    w.add_argument("--seconds", type=float, required=True)
    w.add_argument("--variables", type=int, default=N_VAR)
    w.add_argument("--population", type=int, default=POP)
    w.add_argument("--scenario", default=None, help="a UAV scenario's plans instead of DTLZ2")
    w.add_argument("--result", required=True)
    ap.add_argument("--sizes", type=int, nargs="+", default=[2, 4, 8, 16])
    ap.add_argument(
        "--sim", nargs="+",
        default=["16:50", "64:15", "256:4", "1024:1", "64:60", "64:60:norec", "16:20:v294:n100"],
        help="simulated runs, ISLANDS:GEN_PER_S[:vVARIABLES][:nROWS][:norec]",
    )  # fmt: skip
    ap.add_argument("--seconds", type=float, default=8.0, help="wall time of each run")
    ap.add_argument("--archive-sizes", type=int, nargs="+", default=[200, 1000, 5000, 20000])
    ap.add_argument("--repeats", type=int, default=5, help="Archive.add repeats")
    ap.add_argument("--quick", action="store_true", help="small and short, to check the script")
    ap.add_argument("--keep", type=Path, default=None, help="keep the run folders here")
    ap.add_argument("--json", type=Path, default=None)
    return ap


def main(argv: list[str] | None = None) -> None:
    a = build_parser().parse_args(argv)
    if a.command == "sim-worker":
        sim_worker(a)
        return
    if a.quick:
        a.sizes, a.sim, a.seconds = [2, 4], ["16:20", "64:5", "8:10:v294:n100"], 5.0
        a.archive_sizes, a.repeats = [200, 1000], 3
    machine = Machine()
    work = a.keep or Path(tempfile.mkdtemp(prefix="bench-scale-"))
    work.mkdir(parents=True, exist_ok=True)
    sizes = measure_sizes()
    procs = measure_procs(a, work)
    print_procs(procs)
    sim = measure_sim(a, work)
    print_sim(sim)
    merge = measure_merge(a)
    model = fit(procs, sim, merge)
    first = procs[0]
    workloads = {
        "paper N=100": {"gens_per_s": sizes["gens_per_s"], "bytes": sizes["bytes"],
                        "population": 100, "front_k": sizes["front_rows"],
                        "row_bytes": sizes["row_bytes"]},
        "dtlz2 N=20": {"gens_per_s": first["gens_per_s_per_island"],
                       "bytes": {k: first["mean_bytes"][k] for k in ISLAND_KINDS},
                       "population": POP, "front_k": POP, "row_bytes": (N_VAR + N_OBJ + 1) * 8},
    }  # fmt: skip
    rows = extrapolate(model, workloads)
    print_model(model, merge, rows)
    print(f"\npaper scenario: {sizes['gens_per_s']:.0f} generations/s on one core (N = 100); "
          "message bytes " + ", ".join(f"{k} {v}" for k, v in sizes["bytes"].items()))  # fmt: skip
    print(machine.line())
    write_json(a.json, {"procs": procs, "sim": sim, "merge": merge, "sizes": sizes,
                        "model": model, "cadence": CADENCE, "expect": rows,
                        "machine": machine.report(), "args": {k: str(v) for k, v in
                                                             vars(a).items()}})  # fmt: skip


if __name__ == "__main__":
    main()
