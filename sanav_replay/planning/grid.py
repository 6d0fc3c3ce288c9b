"""The occupancy grid and the planar geometry every planning stage shares (floor metres).

Frame ``floor`` (see :mod:`sanav_replay.world`): origin at the map's lower-left corner,
x along the length U, y along the breadth V. The grid's row 0 lies at y = 0 (floor frame,
NOT image frame): cell ``(row, col)`` covers ``[col*c, (col+1)*c] x [row*c, (row+1)*c]``
for cell size ``c``, and every path node is a cell centroid
``((col + 1/2) c, (row + 1/2) c)``. :meth:`Grid.cell_from_world` and
:meth:`Grid.world_from_cell` are the one place that converts between the two.

A cell is occupied when an obstacle polygon overlaps its *interior*: touching an edge or a
corner does not occupy it (separating-axis test with a strict overlap of more than
:data:`GEOM_EPS_M`).

The geometry (all convex polygons as counter-clockwise ``(V, 2)`` vertex arrays in metres)
is exact: point-segment distances, separating-axis intersection tests, convex hulls and
Minkowski sums. The raster kernels are numba nopython functions (compiled ahead of time, or by
numba's JIT: :mod:`sanav_replay.planning.kernels`) because the shape-aware planner evaluates
them for every cell and heading.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sanav_replay.errors import BadInputError
from sanav_replay.planning.kernels import compiled, kernel
from sanav_replay.world import Obstacle

GEOM_EPS_M = 1e-9
"""Tolerance of every geometric comparison (metres): 'at least d' means >= d - GEOM_EPS_M."""

WALL_THICKNESS_M = 10.0
"""Thickness of the four wall polygons placed just outside the map (any value > the robot)."""

WALL_NAMES = ("bottom", "right", "top", "left")


# --------------------------------------------------------------------------- the grid


@dataclass(frozen=True)
class Grid:
    """Occupancy on square cells; row 0 at y = 0 (floor frame, not image frame)."""

    occupied: np.ndarray
    """(rows, cols) bool; True where an obstacle overlaps the cell's interior."""
    cell_size_m: float
    map_size_m: tuple[float, float]
    """(U, V) map length along x and breadth along y, metres."""

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.occupied.shape[0]), int(self.occupied.shape[1]))

    def contains(self, xy_m: Sequence[float] | np.ndarray) -> bool:
        """True when the floor point lies inside the map (boundary included)."""
        x, y = float(xy_m[0]), float(xy_m[1])
        u, v = self.map_size_m
        return -GEOM_EPS_M <= x <= u + GEOM_EPS_M and -GEOM_EPS_M <= y <= v + GEOM_EPS_M

    def cell_from_world(self, xy_m: Sequence[float] | np.ndarray) -> tuple[int, int]:
        """(row, col) of the cell holding a floor point (metres).

        ``col = floor(x / c)``, ``row = floor(y / c)`` with a 1e-9 cell nudge so that points
        exactly on a cell edge (1.2 m on a 0.12 m grid) land in the cell above / right
        regardless of rounding; points on the far map edge belong to the last cell. Points
        outside the map give indices outside the grid (check :meth:`contains`).
        """
        rows, cols = self.shape
        col = math.floor(float(xy_m[0]) / self.cell_size_m + 1e-9)
        row = math.floor(float(xy_m[1]) / self.cell_size_m + 1e-9)
        if self.contains(xy_m):
            col = min(max(col, 0), cols - 1)
            row = min(max(row, 0), rows - 1)
        return (row, col)

    def world_from_cell(self, row: int, col: int) -> tuple[float, float]:
        """The floor point (metres) of a cell's centroid."""
        return ((col + 0.5) * self.cell_size_m, (row + 0.5) * self.cell_size_m)

    def world_from_cells(self, rc: np.ndarray) -> np.ndarray:
        """Centroids (N, 2) metres of cells given as (N, 2) (row, col)."""
        rc = np.asarray(rc, dtype=np.float64).reshape(-1, 2)
        return np.column_stack(((rc[:, 1] + 0.5) * self.cell_size_m, (rc[:, 0] + 0.5) * self.cell_size_m))

    def cells_from_world(self, xy_m: np.ndarray) -> np.ndarray:
        """(N, 2) int (row, col) of floor points; the vector form of :meth:`cell_from_world`."""
        return np.array([self.cell_from_world(p) for p in np.asarray(xy_m, dtype=float).reshape(-1, 2)],
                        dtype=np.int64).reshape(-1, 2)


def grid_shape(map_size_m: tuple[float, float], cell_size_m: float) -> tuple[int, int]:
    """(rows, cols) covering the map; a partial last cell counts as a cell."""
    if not (cell_size_m > 0 and math.isfinite(cell_size_m)):
        raise BadInputError(f"cell size {cell_size_m} m is not a positive number",
                            hint="use e.g. 0.12 or 0.15 (planner.cell_size_m)")
    u, v = map_size_m
    if not (u > 0 and v > 0):
        raise BadInputError(f"map size {u} x {v} m is not positive", hint="give the map's length and breadth")
    cols = math.ceil(u / cell_size_m - 1e-9)
    rows = math.ceil(v / cell_size_m - 1e-9)
    return rows, cols


def grid_from_obstacles(obstacles: Sequence[Obstacle], map_size_m: tuple[float, float],
                        cell_size_m: float) -> Grid:
    """Rasterise obstacles (floor metres) on cells of ``cell_size_m``.

    A cell is occupied when an obstacle overlaps its interior (edge contact is not
    occupancy). Cells whose centroid lies outside the map (a partial last row/column)
    are occupied as well.
    """
    rows, cols = grid_shape(map_size_m, cell_size_m)
    occupied = np.zeros((rows, cols), dtype=np.bool_)
    if obstacles:
        polys, nverts = pack_polygons([o.corners_m() for o in obstacles])
        compiled(_rasterize_overlap)(polys, nverts, cell_size_m, occupied)
    u, v = map_size_m
    centres_x = (np.arange(cols) + 0.5) * cell_size_m
    centres_y = (np.arange(rows) + 0.5) * cell_size_m
    occupied[:, centres_x > u + GEOM_EPS_M] = True
    occupied[centres_y > v + GEOM_EPS_M, :] = True
    return Grid(occupied=occupied, cell_size_m=float(cell_size_m), map_size_m=(float(u), float(v)))


# --------------------------------------------------------------------------- polygons


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (Andrew's monotone chain) of (N, 2) points.

    Collinear points are dropped; degenerate input gives 1 or 2 vertices.
    """
    pts = np.unique(np.asarray(points, dtype=np.float64).reshape(-1, 2), axis=0)
    if len(pts) <= 2:
        return pts
    # coordinates within GEOM_EPS_M of each other made equal (a vertex and its foot on another
    # polygon come out an ulp apart): a point an ulp off a line through two others makes the
    # chain's collinearity tolerance drop a true hull vertex
    for axis in (0, 1):
        values = pts[:, axis]
        order = np.argsort(values, kind="stable")
        base = values[order[0]]
        for k in order[1:]:
            if values[k] - base <= GEOM_EPS_M:
                values[k] = base
            else:
                base = values[k]
    pts = np.unique(pts, axis=0)
    if len(pts) <= 2:
        return pts

    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    lower: list[np.ndarray] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 1e-15:
            lower.pop()
        lower.append(p)
    upper: list[np.ndarray] = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 1e-15:
            upper.pop()
        upper.append(p)
    hull = np.array(lower[:-1] + upper[:-1])
    return hull if len(hull) >= 2 else pts[:2]


def minkowski_sum(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A (+) B = {p + q} of two convex polygons: the hull of all vertex sums (CCW)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 2)
    return convex_hull((a[:, None, :] + b[None, :, :]).reshape(-1, 2))


def rectangle_corners(center_xy_m: Sequence[float], heading_rad: float, length_m: float,
                      breadth_m: float) -> np.ndarray:
    """(4, 2) CCW corners of a rectangle of ``length_m`` along ``heading_rad``, ``breadth_m`` across."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    hl, hb = length_m / 2.0, breadth_m / 2.0
    local = np.array([[-hl, -hb], [hl, -hb], [hl, hb], [-hl, hb]])
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(center_xy_m, dtype=np.float64)


def footprint_corners(center_xy_m: Sequence[float], heading_rad: float, length_m: float,
                      breadth_m: float) -> np.ndarray:
    """The robot body L x B at a pose: (4, 2) CCW corners, length along the heading."""
    return rectangle_corners(center_xy_m, heading_rad, length_m, breadth_m)


def wall_polygons(map_size_m: tuple[float, float]) -> list[np.ndarray]:
    """The four walls as rectangles just outside the map, in :data:`WALL_NAMES` order.

    Distances from points inside the map to these equal the distances to the wall lines.
    """
    u, v = map_size_m
    t = WALL_THICKNESS_M
    boxes = [
        (-t, -t, u + t, 0.0),      # bottom: y <= 0
        (u, -t, u + t, v + t),     # right: x >= U
        (-t, v, u + t, v + t),     # top: y >= V
        (-t, -t, 0.0, v + t),      # left: x <= 0
    ]
    return [np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]) for x0, y0, x1, y1 in boxes]


def pack_polygons(polygons: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Pad convex polygons into ``(K, Vmax, 2)`` float64 plus their vertex counts ``(K,)``."""
    k = len(polygons)
    vmax = max((len(p) for p in polygons), default=1)
    polys = np.zeros((k, max(vmax, 1), 2), dtype=np.float64)
    nverts = np.zeros(k, dtype=np.int64)
    for i, p in enumerate(polygons):
        p = np.asarray(p, dtype=np.float64).reshape(-1, 2)
        polys[i, : len(p)] = p
        nverts[i] = len(p)
    return polys, nverts


def polygon_distance_m(a: np.ndarray, b: np.ndarray) -> float:
    """Euclidean distance between two convex polygons (0 when they touch or overlap)."""
    a = np.ascontiguousarray(a, dtype=np.float64).reshape(-1, 2)
    b = np.ascontiguousarray(b, dtype=np.float64).reshape(-1, 2)
    return float(compiled(_convex_distance)(a, len(a), b, len(b)))


def closest_points_m(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A closest pair (point on A, point on B) of two disjoint convex polygons.

    Where the closest features are parallel edges, the pair is the middle of their overlap
    (so the segment between them lies across the middle of the gap).
    """
    a = np.ascontiguousarray(a, dtype=np.float64).reshape(-1, 2)
    b = np.ascontiguousarray(b, dtype=np.float64).reshape(-1, 2)
    out = compiled(_closest_pair_mean)(a, b)
    return out[0].copy(), out[1].copy()


@kernel("float64[:, ::1](float64[:, ::1], float64[:, ::1])")
def _closest_pair_mean(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean of all closest (point on a, point on b) vertex-to-edge pairs (ties within 1e-12 m)."""
    best = math.inf
    acc = np.zeros((2, 2))
    count = 0
    for flip in range(2):
        src = b if flip else a
        dst = a if flip else b
        n = dst.shape[0]
        for i in range(src.shape[0]):
            px, py = src[i, 0], src[i, 1]
            for j in range(n):
                k = (j + 1) % n
                dx = dst[k, 0] - dst[j, 0]
                dy = dst[k, 1] - dst[j, 1]
                den = dx * dx + dy * dy
                t = 0.0
                if den > 0.0:
                    t = min(max(((px - dst[j, 0]) * dx + (py - dst[j, 1]) * dy) / den, 0.0), 1.0)
                qx = dst[j, 0] + t * dx
                qy = dst[j, 1] + t * dy
                d = math.sqrt((px - qx) ** 2 + (py - qy) ** 2)
                if d < best - 1e-12:
                    best = d
                    acc[:] = 0.0
                    count = 0
                if d <= best + 1e-12:
                    # (point on a, point on b)
                    if flip:
                        acc[0, 0] += qx
                        acc[0, 1] += qy
                        acc[1, 0] += px
                        acc[1, 1] += py
                    else:
                        acc[0, 0] += px
                        acc[0, 1] += py
                        acc[1, 0] += qx
                        acc[1, 1] += qy
                    count += 1
    return acc / max(count, 1)


def _closest_on_segment(p: np.ndarray, s0: np.ndarray, s1: np.ndarray) -> np.ndarray:
    d = s1 - s0
    den = float(d @ d)
    t = 0.0 if den == 0.0 else min(max(float((p - s0) @ d) / den, 0.0), 1.0)
    return s0 + t * d


def point_in_polygon(xy_m: Sequence[float], poly: np.ndarray) -> bool:
    """True when the point is inside or on a convex CCW polygon (3+ vertices)."""
    p = np.ascontiguousarray(poly, dtype=np.float64).reshape(-1, 2)
    return len(p) >= 3 and bool(compiled(_point_polygon_distance)(float(xy_m[0]), float(xy_m[1]), p, len(p)) <= GEOM_EPS_M)


def clearance_m(shape: np.ndarray, polys: np.ndarray, nverts: np.ndarray) -> tuple[float, int]:
    """(distance, index) of the nearest packed polygon to a convex shape (inf, -1 if none)."""
    s = np.ascontiguousarray(shape, dtype=np.float64).reshape(-1, 2)
    return compiled(_min_distance)(s, len(s), polys, nverts)


def clearances_m(shapes: np.ndarray, polys: np.ndarray, nverts: np.ndarray) -> np.ndarray:
    """Distance from each of (S, V, 2) convex shapes to the nearest packed polygon, (S,)."""
    shapes = np.ascontiguousarray(shapes, dtype=np.float64)
    return compiled(_min_distances)(shapes, polys, nverts)


# --------------------------------------------------------------------------- numba kernels
# Point-segment distance: with d = b - a, t = clamp(((p - a) . d) / |d|^2, 0, 1),
# the distance is |p - (a + t d)|. A point is inside a CCW convex polygon when it is on
# the left of (or on) every edge: cross(b - a, p - a) >= 0.


@kernel()
def _seg_dist(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    dx = bx - ax
    dy = by - ay
    den = dx * dx + dy * dy
    t = 0.0
    if den > 0.0:
        t = ((px - ax) * dx + (py - ay) * dy) / den
        t = min(max(t, 0.0), 1.0)
    ex = px - (ax + t * dx)
    ey = py - (ay + t * dy)
    return math.sqrt(ex * ex + ey * ey)


@kernel()
def _inside_convex(px: float, py: float, poly: np.ndarray, n: int) -> bool:
    if n < 3:
        return False
    for i in range(n):
        j = (i + 1) % n
        ax, ay = poly[i, 0], poly[i, 1]
        bx, by = poly[j, 0], poly[j, 1]
        if (bx - ax) * (py - ay) - (by - ay) * (px - ax) < 0.0:
            return False
    return True


@kernel("float64(float64, float64, float64[:, ::1], int64)")
def _point_polygon_distance(px: float, py: float, poly: np.ndarray, n: int) -> float:
    """Distance from a point to a convex polygon; 0 inside."""
    if _inside_convex(px, py, poly, n):
        return 0.0
    best = math.inf
    for i in range(n):
        j = (i + 1) % n
        d = _seg_dist(px, py, poly[i, 0], poly[i, 1], poly[j, 0], poly[j, 1])
        if d < best:
            best = d
    return best


@kernel()
def _separated(p: np.ndarray, np_: int, q: np.ndarray, nq: int, strict_eps: float) -> bool:
    """Separating-axis test over the edge normals of both convex polygons.

    True when some axis separates the projections with an overlap <= strict_eps (so with a
    positive eps, shapes that merely touch count as separated; with a negative one they
    intersect).
    """
    for shape in range(2):
        a = p if shape == 0 else q
        na = np_ if shape == 0 else nq
        for i in range(na):
            j = (i + 1) % na
            nx = -(a[j, 1] - a[i, 1])
            ny = a[j, 0] - a[i, 0]
            norm = math.sqrt(nx * nx + ny * ny)
            if norm == 0.0:
                continue
            nx /= norm
            ny /= norm
            pmin, pmax = math.inf, -math.inf
            for k in range(np_):
                v = p[k, 0] * nx + p[k, 1] * ny
                pmin = min(pmin, v)
                pmax = max(pmax, v)
            qmin, qmax = math.inf, -math.inf
            for k in range(nq):
                v = q[k, 0] * nx + q[k, 1] * ny
                qmin = min(qmin, v)
                qmax = max(qmax, v)
            if min(pmax, qmax) - max(pmin, qmin) <= strict_eps:
                return True
    return False


@kernel("float64(float64[:, ::1], int64, float64[:, ::1], int64)")
def _convex_distance(p: np.ndarray, np_: int, q: np.ndarray, nq: int) -> float:
    """Distance between convex polygons: 0 if they intersect (SAT finds no separating
    axis), else the smallest vertex-to-edge distance in either direction (for disjoint
    convex polygons one closest point is always a vertex)."""
    if not _separated(p, np_, q, nq, -1e-12):  # touching (zero overlap) is not separated
        return 0.0
    best = math.inf
    for i in range(np_):
        for j in range(nq):
            k = (j + 1) % nq
            d = _seg_dist(p[i, 0], p[i, 1], q[j, 0], q[j, 1], q[k, 0], q[k, 1])
            best = min(best, d)
    for i in range(nq):
        for j in range(np_):
            k = (j + 1) % np_
            d = _seg_dist(q[i, 0], q[i, 1], p[j, 0], p[j, 1], p[k, 0], p[k, 1])
            best = min(best, d)
    return best


@kernel()
def _bounds(pts: np.ndarray, n: int) -> tuple[float, float, float, float]:
    """Axis-aligned bounds (xmin, ymin, xmax, ymax) of the first n points of a (V, 2) array."""
    x0, y0, x1, y1 = math.inf, math.inf, -math.inf, -math.inf
    for i in range(n):
        x0 = min(x0, pts[i, 0])
        y0 = min(y0, pts[i, 1])
        x1 = max(x1, pts[i, 0])
        y1 = max(y1, pts[i, 1])
    return x0, y0, x1, y1


@kernel("Tuple((float64, int64))(float64[:, ::1], int64, float64[:, :, ::1], int64[::1])")
def _min_distance(shape: np.ndarray, ns: int, polys: np.ndarray, nverts: np.ndarray) -> tuple[float, int]:
    best = math.inf
    arg = -1
    sx0, sy0, sx1, sy1 = _bounds(shape, ns)
    for k in range(polys.shape[0]):
        n = nverts[k]
        # cheap lower bound from the bounding boxes before the exact test
        px0, py0, px1, py1 = _bounds(polys[k], n)
        gx = max(0.0, max(px0 - sx1, sx0 - px1))
        gy = max(0.0, max(py0 - sy1, sy0 - py1))
        if math.sqrt(gx * gx + gy * gy) >= best:
            continue
        d = _convex_distance(shape, ns, polys[k], n)
        if d < best:
            best = d
            arg = k
    return best, arg


@kernel("float64[::1](float64[:, :, ::1], float64[:, :, ::1], int64[::1])")
def _min_distances(shapes: np.ndarray, polys: np.ndarray, nverts: np.ndarray) -> np.ndarray:
    out = np.empty(shapes.shape[0])
    for s in range(shapes.shape[0]):
        out[s] = _min_distance(shapes[s], shapes.shape[1], polys, nverts)[0]
    return out


@kernel("void(float64[:, :, ::1], int64[::1], float64, boolean[:, ::1])")
def _rasterize_overlap(polys: np.ndarray, nverts: np.ndarray, cell: float, out: np.ndarray) -> None:
    """Mark cells whose interior a polygon overlaps (overlap > GEOM_EPS_M on every axis)."""
    rows, cols = out.shape
    square = np.empty((4, 2))
    for k in range(polys.shape[0]):
        n = nverts[k]
        x0, y0, x1, y1 = _bounds(polys[k], n)
        c0 = max(int(math.floor(x0 / cell)) - 1, 0)
        c1 = min(int(math.floor(x1 / cell)) + 1, cols - 1)
        r0 = max(int(math.floor(y0 / cell)) - 1, 0)
        r1 = min(int(math.floor(y1 / cell)) + 1, rows - 1)
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                if out[r, c]:
                    continue
                square[0, 0] = c * cell
                square[0, 1] = r * cell
                square[1, 0] = (c + 1) * cell
                square[1, 1] = r * cell
                square[2, 0] = (c + 1) * cell
                square[2, 1] = (r + 1) * cell
                square[3, 0] = c * cell
                square[3, 1] = (r + 1) * cell
                if not _separated(square, 4, polys[k], n, 1e-9):
                    out[r, c] = True


@kernel("void(float64[:, :, ::1], int64[::1], float64, float64, boolean[:, ::1])")
def _rasterize_within(polys: np.ndarray, nverts: np.ndarray, cell: float, clearance: float,
                      out: np.ndarray) -> None:
    """Mark cells whose *centroid* is closer than ``clearance - GEOM_EPS_M`` to a polygon.

    This is the sub-cell-exact test of the shape-aware planner: with polygons that are
    Minkowski sums of obstacles and the (reflected) robot shape, a marked centroid is a
    pose where the body would come closer than ``clearance`` to the obstacle.
    """
    rows, cols = out.shape
    for k in range(polys.shape[0]):
        n = nverts[k]
        x0, y0, x1, y1 = _bounds(polys[k], n)
        c0 = max(int(math.floor((x0 - clearance) / cell)) - 1, 0)
        c1 = min(int(math.floor((x1 + clearance) / cell)) + 1, cols - 1)
        r0 = max(int(math.floor((y0 - clearance) / cell)) - 1, 0)
        r1 = min(int(math.floor((y1 + clearance) / cell)) + 1, rows - 1)
        if c0 > c1 or r0 > r1:
            continue
        for r in range(r0, r1 + 1):
            py = (r + 0.5) * cell
            for c in range(c0, c1 + 1):
                if out[r, c]:
                    continue
                px = (c + 0.5) * cell
                if _point_polygon_distance(px, py, polys[k], n) < clearance - 1e-9:
                    out[r, c] = True


def rasterize_within(polygons: Sequence[np.ndarray] | tuple[np.ndarray, np.ndarray],
                     shape: tuple[int, int], cell_size_m: float, clearance_m_: float) -> np.ndarray:
    """(rows, cols) bool: cell centroids closer than ``clearance_m_`` to any polygon."""
    out = np.zeros(shape, dtype=np.bool_)
    if isinstance(polygons, tuple):
        polys, nverts = polygons
    else:
        if not polygons:
            return out
        polys, nverts = pack_polygons(polygons)
    if len(nverts):
        compiled(_rasterize_within)(polys, nverts, float(cell_size_m), float(clearance_m_), out)
    return out


def rasterize_overlap(polygons: Sequence[np.ndarray], shape: tuple[int, int], cell_size_m: float) -> np.ndarray:
    """(rows, cols) bool: cells whose interior any polygon overlaps."""
    out = np.zeros(shape, dtype=np.bool_)
    if polygons:
        polys, nverts = pack_polygons(polygons)
        compiled(_rasterize_overlap)(polys, nverts, float(cell_size_m), out)
    return out


@kernel()
def _hull_into(points: np.ndarray, out: np.ndarray) -> int:
    """Monotone-chain convex hull of (N, 2) points written CCW into ``out``; returns its size."""
    # sort by x, then y (two stable sorts)
    by_y = np.argsort(points[:, 1], kind="mergesort")
    order = by_y[np.argsort(points[by_y, 0], kind="mergesort")]
    pts = points[order]
    n = pts.shape[0]
    hull = np.empty((2 * n, 2))
    k = 0
    for i in range(n):
        while k >= 2 and ((hull[k - 1, 0] - hull[k - 2, 0]) * (pts[i, 1] - hull[k - 2, 1])
                          - (hull[k - 1, 1] - hull[k - 2, 1]) * (pts[i, 0] - hull[k - 2, 0])) <= 1e-15:
            k -= 1
        hull[k] = pts[i]
        k += 1
    lower = k + 1
    for i in range(n - 2, -1, -1):
        while k >= lower and ((hull[k - 1, 0] - hull[k - 2, 0]) * (pts[i, 1] - hull[k - 2, 1])
                              - (hull[k - 1, 1] - hull[k - 2, 1]) * (pts[i, 0] - hull[k - 2, 0])) <= 1e-15:
            k -= 1
        hull[k] = pts[i]
        k += 1
    k -= 1  # the last point repeats the first
    if k < 1:
        k = 1
    for i in range(k):
        out[i] = hull[i]
    return k


@kernel("Tuple((float64[:, :, ::1], int64[::1]))(float64[:, :, ::1], int64[::1], float64[:, ::1])")
def _minkowski_batch(polys: np.ndarray, nverts: np.ndarray, shape: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """P_k (+) shape for every packed convex polygon P_k: hulls of all vertex sums."""
    kk = polys.shape[0]
    ns = shape.shape[0]
    vmax = polys.shape[1] * ns
    out = np.zeros((kk, vmax, 2))
    counts = np.zeros(kk, dtype=np.int64)
    for k in range(kk):
        n = nverts[k]
        pts = np.empty((n * ns, 2))
        for i in range(n):
            for j in range(ns):
                pts[i * ns + j, 0] = polys[k, i, 0] + shape[j, 0]
                pts[i * ns + j, 1] = polys[k, i, 1] + shape[j, 1]
        counts[k] = _hull_into(pts, out[k])
    return out, counts


def minkowski_batch(packed: tuple[np.ndarray, np.ndarray], shape: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minkowski sum of every packed convex polygon with one convex shape (packed result)."""
    polys, nverts = packed
    return compiled(_minkowski_batch)(polys, nverts, np.ascontiguousarray(shape, dtype=np.float64))


# --------------------------------------------------------------------------- polylines


def segment_headings_rad(nodes_xy_m: np.ndarray) -> np.ndarray:
    """Heading (rad, CCW from +x) of each of the N-1 segments of a polyline (N, 2)."""
    d = np.diff(np.asarray(nodes_xy_m, dtype=np.float64).reshape(-1, 2), axis=0)
    return np.arctan2(d[:, 1], d[:, 0])


def wrap_angle_rad(angle: np.ndarray | float) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(angle) + math.pi) % (2.0 * math.pi) - math.pi


def node_heading_changes_deg(nodes_xy_m: np.ndarray, initial_heading_rad: float | None = None) -> np.ndarray:
    """Heading change at each node (N,), degrees, signed counter-clockwise positive.

    Node i (0 < i < N-1) turns from segment i-1 to segment i:
    ``wrap(heading_i - heading_{i-1})``. Node 0 turns from ``initial_heading_rad`` (the
    robot's start heading) to the first segment, or 0 when not given; the last node is 0.
    Repeated nodes (zero-length segments) are ignored.
    """
    nodes = np.asarray(nodes_xy_m, dtype=np.float64).reshape(-1, 2)
    out = np.zeros(len(nodes))
    if len(nodes) < 2:
        return out
    keep = np.concatenate(([True], np.any(np.abs(np.diff(nodes, axis=0)) > GEOM_EPS_M, axis=1)))
    idx = np.flatnonzero(keep)
    heads = segment_headings_rad(nodes[idx])
    if len(heads) == 0:
        return out
    changes = np.degrees(wrap_angle_rad(np.diff(heads)))
    out[idx[1:-1]] = changes
    if initial_heading_rad is not None:
        out[idx[0]] = math.degrees(float(wrap_angle_rad(heads[0] - initial_heading_rad)))
    out[np.abs(out) < 1e-9] = 0.0
    return out


def format_heading_change(change_deg: float) -> str:
    """The chapter's Table 5.1 notation: '13 CCW', '45 CW', '0' (whole degrees)."""
    rounded = int(round(abs(change_deg)))
    if rounded == 0:
        return "0"
    return f"{rounded} {'CCW' if change_deg > 0 else 'CW'}"


def rotation_summary(nodes_xy_m: np.ndarray, initial_heading_rad: float | None = None) -> tuple[int, float]:
    """(number of heading changes, total absolute heading change in degrees) along a path."""
    changes = node_heading_changes_deg(nodes_xy_m, initial_heading_rad)
    nonzero = np.abs(changes) > 1e-6
    return int(nonzero.sum()), float(np.abs(changes).sum())


def path_length_m(nodes_xy_m: np.ndarray) -> float:
    """Length of a polyline (N, 2) in metres."""
    d = np.diff(np.asarray(nodes_xy_m, dtype=np.float64).reshape(-1, 2), axis=0)
    return float(np.hypot(d[:, 0], d[:, 1]).sum())
