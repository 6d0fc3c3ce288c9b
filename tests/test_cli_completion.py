"""Shell completion through argcomplete, driven the way the shell hook drives it (COMP_LINE/COMP_POINT)."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import argcomplete
import pytest

from sanav_replay.cli import build_parser

IFS = "\013"


class _Finder(argcomplete.CompletionFinder):
    """argcomplete's finder with its debug stream on stderr (fd 9 may be one of pytest's)."""

    def _init_debug_stream(self) -> None:
        argcomplete.io.debug_stream = sys.stderr


def _complete(line: str, monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """argcomplete's own harness: the environment the bash hook sets, output to a stream."""
    monkeypatch.setenv("_ARGCOMPLETE", "1")
    monkeypatch.setenv("_ARGCOMPLETE_IFS", IFS)
    monkeypatch.setenv("COMP_LINE", line)
    monkeypatch.setenv("COMP_POINT", str(len(line)))
    monkeypatch.setenv("_ARGCOMPLETE_SUPPRESS_SPACE", "1")
    out = io.StringIO()
    with pytest.raises(SystemExit):
        _Finder()(build_parser(), output_stream=out, exit_method=sys.exit)
    return [c.rstrip() for c in out.getvalue().split(IFS) if c]


def test_subcommands_complete(monkeypatch: pytest.MonkeyPatch) -> None:
    assert {"replay", "recover"} <= set(_complete("sanav re", monkeypatch))
    assert "params" in _complete("sanav pa", monkeypatch)


def test_options_complete(monkeypatch: pytest.MonkeyPatch) -> None:
    opts = _complete("sanav replay --", monkeypatch)
    assert {"--set", "--json", "--rrd", "--from", "--to"} <= set(opts)


def test_parameter_names_complete_after_set(monkeypatch: pytest.MonkeyPatch) -> None:
    got = _complete("sanav replay run.mcap --set detection.th", monkeypatch)
    assert got == ["detection.threshold="]
    planner = _complete("sanav simulate --set planner.", monkeypatch)
    assert "planner.margin_m=" in planner and all(c.startswith("planner.") for c in planner)
    assert _complete("sanav plan --set planner.margin_m=", monkeypatch) == ["planner.margin_m=0.05"]


def test_the_installed_entry_point_completes(tmp_path: Path) -> None:
    """The real process: `sanav` run by the shell hook writes completions to the file it is given."""
    out = tmp_path / "completions"
    line = "sanav replay x.mcap --set tracker.kalman_mo"
    env = {**os.environ, "_ARGCOMPLETE": "1", "_ARGCOMPLETE_IFS": IFS, "COMP_LINE": line,
           "COMP_POINT": str(len(line)), "_ARGCOMPLETE_STDOUT_FILENAME": str(out),
           "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-m", "sanav_replay.cli"], env=env, capture_output=True, text=True,
                          timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr
    assert [c.rstrip() for c in out.read_text().split(IFS)] == ["tracker.kalman_model="]
