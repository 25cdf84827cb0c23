"""Benchmark: is the live web view (``archipel view``) responsive at 64 islands and a 2,000-member
merged archive?

A real ``archipel coordinator`` (DTLZ2, 4 objectives, ``--archive-size 2000``, recording its
``bus.mcap``) takes K simulated islands from ``bench_scale.py sim-worker`` (valid stats,
fronts, migrants and checkpoints at G generations/s each); ``archipel view --connect`` follows
it. Once the archive is full, headless chromium (Debian's, through Playwright with
``executable_path``) loads the page ``--repeats`` times and measures, each time:

* ``first render``: from navigation to the island table having K rows and both front plots
  (parallel coordinates, scatter matrix) drawn with the whole archive;
* over ``--stream`` seconds of updates: the main thread's long tasks (PerformanceObserver
  ``longtask``: count, longest, share of the time), the time the page's update handler runs
  per update, and how far the page lags behind the stream (from an update's arrival to the
  end of its drawing; updates dropped because a newer one came first are counted);
* ``redraw``: the front drawn again (what a new archive version does), ``--redraws`` times,
  until both plots hold every member: its time and its longest task (the coordinator
  publishes the archive less often on a loaded machine, so the stream may bring none);
* ``select``: a front member's selection (what a click on a plot does) until the selected
  member's line and the member panel are redrawn, for ``--selects`` members;
* the push channel: bytes/s of the page's event stream and the size of one ``/api/front``.

``--scenario paper``: the simulated islands send plans of the paper's UAV scenario instead
(its best known plan moved by small noise, evaluated for their true F), so the page also
draws the selected member's trajectories in 3-D and from above; the first render then
waits for the 3-D view too, and a selection includes redrawing it.

Medians over the repeats. Example: ``python bench/bench_view.py --json results/bench/view.json``.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core per process (inherited by the children)

import argparse  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import urllib.request  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

from _common import ROOT, Machine, table, write_json  # noqa: E402
from _procs import Child, archipel, wait_listening  # noqa: E402

N_OBJ, N_VAR, POP = 4, 13, 20  # as bench_scale.py's simulated islands
URL = re.compile(r"on (http://\S+/)")
PAGE_MS = 180_000  # bound of every page wait (software WebGL on a busy machine is slow)

# Before the page's own script: long tasks and every pushed event (arrival time, size).
PROBE = """
window.__bench = {longtasks: [], events: []};
new PerformanceObserver((l) => { for (const e of l.getEntries())
  window.__bench.longtasks.push([e.startTime, e.duration]); })
  .observe({type: 'longtask', buffered: true});
const add = EventSource.prototype.addEventListener;
EventSource.prototype.addEventListener = function (type, fn, ...rest) {
  return add.call(this, type, (ev) => {
    window.__bench.events.push([performance.now(), ev.data.length, JSON.parse(ev.data).seq]);
    fn(ev);
  }, ...rest);
};
"""

# After the first render: time the page's update handler, note when each update was drawn,
# and time the drawing functions it calls (the page's globals, so wrapping them reaches the calls).
WRAP = """(parts) => {
  const orig = applyUpdate;
  window.__bench.applied = [];
  window.__bench.parts = Object.fromEntries(parts.map((p) => [p, []]));
  applyUpdate = function (u) {
    const t0 = performance.now();
    const r = orig(u);
    window.__bench.applied.push([t0, performance.now(), u.seq]);
    return r;
  };
  for (const p of parts) {
    const f = window[p];
    window[p] = function (...args) {
      const t0 = performance.now();
      const r = f(...args);
      window.__bench.parts[p].push(performance.now() - t0);
      return r;
    };
  }
}"""
PARTS = ["showStatus", "drawGraph", "drawHypervolume", "drawParcoords", "drawSplom", "markSelected"]

# The island table has K rows, both front plots have drawn the whole front and, with a scene,
# the 3-D view a member; polled once per animation frame, so the frame that drew them has gone.
RENDERED = """([k, scene]) => {
  const n = (id) => document.getElementById(id).dataset.members;
  return document.querySelectorAll('#islands tbody tr').length === k && view.front !== null
    && view.front.F.length > 0 && n('splom') === String(view.front.F.length)
    && n('parcoords') === String(view.front.F.length)
    && (!scene || document.querySelector('#scene3d[data-member]') !== null);
}"""

SELECT = """async (i) => {
  const t0 = performance.now();
  await selectMember(i, true);
  await new Promise((r) => requestAnimationFrame(() => setTimeout(r, 0)));
  return performance.now() - t0;
}"""

# The front drawn again from the page's data (as a new archive version is), until every
# member is on both plots and the frame after it has gone: its start and end.
REDRAW = """async () => {
  const t0 = performance.now();
  drawFront();
  const drawn = () => ['parcoords', 'splom'].every(
    (id) => document.getElementById(id).dataset.members !== undefined);
  await new Promise((r) => {
    const f = () => requestAnimationFrame(drawn() ? () => setTimeout(r, 0) : f);
    f();
  });
  return [t0, performance.now()];
}"""


def median(xs: list[float]) -> float:
    return statistics.median(xs) if xs else float("nan")


def archive_size(endpoint: str, run: str) -> int:
    """The merged archive's size from ``archipel ctl status --json`` (-1 if no answer)."""
    r = subprocess.run(
        archipel("ctl", "--connect", endpoint, "--run", run, "--timeout", "20", "status", "--json"),
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    if r.returncode != 0:
        return -1
    return int((json.loads(r.stdout).get("archive") or {}).get("size") or 0)


def wait_url(view: Child, timeout: float) -> str:
    """The page address ``archipel view`` prints."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = URL.search(view.log_path.read_text(errors="replace"))
        if m:
            return m.group(1)
        if view.poll() is not None:
            raise RuntimeError(f"archipel view exited:\n{view.tail()}")
        time.sleep(0.1)
    raise TimeoutError(f"archipel view printed no address:\n{view.tail()}")


def measure_page(browser: Any, url: str, a: argparse.Namespace, r: int) -> dict[str, Any]:
    """One page load: first render, then ``a.stream`` seconds of updates, then selections."""
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    page.set_default_timeout(PAGE_MS)
    page.add_init_script(PROBE)
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        page.goto(url, wait_until="domcontentloaded")
        scene = a.scenario is not None
        page.wait_for_function(RENDERED, arg=[a.islands, scene], polling="raf", timeout=PAGE_MS)
        first = page.evaluate("performance.now()")
        members = page.evaluate("view.front.F.length")
        page.evaluate(WRAP, PARTS)
        t0 = page.evaluate("performance.now()")
        page.wait_for_timeout(a.stream * 1000)  # the stream runs for this long: what we measure
        t1 = page.evaluate("performance.now()")
        b = page.evaluate("window.__bench")
        sel = [page.evaluate(SELECT, (37 * (r * a.selects + s)) % members)
               for s in range(a.selects)]  # fmt: skip
        redraws = [page.evaluate(REDRAW) for _ in range(a.redraws)]
        parts = page.evaluate("window.__bench.parts")  # with the selections' and redraws'
        tasks = page.evaluate("window.__bench.longtasks")
    finally:
        page.close()
    span = (t1 - t0) / 1000
    lt = [d for s, d in b["longtasks"] if t0 <= s < t1]
    lt_first = [d for s, d in b["longtasks"] if s < first]
    ev = [e for e in b["events"] if t0 <= e[0] < t1]
    arrived = {seq: t for t, _, seq in b["events"]}
    applied = [x for x in b["applied"] if x[0] < t1]
    lags = [end - arrived[seq] for _, end, seq in applied if seq in arrived]
    handler = [end - start for start, end, _ in applied]
    return {
        "first_render_ms": first,
        "first_longtask_max_ms": max(lt_first, default=0.0),
        "members": members,
        "stream_s": span,
        "updates": len(ev),
        "drawn": len(applied),
        "longtasks": len(lt),
        "longtask_max_ms": max(lt, default=0.0),
        "longtask_share": sum(lt) / 1000 / span,
        "handler_ms_median": median(handler),
        "handler_ms_max": max(handler, default=float("nan")),
        "lag_ms_median": median(lags),
        "lag_ms_max": max(lags, default=float("nan")),
        "stream_bytes_per_s": sum(n for _, n, _ in ev) / span,
        "select_ms": sel,
        "redraw_ms": [t1 - t0 for t0, t1 in redraws],
        "redraw_task_ms": [
            max((d for s, d in tasks if t0 <= s < t1), default=0.0) for t0, t1 in redraws
        ],  # fmt: skip
        "page_errors": errors,
        **{f"{p}_ms": median(parts[p]) for p in PARTS},
    }


def run(a: argparse.Namespace, work: Path) -> dict[str, Any]:
    from playwright.sync_api import sync_playwright

    from archipel.shared.bus.session import free_tcp_port, local_endpoint

    chromium = shutil.which("chromium")
    if chromium is None:
        raise SystemExit("chromium is not installed (scripts/setup.sh test installs it)")
    port = free_tcp_port()
    endpoint, run_name = local_endpoint(port), f"view-{a.islands}"
    nice = ["nice", "-n", str(a.nice)]
    problem = (
        [a.scenario]
        if a.scenario
        else ["--problem", "dtlz2", "--objectives", str(N_OBJ), "--variables", str(N_VAR)]
    )
    gens = "100000" if a.scenario else "10000000"  # a scenario's log is larger a generation
    coord = Child(
        [*nice, *archipel("coordinator", *problem, "--generations", gens, "--population",
         str(POP), "--archive-size",
         str(a.archive), "--listen", endpoint, "--run", run_name, "--out", str(work / run_name),
         "--quiet", "--insecure")],
        work / "coordinator.log",
    )  # fmt: skip
    sim = view = None
    try:
        wait_listening(port, 60, coord)
        sim = Child(
            [*nice, sys.executable, str(ROOT / "bench" / "bench_scale.py"), "sim-worker",
             "--endpoint", endpoint, "--run", run_name, "--islands", str(a.islands),
             "--rate", str(a.rate), "--seconds", "100000", "--result", str(work / "sim.json"),
             *(["--scenario", a.scenario] if a.scenario else [])],
            work / "sim.log",
        )  # fmt: skip
        t_fill = time.monotonic()
        while (size := archive_size(endpoint, run_name)) < a.archive:
            if sim.poll() is not None or (time.monotonic() - t_fill > a.fill_s and size <= 0):
                raise RuntimeError(f"archive at {size} of {a.archive}:\n{sim.tail()}")
            if time.monotonic() - t_fill > a.fill_s:
                break  # measured at the size it reached (printed, and in each repeat's members)
            time.sleep(1.0)
        fill_s = time.monotonic() - t_fill
        print(f"archive at {size} of {a.archive} {fill_s:.0f} s after the simulator started",
              flush=True)  # fmt: skip
        view = Child(
            [*nice, *archipel("view", "--connect", endpoint, "--run", run_name, "--port", "0")],
            work / "view.log",
        )  # fmt: skip
        url = wait_url(view, 60)
        with urllib.request.urlopen(url + "api/front", timeout=60) as resp:
            front_bytes = len(resp.read())
        repeats = []
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
            try:
                for r in range(a.repeats):
                    repeats.append(measure_page(browser, url, a, r))
                    x = repeats[-1]
                    print(f"repeat {r}: first render {x['first_render_ms']:.0f} ms, "
                          f"{x['longtasks']} long tasks (max {x['longtask_max_ms']:.0f} ms), "
                          f"handler {x['handler_ms_median']:.0f} ms, lag "
                          f"{x['lag_ms_median']:.0f} ms, select "
                          f"{median(x['select_ms']):.0f} ms", flush=True)  # fmt: skip
            finally:
                browser.close()
        # the front as the view serves it at the end (its size if it has grown since)
        with urllib.request.urlopen(url + "api/front", timeout=60) as resp:
            front_bytes = max(front_bytes, len(resp.read()))
    finally:
        for c in (view, sim):
            if c is not None:
                c.close()
        coord.close()
    return {"repeats": repeats, "front_bytes": front_bytes, "fill_s": fill_s}


def summary(repeats: list[dict[str, Any]]) -> dict[str, float]:
    lists = ("select_ms", "redraw_ms", "redraw_task_ms")
    keys = [k for k in repeats[0] if k not in (*lists, "page_errors")]
    out = {k: median([float(x[k]) for x in repeats]) for k in keys}
    for k in lists:
        out[k] = median([s for x in repeats for s in x[k]])
        out[f"{k}_max"] = max((s for x in repeats for s in x[k]), default=float("nan"))
    out["page_errors"] = sum(len(x["page_errors"]) for x in repeats)
    return out


def pair(s: dict[str, float], a: str, b: str) -> str:
    """Two figures of a summary as "a / b" in whole units."""
    return f"{s[a]:.0f} / {s[b]:.0f}"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--islands", type=int, default=64, help="simulated islands")
    ap.add_argument("--rate", type=float, default=5.0, help="generations/s of each island")
    ap.add_argument("--archive", type=int, default=2000, help="merged archive capacity")
    ap.add_argument("--scenario", default=None,
                    help="islands sending plans of this UAV scenario (paper) instead of DTLZ2; "
                         "the page then draws the 3-D view too")  # fmt: skip
    ap.add_argument("--fill-s", type=float, default=300.0,
                    help="longest wait for a full archive (then: measured as it is)")  # fmt: skip
    ap.add_argument("--repeats", type=int, default=3, help="page loads")
    ap.add_argument("--stream", type=float, default=20.0, help="seconds of updates per load")
    ap.add_argument("--selects", type=int, default=5, help="member selections per load")
    ap.add_argument("--redraws", type=int, default=3, help="front redraws timed per load")
    ap.add_argument("--nice", type=int, default=5, help="niceness of the run's processes")
    ap.add_argument("--keep", type=Path, default=None, help="keep the run folder here")
    ap.add_argument("--json", type=Path, default=None)
    return ap


def main(argv: list[str] | None = None) -> None:
    a = build_parser().parse_args(argv)
    machine = Machine()
    if a.keep is not None:
        a.keep.mkdir(parents=True, exist_ok=True)
        res = run(a, a.keep)
    else:
        with tempfile.TemporaryDirectory(prefix="bench-view-") as tmp:
            res = run(a, Path(tmp))
    s = summary(res["repeats"])
    problem = f"scenario {a.scenario}" if a.scenario else f"DTLZ2, {N_OBJ} objectives"
    print(f"\narchipel view, {a.islands} simulated islands at {a.rate:g} generations/s, "
          f"archive {s['members']:.0f} of {a.archive} ({problem}); "
          f"medians of {a.repeats} page loads:")  # fmt: skip
    rows = [
        ["first render (table + front plots), ms", s["first_render_ms"]],
        ["its longest task, ms", s["first_longtask_max_ms"]],
        ["updates received / drawn in the window", f"{s['updates']:.0f} / {s['drawn']:.0f}"],
        ["long tasks in the window", s["longtasks"]],
        ["longest long task, ms", s["longtask_max_ms"]],
        ["main thread in long tasks, share", s["longtask_share"]],
        ["update handler, ms (median / max)", pair(s, "handler_ms_median", "handler_ms_max")],
        ["lag arrival -> drawn, ms (median / max)", pair(s, "lag_ms_median", "lag_ms_max")],
        ["member selection, ms (median / max)", pair(s, "select_ms", "select_ms_max")],
        ["front redrawn (new version), ms (median / max)", pair(s, "redraw_ms", "redraw_ms_max")],
        ["its longest task, ms (median / max)", pair(s, "redraw_task_ms", "redraw_task_ms_max")],
        ["drawing: hypervolume chart, ms", s["drawHypervolume_ms"]],
        ["drawing: parallel coordinates / scatter matrix, ms",
         pair(s, "drawParcoords_ms", "drawSplom_ms")],
        ["drawing: selection marks, ms", f"{s['markSelected_ms']:.1f}"],
        ["push channel, kB/s", s["stream_bytes_per_s"] / 1e3],
        ["/api/front, kB", res["front_bytes"] / 1e3],
        ["page errors (all loads)", s["page_errors"]],
    ]  # fmt: skip
    print(table(["what", "value"], rows, digits=2))
    line = machine.line()
    print(line)
    write_json(a.json, {"args": {k: str(v) for k, v in vars(a).items()}, "summary": s, **res,
                        "machine": machine.report()})  # fmt: skip


if __name__ == "__main__":
    main()
