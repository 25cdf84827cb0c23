"""The status line of `archipel solve` on stderr: one island's generation statistics."""

from __future__ import annotations

import sys

from archipel.island.evolve import GenerationStats


class Progress:
    """One status line on stderr: rewritten in place on a terminal, every 10% otherwise."""

    def __init__(self, generations: int, names: tuple[str, ...], quiet: bool) -> None:
        self.generations, self.names, self.quiet = generations, names, quiet
        self.tty = sys.stderr.isatty()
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
        means = " ".join(f"{n[:5]}={m:.5g}" for n, m in zip(self.names, s.means, strict=True))
        line = (
            f"gen {s.gen}/{self.generations} ({done:4.0%})  feasible {s.feasible_share:4.0%}"
            f"  hv {s.hv:.4f}  pc {s.pc1:.2f}/{s.pc2:.2f}  {means}  "
            f"{rate:.0f} gen/s  eta {eta:.0f}s"
        )
        sys.stderr.write(("\r" + line + "\x1b[K") if self.tty else line + "\n")
        sys.stderr.flush()

    def close(self) -> None:
        """End the line a terminal was rewriting."""
        if self.tty and not self.quiet:
            sys.stderr.write("\n")
            sys.stderr.flush()
