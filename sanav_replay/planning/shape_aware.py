"""Shape-aware re-planning (pipeline steps 1 and 3): the chapter's plan / sense / re-plan loop.

:func:`plan_paths` first plans with plain A* on the occupancy grid (obstacles are just
blocked cells). It then checks that plan against the robot's body; when the body cannot
follow it, it re-plans with the robot's shape and records both plans and why.

The shape rule (SPEC "The shape rule, exactly"), with footprint L x B, ``M = max(L, B)``
and ``margin``:

* Gaps. The distance ``d`` between two obstacle polygons, or an obstacle and one of the
  four walls, is computed exactly in metres (convex polygon distances). A gap is
  passable iff ``d > M + margin``; a narrower one is closed before planning by a *bridge*
  polygon that fills the region between the two across the gap (the convex hull of the
  vertices of each within ``M + margin`` of the other and their closest points on the
  other). Bridges are kept as their own layer (:attr:`PlanResult.blocked_gaps`).
* Body clearance. The body is a rectangle L x B along the heading of the move (8
  headings, diagonal moves at 45 deg). A move from centroid p along unit direction u by
  the step s sweeps the rectangle S = (L + s) x B centred at p + (s/2) u (a rectangle
  translating along its own axis sweeps exactly that). It keeps clearance ``margin / 2``
  from obstacle O iff ``dist(p, O (+) (-S)) >= margin / 2``; the Minkowski sums are
  computed from the polygons in metres and tested at each cell centroid, so the check is
  exact at sub-cell precision (a grid dilation would be too coarse at 0.12 m cells).
  Obstacles here are the detected ones, the bridges and the walls.
* Turning in place is allowed only where the point is at least
  ``sqrt(L^2 + B^2) / 2 + margin / 2`` from every obstacle, bridge and wall (the
  circumscribed circle, as Nav2's costmap uses).

The re-plan (when plain A*'s path crosses a closed gap or the body cannot follow it) is
the any-angle search of :mod:`sanav_replay.planning.anyangle`: turning points placed from
the geometry (every open gap's straight passage, corner offsets, start / goal rays), exact
swept-body and turning-circle checks, from the true start pose to the true goal; what is
complete there, independent of the grid, and where a resolution still matters is stated
in that module. Only when its roadmap has no path does the heading lattice below run, at
the planner's cells and then halved down to :data:`REFINE_MIN_CELL_M`:

* the search state is (cell, heading of the last move); changing heading by k * 45
  degrees costs ``k * planner.turn_cost_per_45deg`` cell lengths on top of the octile
  step, so among equally long paths the one with the least rotation wins; a flood fill
  over the same state graph first checks that the goal is reachable at all.

"No path" raises :class:`PlanNoPathError` with a :class:`NoPathCertificate`: the closed
gaps (by the obstacles' ids) that border both the region the body reaches from the start
and the one it reaches from the goal on the finest lattice, or that no turning place
connects them. An open gap is never named as the cause, and an obstacle within
:data:`CONTACT_M` of another or of a wall touches it (no "0.00 m gap").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from sanav_replay.config import PlannerParams, RobotParams
from sanav_replay.errors import NoPathError
from sanav_replay.planning.anyangle import (
    GAP_NODE_SLACK_M,
    AnyAngleResult,
    PolygonSet,
    anyangle_search,
    build_roadmap,
    points_clear,
    polygon_set,
    relax,
    segment_clear,
    segment_clearance,
    shortcut,
    turn_clear,
)
from sanav_replay.planning.astar import (
    DIRECTIONS,
    STEP_COST,
    AStarResult,
    astar,
    heap_grow,
    heap_pop,
    heap_push,
)
from sanav_replay.planning.grid import (
    GEOM_EPS_M,
    WALL_NAMES,
    Grid,
    clearance_m,
    closest_points_m,
    convex_hull,
    grid_from_obstacles,
    minkowski_batch,
    pack_polygons,
    path_length_m,
    point_in_polygon,
    polygon_distance_m,
    rasterize_overlap,
    rasterize_within,
    rectangle_corners,
    rotation_summary,
    wall_polygons,
    wrap_angle_rad,
)
from sanav_replay.planning.kernels import compiled, kernel
from sanav_replay.world import Obstacle, Pose2D

HEADINGS_RAD = np.arange(8) * (math.pi / 4.0)
"""Heading of search direction d (see :data:`~sanav_replay.planning.astar.DIRECTIONS`)."""


# --------------------------------------------------------------------------- gaps

CONTACT_M = 0.005
"""Obstacles closer than this (metres) to each other or to a wall touch: one wall, no gap
(detected boxes touching a wall come out a few millimetres off it; no body fits there)."""


@dataclass(frozen=True)
class Gap:
    """The free space between two obstacles, or an obstacle and a wall."""

    obstacle_a: int
    obstacle_b: int
    """Id of the second obstacle; 0 = the map boundary (see :attr:`boundary`)."""
    width_m: float
    """Shortest distance between the two, metres."""
    passable: bool
    """``width_m > M + margin``."""
    boundary: str = ""
    """'bottom', 'right', 'top' or 'left' when obstacle_b is the boundary, else ''."""
    points_m: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 0.0), (0.0, 0.0))
    """Closest points (on a, on b) in floor metres."""

    def describe(self) -> str:
        """'0.32 m between obstacles 1 and 2' / '0.28 m between obstacle 1 and the bottom wall'."""
        if self.obstacle_b == 0:
            return f"{self.width_m:.2f} m between obstacle {self.obstacle_a} and the {self.boundary} wall"
        return f"{self.width_m:.2f} m between obstacles {self.obstacle_a} and {self.obstacle_b}"


@dataclass(frozen=True)
class Bridge:
    """A closed gap: the polygon (floor metres, CCW) filling it."""

    gap: Gap
    polygon_m: np.ndarray


def closed_gaps_view(obstacles: Sequence[Obstacle], map_size_m: tuple[float, float], robot: RobotParams,
                     planner: PlannerParams) -> ClosedGaps:
    """What shows why a map has no path (the layers a plan carries, without planning)."""
    grid = grid_from_obstacles(obstacles, map_size_m, planner.cell_size_m)
    _, bridges = compute_gaps(obstacles, grid.map_size_m, robot, planner)
    blocked = rasterize_overlap([b.polygon_m for b in bridges], grid.shape, grid.cell_size_m)
    return ClosedGaps(grid, blocked, bridges)


@dataclass(frozen=True)
class ClosedGaps:
    """A map's occupancy grid, the cells its closed gaps fill and their bridges, as a plan
    (:class:`PlanResult`) would carry them: ``grid``, ``blocked_gaps``, ``bridges``."""

    grid: Grid
    blocked_gaps: np.ndarray
    """(rows, cols) bool: cells filled by bridges over closed gaps."""
    bridges: tuple[Bridge, ...]
    """One per gap narrower than ``M + margin``: its polygon and its gap (width, obstacles)."""


def _bridge_polygon(a: np.ndarray, b: np.ndarray, reach_m: float) -> np.ndarray:
    """Fill between convex polygons a and b: hull of each one's vertices within reach of
    the other together with their closest points on the other."""
    pts: list[np.ndarray] = []
    for src, dst in ((a, b), (b, a)):
        for v in src:
            _, q = closest_points_m(v[None, :], dst)  # the nearest boundary point (the mean of ties)
            if float(np.hypot(*(q - v))) <= reach_m + GEOM_EPS_M:
                pts.append(v)
                pts.append(q)
    pa, pb = closest_points_m(a, b)
    pts.extend([pa, pb])
    return convex_hull(np.array(pts))


def compute_gaps(obstacles: Sequence[Obstacle], map_size_m: tuple[float, float], robot: RobotParams,
                 planner: PlannerParams) -> tuple[tuple[Gap, ...], tuple[Bridge, ...]]:
    """Gaps up to ``planner.gap_report_max_m`` wide and bridges over every closed gap.

    Candidate pairs are pruned by their bounding boxes, so thousands of obstacles are fine.
    Obstacles that touch or overlap (distance 0) form one wall and have no gap.
    """
    limit_block = robot.footprint_m + planner.margin_m
    horizon = max(planner.gap_report_max_m, limit_block)
    corners = [o.corners_m() for o in obstacles]
    walls = wall_polygons(map_size_m)
    u, v = map_size_m
    gaps: list[Gap] = []
    bridges: list[Bridge] = []

    def add(ia: int, poly_a: np.ndarray, poly_b: np.ndarray, id_b: int, boundary: str) -> None:
        d = polygon_distance_m(poly_a, poly_b)
        if d <= CONTACT_M or d > horizon:  # touching (a wall contact is not a gap) or too far
            return
        pa, pb = closest_points_m(poly_a, poly_b)
        passable = d > limit_block + GEOM_EPS_M
        id_a = obstacles[ia].id
        if id_b != 0 and id_b < id_a:  # named smaller id first, whatever order the detector found them in
            id_a, id_b, pa, pb = id_b, id_a, pb, pa
        gap = Gap(id_a, id_b, float(d), bool(passable), boundary,
                  ((float(pa[0]), float(pa[1])), (float(pb[0]), float(pb[1]))))
        gaps.append(gap)
        if not passable:
            bridges.append(Bridge(gap, _bridge_polygon(poly_a, poly_b, limit_block)))

    if corners:
        boxes = np.array([[c[:, 0].min(), c[:, 1].min(), c[:, 0].max(), c[:, 1].max()] for c in corners])
        for i in range(len(corners)):
            # pairs (i, j > i) whose boxes come within the horizon of each other
            near = np.flatnonzero(
                (boxes[i + 1:, 0] - boxes[i, 2] <= horizon) & (boxes[i, 0] - boxes[i + 1:, 2] <= horizon)
                & (boxes[i + 1:, 1] - boxes[i, 3] <= horizon) & (boxes[i, 1] - boxes[i + 1:, 3] <= horizon)
            ) + i + 1
            for j in near:
                add(i, corners[i], corners[j], obstacles[int(j)].id, "")
            x0, y0, x1, y1 = boxes[i]
            wall_distance = (y0, u - x1, v - y1, x0)
            for w, name in enumerate(WALL_NAMES):
                if wall_distance[w] <= horizon:
                    add(i, corners[i], walls[w], 0, name)
    return tuple(gaps), tuple(bridges)


# --------------------------------------------------------------------------- body layers


@dataclass(frozen=True)
class BodyLayers:
    """Where the body fits, per heading, on the grid's cell centroids."""

    move_ok: np.ndarray
    """(8, rows, cols) bool: the move from the cell in direction d keeps the swept body
    ``margin / 2`` clear of obstacles, bridges and walls (and stays on the grid)."""
    rotate_ok: np.ndarray
    """(rows, cols) bool: the circumscribed circle (+ margin/2) is clear: turning in place is allowed."""
    blocked_gaps: np.ndarray
    """(rows, cols) bool: cells whose interior a bridge over a closed gap overlaps."""
    polygons: tuple[np.ndarray, ...]
    """Every obstacle the body must clear: obstacles, then bridges, then the 4 walls."""
    labels: tuple[str, ...]
    """Human name of each polygon ('obstacle 2', 'the closed gap ...', 'the top wall')."""


def swept_shape(direction: int, step_m: float, robot: RobotParams) -> np.ndarray:
    """The body swept by one move along direction d from the origin: (L + s) x B rectangle (4, 2)."""
    heading = float(HEADINGS_RAD[direction])
    centre = (0.5 * step_m * math.cos(heading), 0.5 * step_m * math.sin(heading))
    return rectangle_corners(centre, heading, robot.length_m + step_m, robot.breadth_m)


def body_polygons(obstacles: Sequence[Obstacle], bridges: Sequence[Bridge],
                  map_size_m: tuple[float, float]) -> tuple[tuple[np.ndarray, ...], tuple[str, ...]]:
    """Polygons the body must keep clear of and their names."""
    polys = [o.corners_m() for o in obstacles] + [b.polygon_m for b in bridges] + wall_polygons(map_size_m)
    labels = ([f"obstacle {o.id}" for o in obstacles]
              + [f"the closed gap of {b.gap.describe()}" for b in bridges]
              + [f"the {name} wall" for name in WALL_NAMES])
    return tuple(polys), tuple(labels)


def body_layers(grid: Grid, obstacles: Sequence[Obstacle], bridges: Sequence[Bridge],
                robot: RobotParams, planner: PlannerParams) -> BodyLayers:
    """Per-heading move feasibility and turn-in-place room at every cell centroid."""
    polys, labels = body_polygons(obstacles, bridges, grid.map_size_m)
    packed = pack_polygons(list(polys))
    rows, cols = grid.shape
    clearance = planner.margin_m / 2.0
    move_ok = np.empty((8, rows, cols), dtype=np.bool_)
    for d in range(8):
        step = grid.cell_size_m * float(STEP_COST[d])
        # p is a valid start of the move iff dist(p, O (+) (-S)) >= margin/2 for every O
        reflected = -swept_shape(d, step, robot)
        sums = minkowski_batch(packed, reflected)
        move_ok[d] = ~rasterize_within(sums, (rows, cols), grid.cell_size_m, clearance)
        dr, dc = int(DIRECTIONS[d, 0]), int(DIRECTIONS[d, 1])
        # the move must also land on the grid
        if dr > 0:
            move_ok[d, rows - dr:, :] = False
        elif dr < 0:
            move_ok[d, :-dr, :] = False
        if dc > 0:
            move_ok[d, :, cols - dc:] = False
        elif dc < 0:
            move_ok[d, :, :-dc] = False
    rotate_ok = ~rasterize_within(packed, (rows, cols), grid.cell_size_m, robot.circumradius_m + clearance)
    blocked = rasterize_overlap([b.polygon_m for b in bridges], (rows, cols), grid.cell_size_m)
    return BodyLayers(move_ok=move_ok, rotate_ok=rotate_ok, blocked_gaps=blocked, polygons=polys, labels=labels)


# --------------------------------------------------------------------------- heading-aware search
# State s = cell * 8 + h, h = heading of the move that entered the cell (0..7, 45 deg each).
# From (c, h) the robot may move in direction d to c + DIRECTIONS[d] when move_ok[d, c];
# if d != h it first turns in place at c, which needs rotate_ok[c] and costs
# turn_cost * k where k = min(|d - h|, 8 - |d - h|) is the number of 45-degree steps.
# Cost of the move: STEP_COST[d] (1 or sqrt 2) + the turn. Heuristic: octile distance to
# the goal cell (turn costs are >= 0, so it stays admissible and consistent).


@kernel()
def _turn_steps(h: int, d: int) -> int:
    k = abs(d - h)
    return min(k, 8 - k)


@kernel("Tuple((int64[:, ::1], int64[::1], float64, int64))(boolean[:, :, ::1], boolean[:, ::1], int64, int64, int64, int64, int64, float64)")
def _shape_aware_kernel(move_ok: np.ndarray, rotate_ok: np.ndarray, sr: int, sc: int, sh: int,
                        gr: int, gc: int, turn_cost: float) -> tuple[np.ndarray, np.ndarray, float, int]:
    rows = rotate_ok.shape[0]
    cols = rotate_ok.shape[1]
    n = rows * cols * 8
    g = np.full(n, np.inf)
    parent_h = np.full(n, -1, dtype=np.int8)
    closed = np.zeros(n, dtype=np.bool_)
    dr = np.array([0, 1, 1, 1, 0, -1, -1, -1])
    dc = np.array([1, 1, 0, -1, -1, -1, 0, 1])
    step = np.array([1.0, math.sqrt(2.0), 1.0, math.sqrt(2.0), 1.0, math.sqrt(2.0), 1.0, math.sqrt(2.0)])
    k_diag = math.sqrt(2.0) - 1.0
    cap = 4096
    hn = np.empty(cap, dtype=np.int64)
    hf = np.empty(cap)
    hg = np.empty(cap)

    start = (sr * cols + sc) * 8 + sh
    g[start] = 0.0
    a0 = abs(gr - sr)
    b0 = abs(gc - sc)
    size = heap_push(hn, hf, hg, 0, start, (a0 + k_diag * b0 if a0 >= b0 else b0 + k_diag * a0), 0.0)
    expansions = 0
    goal_state = -1
    while size > 0:
        s, g_popped, size = heap_pop(hn, hf, hg, size)
        if closed[s] or g_popped > g[s]:
            continue
        closed[s] = True
        cell = s >> 3
        h = s & 7
        r = cell // cols
        c = cell - r * cols
        if r == gr and c == gc:
            goal_state = s
            break
        expansions += 1
        can_turn = rotate_ok[r, c]
        for d in range(8):
            if not move_ok[d, r, c]:
                continue
            k = _turn_steps(h, d)
            if k > 0 and not can_turn:
                continue
            nr = r + dr[d]
            nc = c + dc[d]
            ns = ((nr * cols + nc) << 3) + d
            if closed[ns]:
                continue
            ng = g[s] + step[d] + turn_cost * k
            if ng < g[ns]:
                g[ns] = ng
                parent_h[ns] = h
                if size >= hn.shape[0]:
                    hn, hf, hg = heap_grow(hn, hf, hg)
                a = abs(gr - nr)
                b = abs(gc - nc)
                size = heap_push(hn, hf, hg, size, ns, ng + (a + k_diag * b if a >= b else b + k_diag * a), ng)
    if goal_state < 0:
        return np.empty((0, 2), dtype=np.int64), np.empty(0, dtype=np.int64), np.inf, expansions
    count = 1
    s = goal_state
    while s != start:
        cell = s >> 3
        d = s & 7
        prev_cell = ((cell // cols) - dr[d]) * cols + (cell % cols) - dc[d]
        s = (prev_cell << 3) + parent_h[s]
        count += 1
    path = np.empty((count, 2), dtype=np.int64)
    heads = np.empty(count, dtype=np.int64)
    s = goal_state
    for i in range(count - 1, -1, -1):
        cell = s >> 3
        d = s & 7
        path[i, 0] = cell // cols
        path[i, 1] = cell % cols
        heads[i] = d
        if i > 0:
            prev_cell = ((cell // cols) - dr[d]) * cols + (cell % cols) - dc[d]
            s = (prev_cell << 3) + parent_h[s]
    return path, heads, g[goal_state], expansions


@kernel("boolean[:, ::1](boolean[:, :, ::1], boolean[:, ::1], int64[::1])")
def _flood_kernel(move_ok: np.ndarray, rotate_ok: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """Cells reachable (in any heading) from the seed states over the search's state graph."""
    rows = rotate_ok.shape[0]
    cols = rotate_ok.shape[1]
    seen = np.zeros(rows * cols * 8, dtype=np.bool_)
    queue = np.empty(rows * cols * 8, dtype=np.int64)
    head = 0
    tail = 0
    dr = np.array([0, 1, 1, 1, 0, -1, -1, -1])
    dc = np.array([1, 1, 0, -1, -1, -1, 0, 1])
    for s in seeds:
        if not seen[s]:
            seen[s] = True
            queue[tail] = s
            tail += 1
    reached = np.zeros((rows, cols), dtype=np.bool_)
    while head < tail:
        s = queue[head]
        head += 1
        cell = s >> 3
        h = s & 7
        r = cell // cols
        c = cell - r * cols
        reached[r, c] = True
        for d in range(8):
            if not move_ok[d, r, c] or (d != h and not rotate_ok[r, c]):
                continue
            ns = (((r + dr[d]) * cols + c + dc[d]) << 3) + d
            if not seen[ns]:
                seen[ns] = True
                queue[tail] = ns
                tail += 1
    return reached


def heading_index(theta_rad: float) -> int:
    """The nearest of the 8 search headings (0 = +x, CCW, 45 degrees each)."""
    return int(round(theta_rad / (math.pi / 4.0))) % 8


@dataclass(frozen=True)
class ShapeAwareResult:
    path_rc: np.ndarray
    """(N, 2) int (row, col)."""
    headings: np.ndarray
    """(N,) int heading index of the move into each node (node 0: the start heading)."""
    cost_cells: float
    """Length plus turn costs, in cell lengths."""
    expansions: int


def shape_aware_search(layers: BodyLayers, start_rc: tuple[int, int], start_heading: int,
                       goal_rc: tuple[int, int], turn_cost_per_45deg: float) -> ShapeAwareResult | None:
    """Heading-aware A* over (cell, heading) on precomputed body layers; None if no path."""
    path, heads, cost, expansions = compiled(_shape_aware_kernel)(
        layers.move_ok, layers.rotate_ok, int(start_rc[0]), int(start_rc[1]), int(start_heading),
        int(goal_rc[0]), int(goal_rc[1]), float(turn_cost_per_45deg))
    if len(path) == 0:
        return None
    heads[0] = start_heading
    return ShapeAwareResult(path, heads, float(cost), int(expansions))


def reachable_cells(layers: BodyLayers, seeds_rc_h: Sequence[tuple[int, int, int]]) -> np.ndarray:
    """(rows, cols) bool: cells the body can reach from seed states (row, col, heading)."""
    cols = layers.rotate_ok.shape[1]
    seeds = np.array([((r * cols + c) << 3) + h for r, c, h in seeds_rc_h], dtype=np.int64)
    return compiled(_flood_kernel)(layers.move_ok, layers.rotate_ok, seeds)


# --------------------------------------------------------------------------- the plan


@dataclass(frozen=True)
class PlanResult:
    """Both plans of one sensing and why the second was made."""

    grid: Grid
    astar_xy_m: np.ndarray | None
    """(N, 2) plain A* nodes (cell centroids, floor metres); None when plain A* found none."""
    shape_aware_xy_m: np.ndarray
    """(M, 2) the plan the robot follows (the shape-aware one, or the plain one when it is feasible)."""
    blocked_gaps: np.ndarray
    """(rows, cols) bool: cells filled by bridges over closed gaps."""
    gaps: tuple[Gap, ...]
    replanned: bool
    reason: str
    start: Pose2D
    goal_xy_m: tuple[float, float]
    astar_length_m: float = math.nan
    shape_aware_length_m: float = math.nan
    astar_rotations: int = 0
    astar_rotation_deg: float = 0.0
    shape_aware_rotations: int = 0
    shape_aware_rotation_deg: float = 0.0
    """Heading changes along the plan, counting the first turn from the start heading."""
    astar_expansions: int = 0
    shape_aware_expansions: int = 0
    bridges: tuple[Bridge, ...] = field(default=(), repr=False)
    method: str = "plain A*"
    """Which search made the followed plan: 'plain A*', 'any-angle' or 'lattice <cell> m' (the fallback)."""
    clearance_m: float = math.nan
    """Least clearance of the followed plan: the swept body of every straight move to the nearest
    obstacle, closed-gap bridge or wall, metres (the rule keeps >= margin/2)."""
    tolerance_m: float = 0.0
    """The execution tolerance the plan was asked to keep beyond margin/2 (``planner.tolerance_m``)."""
    margin_m: float = 0.0
    """``planner.margin_m`` the plan was made with."""

    @property
    def room_m(self) -> float:
        """What the plan leaves beyond margin/2 where it passes closest, metres."""
        return self.clearance_m - self.margin_m / 2.0

    def clearance_text(self) -> str:
        """See :func:`clearance_summary`."""
        return clearance_summary(self.clearance_m, self.margin_m, self.tolerance_m)


def clearance_summary(clearance_m: float, margin_m: float, tolerance_m: float) -> str:
    """'least clearance 0.056 m = margin/2 + 0.031 m (tolerance 0.030 m kept)', or 'not kept there'."""
    if not math.isfinite(clearance_m):
        return ""
    room = clearance_m - margin_m / 2.0
    kept = "kept" if room >= tolerance_m - 1e-4 else "not kept there"
    return f"least clearance {clearance_m:.3f} m = margin/2 + {room:.3f} m (tolerance {tolerance_m:.3f} m {kept})"


def _names(labels: Sequence[str], index: int) -> str:
    return labels[index] if 0 <= index < len(labels) else "an obstacle"


def _body_violation(path_rc: np.ndarray, start_heading: int, layers: BodyLayers, grid: Grid,
                    robot: RobotParams, planner: PlannerParams) -> str:
    """Why the body cannot follow a grid path ('' when it can)."""
    packed = pack_polygons(list(layers.polygons))
    heading = start_heading
    for i in range(len(path_rc) - 1):
        (r0, c0), (r1, c1) = path_rc[i], path_rc[i + 1]
        d = int(np.flatnonzero((DIRECTIONS[:, 0] == r1 - r0) & (DIRECTIONS[:, 1] == c1 - c0))[0])
        x, y = grid.world_from_cell(int(r0), int(c0))
        if d != heading and not layers.rotate_ok[r0, c0]:
            circle = rectangle_corners((x, y), 0.0, 1e-9, 1e-9)
            _, k = clearance_m(circle, *packed)
            return (f"plain A* path turns in place at ({x:.2f}, {y:.2f}) m where the robot's turning circle "
                    f"(radius {robot.circumradius_m:.3f} m + {planner.margin_m / 2:.3f} m) reaches "
                    f"{_names(layers.labels, k)}")
        if not layers.move_ok[d, r0, c0]:
            shape = swept_shape(d, grid.cell_size_m * float(STEP_COST[d]), robot) + np.array([x, y])
            dist, k = clearance_m(shape, *packed)
            return (f"plain A* path brings the robot's {robot.length_m:.2f} x {robot.breadth_m:.2f} m body "
                    f"{max(dist, 0.0):.3f} m from {_names(layers.labels, k)} near ({x:.2f}, {y:.2f}) m, "
                    f"closer than margin/2 = {planner.margin_m / 2:.3f} m")
        heading = d
    return ""


def _gap_crossed(nodes_xy_m: np.ndarray, bridges: Sequence[Bridge]) -> Bridge | None:
    for bridge in bridges:
        for i in range(len(nodes_xy_m) - 1):
            if polygon_distance_m(nodes_xy_m[i:i + 2], bridge.polygon_m) <= GEOM_EPS_M:
                return bridge
    return None


def _closed_gap_text(bridges: Sequence[Bridge], robot: RobotParams, planner: PlannerParams) -> str:
    widths = [b.gap.describe().replace(" m between", " m between", 1) for b in bridges]
    noun = "gap" if len(widths) == 1 else "gaps"
    verb = "is" if len(widths) == 1 else "are"
    return (f"{noun} of {' and '.join(widths)} {verb} narrower than robot {robot.footprint_m:.2f} m "
            f"+ margin {planner.margin_m:.2f} m")


def _check_ends(obstacles: Sequence[Obstacle], grid: Grid, start: Pose2D, goal_xy_m: tuple[float, float]) -> None:
    u, v = grid.map_size_m
    for label, xy in (("start", start.xy_m), ("goal", goal_xy_m)):
        if not all(math.isfinite(t) for t in xy):
            raise NoPathError(f"{label} outside the map: ({xy[0]}, {xy[1]}) is not a finite position")
        if not grid.contains(xy):
            raise NoPathError(f"{label} outside the map: ({xy[0]:.2f}, {xy[1]:.2f}) m is not inside the "
                              f"{u:g} x {v:g} m map")
    for label, xy in (("start", start.xy_m), ("goal", goal_xy_m)):
        for o in obstacles:
            if point_in_polygon(xy, o.corners_m()):
                raise NoPathError(f"{label} inside an obstacle: ({xy[0]:.2f}, {xy[1]:.2f}) m is inside obstacle {o.id}")


def _no_path_reason(layers: BodyLayers, bridges: Sequence[Bridge], gaps: Sequence[Gap], grid: Grid,
                    start_rc: tuple[int, int], start_h: int, goal_rc: tuple[int, int], start_reached: np.ndarray,
                    robot: RobotParams, planner: PlannerParams) -> tuple[str, NoPathCertificate]:
    """The reason text and its certificate, from the finest lattice searched."""
    packed = pack_polygons(list(layers.polygons))
    body = f"{robot.length_m:.2f} x {robot.breadth_m:.2f} m body"
    sr, sc = start_rc
    gr, gc = goal_rc
    cell = grid.cell_size_m
    first_moves = [d for d in range(8) if layers.move_ok[d, sr, sc] and (d == start_h or layers.rotate_ok[sr, sc])]
    if not first_moves:
        x, y = grid.world_from_cell(sr, sc)
        footprint = rectangle_corners((x, y), float(HEADINGS_RAD[start_h]), robot.length_m, robot.breadth_m)
        _, k = clearance_m(footprint, *packed)
        return (f"start too close to {_names(layers.labels, k)}: the robot's {body} cannot leave "
                f"({x:.2f}, {y:.2f}) m with {planner.margin_m / 2:.3f} m clearance",
                NoPathCertificate((), cell, False))
    rows, cols = grid.shape
    entries = [d for d in range(8)
               if 0 <= gr - DIRECTIONS[d, 0] < rows and 0 <= gc - DIRECTIONS[d, 1] < cols
               and layers.move_ok[d, gr - DIRECTIONS[d, 0], gc - DIRECTIONS[d, 1]]]
    if not entries:
        x, y = grid.world_from_cell(gr, gc)
        footprint = rectangle_corners((x, y), 0.0, robot.length_m, robot.breadth_m)
        _, k = clearance_m(footprint, *packed)
        return (f"goal too close to {_names(layers.labels, k)}: the robot's {body} does not fit at "
                f"({x:.2f}, {y:.2f}) m with {planner.margin_m / 2:.3f} m clearance",
                NoPathCertificate((), cell, False))
    goal_reached = reachable_cells(layers, [(gr, gc, h) for h in range(8)])
    reach = robot.circumradius_m + planner.margin_m + 2.0 * cell

    def borders_both(polygon: np.ndarray) -> bool:
        near = rasterize_within([polygon], grid.shape, cell, reach)
        return bool((near & start_reached).any() and (near & goal_reached).any())

    separating = tuple(b for b in bridges if borders_both(b.polygon_m))
    if separating:
        return ("goal enclosed: " + _closed_gap_text(separating, robot, planner),
                NoPathCertificate(tuple(b.gap for b in separating), cell, False))
    return (f"goal unreachable: no straight passage keeps the robot's {body} {planner.margin_m / 2:.3f} m clear "
            f"of obstacles and walls between places where its turning circle (radius {robot.circumradius_m:.3f} m "
            f"+ {planner.margin_m / 2:.3f} m) fits, on the any-angle roadmap or the heading lattice down to "
            f"{cell:g} m", NoPathCertificate((), cell, True))


class PlanNoPathError(NoPathError):
    """No path, with the :class:`NoPathCertificate` that shows why (tests verify it)."""

    def __init__(self, what: str, certificate: NoPathCertificate, *, hint: str = "") -> None:
        super().__init__(what, hint=hint)
        self.certificate = certificate


@dataclass(frozen=True)
class NoPathCertificate:
    """Why the body cannot reach the goal.

    ``closed_gaps``: the gaps narrower than ``M + margin`` (their bridges) that border both
    the region the body reaches from the start and the region it reaches from the goal, on
    the finest lattice searched (``cell_size_m``). Empty when the goal region is closed by
    obstacles and walls alone or by room to turn (``turn_blocked``).
    """

    closed_gaps: tuple[Gap, ...]
    cell_size_m: float
    turn_blocked: bool


REFINE_MIN_CELL_M = 0.03
"""Finest lattice the fallback search refines to when the any-angle roadmap finds no path."""


def _plain_taut(plain_rc: np.ndarray, layers: BodyLayers, grid: Grid, start: Pose2D, goal_xy_m: tuple[float, float],
                robot: RobotParams, planner: PlannerParams) -> np.ndarray | None:
    """The feasible plain path from the true start to the true goal, string-pulled; None if it cannot be joined."""
    nodes = grid.world_from_cells(plain_rc)
    pts = np.vstack([np.asarray(start.xy_m)[None, :], nodes[1:-1], np.asarray(goal_xy_m)[None, :]]) \
        if len(nodes) >= 2 else np.array([start.xy_m, goal_xy_m])
    polygons = polygon_set(layers.polygons, grid.map_size_m)
    radius = robot.circumradius_m + planner.margin_m / 2.0
    can_turn = points_clear(pts, radius_m=radius, polygons=polygons)
    taut = shortcut(pts, can_turn=can_turn, start_heading_rad=start.theta_rad, length_m=robot.length_m,
                    breadth_m=robot.breadth_m, clearance_m=planner.margin_m / 2.0, polygons=polygons)
    if not path_feasible(taut, start.theta_rad, robot, planner, polygons):
        return None
    if planner.tolerance_m > 0 and planner.clearance_weight > 0 and len(taut) > 2:
        # the clearance term moves the turning points off the corners (relax keeps the rule)
        taut = relax(taut, start_heading_rad=start.theta_rad, start_can_turn=bool(can_turn[0]),
                     length_m=robot.length_m, breadth_m=robot.breadth_m, clearance_m=planner.margin_m / 2.0,
                     turn_radius_m=radius, polygons=polygons, turn_weight_m_per_rad=0.0,
                     target_clearance_m=planner.margin_m / 2.0 + planner.tolerance_m,
                     clearance_weight=planner.clearance_weight)
    return taut


def path_feasible(nodes_xy_m: np.ndarray, start_heading_rad: float, robot: RobotParams, planner: PlannerParams,
                  polygons: PolygonSet) -> bool:
    """Does a polyline obey the shape rule: every segment's swept body and every turn's circle clear?"""
    pts = np.asarray(nodes_xy_m, dtype=np.float64).reshape(-1, 2)
    clearance = planner.margin_m / 2.0
    radius = robot.circumradius_m + clearance
    heading = start_heading_rad
    for i in range(len(pts) - 1):
        d = pts[i + 1] - pts[i]
        if float(np.hypot(*d)) <= GEOM_EPS_M:
            continue
        new = math.atan2(d[1], d[0])
        turn = abs(float(wrap_angle_rad(new - heading)))
        if turn > 1e-7 and not turn_clear(pts[i], radius_m=radius, polygons=polygons):
            return False
        if not segment_clear(pts[i], pts[i + 1], length_m=robot.length_m, breadth_m=robot.breadth_m,
                             clearance_m=clearance, polygons=polygons):
            return False
        heading = new
    return True


def _anyangle_plan(polys: Sequence[np.ndarray], n_corner_polys: int, gaps: Sequence[Gap], start: Pose2D,
                   goal_xy_m: tuple[float, float], map_size_m: tuple[float, float], robot: RobotParams,
                   planner: PlannerParams) -> AnyAngleResult | None:
    clearance = planner.margin_m / 2.0
    radius = robot.circumradius_m + clearance
    narrow = [(np.array(g.points_m[0]), np.array(g.points_m[1])) for g in gaps
              if g.passable and g.width_m < 2.0 * radius + GAP_NODE_SLACK_M]
    weighted = planner.tolerance_m > 0 and planner.clearance_weight > 0
    roadmap = build_roadmap(start.xy_m, start.theta_rad, goal_xy_m, polys, polys[:n_corner_polys], map_size_m,
                            narrow, turn_radius_m=radius, tolerance_m=planner.tolerance_m if weighted else 0.0)
    # turn cost: turn_cost_per_45deg cell lengths per 45 degrees, as in the lattice search
    per_rad = planner.turn_cost_per_45deg * planner.cell_size_m / (math.pi / 4.0)
    return anyangle_search(roadmap, start.theta_rad, length_m=robot.length_m, breadth_m=robot.breadth_m,
                           clearance_m=clearance, turn_cost_m_per_rad=per_rad,
                           target_clearance_m=clearance + planner.tolerance_m if weighted else 0.0,
                           clearance_weight=planner.clearance_weight if weighted else 0.0)


def _unjoinable_reason(layers: BodyLayers, start: Pose2D, robot: RobotParams, planner: PlannerParams,
                       polygons: PolygonSet) -> str:
    """Why the lattice's centroid path cannot be joined to the true start pose (or goal)."""
    x, y = start.xy_m
    packed = pack_polygons(list(layers.polygons))
    _, k = clearance_m(rectangle_corners((x, y), 0.0, 1e-9, 1e-9), *packed)
    radius = robot.circumradius_m + planner.margin_m / 2.0
    if not turn_clear(start.xy_m, radius_m=radius, polygons=polygons):
        return (f"start too close to {_names(layers.labels, k)}: at ({x:.2f}, {y:.2f}) m the robot can neither turn in "
                f"place (turning circle radius {robot.circumradius_m:.3f} m + {planner.margin_m / 2:.3f} m) nor drive "
                f"along its heading of {math.degrees(start.theta_rad):.0f} deg to a place where it can")
    return (f"goal unreachable: no straight move keeps the robot's {robot.length_m:.2f} x {robot.breadth_m:.2f} m body "
            f"{planner.margin_m / 2:.3f} m clear on the way into the goal")


def _lattice_plan(obstacles: Sequence[Obstacle], bridges: Sequence[Bridge], gaps: Sequence[Gap], grid0: Grid,
                  layers0: BodyLayers, start: Pose2D, goal_xy_m: tuple[float, float], robot: RobotParams,
                  planner: PlannerParams) -> tuple[np.ndarray, int, float]:
    """The heading lattice at the planner's cells, then halved down to REFINE_MIN_CELL_M; raises with a certificate.

    A lattice path runs between cell centroids; it counts only when it joins the true start
    pose and the true goal under the rule (checked exactly), so every answer is a path of
    the real robot.
    """
    grid, layers = grid0, layers0
    start_h = heading_index(start.theta_rad)
    polygons = polygon_set(layers0.polygons, grid0.map_size_m)
    unjoinable = False
    while True:
        start_rc = grid.cell_from_world(start.xy_m)
        goal_rc = grid.cell_from_world(goal_xy_m)
        start_reached = reachable_cells(layers, [(start_rc[0], start_rc[1], start_h)])
        if start_reached[goal_rc]:
            result = shape_aware_search(layers, start_rc, start_h, goal_rc, planner.turn_cost_per_45deg)
            if result is not None:
                cells = grid.world_from_cells(result.path_rc)
                ends = (np.asarray(start.xy_m)[None, :], np.asarray(goal_xy_m)[None, :])
                for joined in (np.vstack([ends[0], cells[1:-1], ends[1]]), np.vstack([ends[0], cells, ends[1]])):
                    keep = np.concatenate(([True], np.hypot(*np.diff(joined, axis=0).T) > GEOM_EPS_M))
                    if path_feasible(joined[keep], start.theta_rad, robot, planner, polygons):
                        return joined[keep], result.expansions, grid.cell_size_m
                unjoinable = True
        finer = grid.cell_size_m / 2.0
        if finer < REFINE_MIN_CELL_M - GEOM_EPS_M:
            if unjoinable:
                raise PlanNoPathError(_unjoinable_reason(layers0, start, robot, planner, polygons),
                                      NoPathCertificate((), grid.cell_size_m, True))
            reason, cert = _no_path_reason(layers, bridges, gaps, grid, start_rc, start_h, goal_rc, start_reached,
                                           robot, planner)
            raise PlanNoPathError(reason, cert)
        grid = grid_from_obstacles(obstacles, grid.map_size_m, finer)
        layers = body_layers(grid, obstacles, bridges, robot, planner)


def plan_clearance_m(nodes_xy_m: np.ndarray, robot: RobotParams, polygons: PolygonSet, cap_m: float = 1.0) -> float:
    """Least clearance (metres, at most ``cap_m``) of the swept body along a polyline's straight moves."""
    pts = np.asarray(nodes_xy_m, dtype=np.float64).reshape(-1, 2)
    best = cap_m
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        if float(np.hypot(*(b - a))) > GEOM_EPS_M:
            best = min(best, segment_clearance(a, b, length_m=robot.length_m, breadth_m=robot.breadth_m, cap_m=cap_m,
                                               polygons=polygons))
    return best


def plan_paths(obstacles: Sequence[Obstacle], map_size_m: tuple[float, float], start: Pose2D,
               goal_xy_m: tuple[float, float], robot: RobotParams, planner: PlannerParams) -> PlanResult:
    """Plain A*, the body check, and the shape-aware re-plan when the body cannot follow.

    All positions in floor metres. Step 1 is plain A* on the cells. When its path is
    feasible for the body it is kept (joined to the true start and goal and string-pulled
    through the nodes where the body may turn). Otherwise the re-plan is the any-angle
    search of :mod:`sanav_replay.planning.anyangle` from the true start pose to the true
    goal; when its roadmap has no path, the heading lattice at the planner's cells and then
    finer ones (down to :data:`REFINE_MIN_CELL_M`). Raises :class:`PlanNoPathError` (a
    :class:`NoPathError`) naming the reason and carrying its certificate when the robot
    cannot reach the goal (start or goal outside the map or inside an obstacle, goal
    enclosed by gaps narrower than ``M + margin``, no room for the body).

    The result carries the plan's least clearance (``clearance_m``, ``room_m``): with
    ``planner.tolerance_m`` and ``planner.clearance_weight`` > 0 the plan keeps margin/2 +
    tolerance wherever that costs little length (see docs/clearance.md).
    """
    result = _plan_paths(obstacles, map_size_m, start, goal_xy_m, robot, planner)
    polys, _ = body_polygons(tuple(obstacles), result.bridges, result.grid.map_size_m)
    clearance = plan_clearance_m(result.shape_aware_xy_m, robot, polygon_set(polys, result.grid.map_size_m))
    return replace(result, clearance_m=clearance, tolerance_m=planner.tolerance_m, margin_m=planner.margin_m)


def _plan_paths(obstacles: Sequence[Obstacle], map_size_m: tuple[float, float], start: Pose2D,
                goal_xy_m: tuple[float, float], robot: RobotParams, planner: PlannerParams) -> PlanResult:
    """The plan itself; :func:`plan_paths` adds its least clearance."""
    obstacles = tuple(obstacles)
    grid = grid_from_obstacles(obstacles, map_size_m, planner.cell_size_m)
    goal_xy_m = (float(goal_xy_m[0]), float(goal_xy_m[1]))
    _check_ends(obstacles, grid, start, goal_xy_m)
    start_rc = grid.cell_from_world(start.xy_m)
    goal_rc = grid.cell_from_world(goal_xy_m)
    start_h = heading_index(start.theta_rad)

    # step 1: plain A* on the cells
    plain: AStarResult | None = None
    plain_error = ""
    try:
        plain = astar(grid.occupied, start_rc, goal_rc)
    except NoPathError as err:
        plain_error = str(err)
    astar_xy = grid.world_from_cells(plain.path_rc) if plain is not None else None

    # step 3: the robot's shape
    gaps, bridges = compute_gaps(obstacles, grid.map_size_m, robot, planner)
    layers = body_layers(grid, obstacles, bridges, robot, planner)

    common = dict(grid=grid, astar_xy_m=astar_xy, blocked_gaps=layers.blocked_gaps, gaps=gaps, start=start,
                  goal_xy_m=goal_xy_m, bridges=bridges)
    plain_stats: dict[str, float | int] = {}
    if plain is not None and astar_xy is not None:
        count, total = rotation_summary(astar_xy, start.theta_rad)
        plain_stats = dict(astar_length_m=path_length_m(astar_xy), astar_rotations=count,
                           astar_rotation_deg=total, astar_expansions=plain.expansions)
        crossed = _gap_crossed(astar_xy, bridges)
        if crossed is not None:
            why = (f"plain A* path passes the {crossed.gap.describe().replace(' m between', ' m gap between', 1)}, "
                   f"narrower than robot {robot.footprint_m:.2f} m + margin {planner.margin_m:.2f} m")
        else:
            why = _body_violation(plain.path_rc, start_h, layers, grid, robot, planner)
        if not why:
            followed = _plain_taut(plain.path_rc, layers, grid, start, goal_xy_m, robot, planner)
            if followed is None:
                followed = astar_xy
            f_count, f_total = rotation_summary(followed, start.theta_rad)
            return PlanResult(shape_aware_xy_m=followed, replanned=False,
                              reason="plain A* path is feasible for the robot's body; no re-plan",
                              shape_aware_length_m=path_length_m(followed),
                              shape_aware_rotations=f_count, shape_aware_rotation_deg=f_total,
                              **plain_stats, **common)  # type: ignore[arg-type]
    else:
        why = f"plain A* found no path ({plain_error})"
    if not planner.shape_aware:
        if plain is None or astar_xy is None:
            raise NoPathError(why)
        return PlanResult(shape_aware_xy_m=astar_xy, replanned=False, reason=why + " (shape-aware re-planning off)",
                          shape_aware_length_m=plain_stats["astar_length_m"],  # type: ignore[arg-type]
                          shape_aware_rotations=plain_stats["astar_rotations"],  # type: ignore[arg-type]
                          shape_aware_rotation_deg=plain_stats["astar_rotation_deg"],  # type: ignore[arg-type]
                          **plain_stats, **common)  # type: ignore[arg-type]

    n_corner = len(obstacles) + len(bridges)
    found = _anyangle_plan(layers.polygons, n_corner, gaps, start, goal_xy_m, grid.map_size_m, robot, planner)
    if found is not None:
        nodes, expansions, method = found.path_xy_m, found.expansions, "any-angle"
    else:
        nodes, expansions, cell = _lattice_plan(obstacles, bridges, gaps, grid, layers, start, goal_xy_m, robot,
                                                planner)
        method = f"lattice {cell:g} m"
    count, total = rotation_summary(nodes, start.theta_rad)
    return PlanResult(shape_aware_xy_m=nodes, replanned=True, reason=why,
                      shape_aware_length_m=path_length_m(nodes), shape_aware_rotations=count,
                      shape_aware_rotation_deg=total, shape_aware_expansions=expansions, method=method,
                      **plain_stats, **common)  # type: ignore[arg-type]
