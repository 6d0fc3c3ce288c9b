"""All Rerun code of the project: turns pipeline data into an ``.rrd`` recording.

Entity paths are the contract with the viewer::

    camera/image                        the frame as recorded (JPEG kept as is)
    {side}/camera/threshold|eroded|clusters   obstacle-detection layers (frames where sensed)
    {side}/camera/obstacles             obstacle boxes, pixels
    {side}/camera/detection             Viola-Jones robot box
    {side}/camera/klt_points            KLT feature points
    world/map                           map boundary
    world/ground_truth                  simulator pose, when the log has it
    {side}/world/grid | blocked_gaps    occupied cells and closed gaps
    {side}/world/obstacles              obstacle rectangles, floor metres
    {side}/world/plan/astar | shape_aware | smoothed
    {side}/world/track/klt | kf | kf_covariance | pose_estimate
    {side}/plots/wheels/left_rad_s | right_rad_s, {side}/plots/velocity_m_per_frame,
    {side}/plots/error_pct/klt | kf     cross-track error vs the smoothed plan (eq. 5.14 scale)
    {side}/events                       re-plans, no path, lost tracks

``side`` is ``recorded`` or ``replayed``. Timelines: ``frame`` (sequence) and ``log_time``.
A live run (``--view`` on record/simulate) streams the ``recorded`` side in full (what the
live pipeline computed, as it is recorded); a replay streams exactly what its ``.rrd`` holds.
The world views draw the floor frame with y flipped (Rerun's 2D y axis points down), so
the top-down map has the same orientation as the camera image.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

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
    recorded_world = ["recorded/world/**"] if live else ["recorded/world/plan/**", "recorded/world/track/**"]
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
                 live: bool = False, application_id: str = "sanav-replay", recording_name: str = "") -> None:
        if (path is not None) + (url is not None) + spawn != 1:
            raise ValueError("RerunSink needs exactly one of path, url or spawn")
        self.path = Path(path) if path is not None else None
        self.rec = rr.RecordingStream(application_id, recording_id=recording_name or None)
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

    def flush(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for everything logged so far to reach the file or viewer;
        False when it did not (a stalled or vanished viewer)."""
        try:
            self.rec.flush(timeout_sec=timeout_s)
        except RuntimeError:
            return False
        return True

    # -- time ------------------------------------------------------------------------------
    FLUSH_EVERY_FRAMES = 256
    """Frames between blocking flushes to the ``.rrd`` file: the SDK otherwise queues data faster
    than its writer thread drains it (images), and memory grows with the replay's length. Not
    for a stream to a viewer: a stalled viewer must not stall the run."""

    def set_frame(self, frame_index: int, log_time_ns: int) -> None:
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
        self.rec.log("world/ground_truth", rr.Points2D(floor_view(np.array(pose.xy_m)), radii=0.015,
                                                       colors=[_COLORS["truth"]]))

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
            self.rec.log(f"{side}/camera/detection", rr.Boxes2D(mins=[[x, y]], sizes=[[w, h]],
                                                                colors=[_COLORS["detection"]]))
        else:
            self.rec.log(f"{side}/camera/detection", rr.Clear(recursive=False))
        self.rec.log(f"{side}/camera/klt_points", rr.Points2D(np.asarray(klt_points_px).reshape(-1, 2),
                                                              radii=1.5, colors=[_COLORS["klt"]]))
        if klt_xy_m is not None and np.all(np.isfinite(klt_xy_m)):
            self.rec.log(f"{side}/world/track/klt", rr.Points2D(floor_view(klt_xy_m), radii=0.008,
                                                                colors=[_COLORS["klt"]]))
        self.log_kf_point(side, kf_xy_m)
        self.rec.log(f"{side}/world/track/kf_covariance", _ellipse(kf_xy_m, kf_cov_xy))
        if estimate is not None:
            tip = np.array(estimate.xy_m) + 0.15 * np.array([np.cos(estimate.theta_rad), np.sin(estimate.theta_rad)])
            self.rec.log(f"{side}/world/track/pose_estimate", rr.Arrows2D(
                origins=floor_view(np.array(estimate.xy_m)), vectors=floor_view(tip - np.array(estimate.xy_m)),
                colors=[_COLORS["estimate"]]))

    def log_kf_point(self, side: str, kf_xy_m: np.ndarray) -> None:
        """One Kalman track point (for the side whose full tracking output is not at hand)."""
        self.rec.log(f"{side}/world/track/kf", rr.Points2D(floor_view(kf_xy_m), radii=0.01, colors=[_COLORS["kf"]]))

    def log_wheels(self, side: str, left_rad_s: float, right_rad_s: float) -> None:
        self.rec.log(f"{side}/plots/wheels/left_rad_s", rr.Scalars(float(left_rad_s)))
        self.rec.log(f"{side}/plots/wheels/right_rad_s", rr.Scalars(float(right_rad_s)))

    def log_scalar(self, side: str, name: str, value: float) -> None:
        if np.isfinite(value):
            self.rec.log(f"{side}/plots/{name}", rr.Scalars(float(value)))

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
            if plan is not None:
                self.log_grid(side, plan.grid.occupied, plan.blocked_gaps, plan.grid.cell_size_m)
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
        if timeout_s is not None and not self.flush(timeout_s):
            return False
        self.rec.flush()
        self.rec.disconnect()
        return True


def _rectangles(obstacles: Sequence[Obstacle], color: tuple[int, int, int], radius: float) -> rr.LineStrips2D:
    strips = [floor_view(np.vstack([o.corners_m(), o.corners_m()[:1]])) for o in obstacles]
    return rr.LineStrips2D(strips, colors=[color], radii=radius, labels=[str(o.id) for o in obstacles])


def _ellipse(xy_m: np.ndarray, cov_xy: np.ndarray, n_sigma: float = 2.0) -> rr.Ellipses2D:
    """The n-sigma ellipse of a 2x2 covariance as an axis-aligned ellipse approximation.

    Rerun's Ellipses2D is axis-aligned in the entity's frame; the covariance's off-diagonal
    term is folded in by using the eigen-extent along x and y (a conservative envelope).
    """
    cov = np.asarray(cov_xy, dtype=float).reshape(2, 2)
    half = n_sigma * np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return rr.Ellipses2D(centers=floor_view(xy_m), half_sizes=[half], colors=[(*_COLORS["kf"], 160)], line_radii=0.003)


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
