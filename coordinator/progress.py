"""The live status line of a run on stderr, for `archipel run`, `archipel coordinator` and
`archipel island`: the run's state, the share done, each island's generation, evaluations,
the merged front, and the time left."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

from archipel.coordinator.node import Coordinator
from archipel.coordinator.termination import TerminationRules
from archipel.shared.status_line import StatusLine


class ProgressSink(Protocol):
    """Where a run's progress goes: called after every tick (``force`` at the end), closed
    once the run is over."""

    def __call__(self, coord: Coordinator, force: bool = False) -> None: ...

    def close(self) -> None: ...


class NoProgress:
    """A progress sink that shows nothing (a run driven from Python)."""

    def __call__(self, coord: Coordinator, force: bool = False) -> None:
        pass

    def close(self) -> None:
        pass


def done_share(st: Mapping[str, Any], rules: TerminationRules | None, run_s: float) -> float | None:
    """How far the run is towards its first stopping rule, in [0, 1] (the largest share of
    generations, evaluations or wall time; the run stops on the first that fires), or None
    when no rule bounds it. ``run_s``: seconds since the run started."""
    isl = st.get("islands", [])
    gens = rules.generations if rules is not None else st.get("generations")
    shares = []
    if gens and isl:
        shares.append(min(i["gen"] or 0 for i in isl) / gens)
    if rules is not None and rules.evaluations:
        shares.append(sum(i["evaluations"] for i in isl) / rules.evaluations)
    if rules is not None and rules.wall_time:
        shares.append(run_s / rules.wall_time)
    return min(1.0, max(shares)) if shares else None


def _island(i: Mapping[str, Any]) -> str:
    """``id:gen``, with the island's state word when it no longer runs (finished, lost)."""
    gen = "-" if i["gen"] is None else i["gen"]
    return f"{i['id']}:{gen}" if i["alive"] else f"{i['id']}:{gen} {i['state']}"


class RunLine:
    """Builds the status line from successive status maps; the time left is extrapolated
    from the share done since this line first saw the run progress."""

    def __init__(self) -> None:
        self.first: tuple[float, float] | None = None  # (now, share) when it first moved
        self.started: float | None = None  # now when the run left 'waiting'

    def __call__(
        self, st: Mapping[str, Any], now: float, rules: TerminationRules | None = None
    ) -> str:
        state = st.get("state", "?")
        if self.started is None and state != "waiting":
            self.started = now
        run_s = now - self.started if self.started is not None else 0.0
        isl = st.get("islands", [])
        if state == "waiting":
            joined = sum(1 for i in isl if i["alive"])
            return f"{now:6.1f}s waiting  for islands: {joined} of {st.get('expected', '?')} joined"
        evals = sum(i["evaluations"] for i in isl)
        live = [i for i in isl if i["alive"]]
        if state in ("finished", "stopping") or not live:
            rate = f"avg {evals / run_s / 1000:.1f}k/s" if run_s > 0 else "-"
        else:
            rate = f"{sum(i['evals_per_s'] for i in live) / 1000:.1f}k/s"
        share = done_share(st, rules, run_s) if state != "finished" else None
        done, eta = "", ""
        if share is not None:
            done = f" {share:4.0%}"
            if self.first is None and share > 0:
                self.first = (now, share)
            if self.first is not None and share > self.first[1]:
                t, s = self.first
                eta = f"  eta {(now - t) * (1 - share) / (share - s):.0f}s"
        a = st.get("archive", {})
        return (
            f"{now:6.1f}s {state:8s}{done}  gen {' '.join(_island(i) for i in isl) or '-'}"
            f"  evals {evals} ({rate})  merged front {a.get('size', 0)}  "
            f"hv {a.get('hv', 0.0):.4f}{eta}"
        )


class Progress(StatusLine):
    """The run's status line on stderr (rewritten in place on a terminal, every few seconds
    otherwise)."""

    def __init__(self, quiet: bool, every: float | None = None) -> None:
        super().__init__(quiet)
        self.every = every if every is not None else (0.25 if self.tty else 5.0)
        self.last = -1e9
        self.line = RunLine()

    def __call__(self, coord: Coordinator, force: bool = False) -> None:
        if self.quiet:
            return
        now = coord.now_s()
        if not force and now - self.last < self.every:
            return
        self.last = now
        self.write(self.line(coord.status, now, coord.state.termination.rules))
