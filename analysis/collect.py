"""Logs -> the analysis tables: the recorded streams of each run, measured per run.

Reads what a run recorded (the shape-aware plan, the KLT and Kalman tracks, ground truth
when simulated) and computes the chapter's per-run metrics with :mod:`sanav_replay.metrics`. Nodes a run did not
get as far as are marked not reached and carry no error (a stopped run is not scored on them).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis.figures import BlockedGap, MapGeometry
from analysis.tables import (
    AnalysisTables,
    FramesCol,
    NodeErrorsCol,
    PathKind,
    PathsCol,
    RunsCol,
    TableName,
    Tracker,
    concat_tables,
    empty_table,
    headings_table,
    make_table,
)
from sanav_replay import metrics
from sanav_replay.log.topics import EVENT_GOAL_REACHED, EVENT_NO_PATH
from sanav_replay.planning.shape_aware import compute_gaps
from sanav_replay.replay import RecordedRun, load_log


def run_id_of(run: RecordedRun) -> str:
    return f"{run.scenario}/trial{run.run.get('trial', '?')}/{Path(run.path).stem}"


def tables_from_run(run: RecordedRun) -> AnalysisTables:
    """The five tables of one recorded run."""
    rid = run_id_of(run)
    scenario = run.scenario
    trial = int(run.run.get("trial", "0") or 0)
    keys: dict[str, object] = {NodeErrorsCol.RUN_ID: rid, NodeErrorsCol.SCENARIO: scenario, NodeErrorsCol.TRIAL: trial}
    stamps_s = (run.stamps_ns - run.stamps_ns[0]) / 1e9
    nodes = run.plans.get("shape_aware")

    reached_goal = any(e.kind == EVENT_GOAL_REACHED for e in run.events)
    executed = run.truth[:, :2] if run.truth is not None else run.kf_xy_m
    n_reached = (metrics.nodes_reached(nodes, executed, reached_goal=reached_goal)
                 if nodes is not None and len(nodes) else 0)
    node_parts = []
    if nodes is not None and len(nodes):
        reached = np.arange(len(nodes)) < n_reached
        for tracker, track in ((Tracker.KLT, run.klt_xy_m), (Tracker.KF, run.kf_xy_m)):
            # nodes not reached are not scored: match and measure on the reached prefix only
            ne = metrics.path_node_errors(nodes[:n_reached], track, run.task.map_size_m)
            frame = np.full(len(nodes), -1, dtype=np.int64)
            frame[:n_reached] = ne.matched_frame
            ok = frame >= 0
            tx = np.where(ok, track[np.clip(frame, 0, None), 0], np.nan)
            ty = np.where(ok, track[np.clip(frame, 0, None), 1], np.nan)
            pad = np.full(len(nodes) - n_reached, np.nan)
            node_parts.append(make_table(TableName.NODE_ERRORS, {
                **keys, NodeErrorsCol.TRACKER: str(tracker), NodeErrorsCol.NODE: np.arange(len(nodes)),
                NodeErrorsCol.NODE_X_M: nodes[:, 0], NodeErrorsCol.NODE_Y_M: nodes[:, 1],
                NodeErrorsCol.TRACK_X_M: tx, NodeErrorsCol.TRACK_Y_M: ty,
                NodeErrorsCol.ERROR_PCT: np.concatenate([ne.error_pct, pad]),
                NodeErrorsCol.ERROR_M: np.concatenate([ne.error_m, pad]),
                NodeErrorsCol.REACHED: reached,
            }))
    node_errors = concat_tables(TableName.NODE_ERRORS, node_parts) if node_parts else empty_table(TableName.NODE_ERRORS)

    clearance = run.clearance()
    vel = metrics.velocity_profile(run.kf_xy_m, stamps_s)
    truth = run.truth if run.truth is not None else np.full((len(run.stamps_ns), 3), np.nan)
    frames = make_table(TableName.FRAMES, {
        **keys, FramesCol.FRAME: np.arange(len(run.stamps_ns)), FramesCol.T_S: stamps_s,
        FramesCol.KLT_X_M: run.klt_xy_m[:, 0], FramesCol.KLT_Y_M: run.klt_xy_m[:, 1],
        FramesCol.KF_X_M: run.kf_xy_m[:, 0], FramesCol.KF_Y_M: run.kf_xy_m[:, 1],
        FramesCol.TRUTH_X_M: truth[:, 0], FramesCol.TRUTH_Y_M: truth[:, 1],
        FramesCol.VELOCITY_M_PER_FRAME: np.concatenate([[np.nan], vel.step_m]),
        FramesCol.VELOCITY_M_S: np.concatenate([[np.nan], vel.speed_m_s]),
        FramesCol.STATUS: [s or "lost" for s in run.klt_status],
        FramesCol.CLEARANCE_M: (clearance.per_frame_m if clearance is not None
                                else np.full(len(run.stamps_ns), np.nan)),
    })

    path_parts = []
    for kind, xy in (
        (PathKind.ASTAR, run.plans.get("astar")),
        (PathKind.SHAPE_AWARE, nodes),
        (PathKind.SMOOTHED, run.plans.get("smoothed")),
        (PathKind.EXECUTED_KF, run.kf_xy_m[np.all(np.isfinite(run.kf_xy_m), axis=1)]),
        (PathKind.TRUTH, truth[np.all(np.isfinite(truth[:, :2]), axis=1), :2]),
    ):
        if xy is not None and len(xy):
            path_parts.append(make_table(TableName.PATHS, {
                **keys, PathsCol.KIND: str(kind), PathsCol.SEQ: np.arange(len(xy)),
                PathsCol.X_M: xy[:, 0], PathsCol.Y_M: xy[:, 1],
            }))
    paths = concat_tables(TableName.PATHS, path_parts) if path_parts else empty_table(TableName.PATHS)

    headings = empty_table(TableName.HEADINGS)
    if nodes is not None and len(nodes) >= 2:
        changes = metrics.node_heading_changes_deg(nodes, run.task.start_heading_rad)
        headings = headings_table(scenario, changes)

    runs = make_table(TableName.RUNS, {
        RunsCol.RUN_ID: [rid], RunsCol.SCENARIO: [scenario], RunsCol.TRIAL: [trial],
        RunsCol.SEED: [int(run.run.get("seed", "-1") or -1)],
        RunsCol.MAP_U_M: [run.task.map_size_m[0]], RunsCol.MAP_V_M: [run.task.map_size_m[1]],
        RunsCol.REACHED_GOAL: [reached_goal], RunsCol.N_FRAMES: [len(run.stamps_ns)],
        RunsCol.DURATION_S: [float(stamps_s[-1]) if len(stamps_s) else 0.0],
        RunsCol.NODES_REACHED: [n_reached], RunsCol.NODES_TOTAL: [0 if nodes is None else len(nodes)],
        RunsCol.NO_PATH_REASON: [no_path_reason(run)],
        RunsCol.CLEARANCE_M: [clearance.closest_clearance_m if clearance is not None else np.nan],
        RunsCol.CLEARANCE_TO: [clearance.closest_to if clearance is not None else ""],
        RunsCol.CLEARANCE_T_S: [clearance.closest_time_s if clearance is not None else np.nan],
        RunsCol.CLEARANCE_SOURCE: [clearance.source if clearance is not None else ""],
        RunsCol.CLEARANCE_REQUIRED_M: [run.config.planner.margin_m / 2.0],
    })
    return AnalysisTables(node_errors=node_errors, frames=frames, paths=paths, headings=headings, runs=runs)


def no_path_reason(run: RecordedRun) -> str:
    """The planner's no-path reason as the run recorded it ('' when it found a path)."""
    return next((e.text for e in run.events if e.kind == EVENT_NO_PATH), "")


def start_xy_m(run: RecordedRun) -> tuple[float, float] | None:
    """Where the robot started: the first true position, else the first tracked one."""
    for xy in (run.truth[:, :2] if run.truth is not None else None, run.kf_xy_m):
        if xy is not None:
            ok = np.flatnonzero(np.all(np.isfinite(xy), axis=1))
            if len(ok):
                return float(xy[ok[0], 0]), float(xy[ok[0], 1])
    return None


def blocked_gaps(run: RecordedRun) -> tuple[BlockedGap, ...]:
    """The planner's gap report on the obstacles the run detected: the gaps too narrow to pass."""
    if run.obstacles is None:
        return ()
    gaps, _ = compute_gaps(run.obstacles, run.task.map_size_m, run.config.robot, run.config.planner)
    return tuple(BlockedGap(tuple(map(float, g.points_m[0])), tuple(map(float, g.points_m[1])),  # type: ignore[arg-type]
                            float(g.width_m), g.describe()) for g in gaps if not g.passable)


def tables_from_log(path: str | Path) -> tuple[AnalysisTables, MapGeometry]:
    """Tables of one log plus its map geometry: obstacles (truth when present, else as detected),
    the task's goal, the start, and for a run without a path the gaps that block it."""
    run = load_log(path, images=False)  # statistics need the frames' stamps, not their JPEGs
    obstacles = run.obstacles_truth or run.obstacles or ()
    geometry = MapGeometry(run.task.map_size_m, tuple(o.corners_m() for o in obstacles),
                           goal_xy_m=run.task.goal_xy_m, start_xy_m=start_xy_m(run),
                           blocked_gaps=blocked_gaps(run) if no_path_reason(run) else ())
    return tables_from_run(run), geometry


