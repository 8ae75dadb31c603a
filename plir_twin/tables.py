"""Markdown tables for reports: one helper, so that every report's tables look alike."""

from __future__ import annotations

from collections.abc import Iterable, Sequence


def cell(value, float_format: str = ".3f") -> str:
    """A table cell: floats with ``float_format``, anything else as ``str``."""
    return format(value, float_format) if isinstance(value, float) else str(value)


def markdown_table(header: Sequence, rows: Iterable[Sequence], float_format: str = ".3f") -> str:
    """A GitHub-flavoured Markdown table: header, separator, one line per row (no trailing newline)."""
    lines = ["| " + " | ".join(str(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v, float_format) for v in row) + " |" for row in rows]
    return "\n".join(lines)
