"""The Foxglove export of a recorded run (``run --foxglove``, ``replay --export-foxglove``).

Real small runs (a 2-island paper run, a 2-island DTLZ2 run) are recorded; every message of
their exports is decoded with the schema its channel declares, independently of the writer:
protobuf with the descriptor set stored in the file (google.protobuf), JSON against the JSON
Schema stored in the file (jsonschema). The decoded content is checked against the run
folder (each island's history, the merged front, the scenario, the events).
"""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from support.processes import CLI, WAIT, ctl, finish
from support.runs import DTLZ

from archipel.shared.bus.session import free_tcp_port, local_endpoint
from archipel.shared.scenario.catalog import builtin_scenarios
from archipel.shared.scenario.load import load_scenario

RUN = ["--islands", "2", "--generations", "8", "--population", "20", "--seed", "3", "--quiet"]


def decode_all(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """Every message of ``path`` decoded with its channel's declared schema: protobuf
    messages as message objects, JSON ones as dicts validated against their schema."""
    classes: dict[int, Any] = {}
    out: dict[str, list[tuple[int, Any]]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert schema is not None, f"{channel.topic}: no schema"
            if schema.encoding == "protobuf":
                assert channel.message_encoding == "protobuf"
                cls = classes.get(schema.id)
                if cls is None:
                    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
                    pool = descriptor_pool.DescriptorPool()
                    for fd in fds.file:
                        pool.Add(fd)
                    desc = pool.FindMessageTypeByName(schema.name)
                    cls = classes[schema.id] = message_factory.GetMessageClass(desc)
                value = cls.FromString(message.data)
                assert value.SerializeToString() == message.data  # every byte understood
            else:
                assert (schema.encoding, channel.message_encoding) == ("jsonschema", "json")
                value = json.loads(message.data)
                jsonschema.validate(value, json.loads(schema.data))
            out.setdefault(channel.topic, []).append((message.log_time, value))
    return out


def history(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def paper(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("paper") / "run"
    r = subprocess.run(
        [*CLI, "run", "paper", *RUN, "--out", str(out), "--foxglove"],
        capture_output=True,
        text=True,
        timeout=WAIT,
    )
    assert r.returncode == 0, r.stderr
    assert f"Foxglove file: {out / 'foxglove.mcap'}" in r.stdout
    return out


def test_paper_export_decodes_with_its_schemas_and_matches_the_run(paper):
    got = decode_all(paper / "foxglove.mcap")
    scenario = load_scenario(next(b.path for b in builtin_scenarios() if b.name == "paper"))
    hs = scenario.space.horizontal_scale
    # the static scene: terrain mesh, one sphere per radar, the weather box
    [(_, static)] = got["/scene/static"]
    ents = {e.id: e for e in static.entities}
    assert set(ents) == {"terrain", "radars", "weather", "starts_and_target"}
    [mesh] = ents["terrain"].triangles
    assert len(mesh.points) == 41 * 41 and len(mesh.indices) == 40 * 40 * 6
    assert max(mesh.indices) == len(mesh.points) - 1
    xs = np.array([p.x for p in mesh.points])
    assert np.isclose(xs.min(), scenario.space.x[0] * hs)
    assert np.isclose(xs.max(), scenario.space.x[1] * hs)
    spheres = ents["radars"].spheres
    assert len(spheres) == len(scenario.radars) > 0
    for s, r in zip(spheres, scenario.radars, strict=True):
        assert np.isclose(s.size.x, 2 * r.radius) and np.isclose(s.pose.position.z, r.centre[2])
    assert (len(ents["weather"].cubes) == 1) == (scenario.weather is not None)
    # each island's statistics: one message per generation, as its history has them
    for island in ("0", "1"):
        rows = history(paper / "islands" / island / "history.csv")
        msgs = [v for _, v in got[f"/islands/{island}/stats"]]
        assert [m["gen"] for m in msgs] == [int(r["gen"]) for r in rows]
        for m, r in zip(msgs, rows, strict=True):
            assert m["island"] == island
            for k in ("pc1", "pc2", "hv"):
                assert m[k] == pytest.approx(float(r[k]), rel=1e-12)
            assert m["means"]["distance"] == pytest.approx(float(r["mean_distance"]), rel=1e-12)
        times = [t for t, _ in got[f"/islands/{island}/stats"]]
        assert times == sorted(times)
    # the best plan for distance last drawn is the merged front's shortest feasible plan
    front = json.loads((paper / "front.json").read_text())
    best = json.loads((paper / "best.json").read_text())
    row = next(b for b in best if b["best_for"] == "distance")
    _, last = got["/scene/best_distance"][-1]
    [entity] = last.entities
    meta = {kv.key: kv.value for kv in entity.metadata}
    assert float(meta["distance"]) == pytest.approx(row["objectives"]["distance"], rel=1e-5)
    traj = np.array(row["trajectories"]) * np.array([hs, hs, 1.0])
    assert len(entity.lines) == scenario.uavs.count == len(traj)
    for line, uav in zip(entity.lines, traj, strict=True):
        pts = np.array([[p.x, p.y, p.z] for p in line.points])
        np.testing.assert_allclose(pts, uav, rtol=1e-9, atol=1e-6)
    archive = [v for _, v in got["/archive"]]
    assert archive[-1]["size"] == len(front["solutions"])
    # the events, as foxglove.Log
    events = json.loads((paper / "events.json").read_text())
    logs = [v for _, v in got["/events"]]
    assert len(logs) == len(events)
    assert [m.message.split(":")[0] for m in logs] == [e["event"] for e in events]
    assert any(m.name == "island 0" for m in logs)


def test_replay_exports_a_non_uav_run_with_statistics_and_events_only(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run(
        [*CLI, "run", "--problem", "dtlz2", "--objectives", "3", *RUN, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=WAIT,
    )
    assert r.returncode == 0, r.stderr
    fg = tmp_path / "dtlz.foxglove.mcap"
    cmd = [*CLI, "replay", str(out / "bus.mcap"), "--no-plots", "--export-foxglove", str(fg)]
    r = subprocess.run([*cmd, "--json"], capture_output=True, text=True, timeout=WAIT)
    assert r.returncode == 0, r.stderr
    said = json.loads(r.stdout)["export_foxglove"]
    got = decode_all(fg)
    assert said["topics"] == {k: len(v) for k, v in got.items()}
    assert not [t for t in got if t.startswith("/scene")]
    assert {"/islands/0/stats", "/islands/1/stats", "/events", "/archive"} <= set(got)
    rows = history(out / "islands" / "1" / "history.csv")
    assert [v["gen"] for _, v in got["/islands/1/stats"]] == [int(r["gen"]) for r in rows]
    assert set(got["/islands/1/stats"][0][1]["means"]) == {"f1", "f2", "f3"}
    # an existing file is kept unless --force
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=WAIT)
    assert r.returncode == 2 and "exists (give --force" in r.stderr
    r = subprocess.run([*cmd, "--force"], capture_output=True, text=True, timeout=WAIT)
    assert r.returncode == 0, r.stderr


def test_foreign_and_truncated_inputs_are_refused_in_one_line(paper, tmp_path):
    def export(src: Path, *extra: str) -> subprocess.CompletedProcess:
        dst = tmp_path / f"{src.stem}.out.mcap"
        cmd = [*CLI, "replay", str(src), "--no-plots", "--export-foxglove", str(dst), *extra]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=WAIT)

    not_mcap = tmp_path / "notes.mcap"
    not_mcap.write_text("hello\n")
    foreign = paper / "foxglove.mcap"  # MCAP, but no archipel bus messages in it
    data = (paper / "bus.mcap").read_bytes()
    header_only = tmp_path / "header.mcap"
    header_only.write_bytes(data[:200])
    cut = tmp_path / "cut.mcap"  # cut inside the last chunk: every earlier chunk survives
    with (paper / "bus.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) >= 2
    last = max(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    cut.write_bytes(data[: last.chunk_start_offset + last.chunk_length // 2])
    for src, why in [
        (not_mcap, "not an MCAP file"),
        (foreign, "not an archipel bus log"),
        (header_only, "nothing to export: the log holds no messages"),
    ]:
        r = export(src)
        assert r.returncode == 2, (src, r.stderr)
        assert why in r.stderr and "Traceback" not in r.stderr
        assert r.stderr.strip().splitlines()[-1].startswith("error: ")
    r = export(cut, "--strict")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.startswith("error: cut.mcap: ") and "(salvaged)" in r.stderr  # the note
    r = export(cut)  # salvaged: exported as far as it was read, and said
    assert r.returncode == 0, r.stderr
    assert r.stderr.startswith("warning: cut.mcap: ") and "(salvaged)" in r.stderr
    got = decode_all(tmp_path / "cut.out.mcap")
    full = decode_all(foreign)
    assert 0 < len(got["/islands/0/stats"]) <= len(full["/islands/0/stats"])


def test_without_the_sdk_the_export_says_what_to_install(paper, tmp_path):
    code = (
        "import sys; sys.modules['foxglove'] = None; from archipel.cli.entry import main; "
        "sys.argv = ['archipel', *sys.argv[1:]]; main()"
    )
    out = tmp_path / "x.mcap"
    args = ["replay", str(paper / "bus.mcap"), "--no-plots", "--export-foxglove", str(out)]
    r = subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        timeout=WAIT,
    )
    assert r.returncode == 2
    assert "pip install 'archipel[foxglove]'" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


@pytest.mark.timeout(300)
def test_record_foxglove_writes_the_export_beside_the_log(procs, tmp_path):
    e, run = local_endpoint(free_tcp_port()), "fxr"
    args = ["run", *DTLZ, "--islands", "2", "--generations", "1000000", "--population", "20"]
    args += ["--listen", e, "--run", run, "--out", str(tmp_path / "out"), "--no-record"]
    p = procs.start([*args, "--quiet"], "run")
    deadline = time.monotonic() + WAIT
    while ctl(e, run, "status").returncode != 0:  # the coordinator is up
        assert time.monotonic() < deadline and p.poll() is None, procs.output(p)
        time.sleep(0.2)
    log = tmp_path / "r.mcap"
    rec = procs.start(["record", "--connect", e, "--run", run, "-o", str(log), "--foxglove"], "rec")
    while True:  # until the recorder has both islands' statistics of a few generations
        st = json.loads(ctl(e, run, "status", "--json").stdout)
        if "recording" in procs.err(rec) and min(i["gen"] for i in st["islands"]) >= 5:
            break
        assert time.monotonic() < deadline and rec.poll() is None, procs.output(rec)
        time.sleep(0.2)
    assert ctl(e, run, "stop").returncode == 0
    assert finish(procs, p) == 0, procs.output(p)
    rec.send_signal(signal.SIGINT)
    assert finish(procs, rec) == 0, procs.output(rec)
    fg = tmp_path / "r.foxglove.mcap"
    assert f"Foxglove file: {fg}" in procs.out(rec)
    got = decode_all(fg)
    gens = [v["gen"] for _, v in got["/islands/0/stats"]]
    assert len(gens) >= 5 and gens == sorted(set(gens))
    assert "terminated" in [m.message.split(":")[0] for _, m in got["/events"]]
