"""The recorder's background writer: drops are counted, disk errors end cleanly, files stay readable."""

from __future__ import annotations

import errno
import threading
from pathlib import Path

import pytest

from recorder.writer import BackgroundRecorder
from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.log.writer import LogWriter


def _frame(i: int) -> m.CompressedFrame:
    return m.CompressedFrame(1_000_000_000 + i * 33_000_000, bytes([i % 256]) * 20_000)


def test_messages_written_in_order_and_summary_complete(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    rec = BackgroundRecorder(path, deterministic=True)
    for i in range(50):
        f = _frame(i)
        assert rec.submit(t.CAMERA_IMAGE, f, f.stamp_ns)
    rec.close({"sanav.recorder": {"frames": "50"}})
    with LogReader(path) as reader:
        assert reader.status.intact
        stamps = [msg.msg.stamp_ns for msg in reader.messages(topics=[t.CAMERA_IMAGE])]
        assert stamps == [_frame(i).stamp_ns for i in range(50)]
        assert reader.metadata()["sanav.recorder"]["frames"] == "50"


class _SlowWriter(LogWriter):
    """A writer whose disk is slow: each write waits until the test releases it."""

    gate = threading.Event()

    def write(self, topic: str, msg: object, log_time_ns: int) -> None:
        self.gate.wait()
        super().write(topic, msg, log_time_ns)


def test_full_queue_drops_and_counts_per_topic(tmp_path: Path) -> None:
    path = tmp_path / "slow.mcap"
    rec = BackgroundRecorder(path, queue_size=4, writer=_SlowWriter(path))
    accepted = sum(rec.submit(t.CAMERA_IMAGE, _frame(i), i) for i in range(20))
    _SlowWriter.gate.set()
    rec.close()
    assert rec.stats.dropped[t.CAMERA_IMAGE] == 20 - accepted
    assert 20 - accepted >= 15  # the queue holds 4 (+1 in the writer's hands)
    with LogReader(path) as reader:
        assert reader.counts().get(t.CAMERA_IMAGE, 0) == accepted


class _DiskFullWriter(LogWriter):
    """A writer whose disk fills after ``limit`` messages (ENOSPC, as a full tmpfs gives)."""

    limit = 10

    def write(self, topic: str, msg: object, log_time_ns: int) -> None:
        if self.message_count >= self.limit:
            raise OSError(errno.ENOSPC, "No space left on device")
        super().write(topic, msg, log_time_ns)
        self.flush()


def test_disk_full_stops_cleanly_and_leaves_a_readable_file(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    rec = BackgroundRecorder(path, deterministic=True, writer=_DiskFullWriter(path))
    for i in range(30):
        rec.submit(t.CAMERA_IMAGE, _frame(i), _frame(i).stamp_ns)
    rec.close()
    assert rec.error is not None and "No space left" in rec.error
    assert rec.stats.written[t.CAMERA_IMAGE] == 10
    assert rec.stats.dropped[t.CAMERA_IMAGE] == 20
    with LogReader(path) as reader:
        frames = [x.msg for x in reader.messages(topics=[t.CAMERA_IMAGE])]
    assert len(frames) == 10
    assert frames[-1] == _frame(9)


def test_unwritable_path_is_one_clear_error(tmp_path: Path) -> None:
    from sanav_replay.errors import RecorderError

    with pytest.raises(RecorderError, match="cannot create log .*missing"):
        BackgroundRecorder(tmp_path / "missing" / "run.mcap")
