"""Plain A* on an occupancy grid (pipeline step 1): 8-connected, octile, no corner cutting.

Moves from cell (r, c) go to the 8 neighbours in the fixed order of :data:`DIRECTIONS`
(E, NE, N, NW, W, SW, S, SE in the floor frame, row up = +y); a straight step costs 1, a
diagonal step sqrt(2) (in cell lengths). A diagonal step needs both orthogonal cells it
passes between to be free (no corner cutting, the MovingAI convention), unless
``allow_corner_cutting`` is set (only used to compare with solvers that cut corners).

The heuristic is the octile distance, admissible and consistent on this graph:

    h(dr, dc) = max(|dr|, |dc|) + (sqrt(2) - 1) * min(|dr|, |dc|)

so the first time the goal is popped its cost is optimal. The open list is an indexed
binary heap on arrays with lazy deletion; ties are broken deterministically: smaller f
first, then larger g (deeper, closer to the goal), then smaller cell index. Memory is
O(cells) plus the open list, which grows by doubling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sanav_replay.errors import NoPathError
from sanav_replay.planning.kernels import compiled, kernel

SQRT2 = math.sqrt(2.0)

DIRECTIONS = np.array(
    [[0, 1], [1, 1], [1, 0], [1, -1], [0, -1], [-1, -1], [-1, 0], [-1, 1]], dtype=np.int64
)
"""(drow, dcol) of the 8 moves; direction d has heading 45 * d degrees CCW from +x."""

STEP_COST = np.array([1.0, SQRT2, 1.0, SQRT2, 1.0, SQRT2, 1.0, SQRT2])
"""Cost of a move in each direction, in cell lengths."""


@dataclass(frozen=True)
class AStarResult:
    """An optimal grid path."""

    path_rc: np.ndarray
    """(N, 2) int64 (row, col) from start to goal inclusive."""
    cost_cells: float
    """Path length in cell lengths (straight 1, diagonal sqrt 2)."""
    expansions: int
    """Number of cells taken off the open list and expanded."""


# --------------------------------------------------------------------------- binary heap
# A binary min-heap on three parallel arrays (node id, f, g) with lazy deletion: a node is
# pushed again whenever its g improves, and stale entries (g larger than the node's best,
# or node already closed) are skipped when popped. Sifting moves a "hole" instead of
# swapping. Order: f ascending, then g descending, then node id ascending (deterministic).
# The arrays grow by doubling, so memory follows the open list, not the grid.


@kernel(inline=True)
def _before(f1: float, g1: float, n1: int, f2: float, g2: float, n2: int) -> bool:
    if f1 != f2:
        return f1 < f2
    if g1 != g2:
        return g1 > g2
    return n1 < n2


@kernel()
def heap_grow(hn: np.ndarray, hf: np.ndarray, hg: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Double the heap's capacity."""
    n = hn.shape[0]
    hn2 = np.empty(2 * n, dtype=hn.dtype)
    hf2 = np.empty(2 * n, dtype=hf.dtype)
    hg2 = np.empty(2 * n, dtype=hg.dtype)
    hn2[:n] = hn
    hf2[:n] = hf
    hg2[:n] = hg
    return hn2, hf2, hg2


@kernel(inline=True)
def heap_push(hn: np.ndarray, hf: np.ndarray, hg: np.ndarray, size: int, node: int, f: float, g: float) -> int:
    """Insert (node, f, g) (capacity guaranteed by the caller); returns the new size."""
    i = size
    while i > 0:
        parent = (i - 1) >> 1
        if _before(f, g, node, hf[parent], hg[parent], hn[parent]):
            hn[i] = hn[parent]
            hf[i] = hf[parent]
            hg[i] = hg[parent]
            i = parent
        else:
            break
    hn[i] = node
    hf[i] = f
    hg[i] = g
    return size + 1


@kernel(inline=True)
def heap_pop(hn: np.ndarray, hf: np.ndarray, hg: np.ndarray, size: int) -> tuple[int, float, int]:
    """Remove the best entry; returns (node, its g, new size)."""
    node = hn[0]
    g_node = hg[0]
    size -= 1
    if size > 0:
        # move the last entry into the root's hole and sift the hole down
        ln, lf, lg = hn[size], hf[size], hg[size]
        i = 0
        while True:
            child = 2 * i + 1
            if child >= size:
                break
            if child + 1 < size and _before(hf[child + 1], hg[child + 1], hn[child + 1],
                                            hf[child], hg[child], hn[child]):
                child += 1
            if _before(hf[child], hg[child], hn[child], lf, lg, ln):
                hn[i] = hn[child]
                hf[i] = hf[child]
                hg[i] = hg[child]
                i = child
            else:
                break
        hn[i] = ln
        hf[i] = lf
        hg[i] = lg
    return node, g_node, size


@kernel(inline=True)
def octile(dr: int, dc: int) -> float:
    """Octile distance in cells: max + (sqrt 2 - 1) min of |dr|, |dc|."""
    a = abs(dr)
    b = abs(dc)
    if a < b:
        a, b = b, a
    return a + (math.sqrt(2.0) - 1.0) * b


# --------------------------------------------------------------------------- the search


@kernel("Tuple((int64[:, ::1], float64, int64))(boolean[:, ::1], int64, int64, int64, int64, boolean)")
def _astar_kernel(free_pad: np.ndarray, sr: int, sc: int, gr: int, gc: int,
                  corner_cut: bool) -> tuple[np.ndarray, float, int]:
    """A* on a grid padded with one blocked cell on every side (no bounds checks).

    ``free_pad`` is (rows + 2, cols + 2) bool; (sr, sc), (gr, gc) are unpadded (row, col).
    Returns (path (N, 2) unpadded (row, col), cost, expansions); an empty path if none.
    """
    rows_p, cols_p = free_pad.shape
    free = free_pad.ravel()
    n = rows_p * cols_p
    g = np.full(n, np.inf)
    parent_dir = np.full(n, -1, dtype=np.int8)
    closed = np.zeros(n, dtype=np.bool_)
    dr = np.array([0, 1, 1, 1, 0, -1, -1, -1])
    dc = np.array([1, 1, 0, -1, -1, -1, 0, 1])
    offset = dr * cols_p + dc  # flat index step of each direction
    sq2 = math.sqrt(2.0)
    k_diag = sq2 - 1.0
    cap = 4096
    hn = np.empty(cap, dtype=np.int64)
    hf = np.empty(cap)
    hg = np.empty(cap)

    start = (sr + 1) * cols_p + (sc + 1)
    goal = (gr + 1) * cols_p + (gc + 1)
    g[start] = 0.0
    size = heap_push(hn, hf, hg, 0, start, octile(gr - sr, gc - sc), 0.0)
    expansions = 0
    found = False
    while size > 0:
        node, g_popped, size = heap_pop(hn, hf, hg, size)
        if closed[node] or g_popped > g[node]:
            continue  # stale entry
        closed[node] = True
        if node == goal:
            found = True
            break
        expansions += 1
        r = node // cols_p - 1
        c = node % cols_p - 1
        g_node = g[node]
        for d in range(8):
            nb = node + offset[d]
            if not free[nb] or closed[nb]:
                continue
            step = 1.0
            if d & 1:
                # diagonal: both orthogonal cells between must be free (no corner cutting)
                if not corner_cut and (not free[node + dc[d]] or not free[node + dr[d] * cols_p]):
                    continue
                step = sq2
            ng = g_node + step
            if ng < g[nb]:
                g[nb] = ng
                parent_dir[nb] = d
                if size >= hn.shape[0]:
                    hn, hf, hg = heap_grow(hn, hf, hg)
                # octile heuristic: max + (sqrt 2 - 1) min of the remaining |drow|, |dcol|
                a = abs(gr - r - dr[d])
                b = abs(gc - c - dc[d])
                f = ng + (a + k_diag * b if a >= b else b + k_diag * a)
                size = heap_push(hn, hf, hg, size, nb, f, ng)
    if not found:
        return np.empty((0, 2), dtype=np.int64), np.inf, expansions
    # walk the parent directions back from the goal
    count = 1
    node = goal
    while node != start:
        node -= offset[parent_dir[node]]
        count += 1
    path = np.empty((count, 2), dtype=np.int64)
    node = goal
    for i in range(count - 1, -1, -1):
        path[i, 0] = node // cols_p - 1
        path[i, 1] = node % cols_p - 1
        if i > 0:
            node -= offset[parent_dir[node]]
    return path, g[goal], expansions


def astar(occupied: np.ndarray, start_rc: tuple[int, int], goal_rc: tuple[int, int], *,
          allow_corner_cutting: bool = False) -> AStarResult:
    """Shortest 8-connected path on a boolean occupancy grid (True = blocked).

    ``start_rc`` and ``goal_rc`` are (row, col). Raises :class:`NoPathError` when either
    end is outside the grid or occupied, or when no path connects them.
    """
    occ = np.asarray(occupied)
    if occ.ndim != 2:
        raise ValueError(f"occupancy must be a 2-D (rows, cols) array, got shape {occ.shape}")
    rows, cols = occ.shape
    for label, (r, c) in (("start", start_rc), ("goal", goal_rc)):
        if not (0 <= r < rows and 0 <= c < cols):
            raise NoPathError(f"{label} cell ({r}, {c}) is outside the {rows} x {cols} grid")
        if occ[r, c]:
            raise NoPathError(f"{label} cell ({r}, {c}) is occupied")
    free_pad = np.zeros((rows + 2, cols + 2), dtype=np.bool_)
    free_pad[1:-1, 1:-1] = ~occ.astype(np.bool_)
    path, cost, expansions = compiled(_astar_kernel)(free_pad, int(start_rc[0]), int(start_rc[1]),
                                           int(goal_rc[0]), int(goal_rc[1]), bool(allow_corner_cutting))
    if len(path) == 0:
        raise NoPathError(
            f"no grid path from cell {tuple(start_rc)} to cell {tuple(goal_rc)}",
            hint="the goal is enclosed by occupied cells",
        )
    return AStarResult(path_rc=path, cost_cells=float(cost), expansions=int(expansions))
