"""Helpers shared by the benchmark scripts: summaries, a plain table, JSON output, and what
the machine was doing meanwhile (load average, CPU steal), so a reader can judge the noise.

Not part of the archipel package; the scripts in this folder import it, and its siblings
``_procs`` (child processes and /proc readings) and ``_samples`` (sample data of the paper
scenario), by their plain names (the folder of a script run as ``python bench/x.py`` is
first on ``sys.path``). No script imports another script.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"


@dataclass(frozen=True)
class Summary:
    """Median, min and max of repeated measurements (NaN-free values only)."""

    median: float
    min: float
    max: float
    n: int

    @classmethod
    def of(cls, values: Iterable[float]) -> Summary:
        """Summarise ``values``; NaN values are left out, an empty set gives NaNs."""
        v = np.array([x for x in values if not math.isnan(x)], dtype=np.float64)
        if v.size == 0:
            return cls(math.nan, math.nan, math.nan, 0)
        return cls(float(np.median(v)), float(v.min()), float(v.max()), int(v.size))

    def as_dict(self) -> dict[str, float | int]:
        return {"median": self.median, "min": self.min, "max": self.max, "n": self.n}


def fmt(x: float | int | str | None, digits: int = 3) -> str:
    """A number for the table: fixed digits, or as is for ints and strings."""
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    if isinstance(x, bool | int | np.integer):
        return str(int(x))
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf"
    return f"{x:.{digits}f}"


def table(headers: Sequence[str], rows: Sequence[Sequence[Any]], digits: int = 3) -> str:
    """A plain, right-aligned text table (first column left-aligned)."""
    cells = [[fmt(c, digits) if not isinstance(c, str) else c for c in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) for i, h in enumerate(headers)]

    def line(items: Sequence[str]) -> str:
        first = items[0].ljust(widths[0])
        rest = (s.rjust(w) for s, w in zip(items[1:], widths[1:], strict=True))
        return "  ".join([first, *rest])

    out = [line(list(headers)), "  ".join("-" * w for w in widths)]
    out += [line(r) for r in cells]
    return "\n".join(out)


def cpu_times() -> list[int] | None:
    """The aggregate 'cpu' line of /proc/stat (jiffies), or None off Linux."""
    try:
        with open("/proc/stat") as f:
            first = f.readline().split()
    except OSError:
        return None
    return [int(v) for v in first[1:]] if first and first[0] == "cpu" else None


class Machine:
    """What the machine did while a benchmark ran: load average and the CPU steal share
    (over all cores, from /proc/stat), both at start and end."""

    def __init__(self) -> None:
        self.t0 = time.time()
        self.load0 = os.getloadavg()
        self.cpu0 = cpu_times()

    def report(self) -> dict[str, Any]:
        """The environment and the noise indicators since construction."""
        cpu1 = cpu_times()
        steal = busy_others = math.nan
        if self.cpu0 is not None and cpu1 is not None:
            d = [b - a for a, b in zip(self.cpu0, cpu1, strict=False)]
            total = sum(d[:8]) or 1
            # user nice system idle iowait irq softirq steal
            steal = d[7] / total if len(d) > 7 else math.nan
            busy_others = 1.0 - (d[3] + d[4]) / total
        return {
            "python": sys.version.split()[0],
            "platform": platform.platform(),
            "numpy": np.__version__,
            "cpu_count": os.cpu_count(),
            "affinity": affinity(),
            "blas_threads_env": {
                k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
            },
            "git": git_revision(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(self.t0)),
            "seconds": time.time() - self.t0,
            "loadavg_start": list(self.load0),
            "loadavg_end": list(os.getloadavg()),
            "cpu_steal_share": steal,
            "cpu_busy_share_all_cores": busy_others,
        }

    def line(self) -> str:
        """One line for the terminal."""
        r = self.report()
        return (
            f"machine: {r['cpu_count']} cores, affinity {r['affinity']}, load average "
            f"{r['loadavg_start'][0]:.2f} -> {r['loadavg_end'][0]:.2f}, steal "
            f"{100 * r['cpu_steal_share']:.1f}%, all cores busy "
            f"{100 * r['cpu_busy_share_all_cores']:.0f}% over {r['seconds']:.0f} s"
        )


def affinity() -> list[int] | None:
    """The cores this process may run on (None where the OS does not say)."""
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return None


def git_revision() -> str | None:
    """HEAD's commit, with '+dirty' when the work tree has changes (None without git)."""
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return rev + ("+dirty" if dirty else "")


def write_json(path: str | os.PathLike[str] | None, data: dict[str, Any]) -> None:
    """Write ``data`` as indented JSON (NaN and inf as null) if a path is given."""
    if path is None:
        return

    def clean(o: Any) -> Any:
        if isinstance(o, dict):
            return {str(k): clean(v) for k, v in o.items()}
        if isinstance(o, list | tuple):
            return [clean(v) for v in o]
        if isinstance(o, np.generic):
            o = o.item()
        if isinstance(o, float) and not math.isfinite(o):
            return None
        return o

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(clean(data), indent=2) + "\n")
    print(f"wrote {p}")


def rotated(items: Sequence[Any], r: int) -> list[Any]:
    """``items`` rotated left by ``r``: repeat r starts with a different contender, so no
    contender always runs first (or right after the same neighbour)."""
    k = r % len(items)
    return [*items[k:], *items[:k]]


class Timer:
    """A callable wrapper that accumulates the wall time and count of calls to ``fn``."""

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.fn = fn
        self.seconds = 0.0
        self.calls = 0

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - t0
            self.calls += 1

    def reset(self) -> None:
        self.seconds = 0.0
        self.calls = 0
