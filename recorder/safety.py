"""The live loop's safety and timing bookkeeping (what :func:`recorder.live.record_run` checks
per frame, kept out of the loop itself).

- the track-lost rule: a run whose tracker has been lost for longer than
  ``SafetyParams.track_lost_s`` (after a first fix) ends with ``stopped_by=track_lost``;
- the camera's measured rate (frame arrival intervals) and the frame-to-command latency
  (frame handed to the loop -> the wheel command returned from the sink, i.e. its bytes are
  with the serial driver), written into ``sanav.recorder`` at the end of a wall-clock run;
- the wheel-command message of the log replaced by what went on the wire.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from sanav_replay.config import SafetyParams
from sanav_replay.log import messages as m
from sanav_replay.log import topics as t

TRACK_LOST = "lost"
"""TrackStep.status of a frame without an accepted measurement."""


class RunMonitor:
    """Per-frame checks and timings of one live run."""

    def __init__(self, safety: SafetyParams | None, *, measure: bool,
                 clock_ns: Callable[[], int] = time.perf_counter_ns) -> None:
        self.safety = safety
        self.measure = measure
        self._clock = clock_ns
        self._arrivals: list[int] = []
        self._latencies: list[int] = []
        self._arrived = 0
        self._had_fix = False
        self._lost_since: int | None = None
        self._watchdog_stops = 0

    def frame_arrived(self) -> None:
        self._arrived = self._clock()
        if self.measure:
            self._arrivals.append(self._arrived)

    def command_sent(self) -> None:
        if self.measure:
            self._latencies.append(self._clock() - self._arrived)

    def check_track(self, status: str, stamp_ns: int) -> str | None:
        """'track_lost' when the track has been lost too long (only with safety parameters)."""
        if self.safety is None:
            return None
        if status != TRACK_LOST:
            self._had_fix = True
            self._lost_since = None
            return None
        if not self._had_fix:
            return None
        if self._lost_since is None:
            self._lost_since = stamp_ns
        if stamp_ns - self._lost_since > self.safety.track_lost_s * 1e9:
            return "track_lost"
        return None

    def sink_events(self, sink: object, stamp_ns: int) -> list[tuple[str, object]]:
        """An event when the sink's host watchdog stopped the wheels since the previous frame."""
        stops = int(getattr(sink, "watchdog_stops", 0))
        if stops <= self._watchdog_stops:
            return []
        self._watchdog_stops = stops
        return [(t.EVENTS, m.EventMsg(stamp_ns, t.EVENT_WHEELS_WATCHDOG,
                                      f"no wheel command in time: wheels stopped ({stops} so far)", m.LOG_WARN))]

    def metadata(self) -> dict[str, str]:
        """Camera rate and command latency (ms) for ``sanav.recorder``; empty on a simulated clock."""
        if not self.measure or len(self._arrivals) < 2:
            return {}
        watchdog = {"wheels_watchdog_stops": str(self._watchdog_stops)} if self._watchdog_stops else {}
        arrivals = np.asarray(self._arrivals, dtype=np.float64)
        intervals_ms = np.diff(arrivals) / 1e6
        span_s = (arrivals[-1] - arrivals[0]) / 1e9
        out = {
            "camera_fps_measured": f"{(len(arrivals) - 1) / span_s:.2f}" if span_s > 0 else "0",
            "frame_interval_ms.p50": f"{np.percentile(intervals_ms, 50):.2f}",
            "frame_interval_ms.p99": f"{np.percentile(intervals_ms, 99):.2f}",
            "frame_interval_ms.max": f"{intervals_ms.max():.2f}",
        }
        if self._latencies:
            lat_ms = np.asarray(self._latencies, dtype=np.float64) / 1e6
            out.update({
                "command_latency_ms.p50": f"{np.percentile(lat_ms, 50):.3f}",
                "command_latency_ms.p99": f"{np.percentile(lat_ms, 99):.3f}",
                "command_latency_ms.max": f"{lat_ms.max():.3f}",
            })
        return {**out, **watchdog}


def with_wire_units(messages: list[tuple[str, object]], wire: tuple[int, int, bool],
                    stamp_ns: int) -> list[tuple[str, object]]:
    """The step's messages with ``/wheels/dynamixel`` holding the values that were sent."""
    left, right, saturated = wire
    msg = m.DynamixelMsg(stamp_ns, left, right, saturated)
    return [(topic, msg if topic == t.WHEELS_DYNAMIXEL else old) for topic, old in messages]


def safe_call(fn: Callable[[], object]) -> str | None:
    """Run a shutdown step; its error as one line instead of an exception (so the log still closes)."""
    try:
        fn()
    except Exception as err:  # noqa: BLE001 - every shutdown step must run whatever the others did
        return str(err) or type(err).__name__
    return None
