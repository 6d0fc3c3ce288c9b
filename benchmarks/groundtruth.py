"""Executed clearance on ground truth, computed with shapely (independent of the planner's geometry).

A simulated robot moves between two frames at one constant twist (``sim/robot.py``: the wheel
rates are held over the frame interval), so its motion between consecutive ground-truth poses is
the circular arc (or straight line, or turn in place) that joins them: heading change
``dtheta``, travel ``s`` with chord ``= 2 (s / dtheta) sin(dtheta / 2)``. The arc is cut into
pieces that move no body point more than :data:`STEP_M`; the body swept over one piece lies in
the convex hull of the oriented L x B footprint at the piece's two ends, up to the bulge of a
corner's arc (``R (1 - cos(dtheta_piece / 2))`` < 0.03 mm), so the union of those hulls is the
swept body. Its distance to the true obstacle rectangles and to the outside of the map is the
executed clearance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon, box

from sanav_replay.config import RobotParams
from sanav_replay.kinematics import integrate_exact
from sanav_replay.world import Obstacle, Pose2D

STEP_M = 0.005
"""Largest motion of any body point between two footprints of the sweep (metres)."""


@dataclass(frozen=True)
class ExecutedClearance:
    clearance_m: float
    """Least distance of the swept body to a true obstacle or the map's edge (0 when touching)."""
    closest: str
    """'obstacle <id>' or 'the wall'."""
    where_xy_m: tuple[float, float]
    """Robot position (floor metres) at the closest approach."""


def _footprint(p: Pose2D, robot: RobotParams) -> np.ndarray:
    c, s = math.cos(p.theta_rad), math.sin(p.theta_rad)
    hl, hb = robot.length_m / 2, robot.breadth_m / 2
    local = np.array([[-hl, -hb], [hl, -hb], [hl, hb], [-hl, hb]])
    return local @ np.array([[c, s], [-s, c]]) + np.array([p.x_m, p.y_m])


def arc_poses(a: Pose2D, b: Pose2D, robot: RobotParams) -> list[Pose2D]:
    """Poses along the constant-twist motion from a to b, no body point moving more than STEP_M apart."""
    dtheta = (b.theta_rad - a.theta_rad + math.pi) % (2 * math.pi) - math.pi
    chord = math.hypot(b.x_m - a.x_m, b.y_m - a.y_m)
    mid = a.theta_rad + dtheta / 2
    forward = (b.x_m - a.x_m) * math.cos(mid) + (b.y_m - a.y_m) * math.sin(mid) >= 0
    travel = chord if abs(dtheta) < 1e-9 else chord * (dtheta / 2) / math.sin(dtheta / 2)
    travel = travel if forward else -travel
    motion = abs(travel) + robot.circumradius_m * abs(dtheta)
    n = max(1, math.ceil(motion / STEP_M))
    return [integrate_exact(a, travel, dtheta, k / n) for k in range(n + 1)]


def executed_clearance(poses: Sequence[Pose2D], obstacles: Sequence[Obstacle], map_size_m: tuple[float, float],
                       robot: RobotParams) -> ExecutedClearance:
    """Closest approach of the body swept along consecutive ground-truth poses (see module docs)."""
    if not poses:
        return ExecutedClearance(math.nan, "", (math.nan, math.nan))
    hulls = []
    centres = []
    prev = _footprint(poses[0], robot)
    hulls.append(Polygon(prev))
    centres.append(poses[0].xy_m)
    for a, b in zip(poses[:-1], poses[1:], strict=True):
        sub = arc_poses(a, b, robot)
        for q in sub[1:]:
            cur = _footprint(q, robot)
            hulls.append(shapely.convex_hull(shapely.MultiPoint(np.vstack([prev, cur]))))
            centres.append(q.xy_m)
            prev = cur
    swept = np.array(hulls, dtype=object)
    u, v = map_size_m
    outside = box(-1.0, -1.0, u + 1.0, v + 1.0).difference(box(0.0, 0.0, u, v))
    targets = [("the wall", outside)] + [(f"obstacle {o.id}", Polygon(o.corners_m())) for o in obstacles]
    best = (math.inf, "", (math.nan, math.nan))
    for name, geom in targets:
        d = shapely.distance(swept, geom)
        k = int(np.argmin(d))
        if float(d[k]) < best[0]:
            best = (float(d[k]), name, (float(centres[k][0]), float(centres[k][1])))
    return ExecutedClearance(*best)
