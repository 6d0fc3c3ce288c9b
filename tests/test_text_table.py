"""Plain-text tables of the terminal summaries."""

from __future__ import annotations

from sanav_replay.text_table import format_text_table


def test_columns_padded_and_right_aligned() -> None:
    assert format_text_table(["a", "b"], [["x", "1"], ["yy", "22"]]) == "a    b\n--  --\nx    1\nyy  22"
    assert format_text_table(["a", "b"], [["x", "1"]], right_align_from=2) == "a  b\n-  -\nx  1"
