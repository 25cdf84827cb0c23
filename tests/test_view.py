"""`archipel view` in a real browser: headless Debian chromium driven by Playwright (its own
browser download is not used), against a live 3-island run and the log it leaves.

The live page's island rows must match `archipel ctl status --json`, its hypervolume chart
and 3-D view must draw, selecting a front member must change the 3-D view, control needs the
printed token, and the replayed log's slider must move the generation shown. A log that is
cut short or not MCAP at all, an endpoint where nothing answers and an unknown run give a
page that says so. Every step waits on what it needs (page selectors, the run's status)
with a generous bound: the machine may be loaded. Screenshots are kept in the test folder
(and in $ARCHIPEL_ARTEFACTS, if set).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from support.processes import WAIT, Procs, ctl, finish

from archipel.shared.bus.session import free_tcp_port, local_endpoint

CHROMIUM = shutil.which("chromium")
playwright = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")

pytestmark = [
    pytest.mark.slow,
    pytest.mark.timeout(900),
    pytest.mark.skipif(
        CHROMIUM is None, reason="chromium is not installed (scripts/setup.sh test)"
    ),
]
PAGE_WAIT_MS = 180_000  # a loaded 2-core machine renders WebGL in software, slowly
URL = re.compile(r"on (http://\S+/)")
TOKEN = re.compile(r"control token: (\S+)")


def start_view(procs: Procs, name: str, *args: str) -> tuple[str, str]:
    """Start ``archipel view ARGS --port 0``; its URL and everything it printed at start."""
    p = procs.start(["view", *args, "--port", "0"], name)
    deadline = time.monotonic() + WAIT
    while time.monotonic() < deadline:
        out = procs.out(p)
        m = URL.search(out)
        if m and (TOKEN.search(out) or "--control" not in args):
            return m.group(1), out
        if p.poll() is not None:
            pytest.fail(f"archipel view exited: {procs.output(p)}")
        time.sleep(0.1)
    pytest.fail(f"archipel view printed no address: {procs.output(p)}")


@pytest.fixture
def browser():
    """Headless chromium (the system's), closed at the end of the test."""
    with playwright.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            yield b
        finally:
            b.close()


def open_page(browser, url: str):
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    page.set_default_timeout(PAGE_WAIT_MS)
    page.goto(url, wait_until="domcontentloaded")
    return page


def rows(page) -> dict[str, dict[str, str]]:
    """The island table as shown: island id -> column -> text."""
    return page.evaluate(
        """() => Object.fromEntries([...document.querySelectorAll('#islands tbody tr')].map(
             tr => [tr.dataset.island, Object.fromEntries([...tr.cells].map(
               td => [td.dataset.col, td.textContent]))]))"""
    )


def drawn(page, selector: str, tmp_path: Path) -> bool:
    """Whether an element's screenshot shows a drawing (pixel values spread, not a blank
    area) within the page timeout: WebGL scenes draw a while after the page has their data."""
    import matplotlib.image

    path = tmp_path / "element.png"
    deadline = time.monotonic() + PAGE_WAIT_MS / 1000
    while True:
        path.write_bytes(page.locator(selector).screenshot(timeout=PAGE_WAIT_MS))
        spread = float(np.asarray(matplotlib.image.imread(path))[..., :3].std())
        if spread > 0.05 or time.monotonic() > deadline:  # a blank area: 0 (values 0..1)
            return spread > 0.05
        page.wait_for_timeout(1000)  # the next frame of the browser, not a state we wait on


def keep(page, tmp_path: Path, name: str) -> Path:
    """A full-page screenshot in the test folder (and $ARCHIPEL_ARTEFACTS)."""
    path = tmp_path / name
    page.screenshot(path=str(path), full_page=True, timeout=PAGE_WAIT_MS)
    if os.environ.get("ARCHIPEL_ARTEFACTS"):
        Path(os.environ["ARCHIPEL_ARTEFACTS"]).mkdir(parents=True, exist_ok=True)
        shutil.copy(path, Path(os.environ["ARCHIPEL_ARTEFACTS"]) / name)
    return path


def post_control(page, command: str, token: str | None) -> tuple[int, dict]:
    """POST a control request from the page, as its buttons do."""
    r = page.evaluate(
        """async ([command, token]) => {
             const body = token === null ? {command} : {command, token};
             const r = await fetch('/api/control', {method: 'POST', body: JSON.stringify(body)});
             return [r.status, await r.json()];
           }""",
        [command, token],
    )
    return r[0], r[1]


# Where member k is drawn, in CSS pixels of its plot: on its parallel-coordinates line halfway
# between the first two axes, or its dot in the scatter matrix's panel (row 1, column 0).
WHERE = """([id, k]) => {
  const pf = view.pf;
  if (id === '#parcoords') {
    const g = view.pcGeometry;
    return [(g.x(0) + g.x(1)) / 2, (g.y(scaled(pf, k, 0)) + g.y(scaled(pf, k, 1))) / 2];
  }
  const g = view.smGeometry;
  return [g.x(0, scaled(pf, k, 0)), g.y(1, scaled(pf, k, 1))];
}"""
# The colour of one pixel (CSS pixels x, y) of a plot's drawing (0) or selection (1) canvas.
PIXEL = """([id, layer, x, y]) => {
  const c = document.querySelectorAll(id + ' canvas')[layer], r = window.devicePixelRatio || 1;
  return [...c.getContext('2d').getImageData(Math.round(x * r), Math.round(y * r), 1, 1).data];
}"""


def click_member(page, plot: str, other: str | None) -> str:
    """Click where a member other than ``other`` is drawn on ``plot``'s canvas; check that it
    was drawn there and that the selection, drawn above it, is there now; the member selected."""
    page.wait_for_function(
        f"document.querySelector('{plot}').dataset.members === String(view.front.F.length)"
    )
    n = page.evaluate("view.front.F.length")
    assert n >= 2, n
    k = n // 2 if str(n // 2) != other else n // 2 + 1
    x, y = page.evaluate(WHERE, [plot, k])
    assert page.evaluate(PIXEL, [plot, 0, x, y])[3] > 0, "the member is not drawn where it is"
    page.locator(plot).scroll_into_view_if_needed()
    box = page.locator(plot).bounding_box()  # in the viewport, where the mouse clicks
    page.mouse.click(box["x"] + x, box["y"] + y)
    page.wait_for_function(f"document.querySelector('#member').dataset.selected !== '{other}'")
    chosen = page.get_attribute("#member", "data-selected")
    page.wait_for_function(  # the selection's canvas has drawn it
        f"document.querySelectorAll('{plot} canvas')[1].dataset.selected === '{chosen}'"
    )
    r, g, b, alpha = page.evaluate(PIXEL, [plot, 1, x, y])
    assert (r, g, b, alpha) == (0xDD, 0x44, 0x00, 255), "the selection is not drawn there"
    return chosen


def test_live_run_and_its_replayed_log_in_a_browser(procs, browser, tmp_path):
    e, run, out = local_endpoint(free_tcp_port()), "view", tmp_path / "out"
    args = ["run", "paper", "--islands", "3", "--generations", "1000000", "--population", "20"]
    runner = procs.start([*args, "--listen", e, "--run", run, "--out", str(out), "--quiet"], "run")
    url, printed = start_view(procs, "live", "--connect", e, "--run", run, "--control")
    token = TOKEN.search(printed).group(1)
    page = open_page(browser, f"{url}?token={token}")
    page.wait_for_function(
        "document.querySelectorAll('#islands tbody tr').length === 3", timeout=PAGE_WAIT_MS
    )
    # control without the token is refused, with it pause is done
    code, reply = post_control(page, "pause", None)
    assert code == 403 and "refused" in reply["message"], reply
    code, reply = post_control(page, "pause", "not-the-token")
    assert code == 403 and "token" in reply["message"], reply
    page.click("button[data-command=pause]")
    page.wait_for_selector("#control-reply[data-ok=true]")
    page.wait_for_function(
        """[...document.querySelectorAll('#islands td[data-col=state]')]
             .filter(td => td.textContent.includes('(paused)')).length === 3""",
        timeout=PAGE_WAIT_MS,
    )
    st = json.loads(ctl(e, run, "status", "--json").stdout)
    seen = page.eval_on_selector("#hv", "e => Number(e.dataset.points)")
    page.wait_for_function(f"Number(document.querySelector('#hv').dataset.points) > {seen}")
    shown = rows(page)
    assert sorted(shown) == sorted(i["id"] for i in st["islands"]) == ["0", "1", "2"]
    for i in st["islands"]:
        r = shown[i["id"]]
        assert r["gen"] == str(i["gen"]) and r["state"] == "running (paused)", (r, i)
        assert r["hv"] == (f"{i['hv']:.4f}" if i["hv"] is not None else "-"), (r, i)
        assert r["front"] == str(i["front_size"]) and r["alive"] == "yes", (r, i)
    api = json.loads(page.evaluate("fetch('/api/status').then(r => r.text())"))
    assert [i["gen"] for i in api["islands"]] == [i["gen"] for i in st["islands"]]
    assert set(api) == set(st)
    # the hypervolume chart has lines, the 3-D view draws the selected member
    assert page.get_attribute("#hv", "data-lines") == "4"  # 3 islands and the merged archive
    assert drawn(page, "#hv", tmp_path)
    page.wait_for_selector("#scene3d[data-member]")
    assert drawn(page, "#scene3d", tmp_path) and drawn(page, "#top", tmp_path)
    before = page.get_attribute("#scene3d", "data-member")
    chosen = click_member(page, "#parcoords", before)
    assert chosen != before
    page.wait_for_selector(f"#scene3d[data-member='{chosen}']")
    again = click_member(page, "#splom", chosen)  # a dot of the scatter matrix, likewise
    page.wait_for_selector(f"#scene3d[data-member='{again}']")
    keep(page, tmp_path, "view-live.png")
    # an unknown run on the same endpoint: a page that says so
    other, _ = start_view(procs, "unknown", "--connect", e, "--run", "nosuch", "--timeout", "2")
    p2 = open_page(browser, other)
    p2.wait_for_selector("body[data-state=error]")
    assert "no coordinator serves run 'nosuch'" in p2.inner_text("#message")
    p2.close()
    # stop the run from the page; it ends and leaves its log
    page.click("button[data-command=stop]")
    assert finish(procs, runner, timeout=180) == 0, procs.output(runner)
    page.close()
    final = json.loads((out / "summary.json").read_text())
    replay_view(procs, browser, tmp_path, out, final)


def replay_view(procs: Procs, browser, tmp_path: Path, out: Path, final: dict) -> None:
    """The run folder replayed: the slider moves the generation shown."""
    url, _ = start_view(procs, "replay", str(out))
    page = open_page(browser, url)
    page.wait_for_selector("body[data-state=ready]")
    end_gen = int(page.get_attribute("#shown-gen", "data-gen"))
    status = json.loads(page.evaluate("fetch('/api/status').then(r => r.text())"))
    assert end_gen == max(i["gen"] for i in status["islands"]), status["islands"]
    assert len(final["islands"]) == 3
    page.wait_for_selector("#scene3d[data-member]")
    frames = json.loads(page.evaluate("fetch('/api/state').then(r => r.text())"))["frames"]
    gens = [max((i["gen"] or 0 for i in f["islands"]), default=0) for f in frames]
    earlier = [k for k, g in enumerate(gens) if 0 < g < end_gen]
    assert earlier, gens
    k = earlier[len(earlier) // 2]
    page.eval_on_selector(  # as dragging the slider does
        "#slider", f"e => {{ e.value = '{k}'; e.dispatchEvent(new Event('input')); }}"
    )
    page.wait_for_function(f"document.querySelector('#shown-gen').dataset.gen === '{gens[k]}'")
    g0 = frames[k]["islands"][0]["gen"]
    assert rows(page)["0"]["gen"] == ("-" if g0 is None else str(g0))
    page.select_option("#speed", "100")
    page.click("#play")
    page.wait_for_function(f"document.querySelector('#shown-gen').dataset.gen === '{end_gen}'")
    assert drawn(page, "#hv", tmp_path)
    keep(page, tmp_path, "view-replay.png")
    code, reply = post_control(page, "stop", "anything")
    assert code == 403 and "refused" in reply["message"]
    page.close()
    # the same log cut short: salvaged up to the cut, and the page says so
    data = (out / "bus.mcap").read_bytes()
    cut = tmp_path / "cut-short.mcap"
    cut.write_bytes(data[: len(data) * 3 // 5])
    url, _ = start_view(procs, "cut", str(cut))
    page = open_page(browser, url)
    page.wait_for_selector("body[data-state=ready]")
    assert page.inner_text("#note").strip(), "no note on a salvaged log"
    page.close()


def test_bad_logs_and_an_unreachable_endpoint_give_a_page_that_says_so(procs, browser, tmp_path):
    foreign = tmp_path / "foreign.mcap"
    foreign.write_bytes(b"this is not an MCAP file\n" * 100)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(b"\x89MCAP0\r\n")  # the magic, then nothing
    nowhere = local_endpoint(free_tcp_port())
    cases = [
        (["view", str(foreign)], ["foreign.mcap"]),
        (["view", str(cut)], ["cut.mcap"]),
        (["view", "--connect", nowhere, "--run", "r", "--timeout", "1"], ["nothing"]),
    ]
    for k, (args, words) in enumerate(cases):
        url, _ = start_view(procs, f"bad{k}", *args[1:])
        page = open_page(browser, url)
        page.wait_for_selector("body[data-state=error]")
        text = page.inner_text("#message")
        assert all(w in text for w in words), text
        page.close()
