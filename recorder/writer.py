"""The recorder's writer: a background thread behind a bounded queue.

The control loop calls :meth:`BackgroundRecorder.submit` and never waits on disk. When the
queue is full the message is dropped and counted per topic (rosbag2's most common complaint
is silent drops: here every drop is counted, reported live and written into the log's
``sanav.recorder`` metadata). An I/O error (disk full, unwritable path) stops the writer
thread; the live loop sees :attr:`BackgroundRecorder.error` and ends the run cleanly. The
underlying :class:`~sanav_replay.log.writer.LogWriter` flushes its open chunk at least every
``flush_interval_s``, so a killed process loses at most that much.
"""

from __future__ import annotations

import queue
import threading
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sanav_replay.errors import SanavError
from sanav_replay.log.writer import LogWriter

_STOP = object()


@dataclass
class RecorderStats:
    """Live counters (read from the control thread; written by the writer thread)."""

    submitted: Counter[str] = field(default_factory=Counter)
    written: Counter[str] = field(default_factory=Counter)
    dropped: Counter[str] = field(default_factory=Counter)
    bytes_written: int = 0

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


class BackgroundRecorder:
    """Owns a LogWriter and writes submitted messages from a background thread."""

    def __init__(self, path: str | Path, *, queue_size: int = 512, flush_interval_s: float = 1.0,
                 deterministic: bool = False, writer: LogWriter | None = None) -> None:
        """``deterministic=True`` (batch simulation): ``submit`` waits instead of dropping and
        chunks are flushed by log time, so the same run gives the same file bit for bit."""
        self.path = Path(path)
        self._block = deterministic
        self._writer = writer if writer is not None else LogWriter(
            self.path, flush_interval_s=flush_interval_s,
            flush_clock="log_time" if deterministic else "monotonic")
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_size)
        self.stats = RecorderStats()
        self.error: str | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="sanav-recorder", daemon=True)
        self._thread.start()

    @property
    def writer(self) -> LogWriter:
        return self._writer

    def submit(self, topic: str, msg: object, log_time_ns: int) -> bool:
        """Queue one message; False (and counted as dropped) when the queue is full or writing failed."""
        self.stats.submitted[topic] += 1
        if self.error is not None:
            self.stats.dropped[topic] += 1
            return False
        try:
            if self._block:
                self._queue.put((topic, msg, log_time_ns))
            else:
                self._queue.put_nowait((topic, msg, log_time_ns))
        except queue.Full:
            self.stats.dropped[topic] += 1
            return False
        return True

    def call(self, fn: Any, *args: Any) -> None:
        """Run ``fn(writer, *args)`` on the writer thread, in order with the messages (blocking put)."""
        self._queue.put(("__call__", fn, args))

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            if self.error is not None:
                if item[0] != "__call__":
                    self.stats.dropped[item[0]] += 1
                continue
            try:
                if item[0] == "__call__":
                    item[1](self._writer, *item[2])
                    continue
                topic, msg, log_time_ns = item
                self._writer.write(topic, msg, log_time_ns)
                self.stats.written[topic] += 1
                self.stats.bytes_written = self._writer.bytes_written
            except Exception as err:  # noqa: BLE001 - the thread must never die silently
                # LogWriter reports disk errors as RecorderError; a raw OSError comes from a
                # custom writer. Anything else is a bug, but the run must still end cleanly.
                self.error = f"writing {self.path} failed: {_reason(err)}"
                self.stats.dropped[item[0] if item[0] != "__call__" else "metadata"] += 1

    def close(self, final_metadata: dict[str, dict[str, str]] | None = None) -> None:
        """Drain the queue, write the final metadata and close the file with its summary."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(_STOP)  # the thread never dies before _STOP, so this cannot block forever
        self._thread.join()
        try:
            if self.error is None:
                for name, data in (final_metadata or {}).items():
                    self._writer.add_metadata(name, data)
            self._writer.close()
        except (OSError, SanavError) as err:
            self.error = self.error or f"closing {self.path} failed: {_reason(err)}"
            self._writer.abandon()
        self.stats.bytes_written = self._writer.bytes_written  # the whole file: last chunk, summary


def _reason(err: BaseException) -> str:
    """The one-line cause: 'No space left on device', not the writer's hint or a traceback."""
    if isinstance(err, OSError):
        return str(err.strerror or err)
    if isinstance(err, SanavError):
        what = err.what
        # LogWriter says "cannot write log PATH: No space left on device"; keep the cause
        return what.rsplit(": ", 1)[-1] if what.startswith("cannot write log ") else what
    return f"{type(err).__name__}: {err}"
