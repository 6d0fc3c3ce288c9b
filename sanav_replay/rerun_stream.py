"""The Rerun stream process behind ``--view`` (started by :mod:`sanav_replay.live_view`).

    python -m sanav_replay.rerun_stream URL|spawn

Reads length-prefixed pickled batches of :class:`~sanav_replay.rerun_adapter.RerunSink`
calls from stdin (one batch per frame; ``("__open__", (name, live), {})`` starts a new
recording) and streams them to the viewer.

Backpressure: after every batch the stream is flushed with a timeout
(:data:`FLUSH_TIMEOUT_S`). A flush that does not finish marks the viewer stalled; while it
is, batches are dropped unlogged (so the SDK's own backlog stays bounded), with one retry
per :data:`RETRY_PERIOD_S`. Progress goes to stdout as JSON lines ``{"confirmed", "frames_confirmed",
"dropped", "error"}`` (confirmed = batches that reached the viewer, frames_confirmed = those
of them holding a camera frame; the last line is final). The process
ends with ``os._exit``: a stalled gRPC stream must not hold the exit.
"""

from __future__ import annotations

import json
import os
import pickle
import struct
import sys
import time
from collections.abc import Sequence
from typing import IO, Any

FLUSH_TIMEOUT_S = 2.0
"""A batch not delivered within this marks the viewer stalled (the wait is the backpressure:
meanwhile the pipe and the run's queue fill, and the run drops viewer frames)."""
PROBE_TIMEOUT_S = 0.1
RETRY_PERIOD_S = 0.5
"""While stalled, the backlog is probed once per this period (for :data:`PROBE_TIMEOUT_S`);
batches in between are dropped unlogged."""
FINAL_FLUSH_S = 3.0
REPORT_PERIOD_S = 0.2
_FRAME = struct.Struct("<Q")

FRAME_CALLS = frozenset({"log_image", "log_live_frame"})
"""Sink calls that carry a camera frame: a batch holding one is a frame (the rest are updates)."""


def is_frame_batch(batch: Sequence[tuple[str, Any, Any]]) -> bool:
    return any(name in FRAME_CALLS for name, _, _ in batch)


class _Streamer:
    def __init__(self, target: str, out: IO[str]) -> None:
        self.target = target
        self.out = out
        self.sink: Any = None
        self.applied = 0
        self.confirmed = 0
        self.frames_applied = 0
        self.frames_confirmed = 0
        self.dropped = 0
        self.error = ""
        self.stalled = False
        self._last_try = 0.0
        self._last_report = 0.0

    def _open(self, name: str, live: bool) -> None:
        from sanav_replay.rerun_adapter import RerunSink

        self._close_sink()
        if self.target == "spawn":
            self.sink = RerunSink(spawn=True, live=live, recording_name=name)
        else:
            self.sink = RerunSink(url=self.target, live=live, recording_name=name)

    def _close_sink(self) -> None:
        if self.sink is not None and not self.stalled and self.sink.close(timeout_s=FINAL_FLUSH_S):
            self._confirm()
        self.sink = None

    def _confirm(self) -> None:
        self.confirmed, self.frames_confirmed = self.applied, self.frames_applied

    def handle(self, batch: list[tuple[str, tuple[Any, ...], dict[str, Any]]]) -> None:
        now = time.monotonic()
        if batch and batch[0][0] == "__open__" and self.stalled:
            self.stalled = False  # a new recording gets a new connection; the stalled one is left behind
            self.sink = None
        if self.stalled:
            if now - self._last_try < RETRY_PERIOD_S or self.sink is None:
                self.dropped += 1
                return
            self._last_try = now
            if not self.sink.flush(PROBE_TIMEOUT_S):
                self.dropped += 1
                return
            self.stalled = False
            self._confirm()
        try:
            for name, args, kwargs in batch:
                if name == "__open__":
                    self._open(*args)
                elif self.sink is not None:
                    getattr(self.sink, name)(*args, **kwargs)
        except Exception as err:  # noqa: BLE001 - one bad batch must not end the stream
            self.error = self.error or f"{type(err).__name__}: {err}"
            self.dropped += 1
            return
        self.applied += 1
        self.frames_applied += is_frame_batch(batch)
        if self.sink is None or self.sink.flush(FLUSH_TIMEOUT_S):
            self._confirm()
        else:
            self.stalled = True
            self._last_try = time.monotonic()
            self.report(final=True)
            return
        self.report()

    def report(self, *, final: bool = False) -> None:
        now = time.monotonic()
        if final or now - self._last_report >= REPORT_PERIOD_S:
            self._last_report = now
            self.out.write(json.dumps({"confirmed": self.confirmed, "frames_confirmed": self.frames_confirmed,
                                       "dropped": self.dropped,
                                       "error": self.error or ("the viewer stalled" if self.stalled else "")}) + "\n")
            self.out.flush()

    def finish(self) -> None:
        if self.sink is not None and self.stalled and self.sink.flush(FINAL_FLUSH_S):
            self.stalled = False
        self._close_sink()
        self.report(final=True)


def _read_exact(stream: IO[bytes], n: int) -> bytes | None:
    data = stream.read(n)
    return data if data is not None and len(data) == n else None


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m sanav_replay.rerun_stream URL|spawn", file=sys.stderr)
        return 2
    import sanav_replay.pipeline  # noqa: F401 - what the batches unpickle into, loaded while the run starts
    import sanav_replay.rerun_adapter  # noqa: F401

    streamer = _Streamer(args[0], sys.stdout)
    inp = sys.stdin.buffer
    while True:
        head = _read_exact(inp, _FRAME.size)
        if head is None:
            break
        data = _read_exact(inp, _FRAME.unpack(head)[0])
        if data is None:
            break
        streamer.handle(pickle.loads(data))
    streamer.finish()
    return 0


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
