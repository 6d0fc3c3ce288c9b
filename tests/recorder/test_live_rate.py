"""The live loop keeps 30 fps for a whole run without dropping a frame; progress stays readable."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from recorder.live import Progress
from recorder.runs import simulate_trial
from sanav_replay.config import PipelineConfig
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.world import load_scenario

pytestmark = pytest.mark.realtime  # timing-sensitive: run serially, see Makefile


def test_five_seconds_at_30_fps_without_a_drop(tmp_path: Path) -> None:
    path = tmp_path / "rate.mcap"
    summary = simulate_trial(load_scenario("case1"), path, trial=1, seed=0, config=PipelineConfig(),
                             duration_s=5.0, realtime=True)
    with LogReader(path) as reader:
        assert reader.status.intact
        meta = reader.metadata()
        frames = list(reader.raw_messages(topics=[t.CAMERA_IMAGE]))
    rec = meta["sanav.recorder"]
    assert meta[t.METADATA_RUN]["clock"] == t.CLOCK_WALL
    assert rec["dropped_total"] == "0" and summary.dropped == {}
    assert int(rec["frames"]) == len(frames) == summary.frames
    assert 140 <= len(frames) <= 160
    capture_s = np.array([f.publish_time_ns for f in frames]) / 1e9   # the camera's stamps
    receive_s = np.array([f.log_time_ns for f in frames]) / 1e9       # when the loop had each frame
    assert abs((len(frames) - 1) / (capture_s[-1] - capture_s[0]) - 30.0) < 1.5
    # Real time kept: after the first frame's planning the loop catches up within a second and
    # then never falls behind the camera by more than a few frames.
    lag_s = receive_s - capture_s
    steady = capture_s - capture_s[0] > 1.0
    print(f"{len(frames)} frames, {(len(frames) - 1) / (capture_s[-1] - capture_s[0]):.2f} fps, "
          f"lag first {lag_s[0] * 1e3:.0f} ms, max {lag_s.max() * 1e3:.0f} ms, "
          f"steady max {lag_s[steady].max() * 1e3:.0f} ms")
    assert lag_s[steady].max() < 0.15


class _Clock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


def _feed(progress: Progress, clock: _Clock, seconds: float, fps: float = 30.0) -> None:
    for i in range(int(seconds * fps)):
        clock.now_s = 100.0 + i / fps
        progress.update(i + 1, 0, (i + 1) * 26_000)
    progress.update(int(seconds * fps), 0, int(seconds * fps) * 26_000, final=True)


def test_progress_on_a_pipe_is_one_plain_line_every_5_s() -> None:
    out, clock = io.StringIO(), _Clock()
    progress = Progress(out, clock=clock)
    assert not progress.tty
    _feed(progress, clock, 12.0)
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert len(lines) == 3  # at 5 s, at 10 s, and the final one
    assert lines[0].split() == ["recording", "5.0", "s", "151", "frames", "30.0", "fps", "0", "dropped",
                                "3.93", "MB"]
    assert lines[-1].endswith("(done)") and " 360 frames" in lines[-1] and "30.0 fps" in lines[-1]


def test_progress_on_a_tty_rewrites_one_line_twice_a_second() -> None:
    # 3 s of frames: rewritten at 0.5, 1.0, ... 2.5 s, then the final line ends with a newline
    out, clock = io.StringIO(), _Clock()
    _feed(Progress(out, tty=True, clock=clock), clock, 3.0)
    text = out.getvalue()
    assert text.count("\r") == 6 and text.count("\n") == 1 and text.endswith("(done)\n")


def test_disabled_progress_writes_nothing() -> None:
    out, clock = io.StringIO(), _Clock()
    _feed(Progress(out, enabled=False, clock=clock), clock, 6.0)
    assert out.getvalue() == ""
