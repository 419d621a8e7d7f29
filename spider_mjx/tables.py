"""The one table printer: rows of dicts as right-aligned columns, for the terminal (``format_table``) or as a
Markdown table for the docs (``markdown_table``)."""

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


def _cells(rows: Sequence[dict], columns: Sequence[Column | str]) -> tuple[list[str], list[list[str]]]:
    """The titles and cells of the columns some row has."""
    columns = [Column(c) if isinstance(c, str) else c for c in columns]
    columns = [c for c in columns if any(c.key in row and row[c.key] is not None for row in rows)]

    def cell(row, column):
        value = row.get(column.key)
        if value is None:
            return ""
        is_number = isinstance(value, (int, float)) and not isinstance(value, bool)
        return column.format.format(value) if is_number else str(value)

    return [c.title or c.key for c in columns], [[cell(row, c) for c in columns] for row in rows]


def format_table(rows: Sequence[dict], columns: Sequence[Column | str]) -> str:
    """The rows as a table of the given columns; a row without a column's key leaves its cell empty.

    Columns that no row has are left out, so one column list serves rows of several kinds.
    """
    titles, cells = _cells(rows, columns)
    widths = [max([len(t)] + [len(r[i]) for r in cells]) for i, t in enumerate(titles)]
    lines = ["  ".join(t.rjust(w) for t, w in zip(titles, widths))]
    lines += ["  ".join(v.rjust(w) for v, w in zip(r, widths)) for r in cells]
    return "\n".join(lines)


def markdown_table(rows: Sequence[dict], columns: Sequence[Column | str]) -> str:
    """The rows as a Markdown table of the given columns (as ``format_table`` chooses and writes them)."""
    titles, cells = _cells(rows, columns)
    lines = ["| " + " | ".join(titles) + " |", "|" + "---|" * len(titles)]
    lines += ["| " + " | ".join(r) + " |" for r in cells]
    return "\n".join(lines)
