"""Watch a run live: stream it to Rerun (``--view``) and serve it over the Foxglove WebSocket
protocol (``--foxglove``) while it records, simulates or replays.

Watching never slows or stops a run. Every viewer sits behind its own bounded queue
(:data:`VIEW_QUEUE_FRAMES` frames) drained by one daemon thread; the run only ever does a
non-blocking put, and a full queue drops that frame's viewer data (counted, reported at the
end). Without a viewer nothing here is imported and no thread runs.

- Rerun: a child process (``python -m sanav_replay.rerun_stream``) owns the Rerun
  recording stream and streams it over gRPC (or to a spawned local viewer). The parent sends
  it one pickled batch of :class:`~sanav_replay.rerun_adapter.RerunSink` calls per frame
  through a pipe, so Rerun's work runs on another core, and a stalled viewer (whose gRPC
  stream the SDK would buffer without bound, and wait for at exit) is the child's problem:
  the child bounds its backlog with flush timeouts, and the parent kills it if it does not
  end in time. The entities and blueprint are those of the ``.rrd`` files.
- Foxglove: an in-process ``foxglove-sdk`` WebSocket server with one channel per log topic,
  schema encoding ``ros2msg`` and message encoding ``cdr``: the same schemas and CDR bytes
  as the MCAP log. Messages are encoded only for channels a client subscribed to; the
  latest message of every once/on-change topic (camera info, plans, grids, obstacles) is
  re-sent when a client subscribes, so late joiners see the plan. Per client the server
  buffers :data:`FOXGLOVE_BACKLOG` messages and drops the oldest for a slow client.
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import queue
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import IO, TYPE_CHECKING, Any
from urllib.parse import urlparse

from sanav_replay.errors import UsageError
from sanav_replay.rerun_stream import is_frame_batch
from sanav_replay.view_args import DEFAULT_FOXGLOVE_PORT as DEFAULT_FOXGLOVE_PORT
from sanav_replay.view_args import DEFAULT_RERUN_PORT

if TYPE_CHECKING:
    from sanav_replay.pipeline import StepResult, Task
    from sanav_replay.world import Pose2D

VIEW_QUEUE_FRAMES = 120
"""Frames each viewer may lag behind the run (4 s at 30 fps) before its data is dropped."""
FOXGLOVE_BACKLOG = 1024
"""Messages the Foxglove server buffers per client (oldest dropped first)."""
DRAIN_TIMEOUT_S = 30.0
"""At the end of a run a viewer gets at most this long to take what is still queued ..."""
DRAIN_STALL_S = 5.0
"""... and is given up on when it took nothing for this long."""
EXIT_TIMEOUT_S = 5.0
"""The Rerun child process gets this long to flush and exit before it is killed."""
_RERUN_SCHEMES = ("rerun", "rerun+http", "rerun+https")
_FRAME = struct.Struct("<Q")
"""Length prefix of one pickled batch on the pipe to the Rerun child."""
_STOP = object()

Message = tuple[str, object]
"""(log topic, message dataclass of :mod:`sanav_replay.log.messages`)."""


@dataclass(frozen=True)
class ViewerStats:
    """What one viewer got: ``frames`` offered by the run, ``dropped`` of them lost to a full
    queue, a stalled or vanished viewer (one frame = one pipeline step; a replay also sends
    its recorded series and end-of-run plots as one update each)."""

    viewer: str
    target: str
    frames: int
    dropped: int
    error: str = ""
    shown: int | None = None
    """Frames a viewer actually got (Foxglove: while a client was subscribed); None: all not dropped."""

    def line(self) -> str:
        shown = self.frames - self.dropped if self.shown is None else self.shown
        text = f"{self.viewer} {self.target}: {shown}/{self.frames} frames shown, {self.dropped} dropped"
        unseen = self.frames - self.dropped - shown
        notes = [self.error] if self.error else []
        if unseen > 0:
            notes.append("no client connected" if shown == 0 else f"no client subscribed for {unseen} of them")
        return text + (f" ({'; '.join(notes)})" if notes else "")


class BoundedFeed:
    """A bounded queue drained by one daemon thread calling ``handler(item)``.

    :meth:`offer` never blocks (unless ``essential``, then at most ``essential_wait_s``); a
    full queue, or a handler that failed once, drops the item and counts it. Items that are
    frames (one pipeline step) are also counted on their own (``frames_offered``,
    ``frames_dropped``): a run's header or a replay's end-of-run series are updates, not frames.
    """

    def __init__(self, name: str, handler: Callable[[Any], None], *, maxsize: int = VIEW_QUEUE_FRAMES,
                 essential_wait_s: float = 2.0) -> None:
        self._handler = handler
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=maxsize)
        self._essential_wait_s = essential_wait_s
        self.offered = 0
        self.dropped = 0
        self.handled = 0
        self.frames_offered = 0
        self.frames_dropped = 0
        self.error = ""
        self._in_handler: bool | None = None
        """The frame flag of the item the handler is working on (None: idle)."""
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def offer(self, item: Any, *, essential: bool = False, frame: bool = True) -> bool:
        self.offered += 1
        self.frames_offered += frame
        if self.error:
            self._drop(frame)
            return False
        try:
            if essential:
                self._queue.put((item, frame), timeout=self._essential_wait_s)
            else:
                self._queue.put_nowait((item, frame))
        except queue.Full:
            self._drop(frame)
            return False
        return True

    def _drop(self, frame: bool) -> None:
        self.dropped += 1
        self.frames_dropped += frame

    def _run(self) -> None:
        while True:
            entry = self._queue.get()
            if entry is _STOP:
                return
            item, frame = entry
            if self.error:
                self._drop(frame)
                continue
            self._in_handler = frame
            try:
                self._handler(item)
            except Exception as err:  # noqa: BLE001 - a viewer failure must never reach the run
                self.error = self.error or f"{type(err).__name__}: {err}"
                self._drop(frame)
            self._in_handler = None
            self.handled += 1

    def close(self, timeout_s: float = DRAIN_TIMEOUT_S, *, stall_s: float = DRAIN_STALL_S,
              progress: Callable[[], int] | None = None) -> bool:
        """Let the thread take what is queued: at most ``timeout_s``, and no longer than
        ``stall_s`` without progress (items taken, or the count ``progress()`` reports going
        up); True when it finished. Items left are counted as dropped."""
        start = time.monotonic()
        deadline = start + timeout_s
        progress_at, handled = start, self.handled + (progress() if progress else 0)
        stop_sent = False
        while self._thread.is_alive():
            now = time.monotonic()
            done = self.handled + (progress() if progress else 0)
            if done != handled:
                progress_at, handled = now, done
            if now > deadline or now - progress_at > stall_s:
                break
            if not stop_sent:
                try:
                    self._queue.put(_STOP, timeout=0.05)
                    stop_sent = True
                except queue.Full:
                    continue
            self._thread.join(0.05)
        if self._thread.is_alive():
            with self._queue.mutex:
                left = [frame for e in self._queue.queue if e is not _STOP for _, frame in (e,)]
            stuck = self._in_handler
            if stuck is not None:  # the handler never finished it
                left.append(stuck)
            self.dropped += len(left)
            self.frames_dropped += sum(left)
            return False
        return True


# --- Rerun ------------------------------------------------------------------------------------

def rerun_url(spec: str) -> str:
    """``--view`` value -> gRPC URL: a bare port means ``rerun+http://127.0.0.1:PORT/proxy``."""
    if spec.isdigit():
        return f"rerun+http://127.0.0.1:{int(spec)}/proxy"
    url = urlparse(spec)
    if url.scheme not in _RERUN_SCHEMES or url.path != "/proxy" or not url.hostname:
        raise UsageError(f"--view {spec} is not a Rerun gRPC URL",
                         hint="give rerun+http://HOST:PORT/proxy, a port number, or no value to spawn a viewer")
    return spec


def _check_reachable(url: str) -> None:
    parsed = urlparse(url)
    host = parsed.hostname or "127.0.0.1"
    port = parsed.port or (443 if parsed.scheme == "rerun+https" else DEFAULT_RERUN_PORT)
    try:
        socket.create_connection((host, port), timeout=2.0).close()
    except OSError as err:
        raise UsageError(f"no Rerun viewer at {url} ({err.strerror or err})",
                         hint=f"start one with `rerun --serve-grpc --port {port}` (headless) or `rerun --port {port}`"
                              ", or give --view without a URL to spawn one") from None


def display_available() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class RerunStream:
    """The Rerun child process and the batches of sink calls the run sends it.

    Calls are collected with :meth:`call` into the current batch; a batch goes to the queue
    at :meth:`end_frame`, or at ``set_frame`` once it holds an image (so a replay's per-frame
    recorded series travels as one update, each replayed frame as one)."""

    def __init__(self, url: str | None, *, queue_frames: int = VIEW_QUEUE_FRAMES) -> None:
        """``url``: a viewer's gRPC URL, or None to spawn a local viewer."""
        self.target = url or "spawned viewer"
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 - closed in close()
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "sanav_replay.rerun_stream", url or "spawn"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr)
        self._pipe: IO[bytes] = self._proc.stdin  # type: ignore[assignment]
        self._feed = BoundedFeed("sanav-view-rerun", self._send, maxsize=queue_frames)
        self._batch: list[tuple[str, tuple[Any, ...], dict[str, Any]]] = []
        self._has_image = False
        self._stats: ViewerStats | None = None
        self._child: dict[str, Any] = {}
        """The child's latest progress line (read all along, so its stdout never fills)."""
        self._reader = threading.Thread(target=self._read_progress, name="sanav-view-rerun-progress", daemon=True)
        self._reader.start()

    def _read_progress(self) -> None:
        assert self._proc.stdout is not None
        for line in self._proc.stdout:
            with contextlib.suppress(ValueError):
                self._child = json.loads(line)

    @property
    def confirmed(self) -> int:
        """Updates the viewer has received so far (as the stream process last reported)."""
        return int(self._child.get("confirmed", 0))

    @property
    def frames_confirmed(self) -> int:
        """Frames (updates with an image) the viewer has received so far."""
        return int(self._child.get("frames_confirmed", 0))

    def _send(self, batch: list[Any]) -> None:
        data = pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL)
        self._pipe.write(_FRAME.pack(len(data)))
        self._pipe.write(data)
        self._pipe.flush()

    def open_recording(self, name: str, *, live: bool) -> None:
        """Start a new recording in the viewer (one per run, trial or replayed log); it goes
        out with the calls that follow up to the first frame, as one update that is never
        dropped for a full queue (it waits up to ``essential_wait_s``)."""
        self.end_frame()
        self._batch = [("__open__", (name, live), {})]

    def call(self, name: str, *args: Any, **kwargs: Any) -> None:
        if name == "set_frame" and self._has_image:
            self.end_frame()
        self._batch.append((name, args, kwargs))
        self._has_image = self._has_image or name == "log_image"

    def end_frame(self, *, essential: bool = False) -> None:
        if self._batch:
            self._feed.offer(self._batch, essential=essential or self._batch[0][0] == "__open__",
                             frame=is_frame_batch(self._batch))
        self._batch, self._has_image = [], False

    def close(self) -> ViewerStats:
        """Hand over what is queued, let the child flush and exit (killed after
        :data:`EXIT_TIMEOUT_S`); dropped = offered - what the child confirmed delivered."""
        if self._stats is not None:
            return self._stats
        self.end_frame()
        drained = self._feed.close(progress=lambda: self.confirmed)
        error = self._feed.error
        with contextlib.suppress(OSError):
            self._pipe.close()
        try:
            self._proc.wait(timeout=EXIT_TIMEOUT_S if drained else 0.5)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
            error = error or "the viewer stalled; the stream was cut"
        self._reader.join(2.0)
        if not self._child:
            self._stderr.seek(0)
            err_lines = [ln for ln in self._stderr.read().decode(errors="replace").splitlines() if ln.strip()]
            error = error or f"the Rerun stream process failed: {err_lines[-1] if err_lines else 'no output'}"
        self._stderr.close()
        frames = self._feed.frames_offered
        error = error or str(self._child.get("error", ""))
        self._stats = ViewerStats("rerun", self.target, frames, frames - min(self.frames_confirmed, frames), error)
        return self._stats


class _ReplaySink:
    """A replay's Rerun sink: every call goes to the ``.rrd`` file (when there is one) and,
    as a batched non-blocking update, to the live stream."""

    def __init__(self, stream: RerunStream, file_sink: Any | None) -> None:
        self._stream = stream
        self._file = file_sink
        self._closed = False

    def __getattr__(self, name: str) -> Callable[..., None]:
        def forward(*args: Any, **kwargs: Any) -> None:
            if self._file is not None:
                getattr(self._file, name)(*args, **kwargs)
            self._stream.call(name, *args, **kwargs)
        return forward

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._file is not None:
            self._file.close()
        self._stream.end_frame(essential=True)


# --- Foxglove ---------------------------------------------------------------------------------

def foxglove_address(spec: str) -> tuple[str, int]:
    """``--foxglove`` value ``[HOST:]PORT`` -> (bind host, port); host defaults to 127.0.0.1."""
    host, _, port = spec.rpartition(":")
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise UsageError(f"--foxglove {spec} is not a port", hint="give PORT or HOST:PORT, e.g. 8765 or 0.0.0.0:8765")
    return host or "127.0.0.1", int(port)


class FoxgloveServer:
    """The live topics over the Foxglove WebSocket protocol (``ws://HOST:PORT``)."""

    def __init__(self, host: str, port: int, *, queue_frames: int = VIEW_QUEUE_FRAMES) -> None:
        import foxglove
        from foxglove.websocket import ServerListener

        from sanav_replay.log import topics as t
        from sanav_replay.log.codec import TopicCodec
        from sanav_replay.log.schemas import schema_text

        self._ctx = foxglove.Context()
        self._channels: dict[str, Any] = {}
        self._codecs: dict[str, TopicCodec] = {}
        self._latched_topics = {s.name for s in t.TOPICS if s.cadence != "per_frame"}
        self._latest: dict[str, tuple[bytes, int]] = {}
        self._lock = threading.Lock()
        self._image_topic = t.CAMERA_IMAGE
        self.frames_sent = 0
        """Frames published while a client was subscribed to the camera image."""
        for spec in t.TOPICS:
            schema = foxglove.Schema(name=spec.msgtype, encoding=t.SCHEMA_ENCODING,
                                     data=schema_text(spec.msgtype).encode())
            self._channels[spec.name] = foxglove.Channel(spec.name, schema=schema, message_encoding=t.MESSAGE_ENCODING,
                                                         context=self._ctx)
            self._codecs[spec.name] = TopicCodec(spec.dataclass, spec.msgtype, schema_text(spec.msgtype))
        by_id = {ch.id(): name for name, ch in self._channels.items()}
        server = self

        class _Listener(ServerListener):
            def on_subscribe(self, client: Any, channel: Any) -> None:
                topic = by_id.get(channel.id)
                if topic in server._latched_topics:
                    server._feed.offer(("__latched__", topic), frame=False)

        try:
            self._server = foxglove.start_server(name="sanav-replay", host=host, port=port, context=self._ctx,
                                                 server_listener=_Listener(), message_backlog_size=FOXGLOVE_BACKLOG)
        except Exception as err:  # noqa: BLE001 - foxglove raises RuntimeError subclasses
            raise UsageError(f"cannot serve Foxglove on {host}:{port}: {err}",
                             hint="choose another port with --foxglove PORT") from None
        self.target = f"ws://{host}:{self._server.port}"
        self._feed = BoundedFeed("sanav-view-foxglove", self._publish, maxsize=queue_frames)

    @property
    def port(self) -> int:
        return int(self._server.port)

    def _publish(self, item: Any) -> None:
        if item[0] == "__latched__":
            with self._lock:
                latest = self._latest.get(item[1])
            if latest is not None:
                self._channels[item[1]].log(latest[0], log_time=latest[1])
            return
        log_time_ns, messages = item
        if any(topic == self._image_topic for topic, _ in messages) and self._channels[self._image_topic].has_sinks():
            self.frames_sent += 1
        for topic, msg in messages:
            channel = self._channels[topic]
            latched = topic in self._latched_topics
            if not latched and not channel.has_sinks():
                continue  # nobody subscribed: no encoding cost
            data = b"".join(self._codecs[topic].encode_parts(msg))
            if latched:
                with self._lock:
                    self._latest[topic] = (data, log_time_ns)
            channel.log(data, log_time=log_time_ns)

    def publish(self, log_time_ns: int, messages: Sequence[Message], *, essential: bool = False,
                frame: bool = True) -> None:
        self._feed.offer((int(log_time_ns), list(messages)), essential=essential, frame=frame)

    def close(self) -> ViewerStats:
        self._feed.close()
        self._server.stop()
        return ViewerStats("foxglove", self.target, self._feed.frames_offered, self._feed.frames_dropped,
                           self._feed.error, shown=self.frames_sent)


# --- the observer the run calls ---------------------------------------------------------------

class LiveViewers:
    """The viewers of one command: what :func:`recorder.live.record_run` and
    :func:`sanav_replay.replay.replay_log` call. Use as a context manager."""

    def __init__(self, rerun: RerunStream | None = None, foxglove: FoxgloveServer | None = None) -> None:
        self.rerun = rerun
        self.foxglove = foxglove
        self.stats: list[ViewerStats] = []

    def __enter__(self) -> LiveViewers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # live runs (record, simulate): the recorded side, frame by frame
    def start(self, name: str, task: Task, log_time_ns: int, header: Sequence[Message]) -> None:
        """A new run: map, goal and the header messages (camera info, true obstacles)."""
        if self.rerun is not None:
            from sanav_replay.log import topics as t

            self.rerun.open_recording(name, live=True)
            self.rerun.call("set_frame", 0, log_time_ns)
            self.rerun.call("log_map", task.map_size_m, task.goal_xy_m)
            for topic, msg in header:
                if topic == t.OBSTACLES_TRUTH:
                    self.rerun.call("log_truth_obstacles", msg.to_obstacles())  # type: ignore[attr-defined]
            self.rerun.end_frame(essential=True)
        if self.foxglove is not None:
            self.foxglove.publish(log_time_ns, header, essential=True, frame=False)

    def frame(self, index: int, log_time_ns: int, jpeg: bytes, step: StepResult, truth: Pose2D | None,
              messages: Sequence[Message]) -> None:
        """One live frame: ``messages`` are the log messages of the frame (image included)."""
        if self.rerun is not None:
            self.rerun.call("log_live_frame", index, log_time_ns, jpeg, step, truth)
            self.rerun.end_frame()
        if self.foxglove is not None:
            self.foxglove.publish(log_time_ns, messages)

    # replay: the .rrd's calls, and the replayed topics
    def replay_sink(self, name: str, file_sink: Any | None) -> Any | None:
        """The sink a replay logs to: ``file_sink`` teed with the live stream (or unchanged)."""
        if self.rerun is None:
            return file_sink
        self.rerun.open_recording(name, live=False)
        return _ReplaySink(self.rerun, file_sink)

    def publish(self, log_time_ns: int, messages: Sequence[Message]) -> None:
        if self.foxglove is not None:
            self.foxglove.publish(log_time_ns, messages)

    def close(self) -> list[ViewerStats]:
        if not self.stats:
            self.stats = [v.close() for v in (self.rerun, self.foxglove) if v is not None]
        return self.stats

    def report(self, stream: IO[str] | None = None) -> None:
        """One line per viewer (to stderr)."""
        for s in self.close():
            print(f"view: {s.line()}", file=stream or sys.stderr)


def open_viewers(view: str | None, foxglove: str | None) -> LiveViewers | None:
    """The viewers the command line asks for (None: no viewer, zero cost); usage errors first."""
    if view is None and foxglove is None:
        return None
    url: str | None = None
    if view is not None:
        if view:
            url = rerun_url(view)
            _check_reachable(url)
        elif not display_available():
            raise UsageError("--view without a URL spawns a local Rerun viewer, but there is no display "
                             "($DISPLAY and $WAYLAND_DISPLAY are unset)",
                             hint="give --view rerun+http://HOST:PORT/proxy of a running viewer or "
                                  "`rerun --serve-grpc`")
    fox = FoxgloveServer(*foxglove_address(foxglove)) if foxglove is not None else None
    if fox is not None:
        print(f"foxglove: serving the live topics at {fox.target} (open it in the Foxglove app)", file=sys.stderr)
    return LiveViewers(RerunStream(url) if view is not None else None, fox)
