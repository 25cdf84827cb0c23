"""The interactive pages of a result: summary.html in a run folder (``archipel run``,
``archipel solve``) and report.html beside an experiment's report.md.

A page must work from the file alone: plotly.js inline, no script loaded from elsewhere,
the figures' data in the file. When chromium and Playwright are there, the page is loaded
headless with every request off the file refused, and must draw each figure with no console
error. Without plotly the page is left out with one line saying why.
"""

from __future__ import annotations

import csv
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from support.processes import CLI, WAIT

CHROMIUM = shutil.which("chromium")
REMOTE_SCRIPT = re.compile(r"<script[^>]*\bsrc\s*=\s*[\"']?\s*(https?:)?//", re.IGNORECASE)
SMALL = ["--generations", "6", "--population", "20", "--seed", "2", "--quiet"]


def check_offline_page(path: Path) -> str:
    """The page's text, after the checks that need no browser."""
    text = path.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    assert not REMOTE_SCRIPT.search(text), "a script loaded from the network"
    assert text.count("<script") >= 2 and "Plotly.newPlot" in text
    assert len(text) > 3_000_000  # plotly.js inline (about 4.8 MB)
    return text


def load_in_chromium(path: Path) -> int:
    """Load ``path`` headless with every non-file request refused; the number of figures
    drawn (each plotly div that became a plot), after asserting no console error."""
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    if CHROMIUM is None:
        pytest.skip("chromium is not installed (scripts/setup.sh test)")
    errors: list[str] = []
    remote: list[str] = []
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1300, "height": 900})
            page.set_default_timeout(WAIT * 1000)
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))

            def route(r):
                if r.request.url.startswith("file:"):
                    return r.continue_()
                remote.append(r.request.url)
                return r.abort()

            page.route("**/*", route)
            page.goto(path.as_uri(), wait_until="load")
            figs = page.evaluate("document.querySelectorAll('div.fig > div > div[id]').length")
            page.wait_for_function(f"document.querySelectorAll('.js-plotly-plot').length == {figs}")
        finally:
            browser.close()
    assert errors == [] and remote == []
    return figs


def test_run_folder_summary_html_is_interactive_offline_and_holds_the_data(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run(
        [*CLI, "run", "paper", "--islands", "2", *SMALL, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=WAIT,
    )
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert "summary.html" in summary["files"]
    text = check_offline_page(out / "summary.html")
    n = summary["front_size"]
    assert f"final front: {n} solutions" in text
    front = json.loads((out / "front.json").read_text())["solutions"]
    assert all(repr(row["distance"]) in text for row in front)  # the front's values
    for heading in ("convergence", "trajectories in 3-D", "trajectories from above",
                    "hypervolume over time", "final front: scatter matrix"):  # fmt: skip
        assert f"<h2>{heading}</h2>" in text
    assert '"type":"surface"' in text and '"type":"scatter3d"' in text
    assert load_in_chromium(out / "summary.html") == text.count("<h2>") == 6


def test_without_plotly_summary_html_is_left_out_with_one_line(tmp_path):
    out = tmp_path / "solve"
    code = (
        "import sys; sys.modules['plotly'] = None; from archipel.cli.entry import main; "
        "sys.argv = ['archipel', *sys.argv[1:]]; main()"
    )
    r = subprocess.run(
        [sys.executable, "-c", code, "solve", "--problem", "dtlz2", *SMALL, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=WAIT,
    )
    assert r.returncode == 0, r.stderr
    notes = [line for line in r.stderr.splitlines() if "summary.html" in line]
    assert notes == ["summary.html not written: plotly is not installed (pip install "
                     "'archipel[view]')"]  # fmt: skip
    assert not (out / "summary.html").exists() and (out / "front_parallel.png").exists()
    assert "summary.html" not in json.loads((out / "summary.json").read_text())["files"]


def test_experiment_report_html_beside_report_md(tmp_path):
    out = tmp_path / "exp"
    args = ["--runs", "2", "--generations", "11", "--population", "16", "--jobs", "2"]
    r = subprocess.run(
        [*CLI, "experiment", "paper", *args, "--only", "protocol", "--quiet", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=WAIT,
    )
    assert r.returncode == 0, r.stderr
    assert "report.html" in (out / "report.md").read_text()
    text = check_offline_page(out / "report.html")
    with (out / "tables" / "runs.csv").open() as fh:
        runs = list(csv.DictReader(fh))
    assert {row["contender"] for row in runs} == {"dsnsga3", "nsga3", "rvea", "grea"}
    for row in runs:  # every run's best distance, with its seed on hover
        assert repr(float(row["best_distance"])) in text
    assert '"seed 1"' in text and '"seed 2"' in text
    for heading in ("Fig. 5: distance", "Fig. 5: coordination", "indicators: hv",
                    "trajectories in 3-D", "trajectories from above"):  # fmt: skip
        assert f"<h2>{heading}</h2>" in text
    assert load_in_chromium(out / "report.html") == text.count("<h2>") >= 9
