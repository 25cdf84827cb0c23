"""What one message of a run may cost its receivers: row and byte bounds derived from the run.

A front, a migrant batch or a checkpoint holds at most a population of solutions, each row
``8 * (n_var + n_obj + n_con + 1)`` bytes (X, F, V and CV). Receivers accept
:data:`ROW_MARGIN` times the population and payloads of that many rows plus
:data:`PAYLOAD_SLACK` for the other fields, never more than the protocol's
``Limits.max_payload``; anything larger is refused before its bytes are copied.
"""

from __future__ import annotations

from archipel.shared.bus.schema import DEFAULT_LIMITS, Limits

__all__ = ["PAYLOAD_SLACK", "ROW_MARGIN", "block_bytes", "receiver_limits"]

ROW_MARGIN = 2  # rows accepted per message, in populations
PAYLOAD_SLACK = 1 << 20  # bytes beyond the rows: statistics lists, the rng state, the maps


def block_bytes(rows: int, n_var: int, n_obj: int, n_con: int) -> int:
    """Bytes of ``rows`` solutions on the wire (the X, F, V and CV arrays, float64)."""
    return 8 * int(rows) * (int(n_var) + int(n_obj) + int(n_con) + 1)


def receiver_limits(
    n_var: int, n_obj: int, n_con: int, population: int, archive: int = 0
) -> Limits:
    """The Limits of a run's receivers: its dimensions, at most :data:`ROW_MARGIN`
    populations of rows (or ``archive`` rows, for the log, which also holds the merged
    archive), and payloads no larger than such a block plus :data:`PAYLOAD_SLACK`."""
    rows = max(ROW_MARGIN * int(population), int(archive))
    payload = block_bytes(rows, n_var, n_obj, n_con) + PAYLOAD_SLACK
    return Limits(
        n_var=n_var,
        n_obj=n_obj,
        n_con=n_con,
        max_rows=rows,
        max_payload=min(payload, DEFAULT_LIMITS.max_payload),
    )
