"""How much DSNSGA-III's dynamic pc1 / pc2 move, with formula (10) on normalised or raw
means, in one population (local scope) and on islands sharing their means (global scope).

    python bench/bench_pc_motion.py [--generations 300] [--seeds 3] [--out results/pc]

Local: `archipel solve`-equivalent runs (N 100) per seed and mode. Global: `archipel run
paper --islands 2 --pc-scope global` (N 50 per island, sync migration) per seed and mode, pc
read from each island's history. Prints per mode and scope the median over runs of the
standard deviation, the 5-95% range and the share of generations off 0.8 (generation 1
on), and draws pc1 / pc2 of seed 1 into OUT/pc_motion.png.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
from _common import PAPER, table

from archipel.island.identity import island_rng
from archipel.shared.moea.registry import make_algorithm
from archipel.shared.plots import plt
from archipel.shared.problems.uav import UAVProblem
from archipel.shared.scenario import load_scenario

MODES = ("normalised", "raw")


def local_pc(mode: str, seed: int, generations: int) -> np.ndarray:
    """(generations, 2) pc1, pc2 of one population of 100."""
    sc = load_scenario(PAPER)
    algo = make_algorithm("dsnsga3", UAVProblem(sc), replace(sc.algorithm, pc_means=mode), 100)
    state, out = algo.init(island_rng(seed)), []
    for _ in range(generations):
        state = algo.step(state)
        out.append((state.pc1, state.pc2))
    return np.array(out)


def global_pc(mode: str, seed: int, generations: int) -> list[np.ndarray]:
    """Per island, (generations, 2) pc1, pc2 of a 2-island global-scope run."""
    with tempfile.TemporaryDirectory(prefix="pcg-") as tmp:
        cmd = [sys.executable, "-m", "archipel", "run", str(PAPER), "--islands", "2"]
        cmd += ["--population", "50", "--generations", str(generations), "--seed", str(seed)]
        cmd += ["--pc-scope", "global", "--pc-means", mode, "--migration-mode", "sync"]
        cmd += ["--out", tmp, "--quiet", "--no-record"]
        subprocess.run(cmd, check=True, capture_output=True)
        out = []
        for f in sorted(Path(tmp, "islands").glob("*/history.csv")):
            rows = list(csv.DictReader(f.open()))
            pcs = [(float(r["pc1"]), float(r["pc2"])) for r in rows if int(r["gen"]) >= 1]
            out.append(np.array(pcs))
        return out


def motion(runs: list[np.ndarray]) -> list[float]:
    """Median over runs of sd, 5-95% range and share off 0.8, for pc1 then pc2 (the first
    generation, which breeds with 0.8, left out)."""
    cells = []
    for k in (0, 1):
        cols = [r[1:, k] for r in runs]
        cells += [
            float(np.median([c.std() for c in cols])),
            float(np.median([np.quantile(c, 0.95) - np.quantile(c, 0.05) for c in cols])),
            float(np.median([(np.abs(c - 0.8) > 1e-12).mean() for c in cols])),
        ]
    return cells


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--generations", type=int, default=300)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path("results/pc-motion"))
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    runs: dict[tuple[str, str], list[np.ndarray]] = {}
    for mode in MODES:
        for seed in range(1, a.seeds + 1):
            runs.setdefault(("local", mode), []).append(local_pc(mode, seed, a.generations))
            runs.setdefault(("global", mode), []).extend(global_pc(mode, seed, a.generations))
    head = ["scope", "means", "runs", "pc1 sd", "pc1 range", "pc1 moved"]
    head += ["pc2 sd", "pc2 range", "pc2 moved"]
    rows = [[s, m, len(r), *motion(r)] for (s, m), r in runs.items()]
    print(table(head, rows))
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True, sharey=True)
    for i, scope in enumerate(("local", "global")):
        for j, k in enumerate(("pc1", "pc2")):
            ax = axes[i, j]
            for mode in MODES:
                ax.plot(runs[(scope, mode)][0][:, j], lw=0.8, label=f"{mode} means")
            ax.set(title=f"{k}, {scope} scope, seed 1", xlabel="generation")
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(a.out / "pc_motion.png", dpi=110)
    print(f"figure: {a.out / 'pc_motion.png'}")


if __name__ == "__main__":
    main()
