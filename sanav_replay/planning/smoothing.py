"""Corner smoothing (pipeline step 4): grid corners become quadratic Bezier splines.

The node polyline (the planner's turning points, floor metres) is reduced to its corners. At a corner V
with incoming unit direction a and outgoing b, the corner is replaced by the quadratic
Bezier spline with control points

    P0 = V - c a,   P1 = V,   P2 = V + c b,    B(t) = (1-t)^2 P0 + 2 t (1-t) P1 + t^2 P2,

which is tangent to both segments (G1 continuity), with ``c = smoothing.corner_cut_m``
limited to half of each adjacent segment so neighbouring splines never overlap.
Heading is atan2 of B'(t) = 2 (1-t)(P1 - P0) + 2 t (P2 - P1); curvature is
``kappa = (B' x B'') / |B'|^3`` with B'' = 2 (P2 - 2 P1 + P0) (1/m, CCW positive).

Every spline is checked before it is used: the oriented footprint (L x B along the local
heading) at dense check poses must keep ``k + e`` from every obstacle, closed-gap
bridge and wall, where ``k`` is what the plan keeps at that corner: ``margin / 2 +
planner.tolerance_m``, or the two adjacent moves' own clearance where that is less (never
below ``margin / 2``), so a spline never cuts into the room the plan left for execution; and ``e`` bounds how far any body point moves between two check
poses: ``e = (arc + R |dtheta|) / 2`` with R the circumscribed radius (the swept area
between poses lies within e of one of them). Straight pieces are parts of the planner's
moves, whose swept rectangles the planner checked. Where a spline would collide the corner cut is halved (twice), and
finally the corner stays sharp: the robot stops and turns in place there (the planner
guaranteed the circumscribed circle is clear at its turning nodes). Such samples are
flagged in :attr:`SmoothedPath.turn_in_place` (the vertex appears twice, once per heading).
Output samples are at most ``smoothing.sample_spacing_m`` apart.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sanav_replay.config import PlannerParams, RobotParams, SmoothingParams
from sanav_replay.planning.grid import (
    GEOM_EPS_M,
    clearance_m,
    clearances_m,
    footprint_corners,
    format_heading_change,
    node_heading_changes_deg,
    pack_polygons,
    rectangle_corners,
)
from sanav_replay.planning.shape_aware import body_polygons, compute_gaps
from sanav_replay.world import Obstacle

__all__ = ["SmoothedPath", "smooth_path", "node_heading_changes_deg", "format_heading_change",
           "footprint_clearances_m"]

CHECK_MOTION_M = 0.004
"""Bound on body-point motion between two collision-check poses on a spline (metres)."""

CUT_TRIES = 3
"""Corner cuts tried per corner: c, c/2, c/4; then the corner stays sharp."""


@dataclass(frozen=True)
class SmoothedPath:
    """A smoothed path, sampled at most ``sample_spacing_m`` apart (floor metres)."""

    xy_m: np.ndarray
    """(S, 2) sample positions."""
    heading_rad: np.ndarray
    """(S,) tangent heading, CCW from +x."""
    curvature_1_m: np.ndarray
    """(S,) signed curvature, 1/m (CCW positive); inf at a turn-in-place sample."""
    nodes_xy_m: np.ndarray
    """(N, 2) the planner's nodes the path was made from."""
    turn_in_place: np.ndarray
    """(S,) bool: at this sample the robot turns in place to the sample's heading."""
    fallback_corners: int = 0
    """Corners where no spline fitted and the path keeps the sharp corner."""

    @property
    def length_m(self) -> float:
        d = np.diff(self.xy_m, axis=0)
        return float(np.hypot(d[:, 0], d[:, 1]).sum())


def _corners(nodes: np.ndarray) -> np.ndarray:
    """Drop repeated and collinear nodes, keeping both ends."""
    keep = [nodes[0]]
    for p in nodes[1:]:
        if np.hypot(*(p - keep[-1])) > GEOM_EPS_M:
            keep.append(p)
    pts = np.array(keep)
    if len(pts) <= 2:
        return pts
    out = [pts[0]]
    for i in range(1, len(pts) - 1):
        a = pts[i] - out[-1]
        b = pts[i + 1] - pts[i]
        cross = a[0] * b[1] - a[1] * b[0]
        if abs(cross) > 1e-9 * np.hypot(*a) * np.hypot(*b) or float(a @ b) < 0:
            out.append(pts[i])
    out.append(pts[-1])
    return np.array(out)


def _bezier(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (T, 2), headings (T,) and curvatures (T,) of a quadratic Bezier at parameters t."""
    t = t[:, None]
    pts = (1 - t) ** 2 * p0 + 2 * t * (1 - t) * p1 + t ** 2 * p2
    d1 = 2 * (1 - t) * (p1 - p0) + 2 * t * (p2 - p1)
    d2 = np.broadcast_to(2 * (p2 - 2 * p1 + p0), d1.shape)
    speed = np.hypot(d1[:, 0], d1[:, 1])
    heading = np.arctan2(d1[:, 1], d1[:, 0])
    curvature = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.maximum(speed, 1e-12) ** 3
    return pts, heading, curvature


def footprint_clearances_m(xy_m: np.ndarray, heading_rad: np.ndarray, robot: RobotParams,
                           packed: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Distance (S,) from the oriented footprint at each pose to the nearest packed polygon."""
    shapes = np.array([footprint_corners(p, h, robot.length_m, robot.breadth_m)
                       for p, h in zip(xy_m, heading_rad, strict=True)]).reshape(-1, 4, 2)
    return clearances_m(shapes, *packed)


def _spline_clear(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, robot: RobotParams,
                  packed: tuple[np.ndarray, np.ndarray], clearance: float) -> bool:
    """Is the footprint along the spline at least ``clearance`` from everything?"""
    c_len = float(np.hypot(*(p1 - p0)) + np.hypot(*(p2 - p1)))
    a, b = p1 - p0, p2 - p1
    turn = abs(math.atan2(float(a[0] * b[1] - a[1] * b[0]), float(a @ b)))
    n = max(2, math.ceil((c_len + robot.circumradius_m * turn) / CHECK_MOTION_M))
    t = np.linspace(0.0, 1.0, n + 1)
    pts, heading, _ = _bezier(p0, p1, p2, t)
    # e_i: half of (arc bound + R |dtheta|) over the interval; arc <= dt * max |B'| at its ends
    d1 = 2 * (1 - t[:, None]) * (p1 - p0) + 2 * t[:, None] * (p2 - p1)
    speed = np.hypot(d1[:, 0], d1[:, 1])
    arc = np.diff(t) * np.maximum(speed[:-1], speed[1:])
    dtheta = np.abs(np.diff(np.unwrap(heading)))
    e = 0.5 * (arc + robot.circumradius_m * dtheta)
    need = clearance + np.maximum(np.concatenate(([0.0], e)), np.concatenate((e, [0.0])))
    return bool(np.all(footprint_clearances_m(pts, heading, robot, packed) >= need - GEOM_EPS_M))


def _segment_clearance(a: np.ndarray, b: np.ndarray, robot: RobotParams, packed: tuple[np.ndarray, np.ndarray]) -> float:
    """Exact clearance of a straight move: the swept rectangle (|ab| + L) x B along ab (inf when a == b)."""
    length = float(np.hypot(*(b - a)))
    if length <= GEOM_EPS_M:
        return math.inf
    heading = math.atan2(b[1] - a[1], b[0] - a[0])
    rect = rectangle_corners((a + b) / 2.0, heading, length + robot.length_m, robot.breadth_m)
    return float(clearance_m(rect, *packed)[0])


def _segment_clear(a: np.ndarray, b: np.ndarray, robot: RobotParams, packed: tuple[np.ndarray, np.ndarray],
                   clearance: float) -> bool:
    """Exact check of a straight move: the swept rectangle (|ab| + L) x B along ab."""
    return _segment_clearance(a, b, robot, packed) >= clearance - GEOM_EPS_M


def smooth_path(nodes_xy_m: np.ndarray, obstacles: Sequence[Obstacle], map_size_m: tuple[float, float],
                robot: RobotParams, planner: PlannerParams, smoothing: SmoothingParams, *,
                goal_xy_m: tuple[float, float] | None = None) -> SmoothedPath:
    """Replace the corners of a node path by checked splines and sample it densely.

    ``nodes_xy_m`` (N, 2) floor metres: the planner's turning points (the any-angle plan
    runs from the true start to the true goal; lattice plans end at the goal *cell's*
    centroid). With ``goal_xy_m`` the exact goal is appended after the last node when it
    differs and the straight move there keeps the body clear.
    """
    nodes = np.asarray(nodes_xy_m, dtype=np.float64).reshape(-1, 2)
    if len(nodes) == 0:
        raise ValueError("cannot smooth an empty path")
    _, bridges = compute_gaps(tuple(obstacles), map_size_m, robot, planner)
    polys, _ = body_polygons(tuple(obstacles), bridges, map_size_m)
    packed = pack_polygons(list(polys))
    clearance = planner.margin_m / 2.0
    spacing = smoothing.sample_spacing_m

    pts = _corners(nodes)
    if goal_xy_m is not None:
        goal = np.asarray(goal_xy_m, dtype=np.float64)
        if np.hypot(*(goal - pts[-1])) > GEOM_EPS_M and _segment_clear(pts[-1], goal, robot, packed, clearance):
            turn_room = clearance_m(rectangle_corners(pts[-1], 0.0, 1e-9, 1e-9), *packed)[0]
            last_dir = pts[-1] - pts[-2] if len(pts) >= 2 else goal - pts[-1]
            to_goal = goal - pts[-1]
            straight = abs(float(last_dir[0] * to_goal[1] - last_dir[1] * to_goal[0])) <= 1e-12
            if straight or turn_room >= robot.circumradius_m + clearance - GEOM_EPS_M:
                pts = _corners(np.vstack([pts, goal]))
    if len(pts) == 1:
        return SmoothedPath(pts.copy(), np.zeros(1), np.zeros(1), nodes, np.zeros(1, dtype=bool))

    seg = np.diff(pts, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    unit = seg / seg_len[:, None]
    # corner pieces: (start point, end point, bezier control points or None for sharp)
    pieces: list[tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray] | None]] = []
    fallbacks = 0
    # a spline keeps what the plan keeps there: margin/2 + tolerance, or the two moves' own clearance if less
    target = clearance + planner.tolerance_m
    move_clearance = [_segment_clearance(pts[i], pts[i + 1], robot, packed) for i in range(len(pts) - 1)]
    for i in range(1, len(pts) - 1):
        v = pts[i]
        cut = min(smoothing.corner_cut_m, seg_len[i - 1] / 2.0, seg_len[i] / 2.0)
        need = max(clearance, min(target, move_clearance[i - 1], move_clearance[i]))
        chosen = None
        for k in range(CUT_TRIES):
            c = cut / (2 ** k)
            p0, p2 = v - c * unit[i - 1], v + c * unit[i]
            if c > GEOM_EPS_M and _spline_clear(p0, v, p2, robot, packed, need):
                chosen = (p0, v, p2)
                break
        if chosen is None:
            fallbacks += 1
            pieces.append((v, v, None))
        else:
            pieces.append((chosen[0], chosen[2], chosen))

    xy: list[np.ndarray] = [pts[0][None, :]]
    head: list[np.ndarray] = [np.array([math.atan2(unit[0, 1], unit[0, 0])])]
    curv: list[np.ndarray] = [np.zeros(1)]
    tip: list[np.ndarray] = [np.zeros(1, dtype=bool)]
    cursor = pts[0]
    for i in range(len(pts) - 1):
        seg_heading = math.atan2(unit[i, 1], unit[i, 0])
        end = pieces[i][0] if i < len(pieces) else pts[-1]
        # straight piece from the cursor to the next corner piece (or the goal)
        length = float(np.hypot(*(end - cursor)))
        if length > GEOM_EPS_M:
            n = math.ceil(length / spacing - 1e-9)
            t = np.arange(1, n + 1)[:, None] / n
            xy.append(cursor + t * (end - cursor))
            head.append(np.full(n, seg_heading))
            curv.append(np.zeros(n))
            tip.append(np.zeros(n, dtype=bool))
        if i >= len(pieces):
            break
        start_pt, end_pt, ctrl = pieces[i]
        next_heading = math.atan2(unit[i + 1, 1], unit[i + 1, 0])
        if ctrl is None:
            # sharp corner: the vertex again, with the outgoing heading, turned in place
            xy.append(start_pt[None, :])
            head.append(np.array([next_heading]))
            curv.append(np.array([math.inf]))
            tip.append(np.ones(1, dtype=bool))
        else:
            p0, p1, p2 = ctrl
            c_len = float(np.hypot(*(p1 - p0)) + np.hypot(*(p2 - p1)))
            # |B'| <= 2 max(|P1 - P0|, |P2 - P1|), so n steps give chords <= spacing
            n = max(2, math.ceil(2.0 * max(np.hypot(*(p1 - p0)), np.hypot(*(p2 - p1))) / spacing))
            n = max(n, math.ceil(c_len / spacing))
            t = np.arange(1, n + 1) / n
            b_pts, b_head, b_curv = _bezier(p0, p1, p2, t)
            xy.append(b_pts)
            head.append(b_head)
            curv.append(b_curv)
            tip.append(np.zeros(n, dtype=bool))
        cursor = end_pt
    return SmoothedPath(
        xy_m=np.vstack(xy), heading_rad=np.concatenate(head), curvature_1_m=np.concatenate(curv),
        nodes_xy_m=nodes, turn_in_place=np.concatenate(tip), fallback_corners=fallbacks,
    )
