"""Progress output: frames counted across a batch, one summary line left, single-log replay on a tty."""

from __future__ import annotations

import fcntl
import io
import json
import os
import pty
import select
import struct
import subprocess
import sys
import termios
from pathlib import Path
from typing import Any

import pytest

from sanav_replay.batch import run_batch
from sanav_replay.commands.replay import replay_item

ROOT = Path(__file__).resolve().parents[1]
LOGS = [ROOT / "sample_logs" / "case1_trial1.mcap", ROOT / "sample_logs" / "case2_trial1.mcap"]


class _Terminal(io.StringIO):
    """stderr that says it is a terminal, so the bars are drawn."""

    def isatty(self) -> bool:
        return True


def _counting(item: int, *, on_frame: Any = None) -> int:
    for k in range(1, item + 1):
        if on_frame is not None:
            on_frame(k, item)
    return item


def _terminal(monkeypatch: pytest.MonkeyPatch) -> _Terminal:
    """Called in the test body: pytest re-installs its own capture between fixtures and the call."""
    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    return term


def _last_bar(text: str) -> str:
    return [part for part in text.split("\r") if "frame" in part and "|" in part][-1]


def test_serial_batch_counts_frames_of_all_logs(monkeypatch: pytest.MonkeyPatch) -> None:
    terminal = _terminal(monkeypatch)
    assert run_batch(_counting, [30, 50, 20], frames=True, desc="t") == [30, 50, 20]
    text = terminal.getvalue()
    assert "100/100" in _last_bar(text)  # the frames of all three logs, not 3 logs
    assert "30/90" in text  # after the first log: 30 done, 2 more of ~30 each expected
    lines = [line for line in text.replace("\r", "\n").splitlines() if line.startswith("t: 3 logs")]
    assert len(lines) == 1 and "100 frames" in lines[0]  # the one line left at the end


def test_local_processes_report_frames_through_the_queue(monkeypatch: pytest.MonkeyPatch) -> None:
    terminal = _terminal(monkeypatch)
    results = run_batch(replay_item, [(p, None) for p in LOGS], jobs=2, frames=True, desc="replay", to_s=0.6)
    frames = sum(r.frames for r in results)
    bar = _last_bar(terminal.getvalue())
    assert f"{frames}/{frames}" in bar and "logs=2/2" in bar
    assert f"replay: 2 logs, 2 ok, 0 failed, {frames} frames" in terminal.getvalue()


def test_no_bar_when_stderr_is_not_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    plain = io.StringIO()
    monkeypatch.setattr(sys, "stderr", plain)
    run_batch(_counting, [5, 5], frames=True, desc="t")
    assert "|" not in plain.getvalue() and plain.getvalue().startswith("t: 2 logs")


def test_single_log_replay_shows_frame_progress_on_a_terminal() -> None:
    """The real command with stderr on a pseudo-terminal: a frame bar, cleared at the end."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-m", "sanav_replay.cli", "replay", str(LOGS[0]), "--to", "1.5", "--json"],
                            stdout=subprocess.PIPE, stderr=slave, env=env)
    os.close(slave)
    seen = b""
    while True:
        ready, _, _ = select.select([master], [], [], 1.0)
        if ready:
            try:
                chunk = os.read(master, 65536)
            except OSError:
                break
            if not chunk:
                break
            seen += chunk
        elif proc.poll() is not None:
            break
    out, _ = proc.communicate(timeout=120)
    os.close(master)
    assert proc.returncode == 0
    text = seen.decode(errors="replace")
    frames = json.loads(out)["logs"][0]["frames"]
    assert f"{frames}/{frames}" in _last_bar(text)
    assert text.endswith("\r") and not text.split("\r")[-2].strip()  # the bar line is blanked at the end
