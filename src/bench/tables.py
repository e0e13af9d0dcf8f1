"""Markdown tables of benchmark rows given as dicts (one key per column)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

__all__ = ["markdown_table"]


def markdown_table(
    rows: Sequence[Mapping[str, Any]],
    columns: Sequence[str],
    precise: Callable[[str], bool] = lambda column: False,
    note: Callable[[str, str], str] | None = None,
    decimals: int = 5,
) -> str:
    """One line per row: floats to 3 significant digits (``decimals`` where ``precise(column)``),
    ``-`` for a missing key, anything else as ``str``; ``note(last_cell, row["note"])`` gives
    the last cell of a row that has a ``note``."""
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for row in rows:
        cells = []
        for column in columns:
            value = row.get(column, "-")
            if isinstance(value, float):
                value = f"{value:.{decimals}f}" if precise(column) else f"{value:.3g}"
            cells.append(str(value))
        if note is not None and "note" in row:
            cells[-1] = note(cells[-1], row["note"])
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
