"""Tables and prose fitted to the terminal; every default text output at COLUMNS=80."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sanav_replay.cli import main
from sanav_replay.text_table import fit_text, format_table, terminal_width

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_logs"


def test_columns_padded_and_right_aligned() -> None:
    assert format_table(["a", "b"], [["x", "1"], ["yy", "22"]]) == "a    b\n--  --\nx    1\nyy  22"
    assert format_table(["a", "b"], [["x", "1"]], right_align_from=2) == "a  b\n-  -\nx  1"


def test_a_table_that_fits_is_unchanged() -> None:
    text = format_table(["a", "bb"], [["x", "1"], ["yy", "22"]], width=None)
    assert text == "a   bb\n--  --\nx    1\nyy  22"
    assert format_table(["a", "bb"], [["x", "1"]], width=80) == "a  bb\n-  --\nx   1"


def test_narrow_tables_wrap_headings_then_hide_columns_then_move_free_text() -> None:
    headers = ["log", "frames per second", "error rate mean/max", "error"]
    rows = [["run_1.mcap", "670", "1.91/2.30", ""], ["run_2.mcap", "-", "-", "x " * 40]]
    wide = format_table(headers, rows, width=200, free=3)
    assert len(wide.splitlines()) == 4  # one heading line, rule, two rows
    wrapped = format_table(headers[:3], [r[:3] for r in rows], width=36)
    heading = wrapped.splitlines()[:3]  # headings wrapped to their column's widest value, bottom-aligned
    assert heading[0].split() == ["frames", "error"] and heading[2].split() == ["log", "second", "mean/max"]
    assert max(map(len, wrapped.splitlines())) <= 36
    dropped = format_table(headers[:3], [r[:3] for r in rows], width=24, drop_order=(1,))
    assert "670" not in dropped and "hidden to fit 24 columns: frames per second" in " ".join(dropped.split())
    spilled = format_table(headers, rows, width=40, free=3)
    lines = spilled.splitlines()
    assert max(map(len, lines)) <= 40
    assert sum(line.startswith("    x x") for line in lines) >= 2  # the free text, wrapped under its row


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.text(st.characters(codec="ascii", categories=["L", "N"]), max_size=30),
                         min_size=4, max_size=4), min_size=1, max_size=6),
       st.integers(min_value=40, max_value=120))
def test_every_line_fits_when_columns_may_be_hidden(rows: list[list[str]], width: int) -> None:
    text = format_table(["name", "value", "other thing", "note"], rows, width=width,
                        drop_order=(2, 1), free=3)
    assert max(map(len, text.splitlines())) <= width


def test_fit_text_wraps_long_lines_only() -> None:
    text = "short\n  " + "word " * 30
    out = fit_text(text, width=40).splitlines()
    assert out[0] == "short" and all(len(line) <= 40 for line in out)
    assert out[2].startswith("      ")  # continuation: the line's indent plus four


def test_terminal_width_follows_columns(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COLUMNS", "97")
    assert terminal_width() == 97 == shutil.get_terminal_size().columns


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("narrow")
    out = {name: Path(shutil.copy(SAMPLE / f"{name}.mcap", d / f"{name}.mcap"))
           for name in ("case1_trial1", "case1_trial2", "nopath_trial1")}
    out["garbage"] = d / "garbage_log_with_a_long_name.mcap"
    out["garbage"].write_text("not a log")
    out["dir"] = d
    return out


def _ends_in_a_long_path(line: str) -> bool:
    """``report: /a/very/long/path``: a path is not wrapped; only what comes before it must fit."""
    last = line.split()[-1]
    return "/" in last and len(line) - len(last) <= 80


DEFAULT_OUTPUTS = {
    "replay": lambda L: ["replay", str(L["case1_trial1"]), str(L["nopath_trial1"]), str(L["garbage"]),
                         "--set", "detection.threshold=190"],
    "check": lambda L: ["check", str(L["case1_trial1"]), str(L["nopath_trial1"]), "--all"],
    "params": lambda L: ["params"],
    "info": lambda L: ["info", str(L["case1_trial1"])],
    "plan": lambda L: ["plan", "--scenario", "case1"],
    "stats": lambda L: ["stats", str(L["case1_trial1"]), str(L["case1_trial2"]), "--out", str(L["dir"] / "rep")],
}


@pytest.mark.parametrize("command", list(DEFAULT_OUTPUTS))
def test_no_default_output_line_is_over_80_columns(command: str, logs: dict[str, Path],
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("COLUMNS", "80")
    if command == "check":
        assert main(["check", str(logs["case1_trial1"]), str(logs["nopath_trial1"]), "--update-golden"]) == 0
        capsys.readouterr()
    main(DEFAULT_OUTPUTS[command](logs))
    out = capsys.readouterr().out
    assert out.strip()
    too_long = [line for line in out.splitlines() if len(line) > 80 and not _ends_in_a_long_path(line)]
    assert not too_long, "\n".join(too_long)
    if command == "replay":
        assert "with --set detection.threshold=190 (log 200)" in out  # the log's own value
        assert "FAILED" in out and "is not an MCAP file" in out  # the error text, under its row
