"""The status line of `archipel solve` on stderr: one island's generation statistics (the
population means of the objectives under their full names)."""

from __future__ import annotations

from archipel.island.evolve import GenerationStats
from archipel.shared.status_line import StatusLine


class Progress(StatusLine):
    """One status line on stderr: rewritten in place on a terminal, every 10% otherwise."""

    def __init__(self, generations: int, names: tuple[str, ...], quiet: bool) -> None:
        super().__init__(quiet)
        self.generations, self.names = generations, names
        self.next_report = 0

    def __call__(self, s: GenerationStats, elapsed: float) -> None:
        if self.quiet:
            return
        done = s.gen / max(self.generations, 1)
        if not self.tty and (s.gen < self.next_report and s.gen != self.generations):
            return
        self.next_report = s.gen + max(1, self.generations // 10)
        rate = s.gen / elapsed if elapsed > 0 else 0.0
        eta = (self.generations - s.gen) / rate if rate > 0 else 0.0
        means = " ".join(f"{n}={m:.5g}" for n, m in zip(self.names, s.means, strict=True))
        line = (
            f"gen {s.gen}/{self.generations} ({done:4.0%})  feasible {s.feasible_share:4.0%}"
            f"  hv {s.hv:.4f}  pc {s.pc1:.2f}/{s.pc2:.2f}  mean {means}  "
            f"{rate:.0f} gen/s  eta {eta:.0f}s"
        )
        self.write(line)
