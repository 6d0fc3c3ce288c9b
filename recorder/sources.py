"""Frame sources behind one small interface: a camera, a video file, the simulator.

A source yields :class:`CapturedFrame` (BGR pixels and the capture stamp). A source that
is also a :class:`WheelSink` receives the wheel commands the pipeline sends (the
simulator moves its robot with them; a real robot's motor driver implements the same
two methods).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from sanav_replay.config import RobotParams, SafetyParams
from sanav_replay.errors import BadInputError, UsageError
from sanav_replay.sim.camera import OverheadCamera
from sanav_replay.sim.robot import SimulatedRobot
from sanav_replay.world import Pose2D, Scenario

SIM_EPOCH_NS = 1_767_225_600_000_000_000
"""Start of the simulated clock: 2026-01-01T00:00:00Z, so batch runs are bit-for-bit repeatable."""


@dataclass(frozen=True)
class CapturedFrame:
    """One frame as a source delivers it."""

    index: int
    stamp_ns: int
    """Capture time, ns since the Unix epoch (or the simulated clock's epoch)."""
    image_bgr: np.ndarray
    truth: Pose2D | None = None
    """Ground-truth robot pose at capture (simulator only)."""


class FrameSource(Protocol):
    """Anything that yields frames; ``close()`` releases the device."""

    name: str
    clock: str
    """'wall' (stamps from the wall clock) or 'simulated'."""

    def frames(self) -> Iterator[CapturedFrame]: ...

    def close(self) -> None: ...


@runtime_checkable
class WheelSink(Protocol):
    """Receives wheel commands (rad/s, counter-clockwise positive) for the coming interval."""

    def send_wheel_rates(self, left_rad_s: float, right_rad_s: float) -> None: ...

    def stop(self) -> None: ...


@runtime_checkable
class WireSink(WheelSink, Protocol):
    """A sink on a real bus: it says what its last command put on the wire."""

    def wire_units(self) -> tuple[int, int, bool]:
        """(left, right, saturated): Dynamixel speed values as sent (magnitude 0..1023, +1024 clockwise)."""
        ...


class NullWheelSink:
    """A sink for sources that drive nothing (a camera watching a robot driven elsewhere)."""

    def send_wheel_rates(self, left_rad_s: float, right_rad_s: float) -> None:
        return None

    def stop(self) -> None:
        return None


def quiet_opencv() -> None:
    """Keep OpenCV's and FFmpeg's own warnings (stream timeouts, decoder chatter) off the terminal;
    the source reports what matters in one line."""
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET, read when FFmpeg starts
    os.environ.setdefault("OPENCV_LOG_LEVEL", "SILENT")
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)


class CameraSource:
    """A live camera through ``cv2.VideoCapture``: a device index (V4L2) or a network URL
    (``http://`` MJPEG, ``rtsp://``; FFmpeg backend); wall-clock stamps at read.

    A stream that delivers no frame for ``stall_s`` (FFmpeg read timeout) or drops is lost:
    :meth:`frames` ends and :attr:`lost` is set (the run ends with ``stopped_by=camera_lost``),
    after ``reconnects`` attempts to reopen it.
    """

    clock = "wall"

    def __init__(self, device: int | str, *, width_px: int = 640, height_px: int = 480,
                 stall_s: float = 2.0, reconnects: int = 0) -> None:
        quiet_opencv()
        self.name = f"camera:{device}"
        self.device = device
        self.stall_s = stall_s
        self.reconnects = reconnects
        self.lost = False
        self.reconnected = 0
        self._size = (width_px, height_px)
        self._cap = self._open()
        if not self._cap.isOpened():
            raise BadInputError(f"camera {device!r} cannot be opened", hint="check the device index or URL")

    def _open(self) -> cv2.VideoCapture:
        if isinstance(self.device, int):
            cap = cv2.VideoCapture(self.device)
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self._size[0])
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self._size[1])
            return cap
        ms = int(max(self.stall_s, 0.05) * 1000)
        return cv2.VideoCapture(self.device, cv2.CAP_FFMPEG,
                                [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, max(ms, 2000), cv2.CAP_PROP_READ_TIMEOUT_MSEC, ms])

    def frames(self) -> Iterator[CapturedFrame]:
        index = 0
        while True:
            ok, image = self._cap.read()
            stamp = time.time_ns()
            if not ok or image is None:
                if self.reconnected < self.reconnects:
                    self.reconnected += 1
                    self._cap.release()
                    self._cap = self._open()
                    if self._cap.isOpened():
                        continue
                self.lost = True
                return
            yield CapturedFrame(index, stamp, image)
            index += 1

    def close(self) -> None:
        self._cap.release()


class VideoFileSource:
    """A recorded video file; stamps from the file's own timestamps after ``start_ns``."""

    clock = "wall"

    def __init__(self, path: str, *, start_ns: int | None = None) -> None:
        self.name = f"video:{path}"
        self._cap = cv2.VideoCapture(path)
        if not self._cap.isOpened():
            raise BadInputError(f"video file {path} cannot be opened", hint="check the path and the codec")
        self._start_ns = time.time_ns() if start_ns is None else start_ns

    def frames(self) -> Iterator[CapturedFrame]:
        index = 0
        while True:
            ok, image = self._cap.read()
            if not ok:
                return
            msec = self._cap.get(cv2.CAP_PROP_POS_MSEC)
            yield CapturedFrame(index, self._start_ns + int(round(msec * 1e6)), image)
            index += 1

    def close(self) -> None:
        self._cap.release()


class SimulatorSource:
    """The simulated robot under the simulated overhead camera, closed loop.

    Frames come at the camera's uneven capture times; the wheel commands received after a
    frame drive the robot until the next one. ``realtime=True`` paces frames at the wall
    clock and stamps them with it (a live run); ``realtime=False`` runs as fast as possible
    on a simulated clock starting at :data:`SIM_EPOCH_NS` (bit-for-bit repeatable).
    """

    def __init__(
        self,
        scenario: Scenario,
        robot: RobotParams,
        *,
        seed: int,
        realtime: bool = True,
        duration_s: float | None = None,
        fps: float | None = None,
    ) -> None:
        self.name = f"sim:{scenario.name}"
        self.scenario = scenario
        self.seed = seed
        self.realtime = realtime
        self.clock = "wall" if realtime else "simulated"
        self.camera = OverheadCamera(scenario, seed=seed)
        self.robot = SimulatedRobot(robot, scenario.noise, scenario.start, seed=seed + 1_000_003)
        self.duration_s = scenario.duration_s if duration_s is None else duration_s
        if not (self.duration_s > 0 and math.isfinite(self.duration_s)):
            raise UsageError(f"duration {self.duration_s} s must be positive")
        self._fps = scenario.camera.fps if fps is None else fps
        self._rates = (0.0, 0.0)
        self._stopped = False

    def _frame_times(self) -> np.ndarray:
        nominal = self.scenario.camera.fps
        n = int(math.ceil(self.duration_s * self._fps * 1.5)) + 2
        times = self.camera.frame_times_s(n) * (nominal / self._fps)
        return times[times <= self.duration_s]

    def frames(self) -> Iterator[CapturedFrame]:
        times = self._frame_times()
        wall0 = time.time_ns()
        mono0 = time.monotonic()
        previous_t = 0.0
        for index, t_s in enumerate(times):
            t = float(t_s)
            dt = t - previous_t
            if dt > 0 and not self._stopped:
                self.robot.step(self._rates[0], self._rates[1], dt)
            previous_t = t
            if self.realtime:
                delay = mono0 + t - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                stamp = wall0 + int(round(t * 1e9))
            else:
                stamp = SIM_EPOCH_NS + int(round(t * 1e9))
            pose = self.robot.pose
            yield CapturedFrame(index, stamp, self.camera.render(pose, t), truth=pose)

    def send_wheel_rates(self, left_rad_s: float, right_rad_s: float) -> None:
        self._rates = (float(left_rad_s), float(right_rad_s))

    def stop(self) -> None:
        self._rates = (0.0, 0.0)

    def close(self) -> None:
        self._stopped = True


def open_source(
    spec: str, *, robot: RobotParams, seed: int = 0, realtime: bool = True, duration_s: float | None = None,
    safety: SafetyParams | None = None,
) -> FrameSource:
    """Open ``camera:INDEX|URL``, ``video:PATH`` or ``sim:SCENARIO`` (name or .json path)."""
    kind, sep, rest = spec.partition(":")
    if not sep or not rest:
        raise UsageError(f"source {spec!r} is not KIND:VALUE", hint="use camera:0, video:PATH or sim:case1")
    if kind == "camera":
        safety = safety or SafetyParams()
        return CameraSource(int(rest) if rest.isdigit() else rest, stall_s=safety.camera_stall_s,
                            reconnects=safety.camera_reconnects)
    if kind == "video":
        return VideoFileSource(rest)
    if kind == "sim":
        from sanav_replay.world import load_scenario

        return SimulatorSource(load_scenario(rest), robot, seed=seed, realtime=realtime, duration_s=duration_s)
    raise UsageError(f"unknown source kind {kind!r}", hint="use camera:0, video:PATH or sim:case1")
