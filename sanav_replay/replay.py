"""The replay engine: re-execute a log offline through the same pipeline and compare.

``replay_log`` reads frames, calibration, task and parameters from a log, drives
:class:`~sanav_replay.pipeline.Pipeline` frame by frame (with the recorded parameters or
overrides), compares what it computed with what was recorded, and optionally writes
both side by side to a Rerun ``.rrd``. Replay never re-implements a stage.
"""

from __future__ import annotations

import heapq
import math
import time
from array import array
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from sanav_replay import clearance as clr
from sanav_replay import metrics
from sanav_replay.calibration import Calibration
from sanav_replay.compare import (
    ObstacleComparison,
    PathComparison,
    SeriesComparison,
    compare_obstacles,
    compare_paths,
    compare_series,
)
from sanav_replay.config import PipelineConfig, parameter_value
from sanav_replay.errors import MissingTopicError, UndecodableFrame, UsageError
from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.log.convert import messages_from_step
from sanav_replay.log.reader import LogReader
from sanav_replay.metrics import distance_to_polyline_m
from sanav_replay.pipeline import Pipeline, StepResult, Task
from sanav_replay.vision.jpeg import CompressedGray
from sanav_replay.world import Obstacle, Pose2D

PLAN_KINDS = ("astar", "shape_aware", "smoothed")
_PLAN_TOPICS = {"astar": t.PLAN_ASTAR, "shape_aware": t.PLAN_SHAPE_AWARE, "smoothed": t.PLAN_SMOOTHED}


@dataclass
class RecordedRun:
    """The recorded streams of one log, aligned to its frames."""

    path: str
    run: dict[str, str]
    task: Task
    config: PipelineConfig
    calibration: Calibration
    frames: list[m.CompressedFrame]
    """The camera frames in capture-stamp order (empty when loaded with ``images=False``)."""
    frame_log_times_ns: list[int]
    stamps_ns: np.ndarray
    """(T,) int64 capture stamp of every frame, in frame order."""
    obstacles: tuple[Obstacle, ...] | None
    obstacles_truth: tuple[Obstacle, ...] | None
    plans: dict[str, np.ndarray]
    wheels_rad_s: np.ndarray
    """(T, 2) recorded wheel commands per frame (NaN where missing)."""
    klt_xy_m: np.ndarray
    kf_xy_m: np.ndarray
    truth: np.ndarray | None
    """(T, 3) ground truth x, y, theta per frame (simulator logs)."""
    klt_status: list[str]
    """Recorded tracker status per frame ('' where missing)."""
    events: list[m.EventMsg]
    complete: bool
    damage: str
    """Empty for a complete log; otherwise what is missing."""
    heading_rad: np.ndarray | None = None
    """(T,) the recorded controller heading (unicycle EKF pose estimate) per frame, when read."""
    detections_px: np.ndarray | None = None
    """(T, 4) recorded detection box x, y, w, h per frame, raw pixels (NaN: none); only when
    read for a viewer (``view``), else None."""
    klt_points_px: list[np.ndarray] | None = None
    """Per frame the recorded (n, 2) KLT feature points, raw pixels (``view`` only)."""
    grids: tuple[tuple[int, np.ndarray, np.ndarray, float], ...] = ()
    """Per recorded planning (``view`` only): (stamp ns, occupied, blocked-gap cells, cell m)."""

    @property
    def scenario(self) -> str:
        return self.run.get("scenario", Path(self.path).stem)

    def clearance(self) -> clr.ExecutedClearance | None:
        """The run's executed clearance as recorded: ground truth against the true obstacles,
        else the KF track (with :attr:`heading_rad`) against the sensed obstacles."""
        track = np.column_stack([self.kf_xy_m, self.heading_rad]) if self.heading_rad is not None else None
        return clr.run_clearance(stamps_s=(self.stamps_ns - self.stamps_ns[0]) / 1e9, map_size_m=self.task.map_size_m,
                                 robot=self.config.robot, planner=self.config.planner, truth_xyt=self.truth,
                                 truth_obstacles=self.obstacles_truth, track_xyt=track,
                                 sensed_obstacles=self.obstacles)


class _StampSeries:
    """A recorded per-frame stream kept compactly: (stamp, values) pairs in arrival order, aligned
    to frame stamps at the end (the last message with a frame's stamp wins, as a dict would)."""

    def __init__(self, width: int) -> None:
        self.width = width
        self._stamps = array("q")
        self._values = array("d")

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, stamp_ns: int, values: Sequence[float]) -> None:
        self._stamps.append(stamp_ns)
        self._values.extend(values)

    def last_index_per_stamp(self, stamps_ns: np.ndarray) -> np.ndarray:
        """Index (into the added pairs) of the last pair with each stamp, -1 where none."""
        have = np.frombuffer(self._stamps, dtype=np.int64) if len(self._stamps) else np.zeros(0, np.int64)
        out = np.full(len(stamps_ns), -1, dtype=np.int64)
        if not len(have):
            return out
        order = np.argsort(have, kind="stable")
        sorted_stamps = have[order]
        pos = np.searchsorted(sorted_stamps, stamps_ns, side="right") - 1
        ok = pos >= 0
        ok[ok] = sorted_stamps[pos[ok]] == stamps_ns[ok]
        out[ok] = order[pos[ok]]
        return out

    def aligned(self, stamps_ns: np.ndarray) -> np.ndarray:
        """(T, width) values at the given frame stamps, NaN where no message has that stamp."""
        out = np.full((len(stamps_ns), self.width), np.nan)
        idx = self.last_index_per_stamp(stamps_ns)
        if len(self._values):
            values = np.frombuffer(self._values, dtype=np.float64).reshape(-1, self.width)
            out[idx >= 0] = values[idx[idx >= 0]]
        return out


class _Recorded:
    """What a log recorded besides its frames, gathered message by message in one pass."""

    _PER_FRAME = (t.WHEELS_COMMAND, t.TRACKING_KLT, t.TRACKING_KF, t.GROUND_TRUTH_POSE)
    RECENT_TRUTH = 1024
    """Ground-truth poses kept by stamp for :meth:`truth_at` (a live viewer's per-frame pose)
    while streaming: more than the reorder window holds, so a frame's pose is still there when
    the frame is replayed."""

    _VIEW = (t.TRACKING_DETECTION, t.MAP_GRID, t.MAP_BLOCKED_GAPS)
    """Read only for a viewer (``view``): what the ``recorded`` side of an .rrd shows besides."""

    def __init__(self, *, keep_truth: bool = False, truth_limit: int | None = RECENT_TRUTH,
                 view: bool = False) -> None:
        """``keep_truth``: keep ground-truth poses by stamp for :meth:`truth_at`, the last
        ``truth_limit`` of them (None: all). ``view``: also keep the recorded detections, KLT
        points and grids (:attr:`_VIEW`) for the ``recorded`` side of a viewer."""
        self.view = view
        self.heading = _StampSeries(1)
        self.wheels = _StampSeries(2)
        self.klt = _StampSeries(2)
        self.klt_status: list[str] = []
        self.klt_points: list[np.ndarray] = []
        self.detection = _StampSeries(4)
        self.grid_msgs: dict[str, list[m.GridMsg]] = {t.MAP_GRID: [], t.MAP_BLOCKED_GAPS: []}
        self.kf = _StampSeries(2)
        self.truth = _StampSeries(3)
        self.first: dict[str, Any] = {}
        self.events: list[m.EventMsg] = []
        self._recent_truth: dict[int, Pose2D] | None = {} if keep_truth else None
        self._truth_limit = truth_limit

    def topics(self, *, heading: bool = False) -> list[str]:
        """The topics to read; ``heading``: also the controller's pose estimate (its heading); with
        ``view`` also what a viewer's recorded side shows."""
        return [t.CAMERA_IMAGE, t.OBSTACLES, t.OBSTACLES_TRUTH, *_PLAN_TOPICS.values(), *self._PER_FRAME, t.EVENTS,
                *([t.TRACKING_POSE_ESTIMATE] if heading else []), *(self._VIEW if self.view else ())]

    def add(self, topic: str, msg: Any) -> None:
        if topic == t.WHEELS_COMMAND:
            self.wheels.add(msg.stamp_ns, (msg.left_rad_s, msg.right_rad_s))
        elif topic == t.TRACKING_KLT:
            self.klt.add(msg.stamp_ns, msg.position_floor_m if msg.valid else (np.nan, np.nan))
            self.klt_status.append(msg.status)
            if self.view:
                self.klt_points.append(msg.points_px)
        elif topic == t.TRACKING_DETECTION:
            self.detection.add(msg.stamp_ns, msg.bbox_px if msg.found else (np.nan,) * 4)
        elif topic in self.grid_msgs:
            self.grid_msgs[topic].append(msg)
        elif topic == t.TRACKING_KF:
            self.kf.add(msg.stamp_ns, (msg.x_m, msg.y_m))
        elif topic == t.GROUND_TRUTH_POSE:
            self.truth.add(msg.stamp_ns, (msg.x_m, msg.y_m, msg.theta_rad))
            if self._recent_truth is not None:
                self._recent_truth[msg.stamp_ns] = Pose2D(msg.x_m, msg.y_m, msg.theta_rad)
                if self._truth_limit is not None and len(self._recent_truth) > self._truth_limit:
                    del self._recent_truth[next(iter(self._recent_truth))]
        elif topic == t.EVENTS:
            self.events.append(msg)
        elif topic == t.TRACKING_POSE_ESTIMATE:
            self.heading.add(msg.stamp_ns, (msg.theta_rad,))
        else:
            self.first.setdefault(topic, msg)

    def truth_at(self, stamp_ns: int) -> Pose2D | None:
        """The (finite) ground-truth pose recorded with this stamp, if kept (``keep_truth``)."""
        pose = self._recent_truth.get(stamp_ns) if self._recent_truth is not None else None
        ok = pose is not None and all(math.isfinite(v) for v in (pose.x_m, pose.y_m, pose.theta_rad))
        return pose if ok else None

    def status_at(self, stamps_ns: np.ndarray) -> list[str]:
        idx = self.klt.last_index_per_stamp(stamps_ns)
        return [self.klt_status[i] if i >= 0 else "" for i in idx]

    def view_streams(self, stamps_ns: np.ndarray) -> dict[str, Any]:
        """The viewer-only streams aligned to the frames (RecordedRun fields; empty unless ``view``)."""
        if not self.view:
            return {}
        idx = self.klt.last_index_per_stamp(stamps_ns)
        none = np.zeros((0, 2), np.float32)
        grids = tuple((g.stamp_ns, g.occupied, b.occupied, g.cell_size_m) for g, b in zip(
            self.grid_msgs[t.MAP_GRID], self.grid_msgs[t.MAP_BLOCKED_GAPS], strict=False))
        return {"detections_px": self.detection.aligned(stamps_ns),
                "klt_points_px": [self.klt_points[i] if i >= 0 else none for i in idx], "grids": grids}

    def plans(self) -> dict[str, np.ndarray]:
        return {kind: np.asarray(self.first[topic].xy_m) for kind, topic in _PLAN_TOPICS.items() if topic in self.first}

    def obstacles(self, topic: str) -> tuple[Obstacle, ...] | None:
        return self.first[topic].to_obstacles() if topic in self.first else None


@dataclass(frozen=True)
class _LogHead:
    """The run's metadata, parameters, calibration and task (read before any message)."""

    run: dict[str, str]
    config: PipelineConfig
    calibration: Calibration
    task: Task
    stopped_by: str = ""
    """How the recorded run ended (``sanav.recorder`` ``stopped_by``; '' when the log does not say)."""


def _read_head(reader: LogReader, path: str | Path) -> _LogHead:
    meta = reader.metadata()
    if t.METADATA_RUN not in meta or t.METADATA_TASK not in meta:
        raise MissingTopicError(f"{path} has no sanav run metadata (sanav.run / sanav.task)",
                                hint="replay needs a log recorded by sanav record or sanav simulate; "
                                     "for a ROS bag add --calib and --scenario, or sanav import it")
    config = reader.config()
    calib_bytes = reader.calibration_bytes()
    if calib_bytes is None:
        raise MissingTopicError(f"{path} has no calibration attachment",
                                hint="record with --calib or re-record the run")
    return _LogHead(dict(meta[t.METADATA_RUN]), config, Calibration.from_json(calib_bytes.decode()),
                    Task.from_metadata(meta[t.METADATA_TASK]),
                    meta.get(t.METADATA_RECORDER, {}).get("stopped_by", ""))


def _no_frames_error(path: str | Path, damage: str) -> MissingTopicError:
    return MissingTopicError(f"{path} has no camera frames ({t.CAMERA_IMAGE})" + (f"; {damage}" if damage else ""),
                             hint="replay needs the recorded frames; check the log with sanav info")


def load_log(path: str | Path, *, start_ns: int | None = None, end_ns: int | None = None,
             images: bool = True) -> RecordedRun:
    """Read everything replay needs from a log, every frame in memory (sorted by capture stamp);
    missing essentials are clear errors. ``images=False`` keeps the frames' stamps but not
    their JPEGs (statistics: memory then does not grow with the log's images). :func:`replay_log`
    streams instead."""
    with LogReader(path) as reader:
        head = _read_head(reader, path)
        frames, frame_times, stamps, rec = _read_all(reader, start_ns=start_ns, end_ns=end_ns, images=images,
                                                     heading=True)
        status = reader.status
        complete = status.intact
        damage = "" if complete else _damage_text(status)
    if not len(stamps):
        raise _no_frames_error(path, damage)
    return _recorded_run(str(path), head, rec, frames, frame_times, stamps, complete, damage)


def _read_all(reader: LogReader, *, start_ns: int | None = None, end_ns: int | None = None,
              keep_truth: bool = False, images: bool = True, heading: bool = False, view: bool = False,
              ) -> tuple[list[m.CompressedFrame], list[int], np.ndarray, _Recorded]:
    """Every frame (sorted by capture stamp, stable; none when not ``images``) with its log
    time and capture stamp, and the other streams (``heading``: the pose estimate's too)."""
    frames: list[m.CompressedFrame] = []
    frame_times: list[int] = []
    stamps = array("q")
    rec = _Recorded(keep_truth=keep_truth, truth_limit=None, view=view)
    for item in reader.messages(topics=rec.topics(heading=heading), start_ns=start_ns, end_ns=end_ns):
        if item.topic == t.CAMERA_IMAGE:
            if images:
                frames.append(item.msg)
            frame_times.append(item.log_time_ns)
            stamps.append(item.msg.stamp_ns)
        else:
            rec.add(item.topic, item.msg)
    stamp_arr = np.frombuffer(stamps, dtype=np.int64) if len(stamps) else np.zeros(0, np.int64)
    order = np.argsort(stamp_arr, kind="stable")
    ordered_frames = [frames[i] for i in order] if images else []
    return ordered_frames, [frame_times[i] for i in order], stamp_arr[order], rec


def _recorded_run(path: str, head: _LogHead, rec: _Recorded, frames: list[m.CompressedFrame],
                  frame_times: list[int], stamps: np.ndarray, complete: bool, damage: str) -> RecordedRun:
    return RecordedRun(
        path=path, run=head.run, task=head.task, config=head.config, calibration=head.calibration,
        frames=frames, frame_log_times_ns=frame_times, stamps_ns=stamps,
        obstacles=rec.obstacles(t.OBSTACLES), obstacles_truth=rec.obstacles(t.OBSTACLES_TRUTH),
        plans=rec.plans(), wheels_rad_s=rec.wheels.aligned(stamps), klt_xy_m=rec.klt.aligned(stamps),
        kf_xy_m=rec.kf.aligned(stamps), truth=rec.truth.aligned(stamps) if len(rec.truth) else None,
        klt_status=rec.status_at(stamps), events=rec.events, complete=complete, damage=damage,
        heading_rad=rec.heading.aligned(stamps)[:, 0] if len(rec.heading) else None,
        **rec.view_streams(stamps),
    )


def _damage_text(status: Any) -> str:
    parts = [] if status.complete else ["the file has no summary (a killed recording?)"]
    parts += list(status.problems)
    last = status.last_log_time_ns
    parts.append(f"{status.message_count} messages readable"
                 + (f", data ends at log time {last / 1e9:.3f} s" if last is not None else ""))
    return "; ".join(parts)


@dataclass(frozen=True)
class NodeErrors:
    """Eq. 5.14 per shape-aware path node the run reached, % of sqrt(U*V).

    The tuples hold the scored nodes ``first_node`` .. ``nodes_reached - 1`` only: nodes the run
    did not reach are not scored (and a window replay starts at the first node not passed
    before its start)."""

    klt_pct: tuple[float, ...]
    kf_pct: tuple[float, ...]
    klt_truth_rmse_m: float
    kf_truth_rmse_m: float
    nodes_total: int = 0
    first_node: int = 0

    @property
    def nodes_reached(self) -> int:
        return self.first_node + len(self.kf_pct)

    def scored_pct(self, tracker: str) -> tuple[float, ...]:
        """The errors that count ('klt' or 'kf'): without node 0, which is 0 by construction (the
        plan begins at the robot); a window replay's first node is not the start and counts."""
        values = self.klt_pct if tracker == "klt" else self.kf_pct
        return values[1:] if self.first_node == 0 else values


@dataclass(frozen=True)
class ReplayReport:
    """What one replay computed and how it compares with the recording."""

    log: str
    scenario: str
    trial: int | None
    """Trial number from the log's run metadata (None when the log does not say)."""
    frames: int
    state: str
    """Pipeline end state: done (goal reached), no_path, following, waiting."""
    no_path_reason: str
    events: tuple[str, ...]
    overrides: tuple[str, ...]
    obstacles: ObstacleComparison | None
    plans: tuple[PathComparison, ...]
    series: tuple[SeriesComparison, ...]
    node_errors: NodeErrors | None
    replayed_plans: dict[str, list[list[float]]]
    complete_log: bool
    damage: str
    timing: dict[str, float] = field(default_factory=dict)
    seeded_frames: int = 0
    """Frames before ``--from`` run through the pipeline (not compared) so that the window starts
    from the recorded obstacles, plan and tracker state; 0 with ``replan`` or without a window."""
    recorded_values: dict[str, Any] = field(default_factory=dict)
    """The log's own values of the ``--set`` parameters (what the overrides replaced)."""
    recorded_stopped_by: str = ""
    """How the recorded run ended (``sanav.recorder`` ``stopped_by``, see :mod:`sanav_replay.run_end`;
    '' when the log does not say, e.g. an imported bag)."""
    clearance: clr.ExecutedClearance | None = None
    """Executed clearance of the replayed frames (ground truth when the log has it, else the
    replayed KF track against the replayed obstacles); None when neither is known."""

    def to_dict(self, *, with_timing: bool = True) -> dict[str, Any]:
        data = asdict(replace(self, clearance=None))
        data["clearance"] = self.clearance.to_dict() if self.clearance is not None else None
        if not with_timing:
            data.pop("timing")
        return _finite(data)

    @property
    def plans_identical(self) -> bool:
        return all(p.identical for p in self.plans)


def _finite(obj: Any) -> Any:
    """JSON-safe: NaN/inf -> None."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


class _Collector:
    """Per-frame values of the replayed run, grown frame by frame (8 bytes per value)."""

    def __init__(self) -> None:
        self._wheels = array("d")
        self._klt = array("d")
        self._kf = array("d")
        self._heading = array("d")
        self.frame_index = array("q")
        """Index of each replayed frame among all the log's frames (the Rerun ``frame`` time)."""
        self.obstacles: tuple[Obstacle, ...] | None = None
        self.plans: dict[str, np.ndarray] = {}
        self.no_path_reason = ""
        self.events: list[str] = []
        self.reached_goal = False

    def __len__(self) -> int:
        return len(self.frame_index)

    @staticmethod
    def _xy(values: array) -> np.ndarray:
        return np.frombuffer(values, dtype=np.float64).reshape(-1, 2).copy() if len(values) else np.zeros((0, 2))

    @property
    def wheels(self) -> np.ndarray:
        return self._xy(self._wheels)

    @property
    def klt(self) -> np.ndarray:
        return self._xy(self._klt)

    @property
    def kf(self) -> np.ndarray:
        return self._xy(self._kf)

    @property
    def heading_rad(self) -> np.ndarray:
        """(T,) the controller's heading estimate (unicycle EKF) per replayed frame."""
        return np.frombuffer(self._heading, dtype=np.float64).copy() if len(self._heading) else np.zeros(0)

    def add(self, frame_index: int, step: StepResult) -> None:
        self.frame_index.append(frame_index)
        cmd = step.command
        self._wheels.extend((cmd.left_rad_s, cmd.right_rad_s) if cmd is not None else (0.0, 0.0))
        self._klt.extend(step.track.klt_xy_m if step.track.klt_xy_m is not None else (np.nan, np.nan))
        self._kf.extend(step.track.kf_xy_m)
        self._heading.append(step.track.pose_estimate.theta_rad)
        self.seed(step)

    def seed(self, step: StepResult) -> None:
        """What a frame before the window contributes: obstacles, plans, events (no series)."""
        if step.obstacles is not None and self.obstacles is None:
            self.obstacles = step.floor_obstacles
        if step.planning is not None and not self.plans and not self.no_path_reason:
            plan = step.planning.plan
            if plan is None:
                self.no_path_reason = step.planning.no_path_reason
            else:
                if plan.astar_xy_m is not None:
                    self.plans["astar"] = np.asarray(plan.astar_xy_m, dtype=float)
                self.plans["shape_aware"] = np.asarray(plan.shape_aware_xy_m, dtype=float)
                if step.planning.smoothed is not None:
                    self.plans["smoothed"] = np.asarray(step.planning.smoothed.xy_m, dtype=float)
        self.events.extend(f"{step.frame_index}: {e.kind}: {e.text}" for e in step.events)
        self.reached_goal |= any(e.kind == t.EVENT_GOAL_REACHED for e in step.events)


class _OutOfOrder(Exception):
    """Frames arrived further out of capture-stamp order than the streaming window holds."""


REORDER_FRAMES = 64
"""Frames held back while streaming so that frames logged slightly out of capture-stamp order
are replayed in stamp order (stable for equal stamps, like sorting the whole log)."""

StepHook = Callable[[int, StepResult], None]
"""Called with (frame index in the log, the pipeline's output) for every replayed frame."""


class _Replayer:
    """Drives the pipeline over frames in capture-stamp order as they are read; holds only
    the current frame, the reorder window and compact per-frame numbers."""

    def __init__(self, head: _LogHead, *, overrides: Sequence[str], from_s: float | None, to_s: float | None,
                 sink: Any, realtime: bool, on_frame: Callable[[int, int], None] | None,
                 on_step: StepHook | None, replan: bool, expected_frames: int | None,
                 truth_obstacles: tuple[Obstacle, ...] | None, viewers: Any = None,
                 recorded: _Recorded | None = None) -> None:
        self.head = head
        self.pipeline = Pipeline(head.config.with_overrides(overrides), head.calibration, head.task,
                                 truth_obstacles=truth_obstacles, keep_filter_history=False)
        self.from_s, self.to_s = from_s, to_s
        self.sink = sink
        self.realtime = realtime
        self.on_frame = on_frame
        self.on_step = on_step
        self.viewers = viewers if viewers is not None and viewers.foxglove is not None else None
        """Live viewers whose Foxglove server gets every replayed frame's topics (the Rerun
        stream is part of ``sink``)."""
        self.recorded = recorded
        """The recorded streams read so far (the ground-truth pose published with a frame)."""
        self.expected = expected_frames if from_s is None and to_s is None else None
        self.collector = _Collector()
        self.stamps = array("q")
        """Capture stamp of every frame of the log (replayed or not), in replay order."""
        self.log_times = array("q")
        self._window: list[tuple[int, int, m.CompressedFrame, int]] = []
        self._serial = 0
        self._last_stamp: int | None = None
        self._lo: int | None = None
        self._hi: int | None = None
        self._wall0 = 0.0
        self._first_replayed: int | None = None
        self.replan = replan
        self.seeded = 0
        """Frames before the window run through the pipeline (not compared, not logged)."""
        self.decode_s = self.step_s = self.rerun_s = self.first_frame_s = self.seed_s = 0.0

    def add(self, frame: m.CompressedFrame, log_time_ns: int) -> None:
        """A frame as read from the log (log-time order)."""
        self._serial += 1
        heapq.heappush(self._window, (frame.stamp_ns, self._serial, frame, log_time_ns))
        if len(self._window) > REORDER_FRAMES:
            self._release()

    def finish(self) -> None:
        while self._window:
            self._release()

    def _release(self) -> None:
        stamp, _, frame, log_time_ns = heapq.heappop(self._window)
        if self._last_stamp is not None and stamp < self._last_stamp:
            raise _OutOfOrder
        self._last_stamp = stamp
        self.replay(frame, log_time_ns)

    def _decode(self, i: int, frame: m.CompressedFrame) -> CompressedGray:
        """The frame, its header read (its pixels are decoded as the pipeline reads them)."""
        try:
            return CompressedGray(frame.data)
        except UndecodableFrame as err:
            raise self._named(i, frame, err) from None

    def _named(self, i: int, frame: m.CompressedFrame, err: UndecodableFrame) -> UndecodableFrame:
        at_s = (frame.stamp_ns - self.stamps[0]) / 1e9
        return UndecodableFrame(f"frame {i} (at {at_s:.3f} s): {err.what}", hint=err.hint)

    def _step(self, i: int, frame: m.CompressedFrame, gray: CompressedGray) -> StepResult:
        """The pipeline on frame ``i``; a JPEG that fails as a stage reads it is named like one
        whose header does not decode."""
        try:
            return self.pipeline.step(gray, frame.stamp_ns)
        except UndecodableFrame as err:
            raise self._named(i, frame, err) from None

    def replay(self, frame: m.CompressedFrame, log_time_ns: int) -> None:
        """One frame, in stamp order."""
        i = len(self.stamps)
        self.stamps.append(frame.stamp_ns)
        self.log_times.append(log_time_ns)
        if i == 0:
            first = frame.stamp_ns
            self._lo = first + int(self.from_s * 1e9) if self.from_s is not None else None
            self._hi = first + int(self.to_s * 1e9) if self.to_s is not None else None
        if self._lo is not None and frame.stamp_ns < self._lo:
            if not self.replan:  # seed the state at T: the frames before the window, not compared
                a = time.perf_counter()
                self.collector.seed(self._step(i, frame, self._decode(i, frame)))
                self.seeded += 1
                self.seed_s += time.perf_counter() - a
            return
        if self._hi is not None and frame.stamp_ns > self._hi:
            return
        j = len(self.collector)
        if self._first_replayed is None:
            self._first_replayed = frame.stamp_ns
            self._wall0 = time.monotonic()
        if self.realtime:
            delay = self._wall0 + (frame.stamp_ns - self._first_replayed) / 1e9 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        a = time.perf_counter()
        gray = self._decode(i, frame)
        b = time.perf_counter()
        step = self._step(i, frame, gray)
        c = time.perf_counter()
        self.collector.add(i, step)
        if self.on_step is not None:
            self.on_step(i, step)
        if self.sink is not None:
            _log_step(self.sink, i, log_time_ns, step, frame.data)
        if self.viewers is not None:
            pose = self.recorded.truth_at(frame.stamp_ns) if self.recorded is not None else None
            self.viewers.publish(log_time_ns, [(t.CAMERA_IMAGE, frame), *messages_from_step(step, pose)])
        d = time.perf_counter()
        self.decode_s += b - a
        self.step_s += c - b
        self.rerun_s += d - c
        if j == 0:
            self.first_frame_s = c - a
        if self.on_frame is not None:
            self.on_frame(j + 1, max(self.expected or 0, j + 1))


def replay_log(
    path: str | Path,
    *,
    overrides: Sequence[str] = (),
    from_s: float | None = None,
    to_s: float | None = None,
    rrd_path: str | Path | None = None,
    realtime: bool = False,
    on_frame: Callable[[int, int], None] | None = None,
    replan: bool = False,
    on_step: StepHook | None = None,
    viewers: Any = None,
    import_options: Any = None,
) -> ReplayReport:
    """Replay one log; ``from_s``/``to_s`` are seconds from the log's first frame.

    A window (``from_s``) starts from the state the run had at ``from_s``: the frames before it
    go through the pipeline first (not compared, not logged), so the obstacles, the plan, the
    follower's progress and the tracker (features, filters) are the recorded ones at T (the
    pipeline is deterministic; with ``overrides`` they are the overridden run's state at T).
    ``replan=True`` starts a fresh pipeline at ``from_s`` instead: it senses and plans from the
    pose at T, so plans and wheel commands differ from the recording by design.

    Frames stream: each is read, decoded, replayed and dropped, so memory does not grow with
    the log's length. Frames are replayed in capture-stamp order; a log whose frames were
    written out of that order by more than :data:`REORDER_FRAMES` is replayed again from the
    start with every frame in memory (same results; ``on_frame`` and ``on_step`` then see
    frame 0 again). ``on_step(i, step)`` gets every replayed frame's pipeline output.

    ``viewers`` (a :class:`~sanav_replay.live_view.LiveViewers`): stream what the ``.rrd``
    holds to Rerun and serve the replayed topics over Foxglove, as the replay runs.
    With ``import_options`` (:class:`sanav_replay.importers.ImportOptions`) ``path`` is a ROS
    bag or video, imported on the fly into a temporary log that is removed afterwards (the
    replay streams from it, so it lives until the replay is done).
    """
    t0 = time.perf_counter()
    if import_options is None:
        return _replay_streaming_or_in_memory(path, path, t0, overrides=overrides, from_s=from_s, to_s=to_s,
                                              rrd_path=rrd_path, realtime=realtime, on_frame=on_frame,
                                              on_step=on_step, replan=replan, viewers=viewers)
    from sanav_replay.importers import imported_log

    with imported_log([path], import_options) as tmp:
        return _replay_streaming_or_in_memory(tmp, path, t0, overrides=overrides, from_s=from_s, to_s=to_s,
                                              rrd_path=rrd_path, realtime=realtime, on_frame=on_frame,
                                              on_step=on_step, replan=replan, viewers=viewers)


def _replay_streaming_or_in_memory(log: str | Path, path: str | Path, t0: float, **kwargs: Any) -> ReplayReport:
    """Stream ``log`` (reported as ``path``); again with every frame in memory when its frames
    are out of order beyond the reorder window."""
    try:
        return _replay(log, path, t0, in_memory=False, **kwargs)
    except _OutOfOrder:
        return _replay(log, path, t0, in_memory=True, **kwargs)


def _open_sink(rrd_path: str | Path | None, viewers: Any, path: str | Path, head: _LogHead,
               truth_obstacles: tuple[Obstacle, ...] | None) -> Any:
    """The ``.rrd`` file sink and/or the live Rerun stream (None when neither), with the map,
    goal and true obstacles logged."""
    name = f"{head.run.get('scenario', Path(path).stem)}-{head.run.get('trial', '')}"
    sink = None
    if rrd_path is not None:
        from sanav_replay.rerun_adapter import RerunSink

        sink = RerunSink(rrd_path, recording_name=name)
    if viewers is not None:
        sink = viewers.replay_sink(name, sink)
    if sink is not None:
        sink.log_map(head.task.map_size_m, head.task.goal_xy_m)
        if truth_obstacles:
            sink.log_truth_obstacles(truth_obstacles)
    return sink


def _trial_number(text: str | None) -> int | None:
    try:
        return int(text) if text is not None else None
    except ValueError:
        return None


def _first_truth_obstacles(reader: LogReader) -> tuple[Obstacle, ...] | None:
    """The scenario's true obstacles (simulator logs), needed before the first frame: the
    detected obstacles take their ids. One look-up (only the chunks holding that topic)."""
    for item in reader.messages(topics=[t.OBSTACLES_TRUTH]):
        return item.msg.to_obstacles()  # type: ignore[no-any-return]
    return None


def _replay(log: str | Path, path: str | Path, t0: float, *, overrides: Sequence[str], from_s: float | None,
            to_s: float | None, rrd_path: str | Path | None, realtime: bool,
            on_frame: Callable[[int, int], None] | None, on_step: StepHook | None, replan: bool,
            viewers: Any, in_memory: bool) -> ReplayReport:
    """Replay the log file ``log``; ``path`` is what the report and the messages call it (the
    bag a temporary log was imported from)."""
    publish = viewers is not None and viewers.foxglove is not None
    with LogReader(log) as reader:
        head = _read_head(reader, path)
        truth_obstacles = _first_truth_obstacles(reader)
        # the pipeline (and so the cascade) before the .rrd is created: a bad input leaves no file
        replayer = _Replayer(head, overrides=overrides, from_s=from_s, to_s=to_s, sink=None, realtime=realtime,
                             on_frame=on_frame, on_step=on_step, replan=replan,
                             expected_frames=reader.counts().get(t.CAMERA_IMAGE),
                             truth_obstacles=truth_obstacles, viewers=viewers)
        sink = replayer.sink = _open_sink(rrd_path, viewers, path, head, truth_obstacles)
        rec = replayer.recorded = _Recorded(keep_truth=publish, view=sink is not None)
        with _closed_on_error(sink):
            if in_memory:
                frames, frame_times, _, replayer.recorded = _read_all(reader, keep_truth=publish, view=rec.view)
                rec = replayer.recorded
                for frame, log_time in zip(frames, frame_times, strict=True):
                    replayer.replay(frame, log_time)
                del frames
            else:
                for item in reader.messages(topics=rec.topics()):
                    if item.topic == t.CAMERA_IMAGE:
                        replayer.add(item.msg, item.log_time_ns)
                    else:
                        rec.add(item.topic, item.msg)
                replayer.finish()
            status = reader.status
    with _closed_on_error(sink):
        return _finish(replayer, sink, rec=rec, head=head, path=path, status=status, t0=t0,
                       overrides=overrides, from_s=from_s, to_s=to_s)


@contextmanager
def _closed_on_error(sink: Any) -> Iterator[None]:
    """Close the Rerun sink (the .rrd file gets its end) when the block raises, then re-raise."""
    try:
        yield
    except BaseException:
        if sink is not None:
            sink.close()
        raise


def _finish(replayer: _Replayer, sink: Any, *, rec: _Recorded, head: _LogHead, path: str | Path,
            status: Any, t0: float, overrides: Sequence[str], from_s: float | None,
            to_s: float | None) -> ReplayReport:
    """After the frames: the recorded side and the whole-run series into the sink, the comparisons."""
    complete = status.intact
    damage = "" if complete else _damage_text(status)
    recorded = _recorded_run(str(path), head, rec, [], list(replayer.log_times),
                             np.frombuffer(replayer.stamps, dtype=np.int64), complete, damage)
    n_all = len(replayer.stamps)
    if n_all == 0:
        raise _no_frames_error(path, damage)
    collector = replayer.collector
    first_stamp = replayer.stamps[0]
    if not len(collector):
        window = " ".join(f"{flag} {t:g} s" for flag, t in (("--from", from_s), ("--to", to_s)) if t is not None)
        raise UsageError(f"no frames of {path} fall in {window}",
                         hint=f"the log spans 0..{(max(replayer.stamps) - first_stamp) / 1e9:.2f} s")
    t_loop = time.perf_counter()
    idx = np.frombuffer(collector.frame_index, dtype=np.int64)
    replayed_kf = collector.kf
    rerun_s = replayer.rerun_s
    config = replayer.pipeline.config
    stamps_all = np.frombuffer(replayer.stamps, dtype=np.int64)
    clearance = clr.run_clearance(
        stamps_s=(stamps_all[idx] - stamps_all[0]) / 1e9, map_size_m=head.task.map_size_m,
        robot=config.robot, planner=config.planner,
        truth_xyt=recorded.truth[idx] if recorded.truth is not None else None,
        truth_obstacles=recorded.obstacles_truth,
        track_xyt=np.column_stack([replayed_kf, collector.heading_rad]), sensed_obstacles=collector.obstacles)
    if sink is not None:
        from sanav_replay.rerun_adapter import RECORDED, REPLAYED

        a = time.perf_counter()
        _log_recorded(sink, recorded, np.frombuffer(replayer.stamps, dtype=np.int64), idx)
        _log_series(sink, recorded, REPLAYED, idx, replayed_kf, collector.plans.get("smoothed"))
        _log_series(sink, recorded, RECORDED, idx, recorded.kf_xy_m[idx], recorded.plans.get("smoothed"))
        if clearance is not None:
            sink.log_clearance_series(REPLAYED, idx, np.asarray(recorded.frame_log_times_ns, dtype=np.int64)[idx],
                                      clearance.per_frame_m, clearance.required_m)
        sink.close()
        rerun_s += time.perf_counter() - a
    t_end = time.perf_counter()

    replayed_klt = collector.klt
    obstacles_cmp = (compare_obstacles(recorded.obstacles, collector.obstacles)
                     if recorded.obstacles is not None and collector.obstacles is not None else
                     ObstacleComparison(None, len(collector.obstacles), 0, float("nan"), float("nan"))
                     if collector.obstacles is not None else None)  # nothing recorded: the replayed count stays
    plans = tuple(compare_paths(kind, recorded.plans.get(kind), collector.plans.get(kind)) for kind in PLAN_KINDS)
    series = (
        compare_series("wheel_commands", recorded.wheels_rad_s[idx], collector.wheels, unit="rad/s"),
        compare_series("klt_track", recorded.klt_xy_m[idx], replayed_klt, unit="m"),
        compare_series("kf_track", recorded.kf_xy_m[idx], replayed_kf, unit="m"),
    )
    node_errors = None
    nodes = collector.plans.get("shape_aware")
    if nodes is not None and len(nodes):
        truth = recorded.truth[idx, :2] if recorded.truth is not None else None
        # a window scores the nodes it passes: those reached by its end but not before it
        k0 = int(idx[0])
        before = recorded.truth[:k0, :2] if recorded.truth is not None else recorded.kf_xy_m[:k0]
        first = metrics.nodes_reached(nodes, before, reached_goal=False) if k0 > 0 else 0
        node_errors = _node_errors(nodes, replayed_klt, replayed_kf, truth, head.task.map_size_m,
                                   reached_goal=collector.reached_goal, first_node=first)
    n = len(collector)
    decode_s, step_s = replayer.decode_s, replayer.step_s
    timing = {
        "load_s": max(0.0, (t_loop - t0) - decode_s - step_s - replayer.seed_s - replayer.rerun_s),
        "seed_s": replayer.seed_s,
        "decode_s": decode_s,
        "pipeline_s": step_s,
        "rerun_s": rerun_s,
        "first_frame_s": replayer.first_frame_s,
        "total_s": t_end - t0,
        "frames_per_s": n / (decode_s + step_s) if decode_s + step_s > 0 else float("nan"),
    }
    return ReplayReport(
        log=str(path), scenario=recorded.scenario, trial=_trial_number(head.run.get("trial")), frames=n,
        state=replayer.pipeline.state, no_path_reason=collector.no_path_reason, events=tuple(collector.events),
        overrides=tuple(overrides), obstacles=obstacles_cmp, plans=plans, series=series, node_errors=node_errors,
        replayed_plans={k: v.round(9).tolist() for k, v in collector.plans.items() if k != "smoothed"},
        complete_log=complete, damage=damage, timing=timing, seeded_frames=replayer.seeded,
        recorded_values={name: parameter_value(head.config, name)
                         for name in (a.partition("=")[0].strip() for a in overrides)},
        recorded_stopped_by=head.stopped_by, clearance=clearance,
    )


def _node_errors(nodes: np.ndarray, klt: np.ndarray, kf: np.ndarray, truth: np.ndarray | None,
                 map_size_m: tuple[float, float], *, reached_goal: bool, first_node: int = 0) -> NodeErrors:
    """Errors at the nodes ``first_node`` .. the last the run got as far as (nodes not reached
    are never scored; a window starts at the first node it has not passed before T)."""
    k = metrics.nodes_reached(nodes, truth if truth is not None else kf, reached_goal=reached_goal)
    k = max(k, first_node)
    klt_pct = metrics.node_errors_pct(nodes[first_node:k], klt, map_size_m)
    kf_pct = metrics.node_errors_pct(nodes[first_node:k], kf, map_size_m)
    klt_rmse = kf_rmse = float("nan")
    if truth is not None:
        klt_rmse = metrics.rmse_m(klt, truth)
        kf_rmse = metrics.rmse_m(kf, truth)
    return NodeErrors(tuple(float(v) for v in klt_pct), tuple(float(v) for v in kf_pct), klt_rmse, kf_rmse,
                      nodes_total=len(nodes), first_node=first_node)


def _log_recorded(sink: Any, run: RecordedRun, stamps_ns: np.ndarray, replayed: np.ndarray) -> None:
    """The recording's side, after the frames: recorded obstacles, plans, grids and the closed
    gaps of the recorded obstacles (a run without a path: the grid too), the recorded per-frame
    streams of every frame (each one column-wise send: one chunk, not one per flush) and the
    recorded events of the replayed frames (the true obstacles went with the map, before the
    frames)."""
    from sanav_replay.planning.shape_aware import closed_gaps_view
    from sanav_replay.rerun_adapter import RECORDED as side
    times = run.frame_log_times_ns
    sink.set_frame(0, times[0])
    if run.obstacles is not None:
        sink.log_obstacles(side, run.obstacles)
        why = closed_gaps_view(run.obstacles, run.task.map_size_m, run.config.robot, run.config.planner)
        sink.log_closed_gaps(side, why.bridges)
        if not run.grids:  # no plan was recorded: the grid shows why
            sink.log_grid(side, why.grid.occupied, why.blocked_gaps, why.grid.cell_size_m)
    for kind, xy in run.plans.items():
        sink.log_path(side, kind, xy)
    frame_of = {int(s): i for i, s in enumerate(stamps_ns)}
    for stamp, occupied, blocked, cell in run.grids:
        i = frame_of.get(int(stamp), 0)
        sink.set_frame(i, times[i])
        sink.log_grid(side, occupied, blocked, cell)
    frames = np.arange(len(times))
    times_ns = np.asarray(times, dtype=np.int64)
    ok = np.all(np.isfinite(run.klt_xy_m), axis=1)
    sink.log_klt_series(side, frames[ok], times_ns[ok], run.klt_xy_m[ok])
    if run.detections_px is not None:
        sink.log_detection_series(side, frames, times_ns, run.detections_px)
    if run.klt_points_px is not None:
        sink.log_klt_points_series(side, frames, times_ns, run.klt_points_px)
    ok = np.all(np.isfinite(run.wheels_rad_s), axis=1)
    sink.log_wheels_series(side, frames[ok], times_ns[ok], run.wheels_rad_s[ok])
    ok = np.all(np.isfinite(run.kf_xy_m), axis=1)
    sink.log_kf_series(side, frames[ok], times_ns[ok], run.kf_xy_m[ok])
    if run.truth is not None:
        ok = np.all(np.isfinite(run.truth), axis=1)
        sink.log_truth_series(frames[ok], times_ns[ok], run.truth[ok, :2])
    replayed_stamps = stamps_ns[replayed]
    for event in run.events:
        for i in replayed[replayed_stamps == event.stamp_ns]:
            sink.set_frame(int(i), times[i])
            sink.log_event(side, event.kind, event.text, "INFO")


def _log_series(sink: Any, run: RecordedRun, side: str, frames: np.ndarray, kf_xy_m: np.ndarray,
                smoothed_xy_m: np.ndarray | None) -> None:
    """Velocity vs frames (m/frame, KF track) and cross-track error of the KF track against
    the smoothed plan, as % of sqrt(U V) (the scale of eq. 5.14)."""
    step = np.full(len(frames), np.nan)
    if len(frames) > 1:
        step[1:] = np.linalg.norm(np.diff(kf_xy_m, axis=0), axis=1)
    err = np.full(len(frames), np.nan)
    if smoothed_xy_m is not None and len(smoothed_xy_m):
        ok = np.all(np.isfinite(kf_xy_m), axis=1)
        err[ok] = 100.0 * distance_to_polyline_m(kf_xy_m[ok], smoothed_xy_m) / metrics.map_scale_m(run.task.map_size_m)
    times_ns = np.asarray(run.frame_log_times_ns, dtype=np.int64)[frames]
    sink.log_scalar_series(side, "velocity_m_per_frame", frames, times_ns, step)
    sink.log_scalar_series(side, "error_pct/kf", frames, times_ns, err)


def _log_step(sink: Any, i: int, log_time_ns: int, step: StepResult, jpeg: bytes) -> None:
    from sanav_replay.rerun_adapter import REPLAYED

    sink.set_frame(i, log_time_ns)
    sink.log_image(jpeg)
    sink.log_step(REPLAYED, step)
