"""Numbers and markdown tables as the experiment report writes them."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["fmt", "md_table"]


def fmt(x: Any, p: bool = False) -> str:
    """A number for a table: p-values with 2 significant digits, large values with one
    decimal, others with 4 significant digits; NaN and inf as words."""
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    if isinstance(x, bool | int | np.integer):
        return str(int(x))
    x = float(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if p:
        return f"{x:.2g}"
    return f"{x:.1f}" if abs(x) >= 1000 else f"{x:.4g}"


def md_table(header: list[str], rows: list[list[Any]]) -> str:
    """A markdown table of ``rows`` under ``header``, cells through :func:`fmt`."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)
