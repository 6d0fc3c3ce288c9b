"""The replay engine: re-execute a log offline through the same pipeline and compare.

``replay_log`` reads frames, calibration, task and parameters from a log, drives
:class:`~sanav_replay.pipeline.Pipeline` frame by frame (with the recorded parameters or
overrides), compares what it computed with what was recorded, and optionally writes
both side by side to a Rerun ``.rrd``. Replay never re-implements a stage.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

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
from sanav_replay.config import PipelineConfig
from sanav_replay.errors import MissingTopicError, UsageError
from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.log.convert import messages_from_step
from sanav_replay.log.reader import LogReader
from sanav_replay.metrics import distance_to_polyline_m
from sanav_replay.pipeline import Pipeline, StepResult, Task, gray_from_jpeg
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
    frame_log_times_ns: list[int]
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

    @property
    def scenario(self) -> str:
        return self.run.get("scenario", Path(self.path).stem)


def load_log(path: str | Path, *, start_ns: int | None = None, end_ns: int | None = None) -> RecordedRun:
    """Read everything replay needs from a log; missing essentials are clear errors."""
    with LogReader(path) as reader:
        meta = reader.metadata()
        if t.METADATA_RUN not in meta or "sanav.task" not in meta:
            raise MissingTopicError(f"{path} has no sanav run metadata (sanav.run / sanav.task)",
                                    hint="replay needs a log recorded by sanav record or sanav simulate; "
                                         "for a ROS bag add --calib and --scenario, or sanav import it")
        config = reader.config()
        calib_bytes = reader.calibration_bytes()
        if calib_bytes is None:
            raise MissingTopicError(f"{path} has no calibration attachment",
                                    hint="record with --calib or re-record the run")
        calibration = Calibration.from_json(calib_bytes.decode())
        task = Task.from_metadata(meta["sanav.task"])
        frames: list[m.CompressedFrame] = []
        frame_times: list[int] = []
        per_frame: dict[str, dict[int, Any]] = {k: {} for k in (t.WHEELS_COMMAND, t.TRACKING_KLT, t.TRACKING_KF,
                                                                 t.GROUND_TRUTH_POSE)}
        first: dict[str, Any] = {}
        events: list[m.EventMsg] = []
        wanted = [t.CAMERA_IMAGE, t.OBSTACLES, t.OBSTACLES_TRUTH, *(_PLAN_TOPICS.values()), *per_frame, t.EVENTS]
        for item in reader.messages(topics=wanted, start_ns=start_ns, end_ns=end_ns):
            msg = item.msg
            if item.topic == t.CAMERA_IMAGE:
                frames.append(msg)
                frame_times.append(item.log_time_ns)
            elif item.topic in per_frame:
                per_frame[item.topic][msg.stamp_ns] = msg
            elif item.topic == t.EVENTS:
                events.append(msg)
            else:
                first.setdefault(item.topic, msg)
        status = reader.status
        complete = status.intact
        damage = "" if complete else _damage_text(status)
    if not frames:
        raise MissingTopicError(f"{path} has no camera frames ({t.CAMERA_IMAGE})"
                                + (f"; {damage}" if damage else ""),
                                hint="replay needs the recorded frames; check the log with sanav info")
    order = np.argsort([f.stamp_ns for f in frames], kind="stable")
    frames = [frames[i] for i in order]
    frame_times = [frame_times[i] for i in order]
    stamps = [f.stamp_ns for f in frames]

    def series(topic: str, fn: Callable[[Any], Sequence[float]], width: int) -> np.ndarray:
        out = np.full((len(stamps), width), np.nan)
        for i, s in enumerate(stamps):
            msg = per_frame[topic].get(s)
            if msg is not None:
                out[i] = fn(msg)
        return out

    wheels = series(t.WHEELS_COMMAND, lambda w: (w.left_rad_s, w.right_rad_s), 2)
    klt = series(t.TRACKING_KLT, lambda k: k.position_floor_m if k.valid else (np.nan, np.nan), 2)
    kf = series(t.TRACKING_KF, lambda k: (k.x_m, k.y_m), 2)
    truth = series(t.GROUND_TRUTH_POSE, lambda p: (p.x_m, p.y_m, p.theta_rad), 3) if per_frame[t.GROUND_TRUTH_POSE] else None
    klt_msgs = per_frame[t.TRACKING_KLT]
    klt_status = [klt_msgs[s].status if s in klt_msgs else "" for s in stamps]
    plans = {kind: np.asarray(first[topic].xy_m) for kind, topic in _PLAN_TOPICS.items() if topic in first}
    return RecordedRun(
        path=str(path), run=dict(meta[t.METADATA_RUN]), task=task, config=config, calibration=calibration,
        frames=frames, frame_log_times_ns=frame_times,
        obstacles=first[t.OBSTACLES].to_obstacles() if t.OBSTACLES in first else None,
        obstacles_truth=first[t.OBSTACLES_TRUTH].to_obstacles() if t.OBSTACLES_TRUTH in first else None,
        plans=plans, wheels_rad_s=wheels, klt_xy_m=klt, kf_xy_m=kf, truth=truth, klt_status=klt_status, events=events,
        complete=complete, damage=damage,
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

    def to_dict(self, *, with_timing: bool = True) -> dict[str, Any]:
        data = asdict(self)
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
    """Per-frame arrays of the replayed run."""

    def __init__(self, n: int) -> None:
        self.wheels = np.full((n, 2), np.nan)
        self.klt = np.full((n, 2), np.nan)
        self.kf = np.full((n, 2), np.nan)
        self.stamps = np.zeros(n, dtype=np.int64)
        self.obstacles: tuple[Obstacle, ...] | None = None
        self.plans: dict[str, np.ndarray] = {}
        self.no_path_reason = ""
        self.events: list[str] = []
        self.reached_goal = False

    def add(self, i: int, step: StepResult) -> None:
        self.stamps[i] = step.stamp_ns
        cmd = step.command
        self.wheels[i] = (cmd.left_rad_s, cmd.right_rad_s) if cmd is not None else (0.0, 0.0)
        if step.track.klt_xy_m is not None:
            self.klt[i] = step.track.klt_xy_m
        self.kf[i] = step.track.kf_xy_m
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


def _trial_number(text: str | None) -> int | None:
    try:
        return int(text) if text is not None else None
    except ValueError:
        return None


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
    ``viewers`` (a :class:`~sanav_replay.live_view.LiveViewers`): stream what the ``.rrd``
    holds to Rerun and serve the replayed topics over Foxglove, as the replay runs.
    With ``import_options`` (:class:`sanav_replay.importers.ImportOptions`) ``path`` is a ROS
    bag or video, imported on the fly into a temporary log that is removed afterwards.
    """
    t0 = time.perf_counter()
    if import_options is None:
        run = load_log(path)
    else:
        from sanav_replay.importers import imported_log

        with imported_log([path], import_options) as tmp:
            run = load_log(tmp)
        run.path = str(path)
    base_config = run.config
    config = base_config.with_overrides(overrides)
    first_stamp = run.frames[0].stamp_ns
    lo = first_stamp + int(from_s * 1e9) if from_s is not None else None
    hi = first_stamp + int(to_s * 1e9) if to_s is not None else None
    selected = [i for i, f in enumerate(run.frames) if (lo is None or f.stamp_ns >= lo) and (hi is None or f.stamp_ns <= hi)]
    if not selected:
        window = " ".join(f"{flag} {t:g} s" for flag, t in (("--from", from_s), ("--to", to_s)) if t is not None)
        raise UsageError(f"no frames of {path} fall in {window}",
                         hint=f"the log spans 0..{(run.frames[-1].stamp_ns - first_stamp) / 1e9:.2f} s")
    t_load = time.perf_counter()
    pipeline = Pipeline(config, run.calibration, run.task, truth_obstacles=run.obstacles_truth)
    sink = None
    name = f"{run.scenario}-{run.run.get('trial', '')}"
    if rrd_path is not None:
        from sanav_replay.rerun_adapter import RerunSink

        sink = RerunSink(rrd_path, recording_name=name)
    if viewers is not None:
        sink = viewers.replay_sink(name, sink)
    publish = viewers is not None and viewers.foxglove is not None
    if sink is not None:
        from sanav_replay.rerun_adapter import REPLAYED

        sink.log_map(run.task.map_size_m, run.task.goal_xy_m)
        if run.obstacles_truth:
            sink.log_truth_obstacles(run.obstacles_truth)
        _log_recorded_static(sink, run)
    collector = _Collector(len(selected))
    seed_frames = [] if replan or lo is None else list(range(selected[0]))  # the frames before T
    for i in seed_frames:
        collector.seed(pipeline.step(gray_from_jpeg(run.frames[i].data), run.frames[i].stamp_ns))
    t_seeded = time.perf_counter()
    decode_s = 0.0
    step_s = 0.0
    rerun_s = 0.0
    first_frame_s = 0.0
    wall0 = time.monotonic()
    for j, i in enumerate(selected):
        frame = run.frames[i]
        if realtime:
            delay = wall0 + (frame.stamp_ns - run.frames[selected[0]].stamp_ns) / 1e9 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        a = time.perf_counter()
        gray = gray_from_jpeg(frame.data)
        b = time.perf_counter()
        step = pipeline.step(gray, frame.stamp_ns)
        c = time.perf_counter()
        collector.add(j, step)
        if sink is not None:
            _log_step(sink, run, i, step, REPLAYED, frame.data)
        if publish:
            pose = Pose2D(*run.truth[i]) if run.truth is not None and np.all(np.isfinite(run.truth[i])) else None
            viewers.publish(run.frame_log_times_ns[i], [(t.CAMERA_IMAGE, frame), *messages_from_step(step, pose)])
        d = time.perf_counter()
        decode_s += b - a
        step_s += c - b
        rerun_s += d - c
        if j == 0:
            first_frame_s = c - a
        if on_frame is not None:
            on_frame(j + 1, len(selected))
    if sink is not None:
        a = time.perf_counter()
        idx_frames = list(selected)
        _log_series(sink, run, REPLAYED, idx_frames, collector.kf, collector.plans.get("smoothed"))
        _log_series(sink, run, "recorded", idx_frames, run.kf_xy_m[idx_frames], run.plans.get("smoothed"))
        sink.close()
        rerun_s += time.perf_counter() - a
    t_end = time.perf_counter()

    idx = np.array(selected)
    obstacles_cmp = (compare_obstacles(run.obstacles, collector.obstacles)
                     if run.obstacles is not None and collector.obstacles is not None else None)
    plans = tuple(compare_paths(kind, run.plans.get(kind), collector.plans.get(kind)) for kind in PLAN_KINDS)
    series = (
        compare_series("wheel_commands", run.wheels_rad_s[idx], collector.wheels, unit="rad/s"),
        compare_series("klt_track", run.klt_xy_m[idx], collector.klt, unit="m"),
        compare_series("kf_track", run.kf_xy_m[idx], collector.kf, unit="m"),
    )
    node_errors = None
    nodes = collector.plans.get("shape_aware")
    if nodes is not None and len(nodes):
        truth = run.truth[idx, :2] if run.truth is not None else None
        # a window scores the nodes it passes: those reached by its end but not before it
        before = run.truth[:selected[0], :2] if run.truth is not None else run.kf_xy_m[:selected[0]]
        first = metrics.nodes_reached(nodes, before, reached_goal=False) if selected[0] > 0 else 0
        node_errors = _node_errors(nodes, collector.klt, collector.kf, truth, run.task.map_size_m,
                                   reached_goal=collector.reached_goal, first_node=first)
    n = len(selected)
    timing = {
        "load_s": t_load - t0,
        "seed_s": t_seeded - t_load,
        "decode_s": decode_s,
        "pipeline_s": step_s,
        "rerun_s": rerun_s,
        "first_frame_s": first_frame_s,
        "total_s": t_end - t0,
        "frames_per_s": n / (decode_s + step_s) if decode_s + step_s > 0 else float("nan"),
    }
    return ReplayReport(
        log=str(path), scenario=run.scenario, trial=_trial_number(run.run.get("trial")), frames=n, state=pipeline.state,
        no_path_reason=collector.no_path_reason, events=tuple(collector.events), overrides=tuple(overrides),
        obstacles=obstacles_cmp, plans=plans, series=series, node_errors=node_errors,
        replayed_plans={k: v.round(9).tolist() for k, v in collector.plans.items() if k != "smoothed"},
        complete_log=run.complete, damage=run.damage, timing=timing, seeded_frames=len(seed_frames),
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


def _log_recorded_static(sink: Any, run: RecordedRun) -> None:
    from sanav_replay.rerun_adapter import RECORDED

    sink.set_frame(0, run.frame_log_times_ns[0])
    if run.obstacles is not None:
        sink.log_obstacles(RECORDED, run.obstacles)
    for kind, xy in run.plans.items():
        sink.log_path(RECORDED, kind, xy)
    for i in range(len(run.frames)):
        sink.set_frame(i, run.frame_log_times_ns[i])
        if np.all(np.isfinite(run.wheels_rad_s[i])):
            sink.log_wheels(RECORDED, *run.wheels_rad_s[i])
        if np.all(np.isfinite(run.kf_xy_m[i])):
            sink.log_kf_point(RECORDED, run.kf_xy_m[i])
        if run.truth is not None and np.all(np.isfinite(run.truth[i])):
            sink.log_truth(Pose2D(*run.truth[i]))


def _log_series(sink: Any, run: RecordedRun, side: str, frames: list[int], kf_xy_m: np.ndarray,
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
    for j, i in enumerate(frames):
        sink.set_frame(i, run.frame_log_times_ns[i])
        sink.log_scalar(side, "velocity_m_per_frame", step[j])
        sink.log_scalar(side, "error_pct/kf", err[j])


def _log_step(sink: Any, run: RecordedRun, i: int, step: StepResult, side: str, jpeg: bytes) -> None:
    sink.set_frame(i, run.frame_log_times_ns[i])
    sink.log_image(jpeg)
    sink.log_step(side, step)
    for recorded in run.events:
        if recorded.stamp_ns == step.stamp_ns:
            sink.log_event("recorded", recorded.kind, recorded.text, "INFO")
