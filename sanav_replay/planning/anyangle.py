"""Any-angle shape-aware search over continuous turning points (pipeline step 3).

The robot follows a polyline: it drives straight along each segment with its heading
along the segment and turns in place at the vertices. Under the shape rule (SPEC "The
shape rule, exactly", clearance ``c = margin / 2``, circumscribed radius ``R``):

* a *segment* a -> b is feasible iff the swept body, the rectangle ``(|ab| + L) x B``
  along ab centred at (a + b) / 2, keeps distance >= c from every obstacle, closed-gap
  bridge and wall (:func:`segment_clear`, exact convex-polygon distances);
* a *vertex* (turn in place) is feasible iff its turning circle keeps c, i.e. the point
  is >= R + c from everything (:func:`turn_clear`); the start needs this only when the
  first segment leaves it off its heading, the goal never (its heading is free).

The search is a lazy A* (Euclidean heuristic, exact edge checks only on the edges it
pops) on a roadmap of turning points built from the geometry, not from a grid:

1. the true start pose and the true goal;
2. around every obstacle / bridge corner, points at ``R + c + ROAD_EPS_M`` along the
   outward normals of its two edges and :data:`CORNER_SAMPLES` directions between them
   (the grown obstacles' corners: where shortest paths bend);
3. for every open gap narrower than ``2 (R + c) + GAP_NODE_SLACK_M`` (where the body
   cannot turn, so it must pass straight): the passage lines through the middle of the
   closest-point segment at :data:`GAP_ANGLES_DEG` to its perpendicular, with a node on
   each side where the turning circle first fits;
4. a sparse lattice (:data:`EDGE_MAX_M` / 3 apart) so that open space is crossed by short edges;
5. where the start (or goal) is too tight to turn, the points along the start heading
   (or along :data:`END_RAYS` rays from the goal) where the turning circle first fits.

What is complete, independent of any grid: every open gap (``d > M + margin``) between
two convex obstacles (or an obstacle and a wall) has a straight passage through it, the
line through the middle of the closest-point segment perpendicular to it: both obstacles
lie beyond the two parallel lines at ``d / 2`` from it (separating-line argument), so the
body of breadth B on that line keeps ``(d - B) / 2 >= margin / 2`` from both. Its nodes
are placed exactly (sphere tracing to 0.05 mm), so no gap is missed because of where it lies.
Where a resolution still matters: a passage whose perpendicular line is blocked by a
*third* obstacle right behind the gap needs one of the sampled angles; the approach to a
start or goal inside a tight pocket needs one of the sampled rays; corridors longer than
a gap and narrower than the turning circle are passed along their sampled lines only.
When this roadmap finds no path, :func:`sanav_replay.planning.shape_aware.plan_paths`
falls back to the heading lattice refined down to ``REFINE_MIN_CELL_M``.

Path quality: the cheapest roadmap path (length, the start turn's cost and the clearance
term), then :func:`relax` moves and drops its turning points while length +
:data:`RELAX_TURN_WEIGHT_M_PER_RAD` x rotation + the clearance term falls; a local optimum, not
the continuous one (measured against OMPL in ``benchmarks/bench_planning.py``). The clearance
term (:data:`DEFICIT_CURVATURE`, ``planner.tolerance_m`` and ``planner.clearance_weight``)
prices what a move's swept body or a turning circle lacks of margin/2 + tolerance, so the path
keeps the tolerance where that costs little length (with a second pair of nodes on each narrow
gap's passage lines, where the turning circle fits with the tolerance) and takes the middle of
a passage that is only just wide enough.

Edges are at most :data:`EDGE_MAX_M` long (every pair on the chapter's maps; on large maps
a path is a chain of such edges between roadmap nodes). Memory: O(nodes) for the roadmap
and O(nodes x nodes within EDGE_MAX_M) for the lazy open list; no per-cell state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sanav_replay.planning.grid import (
    GEOM_EPS_M,
    _bounds,
    _convex_distance,
    _point_polygon_distance,
    pack_polygons,
)
from sanav_replay.planning.kernels import compiled, kernel

ROAD_EPS_M = 2e-3
"""How far outside the turning circle's limit roadmap nodes are placed (metres)."""

CORNER_SAMPLES = 3
"""Directions sampled at each polygon corner between its two edge normals (plus the normals)."""

GAP_ANGLES_DEG = (0.0, -10.0, 10.0, -20.0, 20.0, -35.0, 35.0)
"""Angles of the passage lines through a narrow gap, from the perpendicular of its closest-point segment."""

GAP_NODE_SLACK_M = 0.10
"""Open gaps up to ``2 (R + c)`` plus this get passage nodes (wider ones are handled by corner nodes)."""

END_RAYS = 48
"""Rays around a goal too tight to turn at, searched for approach nodes."""

EDGE_MAX_M = 6.0
"""Longest roadmap edge (metres): longer than the chapter's 3.6 x 2.4 m map's diagonal, so
there every pair of nodes is a candidate edge; on large maps it bounds the work per node."""

RAY_MAX_M = 3.0
"""How far along a ray the first turning point is searched (metres)."""


@dataclass(frozen=True)
class Roadmap:
    """Turning points (floor metres) and what the edge checks need."""

    nodes_xy_m: np.ndarray
    """(N, 2); node 0 is the start, node 1 the goal."""
    polygons: PolygonSet
    start_can_turn: bool
    turn_radius_m: float


@dataclass(frozen=True)
class AnyAngleResult:
    path_xy_m: np.ndarray
    """(K, 2) from the true start to the true goal."""
    length_m: float
    expansions: int
    """Roadmap nodes closed by the search."""
    edge_checks: int
    nodes: int
    peak_open: int
    """Largest open list (entries of 32 bytes): the search's memory beyond the roadmap."""


# --------------------------------------------------------------------------- exact checks


@kernel()
def _swept(ax: float, ay: float, bx: float, by: float, length: float, breadth: float) -> np.ndarray:
    dx = bx - ax
    dy = by - ay
    n = math.sqrt(dx * dx + dy * dy)
    out = np.empty((4, 2))
    if n <= 0.0:
        ux, uy = 1.0, 0.0
    else:
        ux, uy = dx / n, dy / n
    hl = 0.5 * (n + length)
    hb = 0.5 * breadth
    cx, cy = 0.5 * (ax + bx), 0.5 * (ay + by)
    # corners (-hl, -hb), (hl, -hb), (hl, hb), (-hl, hb) in the segment frame, CCW
    sx = (-hl, hl, hl, -hl)
    sy = (-hb, -hb, hb, hb)
    for i in range(4):
        out[i, 0] = cx + sx[i] * ux - sy[i] * uy
        out[i, 1] = cy + sx[i] * uy + sy[i] * ux
    return out


INDEX_CELL_M = 1.0
"""Bucket size of the polygon index that the exact checks query (metres)."""


@dataclass(frozen=True)
class PolygonSet:
    """Convex polygons (packed) with a bucket index over their bounding boxes, for the exact checks."""

    polys: np.ndarray
    nverts: np.ndarray
    offsets: np.ndarray
    """CSR offsets into ``items`` per bucket (row-major, ``grid_i = (nbx, nby)``)."""
    items: np.ndarray
    grid_f: np.ndarray
    """(x0, y0, cell) of the bucket grid, metres."""
    grid_i: np.ndarray


@kernel()
def _bucket_range(x0: float, y0: float, x1: float, y1: float, grid_f: np.ndarray,
                  grid_i: np.ndarray) -> tuple[int, int, int, int]:
    gx, gy, cell = grid_f[0], grid_f[1], grid_f[2]
    nbx, nby = grid_i[0], grid_i[1]
    c0 = min(max(int(math.floor((x0 - gx) / cell)), 0), nbx - 1)
    c1 = min(max(int(math.floor((x1 - gx) / cell)), 0), nbx - 1)
    r0 = min(max(int(math.floor((y0 - gy) / cell)), 0), nby - 1)
    r1 = min(max(int(math.floor((y1 - gy) / cell)), 0), nby - 1)
    return c0, c1, r0, r1


@kernel("UniTuple(int64[::1], 2)(float64[:, :, ::1], int64[::1], float64[::1], int64[::1])")
def _build_index(polys: np.ndarray, nverts: np.ndarray, grid_f: np.ndarray,
                 grid_i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    nbx, nby = grid_i[0], grid_i[1]
    counts = np.zeros(nbx * nby + 1, dtype=np.int64)
    for k in range(polys.shape[0]):
        x0, y0, x1, y1 = _bounds(polys[k], nverts[k])
        c0, c1, r0, r1 = _bucket_range(x0, y0, x1, y1, grid_f, grid_i)
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                counts[r * nbx + c + 1] += 1
    for b in range(nbx * nby):
        counts[b + 1] += counts[b]
    items = np.empty(counts[-1], dtype=np.int64)
    fill = counts[:-1].copy()
    for k in range(polys.shape[0]):
        x0, y0, x1, y1 = _bounds(polys[k], nverts[k])
        c0, c1, r0, r1 = _bucket_range(x0, y0, x1, y1, grid_f, grid_i)
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                items[fill[r * nbx + c]] = k
                fill[r * nbx + c] += 1
    return counts, items


def polygon_set(polygons: Sequence[np.ndarray], map_size_m: tuple[float, float]) -> PolygonSet:
    """Pack convex polygons and index them on buckets covering the map (and 1 m around it)."""
    polys, nverts = pack_polygons(list(polygons))
    u, v = map_size_m
    cell = max(INDEX_CELL_M, max(u, v) / 512.0)
    grid_f = np.array([-1.0, -1.0, cell])
    grid_i = np.array([int((u + 2.0) / cell) + 1, int((v + 2.0) / cell) + 1], dtype=np.int64)
    offsets, items = compiled(_build_index)(polys, nverts, grid_f, grid_i)
    return PolygonSet(polys, nverts, offsets, items, grid_f, grid_i)


@kernel()
def _shape_clear(shape: np.ndarray, clearance: float, polys: np.ndarray, nverts: np.ndarray, offsets: np.ndarray,
                 items: np.ndarray, grid_f: np.ndarray, grid_i: np.ndarray) -> bool:
    limit = clearance - 1e-9
    return _shape_clearance(shape, clearance, limit, polys, nverts, offsets, items, grid_f, grid_i) >= limit


@kernel("boolean(float64, float64, float64, float64, float64, float64, float64, float64[:, :, ::1], int64[::1], int64[::1], int64[::1], float64[::1], int64[::1])")
def _segment_clear(ax: float, ay: float, bx: float, by: float, length: float, breadth: float, clearance: float,
                   polys: np.ndarray, nverts: np.ndarray, offsets: np.ndarray, items: np.ndarray,
                   grid_f: np.ndarray, grid_i: np.ndarray) -> bool:
    return _shape_clear(_swept(ax, ay, bx, by, length, breadth), clearance, polys, nverts, offsets, items,
                        grid_f, grid_i)


@kernel()
def _shape_clearance(shape: np.ndarray, cap: float, stop: float, polys: np.ndarray, nverts: np.ndarray,
                     offsets: np.ndarray, items: np.ndarray, grid_f: np.ndarray, grid_i: np.ndarray) -> float:
    """min(cap, distance from a convex shape to the nearest polygon); returns early once below ``stop``."""
    best = cap
    sx0, sy0, sx1, sy1 = _bounds(shape, shape.shape[0])
    c0, c1, r0, r1 = _bucket_range(sx0 - cap, sy0 - cap, sx1 + cap, sy1 + cap, grid_f, grid_i)
    nbx = grid_i[0]
    for r in range(r0, r1 + 1):
        for c in range(c0, c1 + 1):
            b = r * nbx + c
            for slot in range(offsets[b], offsets[b + 1]):
                k = items[slot]
                px0, py0, px1, py1 = _bounds(polys[k], nverts[k])
                gx = max(0.0, max(px0 - sx1, sx0 - px1))
                gy = max(0.0, max(py0 - sy1, sy0 - py1))
                if gx * gx + gy * gy >= best * best:
                    continue
                best = min(best, _convex_distance(shape, shape.shape[0], polys[k], nverts[k]))
                if best < stop:
                    return best
    return best


@kernel("float64(float64, float64, float64, float64, float64, float64, float64, float64[:, :, ::1], int64[::1], int64[::1], int64[::1], float64[::1], int64[::1])")
def _segment_clearance(ax: float, ay: float, bx: float, by: float, length: float, breadth: float, cap: float,
                       polys: np.ndarray, nverts: np.ndarray, offsets: np.ndarray, items: np.ndarray,
                       grid_f: np.ndarray, grid_i: np.ndarray) -> float:
    """min(cap, clearance of the body driven straight from a to b)."""
    return _shape_clearance(_swept(ax, ay, bx, by, length, breadth), cap, -1.0, polys, nverts, offsets, items,
                            grid_f, grid_i)


@kernel("boolean(float64, float64, float64, float64[:, :, ::1], int64[::1], int64[::1], int64[::1], float64[::1], int64[::1])")
def _point_clear(px: float, py: float, radius: float, polys: np.ndarray, nverts: np.ndarray, offsets: np.ndarray,
                 items: np.ndarray, grid_f: np.ndarray, grid_i: np.ndarray) -> bool:
    """No polygon closer than ``radius`` to the point."""
    return _distance_capped(px, py, radius, polys, nverts, offsets, items, grid_f, grid_i) >= radius - 1e-9


@kernel("boolean[::1](float64[:, ::1], float64, float64[:, :, ::1], int64[::1], int64[::1], int64[::1], float64[::1], int64[::1])")
def _points_clear(pts: np.ndarray, radius: float, polys: np.ndarray, nverts: np.ndarray, offsets: np.ndarray,
                  items: np.ndarray, grid_f: np.ndarray, grid_i: np.ndarray) -> np.ndarray:
    out = np.empty(pts.shape[0], dtype=np.bool_)
    for i in range(pts.shape[0]):
        out[i] = _point_clear(pts[i, 0], pts[i, 1], radius, polys, nverts, offsets, items, grid_f, grid_i)
    return out


def _arrays(ps: PolygonSet) -> tuple[np.ndarray, ...]:
    return (ps.polys, ps.nverts, ps.offsets, ps.items, ps.grid_f, ps.grid_i)


def points_clear(points: np.ndarray, *, radius_m: float, polygons: PolygonSet) -> np.ndarray:
    """(N,) bool: which points are at least ``radius_m`` from every polygon."""
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    return np.asarray(compiled(_points_clear)(pts, float(radius_m), *_arrays(polygons)))


def segment_clear(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray, *, length_m: float, breadth_m: float,
                  clearance_m: float, polygons: PolygonSet) -> bool:
    """Does the body driven straight from a to b (heading along ab) keep ``clearance_m``?"""
    return bool(compiled(_segment_clear)(float(a[0]), float(a[1]), float(b[0]), float(b[1]), float(length_m),
                               float(breadth_m), float(clearance_m), *_arrays(polygons)))


def turn_clear(p: Sequence[float] | np.ndarray, *, radius_m: float, polygons: PolygonSet) -> bool:
    """Is the point at least ``radius_m`` from every polygon (room to turn in place)?"""
    return bool(compiled(_point_clear)(float(p[0]), float(p[1]), float(radius_m), *_arrays(polygons)))


def segment_clearance(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray, *, length_m: float,
                      breadth_m: float, cap_m: float, polygons: PolygonSet) -> float:
    """Clearance (metres, at most ``cap_m``) of the body driven straight from a to b, heading along ab."""
    return float(compiled(_segment_clearance)(float(a[0]), float(a[1]), float(b[0]), float(b[1]), float(length_m),
                                              float(breadth_m), float(cap_m), *_arrays(polygons)))


# --------------------------------------------------------------------------- the search


@kernel()
def _buckets(nodes: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray, int, int, float, float]:
    """Nodes sorted into square buckets of ``size`` (CSR: start offsets per bucket, node ids)."""
    x0 = nodes[:, 0].min()
    y0 = nodes[:, 1].min()
    nbx = int((nodes[:, 0].max() - x0) / size) + 1
    nby = int((nodes[:, 1].max() - y0) / size) + 1
    key = np.empty(nodes.shape[0], dtype=np.int64)
    for i in range(nodes.shape[0]):
        key[i] = int((nodes[i, 1] - y0) / size) * nbx + int((nodes[i, 0] - x0) / size)
    order = np.argsort(key, kind="mergesort")
    offsets = np.zeros(nbx * nby + 1, dtype=np.int64)
    for i in range(nodes.shape[0]):
        offsets[key[i] + 1] += 1
    for b in range(nbx * nby):
        offsets[b + 1] += offsets[b]
    return offsets, order, nbx, nby, x0, y0


@kernel()
def _open_push(hf: np.ndarray, hg: np.ndarray, hv: np.ndarray, hp: np.ndarray, he: np.ndarray, size: int, f: float,
               g: float, v: int, p: int, checked: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                             np.ndarray, int]:
    """Push (f, g, node, parent, checked) on the lazy A*'s binary heap (arrays doubled when full)."""
    if size >= hf.shape[0]:
        m = hf.shape[0]
        hf2 = np.empty(2 * m)
        hg2 = np.empty(2 * m)
        hv2 = np.empty(2 * m, dtype=np.int64)
        hp2 = np.empty(2 * m, dtype=np.int64)
        he2 = np.zeros(2 * m, dtype=np.bool_)
        hf2[:m] = hf
        hg2[:m] = hg
        hv2[:m] = hv
        hp2[:m] = hp
        he2[:m] = he
        hf, hg, hv, hp, he = hf2, hg2, hv2, hp2, he2
    i = size
    while i > 0:
        par = (i - 1) >> 1
        if f < hf[par]:
            hf[i], hg[i], hv[i], hp[i], he[i] = hf[par], hg[par], hv[par], hp[par], he[par]
            i = par
        else:
            break
    hf[i], hg[i], hv[i], hp[i], he[i] = f, g, v, p, checked
    return hf, hg, hv, hp, he, size + 1


@kernel("Tuple((int64[::1], float64, int64, int64, int64))(float64[:, ::1], boolean, float64, float64, float64, float64, float64, float64[:, :, ::1], int64[::1], int64[::1], int64[::1], float64[::1], int64[::1], float64, float64, float64)")
def _lazy_astar(nodes: np.ndarray, start_can_turn: bool, start_heading: float, turn_cost_m_per_rad: float,
                length: float, breadth: float, clearance: float, polys: np.ndarray, nverts: np.ndarray,
                offsets_p: np.ndarray, items_p: np.ndarray, grid_f: np.ndarray, grid_i: np.ndarray,
                radius: float, target: float, weight: float) -> tuple[np.ndarray, float, int, int, int]:
    """Lazy A* from node 0 to node 1 over edges up to ``radius`` long; edges are checked when popped.

    An edge costs its length plus ``weight * max(0, target - its clearance)`` (the clearance
    term, known once the edge is checked): an edge popped with only its length is checked and,
    when it passes closer than ``target``, pushed again with its penalty (lazy weighted A*; the
    Euclidean heuristic stays admissible). Returns (node ids, cost, closed nodes, edge checks,
    peak open-list size).
    """
    n = nodes.shape[0]
    offsets, order, nbx, nby, bx0, by0 = _buckets(nodes, radius)
    gx, gy = nodes[1, 0], nodes[1, 1]
    closed = np.zeros(n, dtype=np.bool_)
    parent = np.full(n, -1, dtype=np.int64)
    gbest = np.full(n, np.inf)
    cap = 1024
    hf = np.empty(cap)
    hg = np.empty(cap)
    hv = np.empty(cap, dtype=np.int64)
    hp = np.empty(cap, dtype=np.int64)
    he = np.zeros(cap, dtype=np.bool_)
    size = 0
    penalised = weight > 0.0 and target > clearance
    # heap push of (f, g, v, p, checked)
    hf[0] = math.hypot(nodes[0, 0] - gx, nodes[0, 1] - gy)
    hg[0] = 0.0
    hv[0] = 0
    hp[0] = -1
    size = 1
    expansions = 0
    checks = 0
    peak = 1
    found = False
    while size > 0:
        f0, g, v, p, was_checked = hf[0], hg[0], hv[0], hp[0], he[0]
        size -= 1
        if size > 0:
            lf, lg, lv, lp, le = hf[size], hg[size], hv[size], hp[size], he[size]
            i = 0
            while True:
                ch = 2 * i + 1
                if ch >= size:
                    break
                if ch + 1 < size and hf[ch + 1] < hf[ch]:
                    ch += 1
                if hf[ch] < lf:
                    hf[i], hg[i], hv[i], hp[i], he[i] = hf[ch], hg[ch], hv[ch], hp[ch], he[ch]
                    i = ch
                else:
                    break
            hf[i], hg[i], hv[i], hp[i], he[i] = lf, lg, lv, lp, le
        if closed[v]:
            continue
        if p >= 0 and not was_checked:
            checks += 1
            if penalised:
                d = _segment_clearance(nodes[p, 0], nodes[p, 1], nodes[v, 0], nodes[v, 1], length, breadth, target,
                                       polys, nverts, offsets_p, items_p, grid_f, grid_i)
                if d < clearance - 1e-9:
                    continue
                pen = _deficit_cost(target - d, target - clearance, weight)
                if pen > 1e-12:  # back on the heap with its penalty
                    hf, hg, hv, hp, he, size = _open_push(hf, hg, hv, hp, he, size, f0 + pen, g + pen, v, p, True)
                    peak = max(peak, size)
                    continue
            elif not _segment_clear(nodes[p, 0], nodes[p, 1], nodes[v, 0], nodes[v, 1], length, breadth,
                                    clearance, polys, nverts, offsets_p, items_p, grid_f, grid_i):
                continue
        closed[v] = True
        parent[v] = p
        gbest[v] = g
        if v == 1:
            found = True
            break
        expansions += 1
        vx, vy = nodes[v, 0], nodes[v, 1]
        cbx = int((vx - bx0) / radius)
        cby = int((vy - by0) / radius)
        for bb in range(9):
            qx = cbx + bb % 3 - 1
            qy = cby + bb // 3 - 1
            if qx < 0 or qy < 0 or qx >= nbx or qy >= nby:
                continue
            b = qy * nbx + qx
            for slot in range(offsets[b], offsets[b + 1]):
                w = order[slot]
                if closed[w]:
                    continue
                dx = nodes[w, 0] - vx
                dy = nodes[w, 1] - vy
                d = math.sqrt(dx * dx + dy * dy)
                if d <= 1e-12 or d > radius:
                    continue
                step = d
                if v == 0:
                    turn = abs((math.atan2(dy, dx) - start_heading + math.pi) % (2.0 * math.pi) - math.pi)
                    if not start_can_turn and turn > 1e-7:
                        continue
                    step += turn_cost_m_per_rad * turn
                ng = g + step
                nf = ng + math.hypot(nodes[w, 0] - gx, nodes[w, 1] - gy)
                hf, hg, hv, hp, he, size = _open_push(hf, hg, hv, hp, he, size, nf, ng, w, v, False)
                peak = max(peak, size)
    if not found:
        return np.empty(0, dtype=np.int64), np.inf, expansions, checks, peak
    count = 1
    v = 1
    while parent[v] >= 0:
        v = parent[v]
        count += 1
    out = np.empty(count, dtype=np.int64)
    v = 1
    for i in range(count - 1, -1, -1):
        out[i] = v
        v = parent[v]
    return out, gbest[1], expansions, checks, peak


# --------------------------------------------------------------------------- the roadmap


@kernel()
def _distance_capped(px: float, py: float, cap: float, polys: np.ndarray, nverts: np.ndarray, offsets: np.ndarray,
                     items: np.ndarray, grid_f: np.ndarray, grid_i: np.ndarray) -> float:
    """min(cap, distance from the point to the nearest polygon)."""
    best = cap
    c0, c1, r0, r1 = _bucket_range(px - cap, py - cap, px + cap, py + cap, grid_f, grid_i)
    nbx = grid_i[0]
    for r in range(r0, r1 + 1):
        for c in range(c0, c1 + 1):
            b = r * nbx + c
            for slot in range(offsets[b], offsets[b + 1]):
                k = items[slot]
                x0, y0, x1, y1 = _bounds(polys[k], nverts[k])
                if px < x0 - best or px > x1 + best or py < y0 - best or py > y1 + best:
                    continue
                best = min(best, _point_polygon_distance(px, py, polys[k], nverts[k]))
    return best


@kernel("float64(float64, float64, float64, float64, float64, float64, float64[:, :, ::1], int64[::1], int64[::1], int64[::1], float64[::1], int64[::1])")
def _ray_first_clear(ox: float, oy: float, dx: float, dy: float, radius: float, t_max: float,
                     polys: np.ndarray, nverts: np.ndarray, offsets: np.ndarray, items: np.ndarray,
                     grid_f: np.ndarray, grid_i: np.ndarray) -> float:
    """Smallest t (to 0.05 mm) with o + t d at least radius from everything; -1 if none up to t_max.

    Sphere tracing: the distance to the obstacles is 1-Lipschitz along the ray, so from a
    point at distance e < radius no point closer than radius - e further on can be clear.
    """
    t = 0.0
    while t <= t_max:
        e = _distance_capped(ox + t * dx, oy + t * dy, radius, polys, nverts, offsets, items, grid_f, grid_i)
        if e >= radius - 1e-9:
            return t
        t += max(radius - e, 5e-5)
    return -1.0


def _first_clear_on_ray(origin: np.ndarray, direction: np.ndarray, radius: float,
                        polygons: PolygonSet) -> float | None:
    """Smallest t in [0, RAY_MAX_M] (to 0.05 mm) with origin + t * direction >= radius from everything."""
    t = compiled(_ray_first_clear)(float(origin[0]), float(origin[1]), float(direction[0]), float(direction[1]), float(radius),
                         RAY_MAX_M, *_arrays(polygons))
    return None if t < 0 else float(t)


def _unit(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


def corner_nodes(polygons: Sequence[np.ndarray], radius: float) -> np.ndarray:
    """Points at ``radius + ROAD_EPS_M`` around every corner of every convex CCW polygon."""
    r = radius + ROAD_EPS_M
    fractions = np.arange(CORNER_SAMPLES + 2) / (CORNER_SAMPLES + 1)
    out: list[np.ndarray] = []
    for poly in polygons:
        poly = np.asarray(poly, dtype=np.float64).reshape(-1, 2)
        if len(poly) < 2:
            ang = np.arange(8) * (math.pi / 4)
            out.append(poly[0] + r * np.column_stack((np.cos(ang), np.sin(ang))))
            continue
        prev_e = poly - np.roll(poly, 1, axis=0)
        next_e = np.roll(poly, -1, axis=0) - poly
        a0 = np.arctan2(prev_e[:, 1], prev_e[:, 0]) - math.pi / 2.0  # outward normal of the incoming edge
        a1 = np.arctan2(next_e[:, 1], next_e[:, 0]) - math.pi / 2.0
        span = np.mod(a1 - a0, 2.0 * math.pi)
        span[span > math.pi] = 0.0  # degenerate corner: one direction
        ang = a0[:, None] + span[:, None] * fractions[None, :]
        pts = poly[:, None, :] + r * np.stack((np.cos(ang), np.sin(ang)), axis=-1)
        out.append(pts.reshape(-1, 2))
    return np.vstack(out) if out else np.empty((0, 2))


def gap_nodes(gaps: Sequence[tuple[np.ndarray, np.ndarray]], radius: float, polygons: PolygonSet) -> np.ndarray:
    """Nodes on both sides of narrow gaps (closest points (a, b)) along their passage lines."""
    out: list[np.ndarray] = []
    for a, b in gaps:
        mid = 0.5 * (a + b)
        across = b - a
        base = math.atan2(across[1], across[0]) + math.pi / 2.0
        for deg in GAP_ANGLES_DEG:
            for side in (0.0, math.pi):
                u = _unit(base + math.radians(deg) + side)
                t = _first_clear_on_ray(mid, u, radius, polygons)
                if t is not None:
                    out.append(mid + (t + ROAD_EPS_M) * u)
    return np.array(out).reshape(-1, 2)


def ray_nodes(origin: np.ndarray, angles: Sequence[float], radius: float, polygons: PolygonSet) -> np.ndarray:
    """The first turning point along each ray from origin (plus one 0.1 m further)."""
    out: list[np.ndarray] = []
    for ang in angles:
        u = _unit(ang)
        t = _first_clear_on_ray(origin, u, radius, polygons)
        if t is not None:
            out.append(origin + (t + ROAD_EPS_M) * u)
            out.append(origin + (t + 0.1) * u)
    return np.array(out).reshape(-1, 2)


def build_roadmap(start_xy_m: Sequence[float], start_heading_rad: float, goal_xy_m: Sequence[float],
                  polygons: Sequence[np.ndarray], corner_polygons: Sequence[np.ndarray],
                  map_size_m: tuple[float, float], narrow_gaps: Sequence[tuple[np.ndarray, np.ndarray]], *,
                  turn_radius_m: float, tolerance_m: float = 0.0) -> Roadmap:
    """Start, goal and the turning points of :mod:`module docs <sanav_replay.planning.anyangle>`.

    ``polygons``: everything the body must clear (obstacles, bridges, walls);
    ``corner_polygons``: those whose corners get nodes (obstacles and bridges);
    ``narrow_gaps``: closest-point pairs of open gaps that get passage nodes. With
    ``tolerance_m`` > 0 every passage line gets a second pair of nodes where the turning circle
    first fits with that much more room (so a path can cross the gap on its central line and
    turn where it keeps the tolerance; round corners :func:`relax` moves the turning points out).
    """
    packed = polygon_set(polygons, map_size_m)
    start = np.asarray(start_xy_m, dtype=np.float64)
    goal = np.asarray(goal_xy_m, dtype=np.float64)
    u, v = map_size_m
    r = turn_radius_m + ROAD_EPS_M
    map_corners = np.array([[r, r], [u - r, r], [u - r, v - r], [r, v - r]])
    # open space: a sparse lattice so that every edge can stay shorter than EDGE_MAX_M
    step = EDGE_MAX_M / 3.0
    xs = np.arange(step / 2, u, step)
    ys = np.arange(step / 2, v, step)
    filler = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    parts = [corner_nodes(corner_polygons, turn_radius_m), map_corners, filler,
             gap_nodes(narrow_gaps, turn_radius_m, packed)]
    if tolerance_m > 0.0 and narrow_gaps:
        # where a narrow gap's passage line first leaves room to turn with the tolerance kept
        parts.append(gap_nodes(narrow_gaps, turn_radius_m + tolerance_m, packed))
    start_can_turn = turn_clear(start, radius_m=turn_radius_m, polygons=packed)
    if not start_can_turn:
        parts.append(ray_nodes(start, [start_heading_rad], turn_radius_m, packed))
    if not turn_clear(goal, radius_m=turn_radius_m, polygons=packed):
        parts.append(ray_nodes(goal, [2.0 * math.pi * k / END_RAYS for k in range(END_RAYS)], turn_radius_m, packed))
    cand = np.vstack(parts)
    inside = (cand[:, 0] > 0) & (cand[:, 0] < u) & (cand[:, 1] > 0) & (cand[:, 1] < v)
    cand = cand[inside]
    cand = cand[points_clear(cand, radius_m=turn_radius_m, polygons=packed)]
    nodes = np.vstack([start[None, :], goal[None, :], cand])
    return Roadmap(nodes_xy_m=nodes, polygons=packed, start_can_turn=bool(start_can_turn),
                   turn_radius_m=float(turn_radius_m))


def anyangle_search(roadmap: Roadmap, start_heading_rad: float, *, length_m: float, breadth_m: float,
                    clearance_m: float, turn_cost_m_per_rad: float, target_clearance_m: float = 0.0,
                    clearance_weight: float = 0.0) -> AnyAngleResult | None:
    """Cheapest roadmap path (length, the start turn's cost and the clearance term), then :func:`relax`-ed.

    The clearance term (``clearance_weight`` metres of length per metre) counts what each move's
    swept body lacks of ``target_clearance_m``; with weight 0 the path is the shortest. None when
    the roadmap has no path.
    """
    ps = roadmap.polygons
    ids, cost, expansions, checks, peak = compiled(_lazy_astar)(
        roadmap.nodes_xy_m, roadmap.start_can_turn, float(start_heading_rad), float(turn_cost_m_per_rad),
        float(length_m), float(breadth_m), float(clearance_m), ps.polys, ps.nverts, ps.offsets, ps.items, ps.grid_f,
        ps.grid_i, EDGE_MAX_M, float(max(target_clearance_m, clearance_m)), float(clearance_weight))
    if len(ids) == 0:
        return None
    path = relax(roadmap.nodes_xy_m[ids], start_heading_rad=start_heading_rad, start_can_turn=roadmap.start_can_turn,
                 length_m=length_m, breadth_m=breadth_m, clearance_m=clearance_m,
                 turn_radius_m=roadmap.turn_radius_m, polygons=roadmap.polygons,
                 target_clearance_m=target_clearance_m, clearance_weight=clearance_weight)
    d = np.diff(path, axis=0)
    return AnyAngleResult(path_xy_m=path, length_m=float(np.hypot(d[:, 0], d[:, 1]).sum()),
                          expansions=int(expansions), edge_checks=int(checks), nodes=len(roadmap.nodes_xy_m),
                          peak_open=int(peak))


RELAX_TURN_WEIGHT_M_PER_RAD = 0.02
"""Relaxation trades this much length (metres) for one radian less rotation."""

RELAX_STEPS_M = (0.04, 0.02, 0.01, 0.005, 0.0025, 0.001)
"""Step sizes with which :func:`relax` moves each turning point."""


@kernel()
def _path_cost(pts: np.ndarray, count: int, start_heading: float, w: float) -> float:
    total = 0.0
    prev = start_heading
    for i in range(count - 1):
        dx = pts[i + 1, 0] - pts[i, 0]
        dy = pts[i + 1, 1] - pts[i, 1]
        total += math.sqrt(dx * dx + dy * dy)
        h = math.atan2(dy, dx)
        total += w * abs((h - prev + math.pi) % (2.0 * math.pi) - math.pi)
        prev = h
    return total


DEFICIT_CURVATURE = 3.0
"""How much steeper the clearance term gets towards margin/2: at a deficit ``e`` of the
tolerance ``t`` it costs ``weight * e * (1 + DEFICIT_CURVATURE * e / t)`` (Nav2's inflation
cost rises the same way towards the inscribed radius), so where a passage is only just wide
enough its last millimetres are worth a longer way through its middle."""


@kernel()
def _deficit_cost(deficit: float, tolerance: float, weight: float) -> float:
    """The clearance term of one move or turning point (metres of length); see DEFICIT_CURVATURE."""
    if deficit <= 0.0:
        return 0.0
    return weight * deficit * (1.0 + DEFICIT_CURVATURE * deficit / max(tolerance, 1e-9))


@kernel()
def _seg_penalty(ax: float, ay: float, bx: float, by: float, length: float, breadth: float, clearance: float,
                 target: float, weight: float, polys: np.ndarray, nverts: np.ndarray, offsets: np.ndarray,
                 items: np.ndarray, grid_f: np.ndarray, grid_i: np.ndarray) -> float:
    """The clearance term of a straight move, or -1 when it breaks the rule."""
    if weight <= 0.0 or target <= clearance:
        ok = _segment_clear(ax, ay, bx, by, length, breadth, clearance, polys, nverts, offsets, items, grid_f, grid_i)
        return 0.0 if ok else -1.0
    d = _segment_clearance(ax, ay, bx, by, length, breadth, target, polys, nverts, offsets, items, grid_f, grid_i)
    if d < clearance - 1e-9:
        return -1.0
    return _deficit_cost(target - d, target - clearance, weight)


@kernel()
def _node_penalty(px: float, py: float, radius: float, target_radius: float, weight: float, polys: np.ndarray,
                  nverts: np.ndarray, offsets: np.ndarray, items: np.ndarray, grid_f: np.ndarray,
                  grid_i: np.ndarray) -> float:
    """The clearance term of a turning point (its turning circle), or -1 when the circle breaks the rule."""
    if weight <= 0.0 or target_radius <= radius:
        return 0.0 if _point_clear(px, py, radius, polys, nverts, offsets, items, grid_f, grid_i) else -1.0
    d = _distance_capped(px, py, target_radius, polys, nverts, offsets, items, grid_f, grid_i)
    if d < radius - 1e-9:
        return -1.0
    return _deficit_cost(target_radius - d, target_radius - radius, weight)


@kernel("float64[:, ::1](float64[:, ::1], float64, boolean, float64, float64, float64, float64, float64, float64[::1], float64[:, :, ::1], int64[::1], int64[::1], int64[::1], float64[::1], int64[::1], float64, float64)")
def _relax(path: np.ndarray, start_heading: float, start_can_turn: bool, w: float, length: float, breadth: float,
           clearance: float, radius: float, steps: np.ndarray, polys: np.ndarray, nverts: np.ndarray,
           offsets: np.ndarray, items: np.ndarray, grid_f: np.ndarray, grid_i: np.ndarray, target: float,
           weight: float) -> np.ndarray:
    pts = path.copy()
    count = pts.shape[0]
    extra = target - clearance
    # clearance terms: seg_pen[i] of the move i -> i + 1, node_pen[i] of the turning point i
    seg_pen = np.zeros(count)
    node_pen = np.zeros(count)
    for i in range(count - 1):
        seg_pen[i] = max(_seg_penalty(pts[i, 0], pts[i, 1], pts[i + 1, 0], pts[i + 1, 1], length, breadth, clearance,
                                      target, weight, polys, nverts, offsets, items, grid_f, grid_i), 0.0)
    for i in range(1, count - 1):
        node_pen[i] = max(_node_penalty(pts[i, 0], pts[i, 1], radius, radius + extra, weight, polys, nverts, offsets,
                                        items, grid_f, grid_i), 0.0)
    for _ in range(50):
        improved = False
        # drop turning points whose neighbours see each other
        i = 1
        while i < count - 1:
            if i > 1 or start_can_turn:
                pen = _seg_penalty(pts[i - 1, 0], pts[i - 1, 1], pts[i + 1, 0], pts[i + 1, 1], length, breadth,
                                   clearance, target, weight, polys, nverts, offsets, items, grid_f, grid_i)
                if pen >= 0.0:
                    trial = np.empty_like(pts[:count - 1])
                    trial[:i] = pts[:i]
                    trial[i:] = pts[i + 1:count]
                    old = _path_cost(pts, count, start_heading, w) + seg_pen[i - 1] + seg_pen[i] + node_pen[i]
                    new = _path_cost(trial, count - 1, start_heading, w) + pen
                    if new < old - 1e-12:
                        pts[:count - 1] = trial
                        seg_pen[i - 1] = pen
                        seg_pen[i:count - 2] = seg_pen[i + 1:count - 1].copy()
                        node_pen[i:count - 1] = node_pen[i + 1:count].copy()
                        count -= 1
                        improved = True
                        continue
            i += 1
        # move each turning point down the cost in small steps, keeping every check
        for i in range(1, count - 1):
            if i == 1 and not start_can_turn:
                continue  # the first segment keeps the start heading
            for step in steps:
                moved = True
                while moved:
                    moved = False
                    base = _path_cost(pts, count, start_heading, w) + seg_pen[i - 1] + seg_pen[i] + node_pen[i]
                    ox, oy = pts[i, 0], pts[i, 1]
                    for k in range(8):
                        nx = ox + step * math.cos(k * math.pi / 4.0)
                        ny = oy + step * math.sin(k * math.pi / 4.0)
                        pts[i, 0], pts[i, 1] = nx, ny
                        geometric = _path_cost(pts, count, start_heading, w)
                        if weight <= 0.0 and geometric >= base - 1e-12:
                            pts[i, 0], pts[i, 1] = ox, oy
                            continue
                        np_ = _node_penalty(nx, ny, radius, radius + extra, weight, polys, nverts, offsets, items,
                                            grid_f, grid_i)
                        if np_ < 0.0 or geometric + np_ >= base - 1e-12:
                            pts[i, 0], pts[i, 1] = ox, oy
                            continue
                        p0 = _seg_penalty(pts[i - 1, 0], pts[i - 1, 1], nx, ny, length, breadth, clearance, target,
                                          weight, polys, nverts, offsets, items, grid_f, grid_i)
                        if p0 < 0.0 or geometric + np_ + p0 >= base - 1e-12:
                            pts[i, 0], pts[i, 1] = ox, oy
                            continue
                        p1 = _seg_penalty(nx, ny, pts[i + 1, 0], pts[i + 1, 1], length, breadth, clearance, target,
                                          weight, polys, nverts, offsets, items, grid_f, grid_i)
                        if p1 < 0.0 or geometric + np_ + p0 + p1 >= base - 1e-12:
                            pts[i, 0], pts[i, 1] = ox, oy
                            continue
                        seg_pen[i - 1], seg_pen[i], node_pen[i] = p0, p1, np_
                        moved = True
                        improved = True
                        break
        if not improved:
            break
    return pts[:count].copy()


def relax(path_xy_m: np.ndarray, *, start_heading_rad: float, start_can_turn: bool, length_m: float,
          breadth_m: float, clearance_m: float, turn_radius_m: float, polygons: PolygonSet,
          turn_weight_m_per_rad: float = RELAX_TURN_WEIGHT_M_PER_RAD, target_clearance_m: float = 0.0,
          clearance_weight: float = 0.0) -> np.ndarray:
    """Locally improve a feasible polyline: length + weight x rotation + the clearance term.

    Turning points are dropped where their neighbours see each other and moved in steps of
    :data:`RELAX_STEPS_M` (8 directions) while the cost falls and the turning circle and both
    swept segments stay clear; the start and the goal stay where they are. The result is
    feasible whenever the input is. The clearance term (with ``clearance_weight`` > 0 and
    ``target_clearance_m`` > ``clearance_m``) is ``clearance_weight`` x the clearance each move's
    swept body and each turning circle lacks of ``target_clearance_m`` (metres of length per
    metre of clearance), so a turning point moves away from a corner while that costs less length.
    """
    pts = np.ascontiguousarray(path_xy_m, dtype=np.float64).reshape(-1, 2)
    if len(pts) <= 2:
        return pts.copy()
    return np.asarray(compiled(_relax)(pts, float(start_heading_rad), bool(start_can_turn), float(turn_weight_m_per_rad),
                             float(length_m), float(breadth_m), float(clearance_m), float(turn_radius_m),
                             np.array(RELAX_STEPS_M), polygons.polys, polygons.nverts, polygons.offsets,
                             polygons.items, polygons.grid_f, polygons.grid_i, float(target_clearance_m),
                             float(clearance_weight)))


def shortcut(path_xy_m: np.ndarray, *, can_turn: np.ndarray, start_heading_rad: float, length_m: float,
             breadth_m: float, clearance_m: float, polygons: PolygonSet) -> np.ndarray:
    """Greedy string pulling: from each kept node jump to the farthest later node reachable straight.

    A node may be kept as a vertex only where ``can_turn`` is True (and the last node); from
    the first node, when it cannot turn, only along ``start_heading_rad``. Jumps are checked
    exactly; where none fits the next node is taken (check the result with a feasibility test).
    """
    pts = np.asarray(path_xy_m, dtype=np.float64).reshape(-1, 2)
    if len(pts) <= 2:
        return pts.copy()
    out = [0]
    i = 0
    last = len(pts) - 1
    while i < last:
        nxt = i + 1
        for j in range(last, i + 1, -1):
            if i == 0 and not can_turn[0]:
                d = pts[j] - pts[0]
                off = (math.atan2(d[1], d[0]) - start_heading_rad + math.pi) % (2.0 * math.pi) - math.pi
                if abs(off) > 1e-7:
                    continue
            if (j == last or can_turn[j]) and segment_clear(pts[i], pts[j], length_m=length_m, breadth_m=breadth_m,
                                                          clearance_m=clearance_m, polygons=polygons):
                nxt = j
                break
        out.append(nxt)
        i = nxt
    kept = pts[out]
    keep = np.concatenate(([True], np.hypot(*np.diff(kept, axis=0).T) > GEOM_EPS_M))
    return kept[keep]
