"""Plain-text tables for the terminal (the commands' summaries and the report's text summary), fitted to it.

A table wider than the terminal first wraps its headings onto several lines, then hides the
columns its caller marked as expendable (least important first, named in a note under the
table), and finally moves one free-text column (an error message, a description) out of the
row onto indented, wrapped lines under it. The full values always stay in ``--json``.
"""

from __future__ import annotations

import os
import shutil
import sys
import textwrap
from collections.abc import Sequence

GAP = "  "
INDENT = "    "
"""Indent of a free-text column moved under its row."""


def terminal_width() -> int | None:
    """Columns to fit: ``$COLUMNS`` if set, the terminal's width when stdout is one, else None (no limit)."""
    if os.environ.get("COLUMNS", "").isdigit():
        return int(os.environ["COLUMNS"])
    if sys.stdout.isatty():
        return shutil.get_terminal_size().columns
    return None


def shorten(text: str, width: int) -> str:
    """``text`` cut to ``width`` characters with an ellipsis when longer."""
    return text if len(text) <= width else text[: max(width - 1, 0)] + "…"


def fit_text(text: str, *, width: int | None = None, indent: str = INDENT) -> str:
    """Prose lines wrapped at word boundaries to ``width`` (default :func:`terminal_width`),
    continuation lines indented; lines that fit are kept as they are."""
    width = terminal_width() if width is None else width
    if width is None:
        return text
    out: list[str] = []
    for line in text.splitlines():
        if len(line) <= width:
            out.append(line)
            continue
        lead = line[: len(line) - len(line.lstrip())]
        out += textwrap.wrap(line, width, initial_indent="", subsequent_indent=lead + indent,
                             break_on_hyphens=False) or [line]
    return "\n".join(out)


def _heading_width(header: str) -> int:
    return max((len(w) for w in header.split()), default=0)


def _widths(headers: Sequence[str], rows: Sequence[Sequence[str]], wrap: bool) -> list[int]:
    return [max([_heading_width(h) if wrap else len(h)] + [len(r[i]) for r in rows])
            for i, h in enumerate(headers)]


def _total(widths: Sequence[int]) -> int:
    return sum(widths) + len(GAP) * (len(widths) - 1)


def format_table(
    headers: Sequence[str],
    rows: Sequence[Sequence[object]],
    *,
    right_align_from: int = 1,
    width: int | None = None,
    drop_order: Sequence[int] = (),
    free: int | None = None,
) -> str:
    """The table as text, fitted to ``width`` columns (default :func:`terminal_width`; None = any).

    ``drop_order``: column indices that may be hidden to fit, the first one first.
    ``free``: the index of a free-text column that may move under its row to fit.
    Columns from ``right_align_from`` on are right-aligned (numbers).
    """
    width = terminal_width() if width is None else width
    heads = [str(h) for h in headers]
    cells = [[str(c) for c in r] for r in rows]
    keep = list(range(len(heads)))
    wrap = False
    widths = _widths(heads, cells, wrap)
    if width is not None and _total(widths) > width:
        wrap = True
        widths = _widths(heads, cells, wrap)
    hidden: list[str] = []
    for col in drop_order:
        if width is None or _total([widths[i] for i in keep]) <= width:
            break
        if col in keep and col != free:
            keep.remove(col)
            hidden.append(heads[col])
    spilled = False
    if width is not None and free is not None and free in keep and _total([widths[i] for i in keep]) > width:
        keep.remove(free)  # the free text goes on its own lines under each row
        spilled = True
    def line(r: Sequence[str]) -> str:
        return GAP.join(r[i].rjust(widths[i]) if i >= right_align_from else r[i].ljust(widths[i])
                        for i in keep).rstrip()

    if wrap:
        wrapped = [textwrap.wrap(heads[i], widths[i]) or [""] for i in range(len(heads))]
        depth = max(len(wrapped[i]) for i in keep)
        padded = [[""] * (depth - len(w)) + w for w in wrapped]  # bottom-aligned headings
        head_lines = [line([padded[i][k] for i in range(len(heads))]) for k in range(depth)]
    else:
        head_lines = [line(heads)]
    rule = GAP.join("-" * widths[i] for i in keep)
    out = [*head_lines, rule]
    for r in cells:
        out.append(line(r))
        if spilled and free is not None and r[free]:
            out += textwrap.wrap(r[free], max(width or 0, 2 * len(INDENT)) - len(INDENT),
                                 initial_indent=INDENT, subsequent_indent=INDENT)
    if hidden:
        note = f"(hidden to fit {width} columns: {', '.join(hidden)}; --json has all)"
        out += textwrap.wrap(note, width or len(note))
    return "\n".join(out)

