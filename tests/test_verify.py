"""Exact re-execution from the log (`archipel replay --verify`) and sync migration.

Real runs (`archipel run`, real island processes and zenoh sessions on loopback) write
bus.mcap; the tests re-execute them, then alter one recorded message in a copy of the log
and check that the verification fails and names the island and generation where it shows.
"""

from __future__ import annotations

import csv
import filecmp
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer
from support.processes import ROOT, Procs, archipel, finish

from archipel.island.verify import Difference, _compare, _Mismatch, verify_log
from archipel.shared.bus import codec
from archipel.shared.bus.stats import rows_of
from archipel.shared.log.reader import Record, read_log

PAPER = str(ROOT / "scenarios" / "paper.toml")

pytestmark = pytest.mark.slow


def paper_run(procs: Procs, out: Path, *extra: str) -> Path:
    """A short paper-scenario run on 3 islands; returns its bus.mcap."""
    args = ["run", PAPER, "--islands", "3", "--generations", "40", "--migration-interval", "4"]
    p = procs.start([*args, "--checkpoint-every", "10", "--out", str(out), "--quiet", *extra])
    assert finish(procs, p, timeout=120) == 0, procs.output(p)
    return out / "bus.mcap"


@pytest.fixture(scope="module")
def async_log(tmp_path_factory) -> Path:
    """One asynchronous 3-island run shared by the tests that only read or copy its log."""
    tmp = tmp_path_factory.mktemp("async")
    with Procs(tmp) as pr:
        return paper_run(pr, tmp / "out", "--seed", "5")


def rewrite(src: Path, dst: Path, edit: Callable[[Record], bytes | None]) -> int:
    """Copy an MCAP log record by record; ``edit`` returns new bytes for a message (or
    None to keep it). Returns how many messages were changed."""
    lg = read_log(src, strict=True)
    changed = 0
    with dst.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="test-rewrite")
        for name, meta in lg.metadata.items():
            w.add_metadata(name, meta)
        for a in lg.attachments:
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        ids = {
            cid: w.register_channel(ch.topic, ch.message_encoding, 0, ch.metadata)
            for cid, ch in lg.channels.items()
        }
        for r in lg.records():
            data = edit(r)
            changed += data is not None
            w.add_message(ids[r.channel_id], r.log_time, data or r.data, r.publish_time, r.sequence)
        w.finish()
    return changed


def reencode(r: Record, change: Callable[[dict[str, Any]], None]) -> bytes:
    m = r.message
    assert m is not None
    body = {k: np.array(v) if isinstance(v, np.ndarray) else v for k, v in m.body.items()}
    change(body)
    return codec.encode(m.kind, m.sender, m.seq, body, m.t)


def test_verify_passes_on_an_async_three_island_run(async_log):
    r = archipel("replay", str(async_log), "--verify")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "every island re-executed bit for bit" in r.stdout
    report = json.loads(archipel("replay", str(async_log), "--verify", "--json").stdout)
    assert [v["island"] for v in report["islands"]] == ["0", "1", "2"]
    sent = emigration_generations(async_log)
    for v in report["islands"]:
        assert v["ok"] and v["generations"] == 40 and v["lives"] == 1
        assert v["stats"] >= 41 and v["checkpoints"] >= 4 and v["fronts"] >= 5
        assert v["emigrations"] == len(sent[v["island"]])  # every emigration compared
    # every 4th generation while the island has an out-neighbour: islands that finish
    # leave the ring, so only the first to finish is sure to have emigrated all 10 times
    assert max(len(g) for g in sent.values()) == 10
    one = json.loads(
        archipel("replay", str(async_log), "--verify", "--island", "2", "--json").stdout
    )
    assert [v["island"] for v in one["islands"]] == ["2"]


def emigration_generations(log_path: Path) -> dict[str, set[int]]:
    """The generations at which each island sent emigrants, from the log's migrant batches."""
    out: dict[str, set[int]] = {}
    for r in read_log(log_path).records():
        if r.message is not None and r.message.kind == "migrants":
            out.setdefault(r.message.body["src"], set()).add(r.message.body["gen"])
    return out


def consumed_batches(log_path: Path) -> list[tuple[str, int, str, int]]:
    """(dst, gen, src, batch) of every consumed batch, in log order."""
    out = []
    for r in read_log(log_path).records():
        if r.message is not None and r.message.kind == "stats":
            for row in rows_of(r.message.body):
                out += [(row["island"], row["gen"], s, k) for s, k in row["consumed"]]
    return out


def test_verify_fails_naming_the_generation_when_a_recorded_migrant_is_altered(async_log, tmp_path):
    dst, gen, src, batch = consumed_batches(async_log)[3]
    bad = tmp_path / "altered.mcap"

    def edit(r: Record) -> bytes | None:
        m = r.message
        if m is None or m.kind != "migrants":
            return None
        b = m.body
        if (b["src"], b["dst"], b["batch"]) != (src, dst, batch):
            return None

        def improve(body: dict[str, Any]) -> None:  # better in every objective: it survives
            body["F"][0] -= np.abs(body["F"][0])

        return reencode(r, improve)

    assert rewrite(async_log, bad, edit) == 1
    sent = next(
        r.message.body["gen"]
        for r in read_log(async_log).records()
        if r.message is not None
        and r.message.kind == "migrants"
        and (r.message.body["src"], r.message.body["batch"]) == (src, batch)
    )
    r = archipel("replay", str(bad), "--verify")
    assert r.returncode == 1, r.stdout + r.stderr
    # the sender's re-drawn emigrants no longer match what the log says it sent ...
    assert f"first difference: island {src}, generation {sent}: emigrants to {dst} F[0, 0]" in (
        r.stdout
    )
    # ... and the receiver's generation that consumed the batch comes out different
    verdicts = {v.island: v for v in verify_log(read_log(bad)).islands}
    assert verdicts[dst].difference is not None and verdicts[dst].difference.gen == gen
    assert verdicts[dst].difference.what.startswith("stats.")
    assert verdicts[dst].generations == gen  # it stopped at the altered generation
    assert f"    generation {gen}: stats." in r.stdout


def test_verify_names_an_altered_statistic_and_an_altered_checkpoint(async_log, tmp_path):
    bad = tmp_path / "stats.mcap"

    def edit_stats(r: Record) -> bytes | None:
        m = r.message
        if m is None or m.kind != "stats" or m.body["island"] != "1" or 17 not in m.body["gen"]:
            return None
        at = int(np.flatnonzero(m.body["gen"] == 17)[0])

        def nudge(b: dict[str, Any]) -> None:
            b["hv"][at] += 1e-12

        return reencode(r, nudge)

    rewrite(async_log, bad, edit_stats)
    first = verify_log(read_log(bad)).first_difference
    assert isinstance(first, Difference)
    assert (first.island, first.gen, first.what) == ("1", 17, "stats.hv")

    bad2 = tmp_path / "ckpt.mcap"

    def edit_ckpt(r: Record) -> bytes | None:
        m = r.message
        if m is None or m.kind != "checkpoint" or (m.body["island"], m.body["gen"]) != ("0", 20):
            return None

        def change(b: dict[str, Any]) -> None:
            st = dict(b["state"])
            st["pop"] = {k: np.array(v) for k, v in st["pop"].items()}
            st["pop"]["F"][7, 2] += 1.0
            b["state"] = st

        return reencode(r, change)

    rewrite(async_log, bad2, edit_ckpt)
    first = verify_log(read_log(bad2)).first_difference
    assert first is not None and (first.island, first.gen) == ("0", 20)
    assert first.what == "checkpoint state.pop.F[7, 2]"


def test_verify_of_a_truncated_log_checks_what_was_kept(async_log, tmp_path):
    cut = tmp_path / "cut.mcap"
    data = async_log.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    r = archipel("replay", str(cut), "--verify")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "salvaged" in r.stderr and "Traceback" not in r.stderr
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    r = archipel("replay", str(junk), "--verify")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "junk.mcap" in r.stderr


def history(out: Path, island: str) -> list[dict[str, str]]:
    rows = list(csv.DictReader((out / "islands" / island / "history.csv").open()))
    for row in rows:
        del row["time_s"]
    return rows


def test_two_sync_runs_with_one_seed_produce_identical_fronts(procs, tmp_path):  # noqa: F811
    logs = []
    for i in (1, 2):
        logs.append(paper_run(procs, tmp_path / f"s{i}", "--seed", "9", "--migration-mode", "sync"))
    a, b = tmp_path / "s1", tmp_path / "s2"
    # filecmp, not ==: pytest's diff of two long byte strings outlasts the test's timeout
    assert filecmp.cmp(a / "front.csv", b / "front.csv", shallow=False), "merged fronts differ"
    for island in ("0", "1", "2"):
        fa, fb = (d / "islands" / island / "front.csv" for d in (a, b))
        assert filecmp.cmp(fa, fb, shallow=False), f"island {island}'s fronts differ"
        assert history(a, island) == history(b, island)
        assert any(row["consumed"] for row in history(a, island))  # migration did happen
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert sa["migration"]["mode"] == "sync"
    assert sa["archive"]["hv"] == sb["archive"]["hv"]
    assert verify_log(read_log(logs[0])).ok


def test_compare_reports_the_first_differing_element():
    a = np.zeros((3, 4))
    b = a.copy()
    b[2, 1] = -0.0  # the same value, other bits: bit-for-bit means bit for bit
    with pytest.raises(_Mismatch) as e:
        _compare({"x": a, "n": 1}, {"x": b, "n": 1}, "state")
    assert e.value.what == "state.x[2, 1]"
    _compare({"f": 0.1 + 0.2, "k": [1, 2]}, {"f": 0.30000000000000004, "k": [1, 2]}, "s")
    with pytest.raises(_Mismatch, match=r"s\.k length"):
        _compare({"k": [1]}, {"k": [1, 2]}, "s")


def test_global_pc_scope_re_executes_from_the_recorded_pc_means(procs, tmp_path):  # noqa: F811
    log = paper_run(procs, tmp_path / "g", "--pc-scope", "global")
    assert verify_log(read_log(log)).ok
    stripped = tmp_path / "stripped.mcap"

    def edit(r: Record) -> bytes | None:
        m = r.message
        if m is None or m.kind != "stats" or "pc_means" not in m.body:
            return None
        return reencode(r, lambda b: b.pop("pc_means"))

    assert rewrite(log, stripped, edit) > 0
    first = verify_log(read_log(stripped)).first_difference
    assert first is not None and first.what.startswith("stats.")  # local means differ


def test_islands_of_different_algorithms_in_one_run_re_execute(procs, tmp_path):  # noqa: F811
    out = tmp_path / "mixed"
    log = paper_run(procs, out, "--algorithm", "dsnsga3,rvea,grea", "--generations", "20")
    summary = json.loads((out / "summary.json").read_text())
    algorithms = {i: v["algorithm"] for i, v in summary["islands"].items()}
    assert algorithms == {"0": "dsnsga3", "1": "rvea", "2": "grea"}
    assert all(v["generations"] == 20 for v in summary["islands"].values())
    report = verify_log(read_log(log))
    assert report.ok and all(v.generations == 20 for v in report.islands)
    assert sum(v.emigrations for v in report.islands) == 3 * 5  # every 4th generation


def rewrite_config(src: Path, dst: Path, change: Callable[[dict[str, Any]], None]) -> None:
    """Copy a log with ``change`` applied to the recorded run configuration's settings."""
    lg = read_log(src, strict=True)
    with dst.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="test-rewrite")
        for name, meta in lg.metadata.items():
            meta = dict(meta)
            if "config" in meta:
                cfg = json.loads(meta["config"])
                change(cfg["settings"])
                meta["config"] = json.dumps(cfg)
            w.add_metadata(name, meta)
        for a in lg.attachments:
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        ids = {
            cid: w.register_channel(ch.topic, ch.message_encoding, 0, ch.metadata)
            for cid, ch in lg.channels.items()
        }
        for r in lg.records():
            w.add_message(ids[r.channel_id], r.log_time, r.data, r.publish_time, r.sequence)
        w.finish()


def test_a_log_without_pc_means_replays_as_raw_and_the_recorded_value_is_used(procs, tmp_path):  # noqa: F811
    log = paper_run(procs, tmp_path / "raw", "--pc-means", "raw")
    assert read_log(log).config["settings"]["pc_means"] == "raw"
    old = tmp_path / "old.mcap"  # as written before the setting existed
    rewrite_config(log, old, lambda s: s.pop("pc_means"))
    assert verify_log(read_log(old)).ok
    other = tmp_path / "normalised.mcap"
    rewrite_config(log, other, lambda s: s.update(pc_means="normalised"))
    first = verify_log(read_log(other)).first_difference
    assert first is not None and first.what.startswith("stats.")
