"""Where an import writes: a sanav log under a temporary name, renamed when complete.

The log is written to ``.<name>.<pid>.partial`` in the output's directory and renamed onto
the output name only after its summary is written, so an error never leaves a half-written
file under the output name (the partial file is removed) and an interrupted import leaves
a complete, shorter log. A SIGINT during the import sets a flag the import loop polls, so
the writer is never interrupted in the middle of a record.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from types import TracebackType
from typing import Any

from sanav_replay.calibration import Calibration
from sanav_replay.config import PipelineConfig
from sanav_replay.errors import ImageSizeError
from sanav_replay.kinematics import wheels_from_body
from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.log.writer import LogWriter
from sanav_replay.pipeline import Task


@dataclass(frozen=True)
class ImportResult:
    """What an import wrote."""

    path: Path
    frames: int
    commands: int
    messages_read: int
    first_stamp_ns: int | None
    last_stamp_ns: int | None
    interrupted: bool
    """True when Ctrl-C ended the import early (the log is complete up to there)."""
    source: str = ""
    """``bag:<paths>`` or ``video:<path>``, as stored in the log's run info."""
    lost: str = ""
    """One line: what of the source could not be read (empty: nothing was lost)."""
    stamp_problems: str = ""
    """One line: frames dropped for a duplicated or out-of-order capture stamp (empty: none)."""
    details: tuple[tuple[str, str], ...] = ()
    """The run-info fields the import stored (image_topic, cmd_topic, bag_format, frame_storage, ...)."""

    @property
    def duration_s(self) -> float:
        if self.first_stamp_ns is None or self.last_stamp_ns is None:
            return 0.0
        return (self.last_stamp_ns - self.first_stamp_ns) / 1e9


class StopFlag:
    """Set by SIGINT while :meth:`catch_sigint` is active (main thread only)."""

    def __init__(self) -> None:
        self.set = False

    @contextlib.contextmanager
    def catch_sigint(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        previous = signal.getsignal(signal.SIGINT)

        def handler(_signum: int, _frame: Any) -> None:
            self.set = True

        signal.signal(signal.SIGINT, handler)
        try:
            yield
        finally:
            signal.signal(signal.SIGINT, previous)


class ImportLog:
    """A sanav log being imported: header on the first frame, frames, wheel commands.

    Use as a context manager: a normal exit closes and renames the log into place; an
    exception removes the partial file. ``frame_size_px`` checks every frame against the
    calibration's image size.
    """

    def __init__(self, out: str | Path, *, calibration: Calibration, task: Task, scenario: str,
                 source: str, config: PipelineConfig | None = None, run_extra: dict[str, str] | None = None) -> None:
        self.out = Path(out)
        self.partial = self.out.with_name(f".{self.out.name}.{os.getpid()}.partial")
        self.calibration = calibration
        self.task = task
        self.config = config or PipelineConfig()
        self.scenario = scenario
        self.source = source
        self.run_extra = dict(run_extra or {})
        self.frames = 0
        self.commands = 0
        self.first_stamp_ns: int | None = None
        self.last_stamp_ns: int | None = None
        self.first_log_ns: int | None = None
        self.last_log_ns: int | None = None
        self.lost = ""
        self.duplicate_stamps = 0
        self.out_of_order_stamps = 0
        self._fps: float | None = None
        self._intervals_ns: list[int] = []
        self._writer: LogWriter | None = None

    def __enter__(self) -> ImportLog:
        self._writer = LogWriter(self.partial, flush_clock="log_time", flush_interval_s=1.0)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        writer = self._writer
        assert writer is not None
        if exc_type is None and self.frames:
            self._trailer()
            writer.close()
            os.replace(self.partial, self.out)
            return
        writer.abandon()
        with contextlib.suppress(OSError):
            self.partial.unlink()

    def set_frame_rate(self, fps: float) -> None:
        """The rate the source's container announces (frames/s), stored as
        ``camera.fps_nominal`` (``sanav info`` counts dropped frames against it). Without it the
        rate is the frames' own: 1 / the median interval of their capture stamps, which a late
        start or a gap does not bend."""
        if math.isfinite(fps) and fps > 0:
            self._fps = float(fps)

    @property
    def frame_rate(self) -> float | None:
        """The nominal frame rate (frames/s) the log stores, None until two frames."""
        if self._fps is not None:
            return self._fps
        if not self._intervals_ns:
            return None
        median = sorted(self._intervals_ns)[len(self._intervals_ns) // 2]
        return 1e9 / median if median > 0 else None

    @property
    def stamp_problems(self) -> str:
        """One line naming the frames dropped for their stamps ('' when none was)."""
        parts = []
        if self.duplicate_stamps:
            parts.append(f"{self.duplicate_stamps} with a duplicated capture stamp")
        if self.out_of_order_stamps:
            parts.append(f"{self.out_of_order_stamps} with a capture stamp earlier than the frame before")
        if not parts:
            return ""
        return f"{self.duplicate_stamps + self.out_of_order_stamps} frame(s) dropped: " + ", ".join(parts)

    def accepts(self, stamp_ns: int) -> bool:
        """False (and counted) for a frame whose capture stamp is not later than the last
        frame's: the pipeline needs strictly increasing stamps."""
        last = self.last_stamp_ns
        if last is None or stamp_ns > last:
            return True
        if stamp_ns == last:
            self.duplicate_stamps += 1
        else:
            self.out_of_order_stamps += 1
        return False

    def _trailer(self) -> None:
        """Run info and parameters, written when every frame is in (the rate is the frames')."""
        w = self._writer
        assert w is not None and self.first_stamp_ns is not None
        fps = self.frame_rate
        if fps is not None:
            camera = replace(self.config.camera, fps_nominal=round(float(fps), 3))
            self.config = replace(self.config, camera=camera)
        extra = dict(self.run_extra)
        if self.lost:
            extra["import_lost"] = self.lost
        if self.stamp_problems:
            extra["import_stamps"] = self.stamp_problems
        w.write_run_info(scenario=self.scenario, trial=1, seed=0, start_time_ns=self.first_stamp_ns,
                         clock=t.CLOCK_WALL, source=self.source, **extra)
        w.write_config(self.config)

    def _header(self, stamp_ns: int) -> None:
        w = self._writer
        assert w is not None
        w.add_metadata(t.METADATA_TASK, self.task.to_metadata())
        w.write_calibration(self.calibration.to_json(), stamp_ns)
        w.write(t.CAMERA_INFO, m.CameraInfoMsg.from_calibration(stamp_ns, self.calibration), stamp_ns)

    def frame(self, stamp_ns: int, data: bytes, fmt: str, size_px: tuple[int, int], log_time_ns: int) -> None:
        """One frame: capture stamp (ns), encoded bytes, "jpeg"/"png", (w, h), receive time (ns)."""
        want = tuple(self.calibration.image_size_px)
        if tuple(size_px) != want:
            raise ImageSizeError(f"frame {self.frames} is {size_px[0]}x{size_px[1]} px but the calibration is "
                                 f"for {want[0]}x{want[1]} px",
                                 hint="give the calibration of the camera that recorded the bag")
        if self.first_stamp_ns is None:
            self.first_stamp_ns = stamp_ns
            self.first_log_ns = log_time_ns
            self._header(stamp_ns)
        elif self.last_stamp_ns is not None:
            self._intervals_ns.append(stamp_ns - self.last_stamp_ns)
        assert self._writer is not None
        self._writer.write_frame(m.CompressedFrame(stamp_ns, data, fmt), log_time_ns)
        self.frames += 1
        self.last_stamp_ns = stamp_ns
        self.last_log_ns = log_time_ns

    def command(self, frame_stamp_ns: int, v_m_s: float, omega_rad_s: float, log_time_ns: int) -> None:
        """The body velocity in effect after the frame stamped ``frame_stamp_ns`` (base_link,
        m/s and rad/s), stored as /cmd_vel and as wheel rates (SPEC eqs. 5.7-5.8 inverted)."""
        assert self._writer is not None
        left, right = wheels_from_body(v_m_s, omega_rad_s, self.config.robot)
        self._writer.write_cmd_vel(m.TwistMsg(frame_stamp_ns, float(v_m_s), float(omega_rad_s)), log_time_ns)
        self._writer.write_wheels(m.WheelStateMsg(frame_stamp_ns, left, right), log_time_ns)
        self.commands += 1

    def reference_pose(self, stamp_ns: int, x_m: float, y_m: float, theta_rad: float, log_time_ns: int) -> None:
        """A pose of the bag's odometry, kept as a reference track (its own frame, metres/rad)."""
        if self.first_stamp_ns is None:
            return
        assert self._writer is not None
        self._writer.write(t.REFERENCE_ODOM, m.PoseMsg(stamp_ns, x_m, y_m, theta_rad, frame_id="odom"), log_time_ns)

    def result(self, *, messages_read: int, interrupted: bool) -> ImportResult:
        return ImportResult(self.out, self.frames, self.commands, messages_read, self.first_stamp_ns,
                            self.last_stamp_ns, interrupted, source=self.source, lost=self.lost,
                            stamp_problems=self.stamp_problems,
                            details=tuple(sorted(self.run_extra.items())))
