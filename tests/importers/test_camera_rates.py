"""Rates and stamps from the camera itself: a camera that starts late in the bag keeps its own
frame rate, commands are kept only over the frames' span, duplicated and out-of-order stamps
are counted and named; and one rule for missing inputs and replays of imported logs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from sanav_replay.importers import ImportOptions, import_recording
from sanav_replay.importers.summary import summarize_recording
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader

W, H = 320, 240
ENV = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}


@pytest.mark.parametrize("storage", ["mcap", "ros1"])
def test_late_camera_keeps_its_own_rate_and_span(tmp_path: Path, small_bag: Any, calib_320: Path, storage: str) -> None:
    """25 fps for 2 s starting 8 s into a 20 s bag (commands at 20 Hz all along)."""
    bag = small_bag(tmp_path / "late", storage, frames=50, fps=25.0, camera_start_s=8.0, duration_s=20.0,
                    width=W, height=H)
    out = tmp_path / "o.mcap"
    result = import_recording(bag.paths, out, ImportOptions(str(calib_320), "case1"))
    assert result.frames == 50
    with LogReader(out) as reader:
        fps = float(reader.metadata()[t.METADATA_CONFIG]["camera.fps_nominal"])
        cmd_times = [m.log_time_ns for m in reader.messages(topics=[t.CMD_VEL])]
        frame_times = [m.log_time_ns for m in reader.messages(topics=[t.CAMERA_IMAGE])]
        span = reader.time_range_ns()
    assert fps == pytest.approx(25.0, rel=1e-3)  # not 49 frames / 20 s
    assert span is not None
    assert max(cmd_times) <= max(frame_times) + 40_000_000  # no command held past the last frame
    assert (span[1] - span[0]) / 1e9 == pytest.approx(49 / 25, abs=0.05)
    assert min(cmd_times) >= min(frame_times)


def test_duplicated_and_out_of_order_stamps_are_named(tmp_path: Path, small_bag: Any, calib_320: Path) -> None:
    base = 1_700_000_000_000_000_000
    stamps = [base + k * 100_000_000 for k in range(20)]
    stamps[5] = stamps[4]  # duplicated
    stamps[12] = stamps[10]  # out of order (after 11)
    bag = small_bag(tmp_path / "odd", "mcap", frames=20, width=W, height=H, stamps_ns=stamps)
    s = summarize_recording(bag.paths)
    (frames,) = s.frames
    assert (frames.duplicate_stamps, frames.out_of_order_stamps) == (1, 1)
    result = import_recording(bag.paths, tmp_path / "o.mcap", ImportOptions(str(calib_320), "case1"))
    assert result.frames == 18
    assert result.stamp_problems == ("2 frame(s) dropped: 1 with a duplicated capture stamp, "
                                     "1 with a capture stamp earlier than the frame before")
    with LogReader(tmp_path / "o.mcap") as reader:
        got = [m.msg.stamp_ns for m in reader.messages(topics=[t.CAMERA_IMAGE])]
        assert reader.run_info()["import_stamps"] == result.stamp_problems
    assert got == sorted(set(stamps)) and len(got) == 18
    with pytest.raises(Exception, match="2 frame\\(s\\) dropped"):
        import_recording(bag.paths, tmp_path / "s.mcap", ImportOptions(str(calib_320), "case1", strict=True))


def _sanav(*args: Any) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sanav_replay.cli", *map(str, args)], capture_output=True, text=True,
                          env=ENV, timeout=600)


def test_missing_inputs_and_recordings_given_to_replay(tmp_path: Path, native_run: Any, small_bag: Any) -> None:
    for argv in (("replay", tmp_path / "nope.mcap"), ("info", tmp_path / "nope"),
                 ("import", tmp_path / "nope_dir", "--calib", native_run.calib, "--scenario", "case1", "--out",
                  tmp_path / "o.mcap"),
                 ("replay", tmp_path / "nope.bag", "--calib", native_run.calib, "--scenario", "case1")):
        proc = _sanav(*argv)
        assert proc.returncode == 3, (argv, proc.stderr)
        assert proc.stderr.count("\n") == 1 and "does not exist" in proc.stderr
    bag = small_bag(tmp_path / "r", "ros1")
    proc = _sanav("replay", bag.paths[0])
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert "--calib CALIB.json --scenario" in proc.stderr and f"sanav info {bag.paths[0]}" in proc.stderr


def test_replay_json_of_an_imported_log_keeps_replayed_obstacles(tmp_path: Path, native_run: Any, bag_writer: Any) -> None:
    bag = bag_writer(tmp_path / "b", "mcap", native_run, "jpeg")
    out = tmp_path / "o.mcap"
    import_recording([bag], out, ImportOptions(str(native_run.calib), "case1"))
    proc = _sanav("replay", out, "--json")
    assert proc.returncode == 0, proc.stderr
    (log,) = json.loads(proc.stdout)["logs"]
    assert log["obstacles"]["recorded_count"] is None and log["obstacles"]["replayed_count"] > 0
