"""What a run is expected to write, estimated from its size before it starts: the bus log
(island fronts, checkpoints, migrants, statistics) and the result files. Checked against
the free space of the output folder (:func:`shared.out_folder.claim`).

The log figure is the payload the islands publish: rows of ``(n_var + n_obj + n_con + 1)``
float64 per front, checkpoint and migrant, about 600 bytes of statistics per generation.
zstd gains little on random doubles; the archive snapshots the coordinator publishes (at
most one a second) are left out, since their count depends on the wall time. On the
paper scenario it is within 15% of the measured log (2 islands: 14.3 MB estimated for 13.9
MB written over 200 generations, 69.9 MB for the 61 MB of docs/performance.md over 1100).
"""

from __future__ import annotations

from typing import Any

from archipel.shared.out_folder import Need, human_bytes

__all__ = ["log_need", "log_rate_warning", "results_need"]

STATS_BYTES = 600  # one generation's statistics message
TEXT_BYTES_PER_VALUE = 45  # front.csv (about 18 characters a value) plus front.json (27)
HISTORY_BYTES_PER_ROW = 550  # history.csv plus history.json
PICTURE_BYTES = 1_000_000  # the pictures of a result folder together
PAGE_BYTES = 5_000_000  # summary.html: plotly.js inline (4.8 MB) and the figures' layout
PAGE_BYTES_PER_VALUE = 60  # each front value three times in summary.html (two figures, hover)
# The fastest generations one core runs at N = 100 (DSNSGA-III on the paper scenario,
# 5.9-7.5 ms: docs/performance.md); a generation's time grows about linearly with N.
GENERATIONS_PER_CORE_S = 150.0


def _row_bytes(n_var: int, n_obj: int, n_con: int) -> int:
    return 8 * (n_var + n_obj + n_con + 1)


def log_need(
    *,
    islands: int,
    population: int,
    generations: int,
    dims: tuple[int, int, int],
    front_every: int,
    checkpoint_every: int,
    migration: dict[str, Any],
) -> Need:
    """The expected size of the run's bus log (``dims``: n_var, n_obj, n_con)."""
    if generations <= 0:
        return Need(0, "the log: of unknown size (no generation limit, or a wall-time one)")
    row = _row_bytes(*dims)
    interval, size = int(migration.get("interval", 10)), int(migration.get("size", 5))
    out_degree = {"ring": 1, "full": islands - 1, "random": int(migration.get("k", 2))}
    degree = min(out_degree.get(migration.get("topology", "ring"), 0), islands - 1)
    fronts = generations // front_every + 2
    checkpoints = (generations // checkpoint_every if checkpoint_every else 0) + 2
    per_island = (
        (fronts + checkpoints) * population * row
        + (generations // interval) * size * degree * row
        + (generations + 1) * STATS_BYTES
    )
    total = islands * per_island
    return Need(
        total,
        f"the log: {islands} islands x {generations} generations, "
        f"{human_bytes(per_island / (generations + 1))} per island-generation "
        f"(fronts every {front_every}, checkpoints every {checkpoint_every or 'request'}); "
        "--no-record writes none",
    )


def results_need(
    *, members: int, generations: int, histories: int, dims: tuple[int, int, int]
) -> Need:
    """The expected size of the result files: ``members`` front rows in all (merged and
    per island), ``histories`` per-generation histories, the pictures and summary.html."""
    cols = sum(dims) + 1
    total = (
        members * cols * TEXT_BYTES_PER_VALUE
        + histories * (max(generations, 0) + 1) * HISTORY_BYTES_PER_ROW
        + PICTURE_BYTES
        + PAGE_BYTES
        + members * dims[1] * PAGE_BYTES_PER_VALUE
    )
    return Need(total, f"the result files: {members} front rows, {histories} histories")


def log_rate_warning(
    *,
    islands: int,
    population: int,
    cores: int,
    dims: tuple[int, int, int],
    front_every: int,
    checkpoint_every: int,
    migration: dict[str, Any],
    wall_time: float | None,
    free: int,
) -> str | None:
    """For a run whose log has no size estimate (a wall-time limit, or none): a warning
    when the log, at the fastest expected rate, fills ``free`` bytes within ``wall_time``
    (or at all, without a limit); None when it fits."""
    per_gen = (
        log_need(
            islands=1,
            population=population,
            generations=1000,
            dims=dims,
            front_every=front_every,
            checkpoint_every=checkpoint_every,
            migration=migration,
        ).bytes
        / 1001
    )
    gens_s = min(islands, max(cores, 1)) * GENERATIONS_PER_CORE_S * 100 / population
    rate = per_gen * gens_s
    fill_s = free / rate
    if wall_time is not None and fill_s >= wall_time:
        return None
    within = f"within the --wall-time of {wall_time:g} s" if wall_time else "if it runs that long"
    return (
        f"the bus log may grow at up to {human_bytes(rate)}/s ({gens_s:.0f} generations/s "
        f"over {islands} islands) and fill the {human_bytes(free)} free in {fill_s:.0f} s, "
        f"{within}; --front-every N and --checkpoint-every N thin it, --no-record skips it"
    )
