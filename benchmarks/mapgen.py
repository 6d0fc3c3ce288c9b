"""Seeded random planning maps like the chapter's (3.6 x 2.4 m), for tests and the planning benchmark.

Each map has 6-14 rotated boxes (0.10-0.40 m sides, any angle) kept clear of the start and
goal turning circles, and every other map (odd seeds) a barrier across the map at a random
x (not aligned to any grid) made of boxes from wall to wall that leave 1-2 gaps whose
widths are drawn from 0.30-0.50 m at random heights: narrower than the robot plus margin
(0.35 m) closes the gap, wider lets the robot through only straight and centred. Start
(x = 0.4 m, random y and heading) and goal (x = 3.2 m, random y) are in free space.
``generate_map(seed)`` is a pure function of the seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sanav_replay.world import Obstacle, Pose2D

MAP_SIZE_M = (3.6, 2.4)
END_CLEARANCE_M = 0.30
"""Boxes keep at least this from start and goal (> the 0.237 m turning radius + margin/2)."""


@dataclass(frozen=True)
class PlanningMap:
    seed: int
    obstacles: tuple[Obstacle, ...]
    start: Pose2D
    goal_xy_m: tuple[float, float]
    barrier_gaps_m: tuple[float, ...]
    """Widths of the barrier's gaps (empty without a barrier)."""
    map_size_m: tuple[float, float] = MAP_SIZE_M


def _box_clear_of(ob: Obstacle, points: list[tuple[float, float]], distance: float) -> bool:
    corners = ob.corners_m()
    for p in points:
        q = np.asarray(p)
        # distance from q to the rotated box: transform into the box frame
        c, s = math.cos(ob.angle_rad), math.sin(ob.angle_rad)
        d = q - np.asarray(ob.center_xy_m)
        lx, ly = d[0] * c + d[1] * s, -d[0] * s + d[1] * c
        ex = max(abs(lx) - ob.size_xy_m[0] / 2, 0.0)
        ey = max(abs(ly) - ob.size_xy_m[1] / 2, 0.0)
        if math.hypot(ex, ey) < distance:
            return False
    del corners
    return True


def generate_map(seed: int) -> PlanningMap:
    """The map of one seed (see the module docs)."""
    rng = np.random.default_rng(seed)
    u, v = MAP_SIZE_M
    start = Pose2D(0.4, float(rng.uniform(0.45, v - 0.45)), float(rng.uniform(-math.pi, math.pi)))
    goal = (3.2, float(rng.uniform(0.45, v - 0.45)))
    ends = [start.xy_m, goal]
    obstacles: list[Obstacle] = []
    gaps: list[float] = []
    if seed % 2 == 1:
        x = float(rng.uniform(1.3, 2.3))
        thick = float(rng.uniform(0.08, 0.2))
        n_gaps = int(rng.integers(1, 3))
        widths = rng.uniform(0.30, 0.50, size=n_gaps)
        # gap centres at random heights, kept apart and away from the walls
        while True:
            centres = np.sort(rng.uniform(0.35, v - 0.35, size=n_gaps))
            if n_gaps == 1 or centres[1] - centres[0] > 0.5 + widths.sum() / 2:
                break
        y0 = 0.0
        for c, w in zip(centres, widths, strict=True):
            y1 = float(c - w / 2)
            obstacles.append(Obstacle(len(obstacles) + 1, (x, (y0 + y1) / 2), (thick, y1 - y0)))
            y0 = float(c + w / 2)
        obstacles.append(Obstacle(len(obstacles) + 1, (x, (y0 + v) / 2), (thick, v - y0)))
        gaps = [float(w) for w in widths]
    n_boxes = int(rng.integers(6, 15)) - (len(obstacles) if obstacles else 0)
    tries = 0
    while n_boxes > 0 and tries < 1000:
        tries += 1
        ob = Obstacle(len(obstacles) + 1, (float(rng.uniform(0.8, u - 0.8)), float(rng.uniform(0.1, v - 0.1))),
                      (float(rng.uniform(0.1, 0.4)), float(rng.uniform(0.1, 0.4))),
                      float(rng.uniform(0.0, math.pi / 2)))
        if not _box_clear_of(ob, ends, END_CLEARANCE_M):
            continue
        obstacles.append(ob)
        n_boxes -= 1
    return PlanningMap(seed, tuple(obstacles), start, goal, tuple(gaps))
