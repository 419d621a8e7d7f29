"""The one plain-text table printer: rows of dicts as right-aligned columns, for the terminal."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple


class Column(NamedTuple):
    key: str
    """The row's key."""
    title: str = ""
    """The heading (default: the key)."""
    format: str = "{:.4g}"
    """How a number is written; any other value is written with str()."""


def format_table(rows: Sequence[dict], columns: Sequence[Column | str]) -> str:
    """The rows as a table of the given columns; a row without a column's key leaves its cell empty.

    Columns that no row has are left out, so one column list serves rows of several kinds.
    """
    columns = [Column(c) if isinstance(c, str) else c for c in columns]
    columns = [c for c in columns if any(c.key in row and row[c.key] is not None for row in rows)]

    def cell(row, column):
        value = row.get(column.key)
        if value is None:
            return ""
        is_number = isinstance(value, (int, float)) and not isinstance(value, bool)
        return column.format.format(value) if is_number else str(value)

    cells = [[cell(row, c) for c in columns] for row in rows]
    titles = [c.title or c.key for c in columns]
    widths = [max([len(t)] + [len(r[i]) for r in cells]) for i, t in enumerate(titles)]
    lines = ["  ".join(t.rjust(w) for t, w in zip(titles, widths))]
    lines += ["  ".join(v.rjust(w) for v, w in zip(r, widths)) for r in cells]
    return "\n".join(lines)
