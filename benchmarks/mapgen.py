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

from sanav_replay.config import PlannerParams, RobotParams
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


def _add_random_boxes(rng: np.random.Generator, obstacles: list[Obstacle], n_boxes: int,
                      ends: list[tuple[float, float]], *, max_side: float, apart_m: float | None = None) -> None:
    """Append up to ``n_boxes`` rotated boxes clear of the ends (and ``apart_m`` from the others)."""
    u, v = MAP_SIZE_M
    tries = 0
    while n_boxes > 0 and tries < 1000:
        tries += 1
        ob = Obstacle(len(obstacles) + 1, (float(rng.uniform(0.8, u - 0.8)), float(rng.uniform(0.1, v - 0.1))),
                      (float(rng.uniform(0.1, max_side)), float(rng.uniform(0.1, max_side))),
                      float(rng.uniform(0.0, math.pi / 2)))
        if not _box_clear_of(ob, ends, END_CLEARANCE_M) or (apart_m is not None and _overlaps(ob, obstacles, apart_m)):
            continue
        obstacles.append(ob)
        n_boxes -= 1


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
    _add_random_boxes(rng, obstacles, n_boxes, ends, max_side=0.4)
    return PlanningMap(seed, tuple(obstacles), start, goal, tuple(gaps))


# --------------------------------------------------------------------------- closed-loop maps

CLOSED_LOOP_KINDS = ("narrow_gap", "corridor", "touching", "merged_looking")
"""What a closed-loop map stresses, by ``seed % 4``:

* ``narrow_gap``: a barrier across the map at a random x with one gap :data:`GAP_ROOM_M`
  wider than the rule's limit ``M + margin`` (0.35 m) at a random height;
* ``corridor``: an offset barrier pair: two walls at random x, each open at a different
  random height (the way bends round two corners), one opening 0.40-0.55 m, the other a gap just
  above the rule's limit (:data:`GAP_ROOM_M`);
* ``touching``: rotated boxes that touch each other (an L and a T: one camera component each);
* ``merged_looking``: pairs of boxes 0.04-0.12 m apart (closer than the detector's 25 px
  clustering distance, ~0.16 m) staggered so that one rectangle round each pair would cover the
  open floor the way runs through.

Every map adds 3-7 random rotated boxes (their bounding boxes 0.4 m or more from the designed
structures' and each other's); every other map (odd ``seed // 4``) places the start
0.27-0.32 m from a wall or a corner facing it (the turning circle, 0.237 m, just fits).
"""


GAP_ROOM_M = (0.015, 0.06)
"""How much wider than ``M + margin`` the designed narrow gaps are (metres): a body through the
middle of one has half of this beyond margin/2 on each side, 7.5-30 mm (the executed runs'
tracking + following error is a few mm, see docs/clearance.md)."""


def _wall_with_openings(x: float, thick: float, openings: list[tuple[float, float]], v: float,
                        first_id: int) -> list[Obstacle]:
    """Boxes from wall to wall at x, leaving (centre y, width) openings."""
    out: list[Obstacle] = []
    y0 = 0.0
    for c, w in sorted(openings):
        y1 = c - w / 2
        if y1 - y0 > 0.02:
            out.append(Obstacle(first_id + len(out), (x, (y0 + y1) / 2), (thick, y1 - y0)))
        y0 = c + w / 2
    if v - y0 > 0.02:
        out.append(Obstacle(first_id + len(out), (x, (y0 + v) / 2), (thick, v - y0)))
    return out


def _rotated_touching(rng: np.random.Generator, centre: tuple[float, float], first_id: int) -> list[Obstacle]:
    """Two or three boxes touching along their edges (an L or a T), rotated together."""
    ang = float(rng.uniform(0.0, math.pi / 2))
    c, s = math.cos(ang), math.sin(ang)
    a = (float(rng.uniform(0.25, 0.45)), float(rng.uniform(0.10, 0.16)))  # the bar
    b = (float(rng.uniform(0.10, 0.16)), float(rng.uniform(0.18, 0.32)))  # the stem
    along = float(rng.uniform(-a[0] / 2 + b[0] / 2, a[0] / 2 - b[0] / 2)) if rng.random() < 0.5 else a[0] / 2 - b[0] / 2
    local = [((0.0, 0.0), a), ((along, (a[1] + b[1]) / 2), b)]
    if rng.random() < 0.5:
        local.append(((-a[0] / 2 - 0.06, 0.0), (0.12, float(rng.uniform(0.10, a[1])))))  # a third, end to end
    out = []
    for k, ((lx, ly), size) in enumerate(local):
        out.append(Obstacle(first_id + k, (centre[0] + lx * c - ly * s, centre[1] + lx * s + ly * c), size, ang))
    return out


def _merged_looking(rng: np.random.Generator, centre: tuple[float, float], first_id: int) -> list[Obstacle]:
    """Two boxes a few cm apart, staggered diagonally: their joint rectangle covers free floor."""
    gap = float(rng.uniform(0.04, 0.12))
    w1, h1 = float(rng.uniform(0.12, 0.25)), float(rng.uniform(0.25, 0.45))
    w2, h2 = float(rng.uniform(0.12, 0.25)), float(rng.uniform(0.25, 0.45))
    sign = 1.0 if rng.random() < 0.5 else -1.0
    x1, y1 = centre[0] - (w1 + gap) / 2, centre[1] - sign * h1 / 2
    x2, y2 = centre[0] + (w2 + gap) / 2, centre[1] + sign * h2 / 2
    return [Obstacle(first_id, (x1, y1), (w1, h1)), Obstacle(first_id + 1, (x2, y2), (w2, h2))]


def _facing_wall_start(rng: np.random.Generator, u: float, v: float) -> Pose2D:
    d = float(rng.uniform(0.27, 0.32))
    corner = rng.random() < 0.5
    y = d if corner and rng.random() < 0.5 else (v - d if corner else float(rng.uniform(0.5, v - 0.5)))
    heading = math.pi if not corner else (math.pi + (-1 if y < v / 2 else 1) * math.pi / 4)
    return Pose2D(d, y, heading + float(rng.uniform(-0.2, 0.2)))


def _overlaps(ob: Obstacle, others: list[Obstacle], distance: float) -> bool:
    ax0, ay0, ax1, ay1 = ob.bounds_m()
    for o in others:
        bx0, by0, bx1, by1 = o.bounds_m()
        if ax0 - distance < bx1 and bx0 - distance < ax1 and ay0 - distance < by1 and by0 - distance < ay1:
            return True
    return False


def generate_closed_loop_map(seed: int) -> PlanningMap:
    """A map for closed-loop runs (see :data:`CLOSED_LOOP_KINDS`); a pure function of the seed.

    ``barrier_gaps_m`` holds the widths of the designed gaps and openings.
    """
    rng = np.random.default_rng(10_000 + seed)
    u, v = MAP_SIZE_M
    kind = CLOSED_LOOP_KINDS[seed % len(CLOSED_LOOP_KINDS)]
    limit = RobotParams().footprint_m + PlannerParams().margin_m  # the rule's limit M + margin
    if (seed // len(CLOSED_LOOP_KINDS)) % 2 == 1:
        start = _facing_wall_start(rng, u, v)
    else:
        start = Pose2D(0.4, float(rng.uniform(0.45, v - 0.45)), float(rng.uniform(-math.pi, math.pi)))
    goal = (float(rng.uniform(3.05, 3.25)), float(rng.uniform(0.45, v - 0.45)))
    obstacles: list[Obstacle] = []
    gaps: list[float] = []
    if kind == "narrow_gap":
        w = limit + float(rng.uniform(GAP_ROOM_M[0], GAP_ROOM_M[1]))
        x = float(rng.uniform(1.2, 2.4))
        obstacles += _wall_with_openings(x, float(rng.uniform(0.08, 0.25)), [(float(rng.uniform(0.4, v - 0.4)), w)],
                                         v, 1)
        gaps.append(w)
    elif kind == "corridor":
        x1 = float(rng.uniform(1.1, 1.6))
        x2 = x1 + float(rng.uniform(0.55, 0.9))
        wa, wb = float(rng.uniform(0.40, 0.55)), limit + float(rng.uniform(GAP_ROOM_M[0], GAP_ROOM_M[1]))
        ya = float(rng.uniform(0.4, v / 2 - 0.2))
        yb = float(rng.uniform(v / 2 + 0.2, v - 0.4))
        if rng.random() < 0.5:
            ya, yb = v - ya, v - yb
        if rng.random() < 0.5:
            wa, wb = wb, wa
        obstacles += _wall_with_openings(x1, float(rng.uniform(0.08, 0.2)), [(ya, wa)], v, 1)
        obstacles += _wall_with_openings(x2, float(rng.uniform(0.08, 0.2)), [(yb, wb)], v, len(obstacles) + 1)
        gaps += [wa, wb]
    ends = [start.xy_m, goal]
    tries = 0
    clusters = 0
    while kind in ("touching", "merged_looking") and clusters < 3 and tries < 500:
        tries += 1
        centre = (float(rng.uniform(1.0, u - 1.0)), float(rng.uniform(0.35, v - 0.35)))
        group = (_rotated_touching if kind == "touching" else _merged_looking)(rng, centre, len(obstacles) + 1)
        if all(_box_clear_of(o, ends, END_CLEARANCE_M) and o.bounds_m()[0] > 0.02 and o.bounds_m()[2] < u - 0.02
               and o.bounds_m()[1] > 0.02 and o.bounds_m()[3] < v - 0.02 for o in group) \
                and not any(_overlaps(o, obstacles, 0.45) for o in group):
            obstacles += group
            clusters += 1
    # farther from the designed structures than M + margin: clutter never closes a designed passage
    _add_random_boxes(rng, obstacles, int(rng.integers(3, 8)), ends, max_side=0.35, apart_m=0.4)
    return PlanningMap(seed, tuple(obstacles), start, goal, tuple(gaps))

