"""What happened in a recorded run: :func:`summarise` reads a bus log into JSON-able data
(messages and bytes per key, migrations, events, hypervolume over time, the final front)
and the coordinator's status at the log's end, reduced by the coordinator's own run state
(:class:`~coordinator.replay.ReplayStatus`)."""

from __future__ import annotations

import os
import re
from collections import Counter, defaultdict
from collections.abc import Mapping
from typing import Any

import numpy as np

from archipel.coordinator.replay import ReplayStatus
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.fronts import FrontReducer
from archipel.shared.log.reader import Log, jsonable, read_log

__all__ = ["run_status", "summarise"]


def _natural(s: str) -> tuple:
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", s))


def _problem_info(config: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """The HV box, objective names and signs of the recorded problem, if the configuration
    rebuilds it; None otherwise (the summary then derives a box from the log)."""
    if not config or not isinstance(config.get("problem"), Mapping):
        return None
    try:
        from archipel.shared.problems.registry import problem_from_config
        from archipel.shared.results import derived_objectives

        problem, _ = problem_from_config(dict(config["problem"]))
        ideal, reference = problem.hv_box()
        return {
            "ideal": ideal,
            "reference": reference,
            "name": str(problem.name),
            "names": [str(n) for n in problem.objective_names],
            "signs": np.asarray(problem.signs, float),
            "derived": derived_objectives(problem),
        }
    except Exception:
        return None


def _recorded_box(config: Mapping[str, Any] | None) -> tuple[np.ndarray, np.ndarray] | None:
    """The hypervolume box a run configuration carries (a user problem's, from generation
    0), or None."""
    problem = (config or {}).get("problem")
    box = problem.get("hv_box") if isinstance(problem, Mapping) else None
    try:
        return np.asarray(box["ideal"], float), np.asarray(box["reference"], float)
    except (KeyError, TypeError, ValueError):
        return None


def _feasible(F: np.ndarray, CV: np.ndarray) -> np.ndarray:
    return F[np.asarray(CV).reshape(-1) <= 0] if len(F) else F


def _hv(F: np.ndarray, ideal: np.ndarray, reference: np.ndarray) -> float:
    from archipel.shared.moea.indicators import normalised_hypervolume

    if len(F) == 0 or F.shape[1] != ideal.shape[0]:
        return 0.0
    return float(normalised_hypervolume(F, ideal, reference))


def summarise(
    path: str | os.PathLike[str],
    *,
    hv_box: tuple[Any, Any] | None = None,
    log: Log | None = None,
) -> dict[str, Any]:
    """What happened in a recorded run, as JSON-able data.

    Keys: ``file``, ``run``, ``problem`` (the recorded problem's name, None when the
    configuration does not rebuild it), ``complete``/``salvaged``/``stopped_at``/
    ``stopped_because`` (why reading stopped early, None for a whole file)/``note``,
    ``duration_s``, ``messages``, ``bytes``, ``islands``, ``kinds`` and ``keys`` (messages and
    bytes per key kind and per key), ``undecodable`` (count by reason and key),
    ``migrations`` (per src->dst pair: batches and emigrant rows), ``events`` (count per
    event), ``termination`` (the last ``terminated`` event), ``liveliness`` (joins/leaves),
    ``hypervolume`` (per island over time from stats; merged over time from
    ``coordinator/front``, or the best island's from stats when there is none; the box
    used), ``final_front`` (the last ``coordinator/front``: F, CV) and ``objectives``.
    ``status`` is :func:`run_status`. Times are seconds since the first message's receive
    time. The HV box comes from ``hv_box``, else from the recorded configuration's problem,
    else from the log's data."""
    lg = log if log is not None else read_log(path)
    t0 = lg.start_time or 0

    def ts(t: int) -> float:
        return round((t - t0) / 1e9, 6)

    kinds: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    keys_: dict[str, dict[str, Any]] = {}
    for ch in sorted(lg.channels.values(), key=lambda c: _natural(c.topic)):
        n, b = lg.counts.get(ch.topic, (0, 0))
        keys_[ch.topic] = {"kind": ch.kind, "messages": n, "bytes": b, "undecodable": 0}
        kinds[ch.kind][0] += n
        kinds[ch.kind][1] += b
    islands: set[str] = set()
    bad_reasons: Counter[str] = Counter()
    migrations: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0])
    events: Counter[str] = Counter()
    termination: dict[str, Any] | None = None
    joins = leaves = 0
    island_hv: dict[str, dict[str, list]] = defaultdict(lambda: {"t": [], "hv": [], "gen": []})
    best_hv: dict[str, float] = {}
    stats_merged: dict[str, list] = {"t": [], "hv": []}
    coord: list[tuple[float, int, np.ndarray, np.ndarray]] = []  # (t, version, F, CV)
    last_island_front: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    island_fronts = FrontReducer()
    lo = hi = None  # objective bounds of every feasible front row, for a log-derived box

    def bound(F: np.ndarray) -> None:
        nonlocal lo, hi
        if len(F) == 0:
            return
        a, b = F.min(axis=0), F.max(axis=0)
        if lo is None or lo.shape != a.shape:
            lo, hi = a, b
        else:
            lo, hi = np.minimum(lo, a), np.maximum(hi, b)

    for ch in lg.channels.values():  # ids in the keys (parsed once per channel)
        m = bus_keys.parse(ch.topic)
        if m is not None:
            islands.update(v for k, v in m.fields.items() if k in ("island", "src", "dst"))
    for r in lg.records():
        if r.liveliness is not None:
            am = bus_keys.parse(r.liveliness["key"])
            if am is not None and "island" in am.fields:
                islands.add(am.fields["island"])
            if r.liveliness["alive"]:
                joins += 1
            else:
                leaves += 1
            continue
        if r.message is None:
            bad_reasons[r.reason or "?"] += 1
            if r.topic in keys_:
                keys_[r.topic]["undecodable"] += 1
            continue
        msg, body = r.message, r.message.body
        if msg.kind == "stats":
            isl = str(body["island"])
            islands.add(isl)
            h = island_hv[isl]
            h["t"].append(ts(r.log_time))
            h["hv"].append(float(body["hv"][-1]))
            h["gen"].append(int(body["gen"][-1]))
            best_hv[isl] = float(body["hv"][-1])
            stats_merged["t"].append(ts(r.log_time))
            stats_merged["hv"].append(max(best_hv.values()))
        elif msg.kind == "migrants":
            pair = (str(body["src"]), str(body["dst"]))
            islands.update(pair)
            migrations[pair][0] += 1
            migrations[pair][1] += int(np.asarray(body["X"]).shape[0])
        elif msg.kind == "coordinator_front":
            F = np.asarray(body["F"], float)
            CV = np.asarray(body["CV"], float)
            coord.append((ts(r.log_time), int(body["version"]), F, CV))
            bound(_feasible(F, CV))
        elif msg.kind == "front":  # a delta's fresh rows: every member is fresh once
            F, CV = np.asarray(body["F"], float), np.asarray(body["CV"], float)
            whole = island_fronts.apply(body)
            if whole is not None:
                last_island_front[str(body["island"])] = (whole["F"], whole["CV"])
            islands.add(str(body["island"]))
            bound(_feasible(F, CV))
        elif msg.kind == "events":
            events[body["event"]] += 1
            if body.get("island") is not None:
                islands.add(str(body["island"]))
            if body["event"] == "terminated":
                termination = {
                    "reason": body["reason"],
                    "t_s": ts(r.log_time),
                    "details": jsonable(body.get("details", {})),
                }

    info = _problem_info(lg.config)
    box_source = "given"
    if hv_box is not None:
        ideal, reference = (np.asarray(v, float).reshape(-1) for v in hv_box)
    elif info is not None:
        ideal, reference, box_source = info["ideal"], info["reference"], "config"
    elif (box := _recorded_box(lg.config)) is not None:  # a user problem not importable here
        ideal, reference, box_source = box[0], box[1], "config"
    elif lo is not None:
        span = np.where(hi > lo, hi - lo, 1.0)
        ideal, reference, box_source = lo, hi + 0.1 * span, "log"
    else:
        ideal = reference = None
        box_source = "none"

    merged: dict[str, Any]
    if coord and ideal is not None:
        merged = {
            "t": [c[0] for c in coord],
            "hv": [_hv(_feasible(c[2], c[3]), ideal, reference) for c in coord],
            "source": "coordinator/front",
        }
    else:
        merged = {**stats_merged, "source": "stats (best island)" if stats_merged["t"] else "none"}

    final: dict[str, Any] | None = None
    if coord:
        t, ver, F, CV = coord[-1]
        final = {"source": "coordinator/front", "version": ver, "t_s": t}
    elif last_island_front:
        parts = [last_island_front[k] for k in sorted(last_island_front, key=_natural)]
        F = np.concatenate([p[0] for p in parts])
        CV = np.concatenate([p[1].reshape(-1) for p in parts])
        final = {"source": "island fronts (no coordinator/front in the log)", "version": None}
    if final is not None:
        final.update(
            size=int(len(F)),
            feasible=int((CV.reshape(-1) <= 0).sum()),
            F=jsonable(F),
            CV=jsonable(CV.reshape(-1)),
            hv=_hv(_feasible(F, CV), ideal, reference) if ideal is not None else None,
        )
    n_obj = (
        len(ideal)
        if ideal is not None
        else (np.asarray(final["F"]).shape[1] if final and final["size"] else 0)
    )
    if info is not None and len(info["names"]) == n_obj:
        objectives = {
            "names": info["names"],
            "signs": info["signs"].tolist(),
            "derived": info["derived"],
        }
    else:
        objectives = {"names": [f"f{i + 1}" for i in range(n_obj)], "signs": [1.0] * n_obj}

    rec_meta = lg.metadata.get("archipel.recorder", {})
    return {
        "file": str(lg.path),
        "size": lg.size,
        "run": lg.run,
        "complete": lg.complete,
        "salvaged": lg.salvaged,
        "stopped_at": lg.stopped_at,
        "problem": info["name"] if info is not None else None,
        "stopped_because": lg.problem,
        "note": lg.note,
        "crc_checks": dict(lg.crc_checks),
        "recorder": {
            "library": lg.library,
            "dropped": int(rec_meta["dropped"]) if rec_meta.get("dropped", "").isdigit() else None,
            "metadata": {k: v for k, v in lg.metadata.get("archipel", {}).items() if k != "config"},
        },
        "start_ns": lg.start_time,
        "end_ns": lg.end_time,
        "duration_s": ts(lg.end_time) if lg.end_time is not None else 0.0,
        "messages": lg.message_count,
        "bytes": lg.bytes,
        "chunks": lg.chunks,
        "islands": sorted(islands, key=_natural),
        "kinds": {k: {"messages": v[0], "bytes": v[1]} for k, v in sorted(kinds.items())},
        "keys": keys_,
        "undecodable": {
            "total": sum(bad_reasons.values()),
            "reasons": dict(sorted(bad_reasons.items())),
            "keys": {k: v["undecodable"] for k, v in keys_.items() if v["undecodable"]},
        },
        "migrations": [
            {"src": s, "dst": d, "batches": v[0], "rows": v[1]}
            for (s, d), v in sorted(migrations.items(), key=lambda kv: tuple(map(_natural, kv[0])))
        ],
        "events": dict(sorted(events.items())),
        "termination": termination,
        "liveliness": {"joined": joins, "left": leaves},
        "hypervolume": {
            "islands": {k: island_hv[k] for k in sorted(island_hv, key=_natural)},
            "merged": merged,
            "box": {
                "source": box_source,
                "ideal": None if ideal is None else ideal.tolist(),
                "reference": None if reference is None else reference.tolist(),
            },
        },
        "final_front": final,
        "objectives": objectives,
        "scenario": lg.scenario.name if lg.scenario is not None else None,
        "status": run_status(lg),
    }


def run_status(lg: Log) -> dict[str, Any] | None:
    """The coordinator's status map at the end of ``lg`` (what ``archipel ctl status`` would
    have shown; ``finished`` when the log is complete), or None when the recorded
    configuration does not rebuild the run."""
    rs = ReplayStatus(lg.config)
    if rs.replay is None:
        return None
    t0 = lg.start_time or 0
    t = 0.0
    for r in lg.records(limits=rs.limits):
        t = max(t, (r.log_time - t0) / 1e9)
        rs.add(r, t)
    status = rs.snapshot(t, finished=lg.complete)
    del status["replay"]
    return jsonable(status)
