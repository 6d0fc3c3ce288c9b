"""Plain-text tables for the terminal (the commands' summaries and the report's text summary)."""

from __future__ import annotations

from collections.abc import Sequence


def format_text_table(headers: Sequence[str], rows: Sequence[Sequence[str]], *,
                      right_align_from: int = 1) -> str:
    """Plain-text table, columns separated by two spaces; columns >= ``right_align_from`` right-aligned."""
    cells = [list(map(str, headers))] + [list(map(str, r)) for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]

    def line(r: list[str]) -> str:
        return "  ".join(c.rjust(w) if i >= right_align_from else c.ljust(w)
                         for i, (c, w) in enumerate(zip(r, widths, strict=True))).rstrip()

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(cells[0]), rule, *(line(r) for r in cells[1:])])
