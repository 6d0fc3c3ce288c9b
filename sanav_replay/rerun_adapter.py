"""All Rerun code of the project: turns pipeline data into an ``.rrd`` recording.

Entity paths are the contract with the viewer::

    camera/image                        the frame as recorded (JPEG kept as is)
    {side}/camera/threshold|eroded|clusters   obstacle-detection layers (frames where sensed)
    {side}/camera/obstacles             obstacle boxes, pixels
    {side}/camera/detection             Viola-Jones robot box
    {side}/camera/klt_points            KLT feature points
    world/map                           map boundary
    world/ground_truth                  simulator pose, when the log has it
    {side}/world/grid | blocked_gaps    occupied cells and the cells closed gaps fill
    {side}/world/closed_gaps            each closed gap's bridge, labelled with its width (m);
                                        a run without a path shows these and the grid too
    {side}/world/obstacles              obstacle rectangles, floor metres
    {side}/world/plan/astar | shape_aware | smoothed
    {side}/world/track/klt | kf | kf_covariance | pose_estimate
    {side}/plots/wheels/left_rad_s | right_rad_s, {side}/plots/velocity_m_per_frame,
    {side}/plots/error_pct/klt | kf     cross-track error vs the smoothed plan (eq. 5.14 scale)
    {side}/plots/clearance/body_m | required_m   executed clearance of the swept body per frame
                                        (docs/clearance-report.md) and the margin / 2 it must keep
    {side}/events                       re-plans, no path, lost tracks

``side`` is ``recorded`` or ``replayed``; a replay's ``recorded`` side holds what the log
recorded (detections, KLT points and track, grid and blocked cells, plans, KF track, wheels;
its closed gaps are recomputed from the recorded obstacles). Timelines: ``frame`` (sequence) and ``log_time``.
A live run (``--view`` on record/simulate) streams the ``recorded`` side in full (what the
live pipeline computed, as it is recorded); a replay streams exactly what its ``.rrd`` holds.
The world views draw the floor frame with y flipped (Rerun's 2D y axis points down), so
the top-down map has the same orientation as the camera image.
"""

from __future__ import annotations

from array import array
from collections.abc import Callable, Iterable, Sequence
from datetime import timedelta
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from sanav_replay.world import Obstacle, Pose2D

if TYPE_CHECKING:
    from sanav_replay.pipeline import StepResult

RECORDED = "recorded"
REPLAYED = "replayed"

_COLORS = {
    "astar": (230, 80, 60),
    "shape_aware": (60, 200, 90),
    "smoothed": (40, 140, 255),
    "klt": (255, 200, 0),
    "kf": (200, 60, 220),
    "truth": (255, 255, 255),
    "obstacle": (250, 250, 250),
    "grid": (120, 120, 120),
    "gap": (255, 150, 0),
    "detection": (0, 255, 255),
    "estimate": (0, 200, 200),
}


def floor_view(xy_m: np.ndarray) -> np.ndarray:
    """Floor metres (y up) -> the world view's 2D coordinates (y down)."""
    xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    return np.column_stack([xy[:, 0], -xy[:, 1]])


def blueprint(*, live: bool = False) -> rrb.Blueprint:
    """The layout the file opens on: camera | top-down world, time series below.

    ``live``: a live run's stream, whose ``recorded`` side carries every layer (a replay file
    shows the replayed layers and only the recorded plans and tracks on top of them)."""
    recorded_camera = ["recorded/camera/**"] if live else ["recorded/camera/detection", "recorded/camera/klt_points"]
    recorded_world = ["recorded/world/**"] if live else ["recorded/world/plan/**", "recorded/world/track/**",
                                                         "recorded/world/grid", "recorded/world/blocked_gaps",
                                                         "recorded/world/closed_gaps"]
    history = rrb.VisibleTimeRange(
        "frame", start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
    )
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial2DView(
                    name="Camera", origin="/",
                    contents=["camera/**", "replayed/camera/**", *recorded_camera],
                ),
                rrb.Spatial2DView(
                    name="World (top-down, m)", origin="/",
                    contents=["world/**", "replayed/world/**", *recorded_world],
                    time_ranges=[history],
                ),
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(name="Wheel commands (rad/s)",
                                   contents=["replayed/plots/wheels/**", "recorded/plots/wheels/**"]),
                rrb.TimeSeriesView(name="Velocity (m/frame)",
                                   contents=["replayed/plots/velocity_m_per_frame", "recorded/plots/velocity_m_per_frame"]),
                rrb.TimeSeriesView(name="Error (% of sqrt(U*V))",
                                   contents=["replayed/plots/error_pct/**", "recorded/plots/error_pct/**"]),
                rrb.TimeSeriesView(name="Executed clearance (m)",
                                   contents=["replayed/plots/clearance/**", "recorded/plots/clearance/**"]),
                rrb.TextLogView(name="Events", contents=["replayed/events", "recorded/events"]),
            ),
            row_shares=[3, 2],
        ),
        collapse_panels=True,
    )


class RerunSink:
    """One recording, written to an ``.rrd`` file (headless) or streamed to a viewer.

    ``path``: the ``.rrd`` file. ``url``: a running viewer or ``rerun --serve-grpc``
    (``rerun+http://HOST:PORT/proxy``). ``spawn``: start a local viewer and stream to it.
    Exactly one of the three. Streaming returns at once; :meth:`flush` waits (bounded).
    """

    def __init__(self, path: str | Path | None = None, *, url: str | None = None, spawn: bool = False,
                 live: bool = False, application_id: str = "sanav-replay", recording_name: str = "",
                 column_frames: int | None = None) -> None:
        """``column_frames``: a file recording keeps its small per-frame streams (track, wheels,
        scalars) as compact columns and sends each entity's rows at once every this many frames
        (default :data:`COLUMN_FRAMES`; 0: row by row, as a stream always does)."""
        if (path is not None) + (url is not None) + spawn != 1:
            raise ValueError("RerunSink needs exactly one of path, url or spawn")
        self.path = Path(path) if path is not None else None
        self.rec = rr.RecordingStream(application_id, recording_id=recording_name or None,
                                      batcher_config=_file_batcher() if self.path is not None else None)
        # ``log_time`` is the log's clock (set_frame); the SDK would otherwise stamp each row with
        # its own wall-clock ``log_time``, overriding ours
        self.rec.set_log_time_enabled(False)
        layout = blueprint(live=live)
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(str(self.path), default_blueprint=layout)
        elif url is not None:
            self.rec.connect_grpc(url, default_blueprint=layout)
        else:
            self.rec.spawn(default_blueprint=layout)
        if self.path is None and recording_name:
            self.rec.send_recording_name(recording_name)
        self._last_kf: dict[str, np.ndarray] = {}
        self._frames_since_flush = 0
        every = COLUMN_FRAMES if column_frames is None else column_frames
        self._columns = _Columns(every) if self.path is not None and every > 0 else None
        self._frame = 0
        self._time_ns = 0
        self._closed = False

    def flush(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for everything logged so far to reach the file or viewer;
        False when it did not (a stalled or vanished viewer)."""
        self._send_columns()
        try:
            self.rec.flush(timeout_sec=timeout_s)
        except RuntimeError:
            return False
        return True

    # -- time ------------------------------------------------------------------------------
    FLUSH_EVERY_FRAMES = 256
    """Frames between blocking flushes to the ``.rrd`` file: the SDK otherwise queues data faster
    than its writer thread drains it (images), and memory grows with the replay's length. Each
    flush ends a chunk of the images (and of the rare rows: layers, plans, events); the small
    per-frame streams go as columns (:data:`COLUMN_FRAMES`). Not for a stream to a viewer: a
    stalled viewer must not stall the run."""

    def set_frame(self, frame_index: int, log_time_ns: int) -> None:
        self._frame, self._time_ns = int(frame_index), int(log_time_ns)
        if self._columns is not None and self._columns.full():
            self._send_columns()
        self._frames_since_flush += 1
        if self._frames_since_flush >= self.FLUSH_EVERY_FRAMES:
            self._frames_since_flush = 0
            if self.path is not None:  # a file only: on a stream it would wait for a stalled viewer
                self.rec.flush()
        self.rec.set_time("frame", sequence=int(frame_index))
        self.rec.set_time("log_time", timestamp=np.datetime64(int(log_time_ns), "ns"))

    # -- static context --------------------------------------------------------------------
    def log_map(self, map_size_m: tuple[float, float], goal_xy_m: tuple[float, float]) -> None:
        u, v = map_size_m
        outline = floor_view(np.array([[0, 0], [u, 0], [u, v], [0, v], [0, 0]], dtype=float))
        self.rec.log("world/map", rr.LineStrips2D([outline], colors=[(90, 90, 90)], radii=0.01), static=True)
        self.rec.log("world/goal", rr.Points2D(floor_view(np.array(goal_xy_m)), radii=0.04,
                                               colors=[(255, 60, 60)], labels=["goal"]), static=True)

    def log_truth_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        self.rec.log("world/obstacles_truth", _rectangles(obstacles, (160, 160, 160), 0.004), static=True)

    # -- per frame -------------------------------------------------------------------------
    def log_image(self, jpeg: bytes) -> None:
        self.rec.log("camera/image", rr.EncodedImage(contents=jpeg, media_type="image/jpeg"))

    def log_truth(self, pose: Pose2D) -> None:
        self._row("world/ground_truth", "points", xy=floor_view(np.array(pose.xy_m)), radius=0.015,
                  color=_COLORS["truth"])

    def log_detection_layers(self, side: str, threshold: np.ndarray, eroded: np.ndarray, labels: np.ndarray) -> None:
        self.rec.log(f"{side}/camera/threshold", rr.Image(threshold, opacity=0.35, draw_order=1.0))
        self.rec.log(f"{side}/camera/eroded", rr.Image(eroded, opacity=0.35, draw_order=1.5))
        self.rec.log(f"{side}/camera/clusters", rr.SegmentationImage(labels.astype(np.uint16), opacity=0.5,
                                                                      draw_order=2.0))

    def log_obstacles(self, side: str, obstacles: Sequence[Obstacle], bbox_px: np.ndarray | None = None) -> None:
        self.rec.log(f"{side}/world/obstacles", _rectangles(obstacles, _COLORS["obstacle"], 0.008))
        if bbox_px is not None and len(bbox_px):
            boxes = np.asarray(bbox_px, dtype=float).reshape(-1, 4)
            self.rec.log(f"{side}/camera/obstacles", rr.Boxes2D(
                mins=boxes[:, :2], sizes=boxes[:, 2:], colors=[_COLORS["gap"]],
                labels=[str(o.id) for o in obstacles]))

    def log_grid(self, side: str, occupied: np.ndarray, blocked: np.ndarray, cell_size_m: float) -> None:
        for name, mask, color in (("grid", occupied, _COLORS["grid"]), ("blocked_gaps", blocked, _COLORS["gap"])):
            rows, cols = np.nonzero(mask)
            centres = np.column_stack([(cols + 0.5) * cell_size_m, (rows + 0.5) * cell_size_m])
            self.rec.log(f"{side}/world/{name}", rr.Boxes2D(
                centers=floor_view(centres), half_sizes=np.full((len(rows), 2), cell_size_m * 0.45),
                colors=[(*color, 90)], draw_order=0.5))

    def log_closed_gaps(self, side: str, bridges: Sequence[Any]) -> None:
        """``{side}/world/closed_gaps``: each bridge polygon (``planning.shape_aware.Bridge``, floor
        metres) labelled with its gap's width, e.g. '0.28 m (1-2)'."""
        strips = [floor_view(np.vstack([b.polygon_m, b.polygon_m[:1]])) for b in bridges]
        labels = [f"{b.gap.width_m:.2f} m ({b.gap.obstacle_a}-{b.gap.boundary or b.gap.obstacle_b})" for b in bridges]
        self.rec.log(f"{side}/world/closed_gaps", rr.LineStrips2D(
            strips, colors=[_COLORS["gap"]], radii=0.006, labels=labels, show_labels=True, draw_order=0.6))

    def log_path(self, side: str, kind: str, xy_m: np.ndarray | None) -> None:
        path = f"{side}/world/plan/{kind}"
        if xy_m is None or len(xy_m) == 0:
            self.rec.log(path, rr.Clear(recursive=False))
            return
        self.rec.log(path, rr.LineStrips2D([floor_view(xy_m)], colors=[_COLORS.get(kind, (255, 255, 255))],
                                           radii=0.012 if kind == "smoothed" else 0.008, labels=[kind]))

    def log_track(
        self,
        side: str,
        *,
        detection_box_px: Sequence[float] | None,
        klt_points_px: np.ndarray,
        klt_xy_m: np.ndarray | None,
        kf_xy_m: np.ndarray,
        kf_cov_xy: np.ndarray,
        estimate: Pose2D | None = None,
    ) -> None:
        if detection_box_px is not None:
            x, y, w, h = (float(v) for v in detection_box_px)
            self._row(f"{side}/camera/detection", "boxes", mins=(x, y), sizes=(w, h), color=_COLORS["detection"])
        else:
            self._row(f"{side}/camera/detection", "clear")
        self._row(f"{side}/camera/klt_points", "points", xy=np.asarray(klt_points_px, dtype=np.float64).reshape(-1, 2),
                  radius=1.5, color=_COLORS["klt"])
        if klt_xy_m is not None and np.all(np.isfinite(klt_xy_m)):
            self._row(f"{side}/world/track/klt", "points", xy=floor_view(klt_xy_m), radius=0.008, color=_COLORS["klt"])
        self.log_kf_point(side, kf_xy_m)
        centre, half = _ellipse(kf_xy_m, kf_cov_xy)
        self._row(f"{side}/world/track/kf_covariance", "ellipses", centre=centre, half=half,
                  color=(*_COLORS["kf"], 160), line_radius=0.003)
        if estimate is not None:
            tip = np.array(estimate.xy_m) + 0.15 * np.array([np.cos(estimate.theta_rad), np.sin(estimate.theta_rad)])
            self._row(f"{side}/world/track/pose_estimate", "arrows", origin=floor_view(np.array(estimate.xy_m)),
                      vector=floor_view(tip - np.array(estimate.xy_m)), color=_COLORS["estimate"])

    def log_kf_point(self, side: str, kf_xy_m: np.ndarray) -> None:
        """One Kalman track point (for the side whose full tracking output is not at hand)."""
        self._row(f"{side}/world/track/kf", "points", xy=floor_view(kf_xy_m), radius=0.01, color=_COLORS["kf"])

    def log_wheels(self, side: str, left_rad_s: float, right_rad_s: float) -> None:
        self._row(f"{side}/plots/wheels/left_rad_s", "scalar", value=float(left_rad_s))
        self._row(f"{side}/plots/wheels/right_rad_s", "scalar", value=float(right_rad_s))

    def log_scalar(self, side: str, name: str, value: float) -> None:
        if np.isfinite(value):
            self._row(f"{side}/plots/{name}", "scalar", value=float(value))

    def _row(self, entity: str, kind: str, **values: Any) -> None:
        """One row of a small per-frame stream at the current frame: into the columns of a file
        recording, else logged at once (the same components either way, see :class:`_Columns`)."""
        if self._columns is not None:
            self._columns.add(entity, kind, self._frame, self._time_ns, values)
        else:
            self.rec.log(entity, _archetype(kind, values))

    def _send_columns(self) -> None:
        if self._columns is not None:
            for entity, frames, times_ns, columns in self._columns.drain():
                self._send(entity, frames, times_ns, columns)

    # -- whole-run series, after the frames: a chunk per entity and COLUMN_FRAMES frames -----
    def log_scalar_series(self, side: str, name: str, frames: np.ndarray, log_times_ns: np.ndarray,
                          values: np.ndarray) -> None:
        """``{side}/plots/{name}``: one row per frame where ``values`` is finite (as
        :meth:`log_scalar` frame by frame). ``frames``/``log_times_ns``: each value's frame
        index and log time (ns)."""
        v = np.asarray(values, dtype=np.float64)
        ok = np.isfinite(v)
        self._send_series(f"{side}/plots/{name}", np.asarray(frames)[ok], np.asarray(log_times_ns)[ok], _scalars(v[ok]))

    def log_clearance_series(self, side: str, frames: np.ndarray, log_times_ns: np.ndarray,
                             clearance_m: np.ndarray, required_m: float) -> None:
        """``{side}/plots/clearance/body_m``: the body's clearance (m) at each of ``frames`` (where
        finite), and ``.../required_m``: the margin / 2 it must keep, over the same frames."""
        self.log_scalar_series(side, "clearance/body_m", frames, log_times_ns, clearance_m)
        self.log_scalar_series(side, "clearance/required_m", frames, log_times_ns,
                               np.where(np.isfinite(clearance_m), required_m, np.nan))

    def log_wheels_series(self, side: str, frames: np.ndarray, log_times_ns: np.ndarray,
                          wheels_rad_s: np.ndarray) -> None:
        """Wheel commands (N x 2, left/right rad/s) of ``frames``, as :meth:`log_wheels` frame by frame."""
        w = np.asarray(wheels_rad_s, dtype=np.float64).reshape(-1, 2)
        for k, name in enumerate(("left_rad_s", "right_rad_s")):
            self._send_series(f"{side}/plots/wheels/{name}", frames, log_times_ns, _scalars(w[:, k]))

    def log_kf_series(self, side: str, frames: np.ndarray, log_times_ns: np.ndarray, kf_xy_m: np.ndarray) -> None:
        """Kalman track points (N x 2, floor m) of ``frames``, as :meth:`log_kf_point` frame by frame."""
        self._send_points(f"{side}/world/track/kf", frames, log_times_ns, kf_xy_m, 0.01, _COLORS["kf"])

    def log_klt_series(self, side: str, frames: np.ndarray, log_times_ns: np.ndarray, klt_xy_m: np.ndarray) -> None:
        """KLT track points (N x 2, floor m) of ``frames``, as :meth:`log_track` draws them."""
        self._send_points(f"{side}/world/track/klt", frames, log_times_ns, klt_xy_m, 0.008, _COLORS["klt"])

    def log_detection_series(self, side: str, frames: np.ndarray, log_times_ns: np.ndarray,
                             boxes_px: np.ndarray) -> None:
        """Detection boxes (N x 4 x, y, w, h raw pixels; a NaN row: no detection, the box is
        cleared) of ``frames``, as :meth:`log_track` draws them."""
        b = np.asarray(boxes_px, dtype=np.float64).reshape(-1, 4)
        found = np.all(np.isfinite(b), axis=1)

        def columns(s: slice) -> Iterable[rr.ComponentColumn]:
            rows = b[s][found[s]].astype(np.float32)
            half = rows[:, 2:] / 2.0
            n = len(rows)
            return [*rr.Boxes2D.columns(centers=rows[:, :2] + half, half_sizes=half).partition(
                found[s].astype(np.int64)),
                *rr.Boxes2D.columns(colors=np.tile(np.array([*_COLORS["detection"], 255], np.uint8), (n, 1))
                                    ).partition(found[s].astype(np.int64))]
        self._send_series(f"{side}/camera/detection", frames, log_times_ns, columns)

    def log_klt_points_series(self, side: str, frames: np.ndarray, log_times_ns: np.ndarray,
                              points_px: Sequence[np.ndarray]) -> None:
        """KLT feature points (one (n, 2) raw-pixel array per frame) of ``frames``."""
        counts = np.array([len(p) for p in points_px], dtype=np.int64)
        flat = (np.concatenate([np.asarray(p, np.float64).reshape(-1, 2) for p in points_px])
                if len(points_px) else np.zeros((0, 2)))
        starts = np.concatenate([[0], np.cumsum(counts)])

        def columns(s: slice) -> Iterable[rr.ComponentColumn]:
            lo, hi = int(starts[s.start]), int(starts[min(s.stop, len(counts))])
            return [*rr.Points2D.columns(positions=flat[lo:hi]).partition(counts[s]),
                    *rr.Points2D.columns(radii=np.full(len(counts[s]), 1.5, np.float32),
                                         colors=np.tile(np.array([*_COLORS["klt"], 255], np.uint8),
                                                        (len(counts[s]), 1)))]
        self._send_series(f"{side}/camera/klt_points", frames, log_times_ns, columns)

    def log_truth_series(self, frames: np.ndarray, log_times_ns: np.ndarray, xy_m: np.ndarray) -> None:
        """Simulator positions (N x 2, floor m) of ``frames``, as :meth:`log_truth` frame by frame."""
        self._send_points("world/ground_truth", frames, log_times_ns, xy_m, 0.015, _COLORS["truth"])

    def _send_points(self, entity: str, frames: np.ndarray, log_times_ns: np.ndarray, xy_m: np.ndarray,
                     radius: float, color: tuple[int, int, int]) -> None:
        xy = floor_view(xy_m)

        def columns(s: slice) -> Iterable[rr.ComponentColumn]:
            n = len(xy[s])
            return rr.Points2D.columns(positions=xy[s], radii=np.full(n, radius, dtype=np.float32),
                                       colors=np.tile(np.array(color, dtype=np.uint8), (n, 1)))
        self._send_series(entity, frames, log_times_ns, columns)

    def _send_series(self, entity: str, frames: np.ndarray, log_times_ns: np.ndarray,
                     columns: Callable[[slice], Iterable[rr.ComponentColumn]]) -> None:
        """``columns(rows)`` sent COLUMN_FRAMES rows at a time (bounded transient memory)."""
        for start in range(0, len(frames), COLUMN_FRAMES):
            rows = slice(start, start + COLUMN_FRAMES)
            self._send(entity, frames[rows], log_times_ns[rows], columns(rows))

    def _send(self, entity: str, frames: np.ndarray, log_times_ns: np.ndarray,
              columns: Iterable[rr.ComponentColumn]) -> None:
        if len(frames) == 0:
            return
        indexes = [rr.TimeColumn("frame", sequence=np.asarray(frames, dtype=np.int64)),
                   rr.TimeColumn("log_time", timestamp=np.asarray(log_times_ns, dtype=np.int64).astype("datetime64[ns]"))]
        self.rec.send_columns(entity, indexes=indexes, columns=columns)

    def log_event(self, side: str, kind: str, text: str, level: str = "INFO") -> None:
        self.rec.log(f"{side}/events", rr.TextLog(f"[{kind}] {text}", level=level.upper()))

    def log_step(self, side: str, step: StepResult, *, velocity: bool = False) -> None:
        """Everything one pipeline step computed, on ``side``: detection layers and obstacles
        (frames where sensed), grid and plans (frames where planned), track, wheels, events.
        ``velocity``: also plot the KF track's step length (m/frame) from the previous step
        (a live run; a replay plots it once the run is complete)."""
        if step.obstacles is not None:
            det = step.obstacles
            self.log_detection_layers(side, det.threshold, det.eroded, det.labels)
            self.log_obstacles(side, step.floor_obstacles,
                               np.array([d.bbox_px for d in det.obstacles if d.floor is not None]).reshape(-1, 4))
        if step.planning is not None:
            plan = step.planning.plan
            why = plan if plan is not None else step.planning.closed_gaps
            if why is not None:
                self.log_grid(side, why.grid.occupied, why.blocked_gaps, why.grid.cell_size_m)
                self.log_closed_gaps(side, why.bridges)
            if plan is not None:
                self.log_path(side, "astar", plan.astar_xy_m)
                self.log_path(side, "shape_aware", plan.shape_aware_xy_m)
                self.log_path(side, "smoothed", step.planning.smoothed.xy_m if step.planning.smoothed else None)
        tr = step.track
        kf = np.asarray(tr.kf_xy_m, dtype=float)
        self.log_track(side, detection_box_px=tr.detection_bbox_px, klt_points_px=tr.klt_points_px,
                       klt_xy_m=tr.klt_xy_m, kf_xy_m=kf, kf_cov_xy=np.asarray(tr.kf_cov_xy),
                       estimate=tr.pose_estimate)
        cmd = step.command
        self.log_wheels(side, cmd.left_rad_s if cmd else 0.0, cmd.right_rad_s if cmd else 0.0)
        for e in step.events:
            self.log_event(side, e.kind, e.text, e.level)
        if velocity:
            last = self._last_kf.get(side)
            if last is not None:
                self.log_scalar(side, "velocity_m_per_frame", float(np.linalg.norm(kf - last)))
            self._last_kf[side] = kf

    def log_live_frame(self, index: int, log_time_ns: int, jpeg: bytes, step: StepResult,
                       truth: Pose2D | None) -> None:
        """One frame of a live run: the image, the simulator pose and the step, on the
        ``recorded`` side (what the run records)."""
        self.set_frame(index, log_time_ns)
        self.log_image(jpeg)
        if truth is not None:
            self.log_truth(truth)
        self.log_step(RECORDED, step, velocity=True)

    def close(self, *, timeout_s: float | None = None) -> bool:
        """Flush (waiting at most ``timeout_s``, None: until done) and disconnect; False when
        the flush did not finish (the stream is then left to the process exit)."""
        if self._closed:
            return True
        if timeout_s is not None and not self.flush(timeout_s):
            return False
        self._send_columns()
        self.rec.flush()
        self.rec.disconnect()
        self._closed = True
        return True


FILE_FLUSH_NUM_BYTES = 32 << 20
"""A file recording's batcher backstop (bytes queued before a chunk is cut regardless of
:attr:`RerunSink.FLUSH_EVERY_FRAMES`)."""


def _file_batcher() -> rr.ChunkBatcherConfig:
    """The batcher of a file recording: chunks end at the sink's periodic flush, not on the SDK's
    200 ms tick. The file sink keeps an index row per chunk until the file is closed (the .rrd
    footer: rerun's ``RrdManifestBuilder``, one entry per chunk for every (timeline, component)
    column of the recording, ~250 columns here), so the chunk count, not the data, is what grows
    in memory; at the default tick a one-hour replay cuts ~20,000 chunks."""
    return rr.ChunkBatcherConfig(flush_tick=timedelta(hours=24), flush_num_bytes=FILE_FLUSH_NUM_BYTES)


def _rectangles(obstacles: Sequence[Obstacle], color: tuple[int, int, int], radius: float) -> rr.LineStrips2D:
    strips = [floor_view(np.vstack([o.corners_m(), o.corners_m()[:1]])) for o in obstacles]
    return rr.LineStrips2D(strips, colors=[color], radii=radius, labels=[str(o.id) for o in obstacles])


def _ellipse(xy_m: np.ndarray, cov_xy: np.ndarray, n_sigma: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """(centre (1 x 2), half sizes (1 x 2)) in the world view of the n-sigma ellipse of a 2x2
    covariance, as an axis-aligned ellipse approximation.

    Rerun's Ellipses2D is axis-aligned in the entity's frame; the covariance's off-diagonal
    term is folded in by using the eigen-extent along x and y (a conservative envelope).
    """
    cov = np.asarray(cov_xy, dtype=float).reshape(2, 2)
    half = n_sigma * np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return floor_view(xy_m), half.reshape(1, 2)


COLUMN_FRAMES = 8192
"""Frames a file recording keeps its small per-frame streams as columns before sending them
(one chunk per entity then, instead of one per :attr:`RerunSink.FLUSH_EVERY_FRAMES`); about
40 bytes per row."""


def _scalars(values: np.ndarray) -> Callable[[slice], Iterable[rr.ComponentColumn]]:
    return lambda rows: rr.Scalars.columns(scalars=values[rows])


def _archetype(kind: str, v: dict[str, Any]) -> Any:
    """The row of a small per-frame stream as one archetype (logged on its own)."""
    if kind == "scalar":
        return rr.Scalars(v["value"])
    if kind == "points":
        return rr.Points2D(v["xy"], radii=v["radius"], colors=[v["color"]])
    if kind == "boxes":
        return rr.Boxes2D(mins=[v["mins"]], sizes=[v["sizes"]], colors=[v["color"]])
    if kind == "clear":
        return rr.Clear(recursive=False)
    if kind == "ellipses":
        return rr.Ellipses2D(centers=v["centre"], half_sizes=v["half"], colors=[v["color"]], line_radii=v["line_radius"])
    if kind == "arrows":
        return rr.Arrows2D(origins=v["origin"], vectors=v["vector"], colors=[v["color"]])
    raise ValueError(f"unknown row kind {kind}")


class _Columns:
    """Rows of the small per-frame streams of a file recording, per (entity, kind), as flat
    typed arrays; :meth:`drain` turns each into the column-wise send of the same components
    :func:`_archetype` logs row by row (one value of each per row; ``points`` rows hold
    ``n`` positions)."""

    _FLOATS = {"scalar": ("value",), "points": ("xy", "radius"), "boxes": ("mins", "sizes"), "clear": (),
               "ellipses": ("centre", "half", "line_radius"), "arrows": ("origin", "vector")}

    def __init__(self, every: int) -> None:
        self.every = every
        self._frames: set[int] = set()
        self._rows: dict[tuple[str, str], dict[str, array[Any]]] = {}

    def full(self) -> bool:
        return len(self._frames) >= self.every

    def add(self, entity: str, kind: str, frame: int, time_ns: int, values: dict[str, Any]) -> None:
        self._frames.add(frame)
        cols = self._rows.get((entity, kind))
        if cols is None:
            cols = self._rows[(entity, kind)] = {"frame": array("q"), "time": array("q"), "n": array("q"),
                                                 "color": array("B"),
                                                 **{name: array("d") for name in self._FLOATS[kind]}}
        cols["frame"].append(frame)
        cols["time"].append(time_ns)
        for name in self._FLOATS[kind]:
            cols[name].extend(np.ravel(values[name]).tolist())
        if kind == "points":
            cols["n"].append(int(np.size(values["xy"]) // 2))
        if "color" in values:
            color = values["color"]
            cols["color"].extend((*color, 255) if len(color) == 3 else color)

    def drain(self) -> list[tuple[str, np.ndarray, np.ndarray, list[rr.ComponentColumn]]]:
        """(entity, frames, log times ns, columns) per (entity, kind) held; empties the buffer."""
        out = []
        for (entity, kind), cols in self._rows.items():
            frames, times = np.frombuffer(cols["frame"], np.int64), np.frombuffer(cols["time"], np.int64)
            out.append((entity, frames, times, _columns(kind, cols, len(frames))))
        self._rows = {}
        self._frames = set()
        return out


def _columns(kind: str, cols: dict[str, array[Any]], n: int) -> list[rr.ComponentColumn]:
    def f(name: str, width: int = 1) -> np.ndarray:
        a = np.frombuffer(cols[name], np.float64)
        return a.reshape(-1, width) if width > 1 else a

    colors = np.frombuffer(cols["color"], np.uint8).reshape(-1, 4)
    if kind == "scalar":
        return list(rr.Scalars.columns(scalars=f("value")))
    if kind == "points":
        return [*rr.Points2D.columns(positions=f("xy", 2)).partition(np.frombuffer(cols["n"], np.int64)),
                *rr.Points2D.columns(radii=f("radius"), colors=colors)]
    if kind == "boxes":  # as rr.Boxes2D(mins=, sizes=) computes them: float32
        half = f("sizes", 2).astype(np.float32) / 2.0
        return list(rr.Boxes2D.columns(centers=f("mins", 2).astype(np.float32) + half, half_sizes=half, colors=colors))
    if kind == "clear":
        return list(rr.Clear.columns(is_recursive=[False] * n))
    if kind == "ellipses":
        return list(rr.Ellipses2D.columns(centers=f("centre", 2), half_sizes=f("half", 2), colors=colors,
                                          line_radii=f("line_radius")))
    if kind == "arrows":
        return list(rr.Arrows2D.columns(origins=f("origin", 2), vectors=f("vector", 2), colors=colors))
    raise ValueError(f"unknown row kind {kind}")


def write_stats_rrd(path: str | Path, per_node: Sequence[tuple[str, str, int, float, float | None, float | None]]) -> Path:
    """The statistics as a Rerun recording: error % per node on a ``node`` timeline.

    ``per_node`` rows: (scenario, tracker, node, mean %, CI low % or None, CI high % or None);
    entities ``stats/{scenario}/{tracker}/mean|ci_low|ci_high``.
    """
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("sanav-replay-stats")
    scenarios = sorted({row[0] for row in per_node})
    bp = rrb.Blueprint(rrb.Grid(*[
        rrb.TimeSeriesView(name=f"{s}: error % per node (KLT vs KF, mean and 95 % CI)", origin=f"stats/{s}")
        for s in scenarios
    ]), collapse_panels=True)
    rec.save(str(out), default_blueprint=bp)
    for scenario, tracker, node, mean, low, high in per_node:
        rec.set_time("node", sequence=int(node))
        base = f"stats/{scenario}/{tracker}"
        rec.log(f"{base}/mean", rr.Scalars(float(mean)))
        if low is not None and high is not None:
            rec.log(f"{base}/ci_low", rr.Scalars(float(low)))
            rec.log(f"{base}/ci_high", rr.Scalars(float(high)))
    rec.flush()
    rec.disconnect()
    return out
