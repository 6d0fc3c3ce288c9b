"""Pipeline results -> log messages: what a live run records for every frame.

The only place that knows both :class:`~sanav_replay.pipeline.StepResult` and the topics, so
the recorder and the replay comparator agree on what each stream holds.
"""

from __future__ import annotations

import numpy as np

from sanav_replay.log import messages as m
from sanav_replay.log import topics as t
from sanav_replay.pipeline import StepResult
from sanav_replay.world import Pose2D

LEVELS = {"debug": m.LOG_DEBUG, "info": m.LOG_INFO, "warn": m.LOG_WARN, "error": m.LOG_ERROR}


def path_headings_rad(xy_m: np.ndarray) -> np.ndarray:
    """Heading of each node towards the next (the last node keeps the previous heading)."""
    xy = np.asarray(xy_m, dtype=float).reshape(-1, 2)
    if len(xy) < 2:
        return np.zeros(len(xy))
    d = np.diff(xy, axis=0)
    heading = np.arctan2(d[:, 1], d[:, 0])
    return np.append(heading, heading[-1])


def path_msg(stamp_ns: int, xy_m: np.ndarray, heading_rad: np.ndarray | None = None) -> m.PathMsg:
    xy = np.asarray(xy_m, dtype=float).reshape(-1, 2)
    return m.PathMsg(stamp_ns, xy, path_headings_rad(xy) if heading_rad is None else heading_rad)


def _box(box: object) -> tuple[int, int, int, int]:
    if box is None:
        return (0, 0, 0, 0)
    x, y, w, h = (int(v) for v in box)  # type: ignore[attr-defined]
    return (x, y, w, h)


def messages_from_step(step: StepResult, truth: Pose2D | None = None) -> list[tuple[str, object]]:
    """Every message one pipeline step produces, as (topic, message) pairs."""
    stamp = step.stamp_ns
    out: list[tuple[str, object]] = []
    if step.obstacles is not None:
        dets = step.obstacles.obstacles
        floor = [d.floor for d in dets if d.floor is not None]
        keep = [d for d in dets if d.floor is not None]
        out.append((t.OBSTACLES, m.ObstacleArrayMsg.from_obstacles(
            stamp, floor,
            bbox_px=np.array([d.bbox_px for d in keep], dtype=np.int64).reshape(-1, 4),
            area_px=np.array([d.area_px for d in keep], dtype=np.int64),
        )))
    if step.planning is not None and step.planning.plan is not None:
        plan = step.planning.plan
        cell = plan.grid.cell_size_m
        out.append((t.MAP_GRID, m.GridMsg.from_bool(stamp, plan.grid.occupied, cell)))
        out.append((t.MAP_BLOCKED_GAPS, m.GridMsg.from_bool(stamp, plan.blocked_gaps, cell)))
        if plan.astar_xy_m is not None:
            out.append((t.PLAN_ASTAR, path_msg(stamp, plan.astar_xy_m)))
        out.append((t.PLAN_SHAPE_AWARE, path_msg(stamp, plan.shape_aware_xy_m)))
        smoothed = step.planning.smoothed
        if smoothed is not None:
            out.append((t.PLAN_SMOOTHED, path_msg(stamp, smoothed.xy_m, smoothed.heading_rad)))
    track = step.track
    box = track.detection_bbox_px
    out.append((t.TRACKING_DETECTION, m.RobotDetectionMsg(
        stamp, box is not None, _box(box),
        float(track.detection_score),
    )))
    valid = track.klt_xy_px is not None and track.klt_xy_m is not None
    out.append((t.TRACKING_KLT, m.KltTrackMsg(
        stamp, track.status,
        np.asarray(track.klt_xy_px, dtype=float) if valid else np.full(2, np.nan),
        np.asarray(track.klt_xy_m, dtype=float) if valid else np.full(2, np.nan),
        valid, np.asarray(track.klt_points_px, dtype=np.float32).reshape(-1, 2),
    )))
    cov = np.zeros((3, 3))
    cov[:2, :2] = track.kf_cov_xy
    vx, vy = (float(v) for v in track.kf_velocity_xy_m_s)
    out.append((t.TRACKING_KF, m.PoseCovMsg(
        stamp, float(track.kf_xy_m[0]), float(track.kf_xy_m[1]), float(np.arctan2(vy, vx)), cov,
    )))
    est = track.pose_estimate
    out.append((t.TRACKING_POSE_ESTIMATE, m.PoseCovMsg(
        stamp, est.x_m, est.y_m, m.wrap_angle_rad(est.theta_rad), np.asarray(track.pose_cov, dtype=float),
    )))
    cmd = step.command
    if cmd is not None:
        out.append((t.CMD_VEL, m.TwistMsg(stamp, cmd.v_m_s, cmd.omega_rad_s)))
        out.append((t.WHEELS_COMMAND, m.WheelStateMsg(stamp, cmd.left_rad_s, cmd.right_rad_s)))
        out.append((t.WHEELS_DYNAMIXEL, m.DynamixelMsg(stamp, cmd.left_units, cmd.right_units, cmd.saturated)))
    else:
        out.append((t.CMD_VEL, m.TwistMsg(stamp, 0.0, 0.0)))
        out.append((t.WHEELS_COMMAND, m.WheelStateMsg(stamp, 0.0, 0.0)))
        out.append((t.WHEELS_DYNAMIXEL, m.DynamixelMsg(stamp, 0, 0, False)))
    if truth is not None:
        out.append((t.GROUND_TRUTH_POSE, m.PoseMsg.from_pose(stamp, truth)))
    for event in step.events:
        out.append((t.EVENTS, m.EventMsg(stamp, event.kind, event.text, LEVELS.get(event.level, m.LOG_INFO))))
    return out
