"""Planning benchmark: plain and shape-aware A* on a 1000 x 1000 grid with ~20 % random rectangles.

Baselines measured in the same run: scikit-image's compiled Dijkstra (``MCP_Geometric``,
which cuts corners, so it is compared with our A* with corner cutting allowed) and a plain
``heapq`` A* in Python (no corner cutting, compared with our default A*). Costs must be
equal (optimal); times are the best of a few repeats. Run: ``python -m benchmarks.bench_planning``.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from sanav_replay.config import PlannerParams, RobotParams
from sanav_replay.planning.astar import astar
from sanav_replay.planning.grid import grid_from_obstacles
from sanav_replay.planning.shape_aware import (
    body_layers,
    compute_gaps,
    heading_index,
    shape_aware_search,
)
from sanav_replay.world import Obstacle

CELLS = 1000
CELL_M = 0.12
COVER = 0.20
SEED = 7


def random_obstacles(seed: int = SEED) -> tuple[tuple[Obstacle, ...], tuple[float, float]]:
    """Axis-aligned rectangles (0.6-3.6 m sides) until ~COVER of the map is covered; corners kept free."""
    rng = np.random.default_rng(seed)
    side = CELLS * CELL_M
    cover = np.zeros((CELLS, CELLS), dtype=bool)
    obstacles: list[Obstacle] = []
    while cover.mean() < COVER:
        w, h = rng.uniform(0.6, 3.6, size=2)
        cx, cy = rng.uniform(0, side, size=2)
        if min(math.hypot(cx, cy), math.hypot(side - cx, side - cy)) < 6.0:
            continue
        obstacles.append(Obstacle(len(obstacles) + 1, (float(cx), float(cy)), (float(w), float(h))))
        c0, c1 = int(max(cx - w / 2, 0) / CELL_M), int(min(cx + w / 2, side) / CELL_M)
        r0, r1 = int(max(cy - h / 2, 0) / CELL_M), int(min(cy + h / 2, side) / CELL_M)
        cover[r0:r1 + 1, c0:c1 + 1] = True
    return tuple(obstacles), (side, side)


def heapq_astar(occupied: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> tuple[float, int]:
    """Reference A* in pure Python (octile, no corner cutting)."""
    rows, cols = occupied.shape
    free = ~occupied
    k = math.sqrt(2) - 1

    def h(r: int, c: int) -> float:
        a, b = abs(r - goal[0]), abs(c - goal[1])
        return max(a, b) + k * min(a, b)

    g = {start: 0.0}
    closed: set[tuple[int, int]] = set()
    heap = [(h(*start), 0.0, start)]
    expansions = 0
    moves = [(0, 1, 1.0), (1, 1, math.sqrt(2)), (1, 0, 1.0), (1, -1, math.sqrt(2)),
             (0, -1, 1.0), (-1, -1, math.sqrt(2)), (-1, 0, 1.0), (-1, 1, math.sqrt(2))]
    while heap:
        _, gn, node = heapq.heappop(heap)
        if node in closed:
            continue
        closed.add(node)
        if node == goal:
            return gn, expansions
        expansions += 1
        r, c = node
        for dr, dc, step in moves:
            nr, nc = r + dr, c + dc
            if not (0 <= nr < rows and 0 <= nc < cols) or not free[nr, nc]:
                continue
            if dr and dc and (not free[r, nc] or not free[nr, c]):
                continue
            ng = gn + step
            if ng < g.get((nr, nc), math.inf):
                g[(nr, nc)] = ng
                heapq.heappush(heap, (ng + h(nr, nc), ng, (nr, nc)))
    return math.inf, expansions


def best_of(fn: Callable[[], Any], repeats: int = 3) -> tuple[float, Any]:
    best, out = math.inf, None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main() -> None:
    from skimage.graph import MCP_Geometric

    obstacles, map_size = random_obstacles()
    grid = grid_from_obstacles(obstacles, map_size, CELL_M)
    occ = grid.occupied
    start, goal = (2, 2), (CELLS - 3, CELLS - 3)
    print(f"grid {CELLS}x{CELLS}, {len(obstacles)} rectangles, {occ.mean():.1%} occupied")

    astar(occ, start, goal)  # compile (or load the numba cache) outside the timing
    astar(occ, start, goal, allow_corner_cutting=True)
    t_astar, res = best_of(lambda: astar(occ, start, goal))
    t_astar_cc, res_cc = best_of(lambda: astar(occ, start, goal, allow_corner_cutting=True))

    costs = np.where(occ, -1.0, 1.0)

    def dijkstra() -> float:
        mcp = MCP_Geometric(costs, fully_connected=True)
        cum, _ = mcp.find_costs([start], [goal])
        return float(cum[goal])

    t_dij, dij_cost = best_of(dijkstra)
    t_heapq, (heapq_cost, heapq_exp) = best_of(lambda: heapq_astar(occ, start, goal), repeats=1)

    print(f"plain A* (no corner cutting): {t_astar * 1e3:7.1f} ms, {res.expansions} expansions, "
          f"{res.expansions / t_astar / 1e6:.2f} M expansions/s, cost {res.cost_cells:.6f}")
    print(f"heapq A* (no corner cutting): {t_heapq * 1e3:7.1f} ms, {heapq_exp} expansions, "
          f"{heapq_exp / t_heapq / 1e6:.2f} M/s, cost {heapq_cost:.6f}, equal: {abs(heapq_cost - res.cost_cells) < 1e-6}")
    print(f"plain A* (corner cutting):    {t_astar_cc * 1e3:7.1f} ms, cost {res_cc.cost_cells:.6f}")
    print(f"skimage MCP_Geometric:        {t_dij * 1e3:7.1f} ms, cost {dij_cost:.6f}, "
          f"equal to A* with corner cutting: {abs(dij_cost - res_cc.cost_cells) < 1e-6}")
    print(f"ratio plain A* / Dijkstra: {t_astar / t_dij:.3f} (goal <= 0.25); "
          f"A* / heapq A*: {t_astar / t_heapq:.3f}")

    robot, planner = RobotParams(), PlannerParams(cell_size_m=CELL_M)
    t = time.perf_counter()
    _, bridges = compute_gaps(obstacles, map_size, robot, planner)
    t_gaps = time.perf_counter() - t
    t = time.perf_counter()
    layers = body_layers(grid, obstacles, bridges, robot, planner)
    t_layers = time.perf_counter() - t
    heading = heading_index(math.pi / 4)
    shape_aware_search(layers, start, heading, goal, planner.turn_cost_per_45deg)  # compile / cache
    t_sa, sa = best_of(lambda: shape_aware_search(layers, start, heading, goal, planner.turn_cost_per_45deg))
    state_bytes = CELLS * CELLS * 8 * (8 + 1 + 1)
    if sa is None:
        print("shape-aware: no path on this map")
    else:
        print(f"shape-aware gaps: {t_gaps:.2f} s ({len(bridges)} closed gaps), body layers: {t_layers:.2f} s")
        print(f"shape-aware search: {t_sa * 1e3:7.1f} ms (goal <= 500 ms), {sa.expansions} state expansions, "
              f"{sa.expansions / t_sa / 1e6:.2f} M/s, cost {sa.cost_cells:.3f} (plain {res.cost_cells:.3f}); "
              f"state arrays {state_bytes / 1e6:.0f} MB + open list; ratio to Dijkstra {t_sa / t_dij:.2f}")


if __name__ == "__main__":
    main()
