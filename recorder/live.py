"""The live loop: source -> pipeline -> wheel sink, everything recorded.

One run, one MCAP file. The loop encodes each frame to JPEG at capture, feeds the decoded
JPEG to the pipeline (so replay sees exactly the pixels the live pipeline saw), sends the
wheel commands to the sink, and submits every stream to the background recorder. SIGINT and
SIGTERM end the run with a complete file; a disk error ends it with a readable one.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2

from recorder.safety import RunMonitor, safe_call, with_wire_units
from recorder.sources import FrameSource, NullWheelSink, SimulatorSource, WheelSink, WireSink
from recorder.writer import BackgroundRecorder
from sanav_replay import run_end
from sanav_replay.calibration import Calibration
from sanav_replay.config import PipelineConfig, SafetyParams
from sanav_replay.errors import BadInputError, BusWatchdogError, WheelsError
from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.log.convert import messages_from_step
from sanav_replay.pipeline import Pipeline, Task
from sanav_replay.tracking.detector import RobotDetector
from sanav_replay.vision.jpeg import CompressedGray

if TYPE_CHECKING:
    from sanav_replay.live_view import LiveViewers

GOAL_LINGER_S = 1.0
"""Keep recording this long after the goal is reached, planning gave up or the clearance stop."""


@dataclass(frozen=True)
class RunInfo:
    """The run facts written into ``sanav.run``."""

    scenario: str
    trial: int
    seed: int
    source: str
    clock: str


@dataclass(frozen=True)
class LiveSummary:
    path: Path
    frames: int
    duration_s: float
    dropped: dict[str, int]
    bytes_written: int
    state: str
    """Pipeline state at the end: done, no_path, following, waiting."""
    stopped_by: str
    """Why the run ended, one of :data:`sanav_replay.run_end.STOP_REASONS` (goal, duration, end,
    no_path, clearance, camera_lost, wheels_error, bus_watchdog, track_lost, io_error, signal)."""
    error: str | None = None
    """The fault's one-line message (wheels_error, bus_watchdog, io_error)."""

    @property
    def exit_code(self) -> int:
        """The process exit code of this end (:func:`sanav_replay.run_end.exit_code`)."""
        return run_end.exit_code(self.stopped_by)

    def to_dict(self) -> dict[str, object]:
        """The run's part of ``sanav record --json`` / ``sanav simulate --json`` (schemas record.json,
        simulate.json); sizes in bytes, duration in seconds."""
        return {"log": str(self.path), "frames": self.frames, "duration_s": self.duration_s,
                "dropped": sum(self.dropped.values()), "bytes": self.bytes_written, "end_state": self.state,
                "stopped_by": self.stopped_by, "ended": run_end.meaning(self.stopped_by),
                "error": self.error, "exit_code": self.exit_code}


class _StopFlag:
    def __init__(self) -> None:
        self.reason: str | None = None

    def set(self, reason: str) -> None:
        self.reason = self.reason or reason


@contextmanager
def _signals(flag: _StopFlag) -> Iterator[None]:
    """SIGINT/SIGTERM set the stop flag (main thread only); handlers restored afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def handler(signum: int, _frame: Any) -> None:
        flag.set("signal")

    for s in previous:
        signal.signal(s, handler)
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


class Progress:
    """Elapsed, frames, fps, drops, MB on one live terminal line (rewritten twice a second on a
    tty; a plain line every :attr:`PIPE_PERIOD_S` when stderr is a pipe or a file).

    Elapsed time counts from the first frame (not from start-up); fps is the rate since the
    previous line, and the final line gives the average over the whole run.
    """

    TTY_PERIOD_S = 0.5
    PIPE_PERIOD_S = 5.0

    def __init__(self, stream: Any = None, *, enabled: bool = True, tty: bool | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if tty is None else tty
        self._clock = clock
        self._start: float | None = None
        self._last_s = 0.0
        self._last_frames = 0

    def update(self, frames: int, drops: int, bytes_written: int, *, final: bool = False) -> None:
        if not self.enabled:
            return
        now = self._clock()
        if self._start is None:
            self._start = self._last_s = now
            self._last_frames = frames
            if not final:
                return
        period = self.TTY_PERIOD_S if self.tty else self.PIPE_PERIOD_S
        if not final and now - self._last_s < period:
            return
        elapsed = now - self._start
        if final:
            fps = (frames - 1) / elapsed if elapsed > 0 and frames > 1 else 0.0
        else:
            fps = (frames - self._last_frames) / (now - self._last_s)
        self._last_s, self._last_frames = now, frames
        line = (f"recording  {elapsed:6.1f} s  {frames:6d} frames  {fps:5.1f} fps  "
                f"{drops} dropped  {bytes_written / 1e6:7.2f} MB" + ("  (done)" if final else ""))
        if self.tty:
            self.stream.write("\r" + line + ("\n" if final else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


def record_run(
    source: FrameSource,
    out_path: str | Path,
    *,
    config: PipelineConfig,
    calibration: Calibration,
    task: Task,
    run: RunInfo,
    sink: WheelSink | None = None,
    duration_s: float | None = None,
    progress: Progress | None = None,
    recorder: BackgroundRecorder | None = None,
    stop_check: Callable[[], bool] | None = None,
    safety: SafetyParams | None = None,
    extra_metadata: dict[str, dict[str, str]] | None = None,
    viewer: LiveViewers | None = None,
    detector: RobotDetector | None = None,
) -> LiveSummary:
    """Run the live loop until the source ends, the duration passes, the goal is reached or
    planning gave up (plus :data:`GOAL_LINGER_S`), a signal arrives, a safety rule or the wheels
    stop it, or writing fails; every such end returns the summary (``stopped_by`` says which,
    ``error`` the fault's message). An exception in a stage is re-raised (``stopped_by=error``
    in the log). ``viewer`` (``--view``, ``--foxglove``) is handed every frame without ever
    blocking the loop. ``detector``: the loaded cascade (default: ``config.tracker.cascade``,
    loaded before the log is opened, so a bad cascade leaves no file)."""
    if sink is None:
        sink = source if isinstance(source, WheelSink) else NullWheelSink()
    simulated = run.clock == t.CLOCK_SIMULATED
    pipeline = Pipeline(config, calibration, task, detector=detector,
                        truth_obstacles=source.scenario.obstacles if isinstance(source, SimulatorSource) else None)
    rec = recorder if recorder is not None else BackgroundRecorder(out_path, deterministic=simulated)
    quality = [int(cv2.IMWRITE_JPEG_QUALITY), config.camera.jpeg_quality]
    flag = _StopFlag()
    frames = 0
    first_stamp: int | None = None
    last_stamp = 0
    finished_at: int | None = None
    state_written = False
    fault: str | None = None
    monitor = RunMonitor(safety, measure=not simulated)
    with _signals(flag):
        try:
            for frame in source.frames():
                monitor.frame_arrived()
                if first_stamp is None:
                    first_stamp = frame.stamp_ns
                    header = _write_header(rec, config, calibration, task, run, frame.stamp_ns, source,
                                           extra_metadata)
                    state_written = True
                    if viewer is not None:
                        viewer.start(f"{run.scenario}-{run.trial}", task, frame.stamp_ns, header)
                ok, buf = cv2.imencode(".jpg", frame.image_bgr, quality)
                if not ok:
                    raise BadInputError(f"frame {frame.index} cannot be JPEG-encoded",
                                        hint="check the source delivers 8-bit BGR images")
                jpeg = buf.tobytes()
                receive_ns = frame.stamp_ns if simulated else time.time_ns()
                image = m.CompressedFrame(frame.stamp_ns, jpeg)
                rec.submit(t.CAMERA_IMAGE, image, receive_ns)
                step = pipeline.step(CompressedGray(jpeg), frame.stamp_ns)  # decoded as replay decodes it
                if step.command is not None:
                    sink.send_wheel_rates(step.command.left_rad_s, step.command.right_rad_s)
                else:
                    sink.stop()
                monitor.command_sent()
                produced_ns = frame.stamp_ns if simulated else time.time_ns()
                messages = messages_from_step(step, frame.truth)
                if isinstance(sink, WireSink):
                    messages = with_wire_units(messages, sink.wire_units(), frame.stamp_ns)
                for topic, msg in messages + monitor.sink_events(sink, frame.stamp_ns):
                    rec.submit(topic, msg, produced_ns)
                if viewer is not None:
                    viewer.frame(frames, receive_ns, jpeg, step, frame.truth, [(t.CAMERA_IMAGE, image), *messages])
                frames += 1
                last_stamp = frame.stamp_ns
                if progress is not None:
                    progress.update(frames, rec.stats.dropped_total, rec.stats.bytes_written)
                if rec.error is not None:
                    flag.set(run_end.IO_ERROR)
                if pipeline.finished and finished_at is None:
                    finished_at = frame.stamp_ns
                if finished_at is not None and frame.stamp_ns - finished_at >= GOAL_LINGER_S * 1e9:
                    flag.set(_finished(pipeline))
                if duration_s is not None and frame.stamp_ns - first_stamp >= duration_s * 1e9:
                    flag.set(_finished(pipeline) if pipeline.finished else run_end.DURATION)
                if stop_check is not None and stop_check():
                    flag.set(run_end.SIGNAL)
                lost = monitor.check_track(step.track.status, frame.stamp_ns)
                if lost is not None:
                    flag.set(lost)
                if flag.reason is not None:
                    break
            if getattr(source, "lost", False):
                flag.set(run_end.CAMERA_LOST)
            if pipeline.finished:  # the frames ended while lingering after the goal or no path
                flag.set(_finished(pipeline))
            # the simulator's frames end at its duration (--duration or the scenario's)
            flag.set(run_end.DURATION if isinstance(source, SimulatorSource) else run_end.SOURCE_END)
        except WheelsError as err:
            flag.set(run_end.BUS_WATCHDOG if isinstance(err, BusWatchdogError) else run_end.WHEELS_ERROR)
            fault = str(err)
        except BaseException:
            flag.set(run_end.ERROR)
            raise
        finally:
            stop_error = safe_call(sink.stop)
            safe_call(source.close)
            stats = rec.stats
            final = {
                t.METADATA_RECORDER: {
                    "frames": str(frames),
                    "dropped_total": str(stats.dropped_total),
                    **{f"dropped.{k}": str(v) for k, v in sorted(stats.dropped.items())},
                    "stopped_by": flag.reason or run_end.SOURCE_END,
                    "end_state": pipeline.state,
                    **monitor.metadata(),
                    **({"wheels_stop_error": stop_error} if stop_error else {}),
                }
            }
            if stats.dropped_total and rec.error is None:
                rec.submit(t.EVENTS, m.EventMsg(last_stamp or 0, t.EVENT_DROPS,
                                                f"{stats.dropped_total} messages dropped", m.LOG_WARN),
                           last_stamp or 0)
            rec.close(final if state_written else None)
    if progress is not None:
        progress.update(frames, rec.stats.dropped_total, rec.stats.bytes_written, final=True)
    duration = (last_stamp - first_stamp) / 1e9 if first_stamp is not None else 0.0
    if rec.error is not None:
        flag.reason = run_end.IO_ERROR  # also when writing failed only while closing
        fault = (f"{rec.error}; stopped after {frames} frames; {out_path} is readable up to the failure "
                 "(sanav info / sanav recover)")
    return LiveSummary(Path(out_path), frames, duration, dict(rec.stats.dropped), rec.stats.bytes_written,
                       pipeline.state, flag.reason or run_end.SOURCE_END, fault)


def _finished(pipeline: Pipeline) -> str:
    """The stop reason of a pipeline that is done: the goal, no path, or the clearance stop."""
    if pipeline.state == "no_path":
        return run_end.NO_PATH
    return run_end.CLEARANCE if pipeline.state == "stopped" else run_end.GOAL


def _write_header(rec: BackgroundRecorder, config: PipelineConfig, calibration: Calibration, task: Task,
                  run: RunInfo, stamp_ns: int, source: FrameSource,
                  extra_metadata: dict[str, dict[str, str]] | None = None) -> list[tuple[str, object]]:
    """Run facts, config, task, calibration and the once-topics; returns the once-topics'
    messages (camera info, true obstacles) for the viewers."""
    messages: list[tuple[str, object]] = [(t.CAMERA_INFO, m.CameraInfoMsg.from_calibration(stamp_ns, calibration))]
    if isinstance(source, SimulatorSource):
        messages.append((t.OBSTACLES_TRUTH, m.ObstacleArrayMsg.from_obstacles(stamp_ns, source.scenario.obstacles)))

    def header(writer: Any) -> None:
        writer.write_run_info(scenario=run.scenario, trial=run.trial, seed=run.seed, start_time_ns=stamp_ns,
                              clock=run.clock, source=run.source)
        writer.write_config(config)
        writer.add_metadata(t.METADATA_TASK, task.to_metadata())
        for name, record in (extra_metadata or {}).items():
            writer.add_metadata(name, record)
        writer.write_calibration(calibration.to_json(), stamp_ns)
        for topic, msg in messages:
            writer.write(topic, msg, stamp_ns)

    rec.call(header)
    return messages
