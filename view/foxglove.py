"""A recorded run as an MCAP file Foxglove opens with its own panels: the UAV scene in 3-D
(foxglove.SceneUpdate: terrain mesh, radar spheres, weather box, and the merged archive's
best plan for each objective as lines, over log time), each island's statistics and the
merged archive's size and hypervolume as JSON with a JSON Schema (for the Plot panel), and
the run's events as foxglove.Log. Written with the ``foxglove-sdk`` package (the
``archipel[foxglove]`` extra) from the msgpack log, which stays as it is."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from archipel.shared.bus.schema import Limits
from archipel.shared.bus.stats import rows_of
from archipel.shared.errors import InputError
from archipel.shared.log.reader import Log, LogError, read_log
from archipel.shared.moea.indicators import normalised_hypervolume
from archipel.shared.plots import COLOURS
from archipel.shared.problems.uav import UAVProblem
from archipel.view.model import TERRAIN_GRID, RunProblem

__all__ = ["FRAME", "STATS_FIELDS", "export_foxglove", "stats_schema"]

FRAME = "terrain"  # the scene's one frame: x, y, z in metres (grid x, y times the scale)
STATS_FIELDS = ("gen", "evaluations", "pc1", "pc2", "hv", "feasible_share", "front_size")
ARCHIVE_SCHEMA = {
    "title": "archipel.Archive",
    "description": "The merged archive after a change: version, size, normalised hypervolume "
    "of its feasible members.",
    "type": "object",
    "properties": {
        "version": {"type": "integer"},
        "size": {"type": "integer"},
        "feasible": {"type": "integer"},
        "hv": {"type": "number"},
    },
    "required": ["version", "size", "feasible", "hv"],
}
PROTOCOL_KINDS = ("stats", "events", "coordinator_front")  # what the export is made of
LEVELS = {"failed": "Error", "respawned": "Warning", "left": "Info", "terminated": "Warning"}


def _sdk() -> tuple[Any, Any, Any]:
    """foxglove, foxglove.messages and foxglove.channels, or a clear InputError."""
    try:
        import foxglove
        from foxglove import channels, messages
    except ImportError:
        raise InputError(
            "the Foxglove export needs the foxglove-sdk package: pip install 'archipel[foxglove]'"
        ) from None
    return foxglove, messages, channels


def require_sdk() -> None:
    """Fail now (exit 2, one line) when foxglove-sdk is missing, before a run starts."""
    _sdk()


def stats_schema(names: tuple[str, ...]) -> dict[str, Any]:
    """The JSON Schema of one island's statistics of one generation; ``names`` are the
    objectives whose population means it carries (``means.<name>``)."""
    number = {"type": "number"}
    props: dict[str, Any] = {k: {"type": "integer"} for k in ("gen", "evaluations", "front_size")}
    props.update({k: number for k in ("pc1", "pc2", "hv", "feasible_share")})
    props["island"] = {"type": "string"}
    props["means"] = {
        "type": "object",
        "properties": {n: number for n in names},
        "required": list(names),
    }
    return {
        "title": "archipel.IslandStats",
        "description": "One generation of an island: evaluations, crossover probabilities "
        "pc1 (threat segments) and pc2 (the others), normalised hypervolume of its feasible "
        "first front, feasible share, front size, population means of the objectives.",
        "type": "object",
        "properties": props,
        "required": ["island", *STATS_FIELDS, "means"],
    }


@dataclass
class _Writer:
    """The open Foxglove MCAP file and its channels (made on first use)."""

    fg: Any
    msg: Any
    ch: Any
    path: Path
    overwrite: bool
    ctx: Any = None
    mcap: Any = None
    channels: dict[str, Any] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)

    def open(self) -> None:
        self.ctx = self.fg.Context()
        try:
            self.mcap = self.fg.open_mcap(
                str(self.path), allow_overwrite=self.overwrite, context=self.ctx
            )
        except Exception as e:  # the SDK raises its own error type for an existing file
            if self.path.exists() and not self.overwrite:
                raise LogError(f"{self.path}: exists (give --force to overwrite it)") from None
            raise LogError(f"{self.path}: cannot create: {e}") from None

    def json(self, topic: str, schema: Mapping[str, Any], value: dict[str, Any], t: int) -> None:
        c = self.channels.get(topic)
        if c is None:
            c = self.channels[topic] = self.fg.Channel(topic, schema=dict(schema), context=self.ctx)
        c.log(value, log_time=t)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def typed(self, topic: str, kind: str, value: Any, t: int) -> None:
        c = self.channels.get(topic)
        if c is None:
            c = self.channels[topic] = getattr(self.ch, kind)(topic, context=self.ctx)
        c.log(value, log_time=t)
        self.counts[topic] = self.counts.get(topic, 0) + 1


def _stamp(msg: Any, t: int) -> Any:
    return msg.Timestamp(sec=t // 1_000_000_000, nsec=t % 1_000_000_000)


def _pose(msg: Any, x: float, y: float, z: float) -> Any:
    return msg.Pose(
        position=msg.Vector3(x=float(x), y=float(y), z=float(z)),
        orientation=msg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
    )


def _colour(msg: Any, rgb: tuple[float, ...], a: float = 1.0) -> Any:
    return msg.Color(r=float(rgb[0]), g=float(rgb[1]), b=float(rgb[2]), a=float(a))


class _Scene:
    """The UAV scene of a run in metres: the static entities and the best plans."""

    def __init__(self, rp: RunProblem, msg: Any) -> None:
        self.rp, self.msg = rp, msg
        assert rp.scenario is not None
        self.sc = rp.scenario
        self.hs = float(self.sc.space.horizontal_scale)
        self.shown: dict[str, bytes] = {}  # objective -> the X row of its plan last drawn

    def _metric(self, p: np.ndarray) -> np.ndarray:
        return np.asarray(p, dtype=float) * np.array([self.hs, self.hs, 1.0])

    def static(self, t: int) -> Any:
        """Terrain (a triangle mesh coloured by height), radars, weather box, starts, target."""
        msg, sc, pb = self.msg, self.sc, self.rp.problem
        assert isinstance(pb, UAVProblem)
        xs = np.linspace(*sc.space.x, TERRAIN_GRID)
        ys = np.linspace(*sc.space.y, TERRAIN_GRID)
        GX, GY = np.meshgrid(xs, ys, indexing="ij")
        H = np.asarray(pb.terrain_height(GX, GY), dtype=float)
        pts = self._metric(np.stack([GX, GY, H], axis=-1).reshape(-1, 3))
        lo, hi = float(H.min()), float(H.max())
        shade = (H.ravel() - lo) / (hi - lo if hi > lo else 1.0)
        n = TERRAIN_GRID
        i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
        a = (i * n + j).ravel()
        quads = np.stack([a, a + n, a + 1, a + 1, a + n, a + n + 1], axis=1).ravel()
        terrain = msg.TriangleListPrimitive(
            pose=_pose(msg, 0, 0, 0),
            points=[msg.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in pts],
            colors=[msg.Color(r=0.25 + 0.5 * s, g=0.55 - 0.15 * s, b=0.25, a=1.0) for s in shade],
            indices=[int(k) for k in quads],
        )
        spheres = [
            msg.SpherePrimitive(
                pose=_pose(msg, *self._metric(np.array(r.centre))),
                size=msg.Vector3(x=2 * r.radius, y=2 * r.radius, z=2 * r.radius),
                color=_colour(msg, (0.9, 0.1, 0.1), 0.3),
            )
            for r in sc.radars
        ]
        cubes = []
        if sc.weather is not None:
            lo3 = self._metric(np.array(sc.weather.box_min))
            hi3 = self._metric(np.array(sc.weather.box_max))
            c, size = (lo3 + hi3) / 2, hi3 - lo3
            cubes.append(
                msg.CubePrimitive(
                    pose=_pose(msg, *c),
                    size=msg.Vector3(x=float(size[0]), y=float(size[1]), z=float(size[2])),
                    color=_colour(msg, (0.27, 0.51, 0.71), 0.25),
                )
            )
        marks = [
            msg.SpherePrimitive(
                pose=_pose(msg, *self._metric(np.array(s))),
                size=msg.Vector3(x=3 * self.hs, y=3 * self.hs, z=3 * self.hs),
                color=_colour(msg, COLOURS[u % 10]),
            )
            for u, s in enumerate(sc.uavs.starts)
        ]
        target = msg.CubePrimitive(
            pose=_pose(msg, *self._metric(np.array(sc.uavs.target))),
            size=msg.Vector3(x=4 * self.hs, y=4 * self.hs, z=4 * self.hs),
            color=_colour(msg, (0.0, 0.0, 0.0)),
        )
        stamp = _stamp(msg, t)

        def entity(eid: str, **kw: Any) -> Any:
            return msg.SceneEntity(timestamp=stamp, frame_id=FRAME, id=eid, **kw)

        return msg.SceneUpdate(
            entities=[
                entity("terrain", triangles=[terrain]),
                entity("radars", spheres=spheres),
                entity("weather", cubes=cubes),
                entity("starts_and_target", spheres=marks, cubes=[target]),
            ]
        )

    def plans(self, body: Mapping[str, Any], t: int) -> list[tuple[str, Any]]:
        """(objective, SceneUpdate) for each objective whose best member changed in this
        merged archive: its plan, one line per UAV (feasible members first)."""
        msg, pb = self.msg, self.rp.problem
        X = np.asarray(body["X"], dtype=float)
        F = np.asarray(body["F"], dtype=float).reshape(len(X), -1)
        CV = np.asarray(body["CV"], dtype=float).reshape(-1)
        if len(X) == 0 or F.shape[1] != len(pb.objective_names):
            return []
        pool = np.flatnonzero(CV <= 0.0)
        pool = pool if len(pool) else np.arange(len(X))
        out = []
        for k, name in enumerate(pb.objective_names):
            best = int(pool[np.argmin(F[pool, k])])
            key = X[best].tobytes()
            if self.shown.get(name) == key:
                continue
            self.shown[name] = key
            pts = self._metric(pb.points(X[best : best + 1])[0])
            lines = [
                msg.LinePrimitive(
                    type=msg.LinePrimitiveLineType.LineStrip,
                    pose=_pose(msg, 0, 0, 0),
                    thickness=3.0,
                    scale_invariant=True,
                    points=[msg.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in uav],
                    color=_colour(msg, COLOURS[u % 10]),
                )
                for u, uav in enumerate(pts)
            ]
            meta = [
                msg.KeyValuePair(key=n, value=f"{v:.6g}")
                for n, v in zip(pb.objective_names, F[best] * pb.signs, strict=True)
            ]
            meta.append(msg.KeyValuePair(key="archive_version", value=str(int(body["version"]))))
            entity = msg.SceneEntity(
                timestamp=_stamp(msg, t),
                frame_id=FRAME,
                id=f"best_{name}",
                lines=lines,
                metadata=meta,
            )
            out.append((name, msg.SceneUpdate(entities=[entity])))
        return out


def _event_log(msg: Any, body: Mapping[str, Any], t: int) -> Any:
    ev, island = str(body["event"]), body.get("island")
    details = dict(body.get("details") or {})
    text = f"{ev}: {body['reason']}" + (f" {details}" if details else "")
    level = getattr(msg.LogLevel, LEVELS.get(ev, "Info"))
    return msg.Log(
        timestamp=_stamp(msg, t),
        level=level,
        message=text,
        name=f"island {island}" if island is not None else "coordinator",
        file="",
        line=0,
    )


def export_foxglove(
    path: str | os.PathLike[str], out: str | os.PathLike[str], *, overwrite: bool = False
) -> dict[str, Any]:
    """Write ``out`` for Foxglove from the bus log ``path`` (see the module docstring); a
    salvaged log is exported as far as it was read. Returns counts per topic."""
    fg, msg, ch = _sdk()
    src, dst = Path(path), Path(out)
    if src.resolve() == dst.resolve():
        raise LogError(f"{dst.name}: the Foxglove export cannot overwrite its source")
    lg = read_log(src)
    if lg.message_count == 0:
        cut = f" ({lg.problem})" if lg.salvaged else ""
        raise LogError(f"{src.name}: nothing to export: the log holds no messages{cut}")
    if not any(c.kind in PROTOCOL_KINDS for c in lg.channels.values()):
        raise LogError(f"{src.name}: not an archipel bus log (no statistics, fronts or events)")
    rp = RunProblem.from_config(lg.config)
    w = _Writer(fg, msg, ch, dst, overwrite)
    w.open()
    try:
        _write(lg, rp, w)
    finally:
        w.mcap.close()
    return {"messages": sum(w.counts.values()), "topics": dict(sorted(w.counts.items()))}


def _write(lg: Log, rp: RunProblem | None, w: _Writer) -> None:
    """Every exported message of ``lg``, in log order (statistics rows at their own time)."""
    msg = w.msg
    names = tuple(rp.problem.objective_names) if rp is not None else ()
    scene = _Scene(rp, msg) if rp is not None and rp.scenario is not None else None
    box = rp.problem.hv_box() if rp is not None else None
    w.mcap.write_metadata(
        "archipel.foxglove",
        {"source": lg.path.name, "run": lg.run or "", "note": lg.note or "", "frame": FRAME},
    )
    static_done = False
    last_t: dict[str, int] = {}  # per island: the time of its last row written
    last_gen: dict[str, int] = {}  # per island: its last generation written
    limits = None
    if rp is not None:  # a message that does not fit the run is left out, as live
        pb = rp.problem
        limits = Limits(n_var=pb.n_var, n_obj=pb.n_obj, n_con=len(pb.constraint_names))
    for r in lg.records(limits=limits):
        t = r.log_time
        if scene is not None and not static_done:
            w.typed("/scene/static", "SceneUpdateChannel", scene.static(t), t)
            static_done = True
        m = r.message
        if m is None:
            continue
        if m.kind == "stats":
            island = str(m.body["island"])
            ages = np.asarray(m.body["age"], dtype=float)
            gens = np.asarray(m.body["gen"])
            if int(gens[0]) < last_gen.get(island, -1):  # restarted from a checkpoint
                last_gen[island] = int(gens[0]) - 1
            for row, age in zip(rows_of(m.body), ages, strict=True):
                if row["gen"] <= last_gen.get(island, -1):
                    continue  # a heartbeat or a repeat: the generation is written already
                last_gen[island] = row["gen"]
                rt = max(last_t.get(island, 0), t - int(age * 1e9))  # the row's own time
                last_t[island] = rt
                row_names = _names(names, row)
                value = _stats_value(island, row, row_names)
                w.json(f"/islands/{island}/stats", stats_schema(row_names), value, rt)
        elif m.kind == "events":
            w.typed("/events", "LogChannel", _event_log(msg, m.body, t), t)
        elif m.kind == "coordinator_front" and int(m.body["version"]) > 0:
            b = m.body
            F, CV = np.asarray(b["F"], dtype=float), np.asarray(b["CV"], dtype=float)
            ok = CV.reshape(-1) <= 0.0
            hv = 0.0
            if box is not None and ok.any() and F.shape[1] == len(names):
                hv = float(normalised_hypervolume(F[ok], *box))
            value = {"version": int(b["version"]), "size": len(F), "feasible": int(ok.sum())}
            w.json("/archive", ARCHIVE_SCHEMA, {**value, "hv": hv}, t)
            if scene is not None:
                for name, update in scene.plans(b, t):
                    w.typed(f"/scene/best_{name}", "SceneUpdateChannel", update, t)


def _names(names: tuple[str, ...], row: Mapping[str, Any]) -> tuple[str, ...]:
    """The objective names of a statistics row (f1, f2... when the problem did not build)."""
    n = len(row["means"])
    return names if len(names) == n else tuple(f"f{i + 1}" for i in range(n))


def _stats_value(island: str, row: Mapping[str, Any], names: tuple[str, ...]) -> dict[str, Any]:
    """One generation's statistics as the JSON its schema describes (the protocol keeps
    them finite, so they are plain JSON numbers)."""
    value: dict[str, Any] = {"island": island, **{k: row[k] for k in STATS_FIELDS}}
    means = np.asarray(row["means"], dtype=float).tolist()
    value["means"] = dict(zip(names, means, strict=True))
    return value
