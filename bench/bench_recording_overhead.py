"""The bus log inside ``archipel run``: what recording costs a run, and how big the log is.

``overhead``: ``archipel run scenarios/paper.toml --islands 2 --generations G`` with the
default recording (``<out>/bus.mcap``) and with ``--no-record``, in pairs whose order
alternates (record first in even pairs, no-record first in odd ones). Per run:

* ``wall``: the whole command, process start to exit (start-up, the run, the results folder
  with its pictures, and for the recording its close: last chunk, summary, fsync);
* ``window``: from the coordinator's start of the clock (``events.json``, "started with N
  islands") to the last island's last statistics (``islands/<id>/history.json``
  ``time_s``): the evolving part, where the recorder's subscriber runs beside the
  coordinator's;
* ``cpu``: user + system CPU seconds of the command and its island processes (``wait4``
  rusage; the run reaps its islands, so theirs is included); ``coord_cpu``: of the command's
  own process (coordinator, recorder, results folder), from ``/proc/<pid>/stat`` sampled
  every 50 ms. The CPU figures are the least disturbed by other load on the machine.

Overhead = recording / no-recording - 1, from the medians and as the median of the per-pair
ratios (a pair runs back to back, so it shares the machine's mood). Target: < 5 % of wall.

``size``: one default paper run (``archipel run scenarios/paper.toml``: 2 islands, 1100
generations), the size of its ``bus.mcap`` and, from ``archipel replay --json``, the
messages and payload bytes per key kind.

    python bench/bench_recording_overhead.py overhead [--generations 500] [--repeats 5]
    python bench/bench_recording_overhead.py size
    python bench/bench_recording_overhead.py all [--json PATH]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from _common import PAPER, ROOT, Machine, Summary, table, write_json  # noqa: E402
from _procs import CLI, proc_cpu_s  # noqa: E402

TIMEOUT_S = 600.0


def run_cli(args: list[str], out: Path) -> dict[str, float]:
    """Run one ``archipel`` command in its own process group; its wall and CPU seconds
    (``cpu_s`` with its island processes, ``coord_cpu_s`` of the command's own process,
    sampled every 50 ms until it exits). The group is killed if it fails or overruns."""
    log = (out.parent / f"{out.name}.log").open("w")
    t0 = time.perf_counter()
    p = subprocess.Popen(
        [*CLI, *args], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + TIMEOUT_S
        coord = 0.0
        while True:
            pid, status, usage = os.wait4(p.pid, os.WNOHANG)
            if pid:
                break
            coord = proc_cpu_s(p.pid) or coord
            if time.monotonic() > deadline:
                raise TimeoutError(f"{args[:2]} did not finish in {TIMEOUT_S:g} s")
            time.sleep(0.05)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        if p.returncode != 0:
            raise RuntimeError(f"{' '.join(args)} exited with {p.returncode}; see {log.name}")
        return {"wall_s": wall, "cpu_s": usage.ru_utime + usage.ru_stime, "coord_cpu_s": coord}
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)  # nothing is left when it ended normally
        log.close()


def window_s(out: Path) -> float:
    """Seconds from the start of the clock to the last island's last statistics."""
    events = json.loads((out / "events.json").read_text())
    start = next(e["time_s"] for e in events if e["reason"].startswith("started with"))
    ends = [
        json.loads((d / "history.json").read_text())[-1]["time_s"]
        for d in (out / "islands").iterdir()
    ]
    return max(ends) - start


def overhead(generations: int, repeats: int, workdir: Path) -> dict[str, Any]:
    """The interleaved pairs; per-run figures and the summary."""
    runs: list[dict[str, Any]] = []
    for r in range(repeats):
        order = ["record", "no-record"] if r % 2 == 0 else ["no-record", "record"]
        for mode in order:
            out = workdir / f"overhead-{r}-{mode}"
            args = ["run", str(PAPER), "--islands", "2", "--generations", str(generations),
                    "--out", str(out), "--quiet"]  # fmt: skip
            if mode == "no-record":
                args.append("--no-record")
            res = {"pair": r, "mode": mode, **run_cli(args, out), "window_s": window_s(out)}
            log = out / "bus.mcap"
            res["log_bytes"] = log.stat().st_size if log.exists() else 0
            runs.append(res)
            print(
                f"pair {r} {mode:9s}: wall {res['wall_s']:.2f} s, window {res['window_s']:.2f}"
                f" s, cpu {res['cpu_s']:.2f} s (coordinator {res['coord_cpu_s']:.2f} s), log "
                f"{res['log_bytes'] / 1e6:.1f} MB",
                flush=True,
            )
    summary: dict[str, Any] = {"generations": generations, "repeats": repeats}
    rows = []
    for what in ("wall_s", "window_s", "cpu_s", "coord_cpu_s"):
        rec = Summary.of(x[what] for x in runs if x["mode"] == "record")
        off = Summary.of(x[what] for x in runs if x["mode"] == "no-record")
        pairs = Summary.of(
            next(x[what] for x in runs if x["pair"] == r and x["mode"] == "record")
            / next(x[what] for x in runs if x["pair"] == r and x["mode"] == "no-record")
            - 1
            for r in range(repeats)
        )
        summary[what] = {
            "record": rec.as_dict(),
            "no_record": off.as_dict(),
            "overhead_of_medians": rec.median / off.median - 1,
            "overhead_paired": pairs.as_dict(),
        }
        rows.append([what.removesuffix("_s"), rec.median, rec.min, off.median, off.min,
                     100 * (rec.median / off.median - 1), 100 * pairs.median,
                     100 * pairs.min, 100 * pairs.max])  # fmt: skip
    print()
    print(f"archipel run scenarios/paper.toml --islands 2 --generations {generations}, "
          f"{repeats} pairs (seconds; overhead in %)")  # fmt: skip
    print(
        table(
            ["figure", "record med", "min", "no-record med", "min", "overhead med %",
             "paired med %", "paired min %", "paired max %"],
            rows,
            digits=2,
        )
    )  # fmt: skip
    return {"summary": summary, "runs": runs}


def size(workdir: Path) -> dict[str, Any]:
    """One default paper run: the log's size and its bytes per key kind."""
    out = workdir / "size"
    timing = run_cli(["run", str(PAPER), "--out", str(out), "--quiet"], out)
    log = out / "bus.mcap"
    rep = subprocess.run(
        [*CLI, "replay", str(log), "--json", "--no-plots"],
        cwd=ROOT, capture_output=True, text=True, check=True, timeout=TIMEOUT_S,
    )  # fmt: skip
    s = json.loads(rep.stdout)
    file_bytes = log.stat().st_size
    kinds = s["kinds"]
    payload = sum(k["bytes"] for k in kinds.values())
    rows = [[k, v["messages"], v["bytes"], 100 * v["bytes"] / payload] for k, v in kinds.items()]
    rows.append(["all", s["messages"], payload, 100.0])
    print()
    print(
        f"default paper run (2 islands x 1100 generations, {s['duration_s']:.1f} s recorded, "
        f"wall {timing['wall_s']:.1f} s): bus.mcap {file_bytes / 1e6:.2f} MB for "
        f"{payload / 1e6:.2f} MB of payload (x{payload / file_bytes:.2f} zstd), "
        f"{s['chunks']} chunks, {file_bytes / s['duration_s'] / 1e6:.2f} MB per recorded s"
    )
    print(table(["kind", "messages", "payload B", "share %"], rows, digits=1))
    return {
        "file_bytes": file_bytes,
        "payload_bytes": payload,
        "messages": s["messages"],
        "chunks": s["chunks"],
        "duration_s": s["duration_s"],
        "complete": s["complete"],
        "kinds": kinds,
        **timing,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("what", choices=["overhead", "size", "all"])
    ap.add_argument("--generations", type=int, default=500, help="overhead: per island")
    ap.add_argument("--repeats", type=int, default=5, help="overhead: pairs of runs")
    ap.add_argument("--keep", type=Path, default=None, help="keep the run folders here")
    ap.add_argument("--json", default=None, help="write the figures here")
    args = ap.parse_args()

    machine = Machine()
    result: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="bench-recording-") as tmp:
        workdir = args.keep or Path(tmp)
        workdir.mkdir(parents=True, exist_ok=True)
        if args.what in ("overhead", "all"):
            result["overhead"] = overhead(args.generations, args.repeats, workdir)
        if args.what in ("size", "all"):
            result["size"] = size(workdir)
    print(machine.line())
    write_json(args.json, {**result, "machine": machine.report()})


if __name__ == "__main__":
    main()
