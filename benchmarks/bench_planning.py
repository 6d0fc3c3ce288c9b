"""Planning benchmark: plain and shape-aware planning on a 1000 x 1000 grid, and against OMPL.

Part 1, a 1000 x 1000 grid (0.12 m cells) with ~20 % random rectangles. Baselines measured
in the same run: scikit-image's compiled Dijkstra (``MCP_Geometric``, which cuts corners, so
it is compared with our A* with corner cutting allowed) and a plain ``heapq`` A* in Python
(no corner cutting, compared with our default A*). Costs must be equal (optimal); times are
the best of a few repeats. Then the shape-aware re-plan (any-angle roadmap + lazy A*) on
the same map, and the 8-heading lattice search it replaced.

Part 2, ``sanav plan``'s planner against OMPL 2.0.1 on the seeded maps of
:mod:`benchmarks.mapgen`: RRT*, BIT* and PRM* in the plane with the same rule (states
valid where the turning circle + margin/2 fits, motions valid where the swept body keeps
margin/2, the exact checks of :mod:`sanav_replay.planning.anyangle`), each given
``--ompl-time`` seconds and its path simplified (the simplified path only when it still
obeys the rule, else the raw one); the best OMPL path per map is the reference.
Side by side: success, length ratio, rotation ratio (both counting the first turn from the
start heading), time. Run: ``python -m benchmarks.bench_planning [--maps 20] [--ompl-time 1]``.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from benchmarks.common import median_ms
from benchmarks.mapgen import PlanningMap, generate_map
from sanav_replay.config import PlannerParams, RobotParams
from sanav_replay.errors import NoPathError
from sanav_replay.planning.anyangle import (
    GAP_NODE_SLACK_M,
    anyangle_search,
    build_roadmap,
    polygon_set,
    segment_clear,
    turn_clear,
)
from sanav_replay.planning.astar import astar
from sanav_replay.planning.grid import grid_from_obstacles, path_length_m, rotation_summary
from sanav_replay.planning.shape_aware import (
    PlanResult,
    body_layers,
    body_polygons,
    compute_gaps,
    heading_index,
    plan_paths,
    shape_aware_search,
)
from sanav_replay.world import Obstacle, Pose2D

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


def ompl_plan(m: PlanningMap, planner_name: str, budget_s: float) -> tuple[np.ndarray | None, float]:
    """Best path of one OMPL planner under our rule (None when it finds none) and its time."""
    from ompl import base as ob
    from ompl import geometric as og

    robot, planner = RobotParams(), PlannerParams()
    _, bridges = compute_gaps(m.obstacles, m.map_size_m, robot, planner)
    polys, _ = body_polygons(m.obstacles, bridges, m.map_size_m)
    polygons = polygon_set(polys, m.map_size_m)
    clearance = planner.margin_m / 2.0
    radius = robot.circumradius_m + clearance
    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    for axis in (0, 1):
        bounds.setLow(axis, 0.0)
        bounds.setHigh(axis, m.map_size_m[axis])
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    si = ss.getSpaceInformation()

    def valid_xy(xy: Any) -> bool:
        return turn_clear((xy[0], xy[1]), radius_m=radius, polygons=polygons)

    def valid(state: Any) -> bool:
        return valid_xy((state[0], state[1]))

    class Motion(ob.MotionValidator):  # type: ignore[misc]
        def checkMotion(self, s1: Any, s2: Any, *_: Any) -> bool:  # noqa: N802 (OMPL's name)
            return valid(s2) and segment_clear((s1[0], s1[1]), (s2[0], s2[1]), length_m=robot.length_m,
                                               breadth_m=robot.breadth_m, clearance_m=clearance,
                                               polygons=polygons)

    ss.setStateValidityChecker(valid)
    validator = Motion(si)
    si.setMotionValidator(validator)
    start, goal = space.allocState(), space.allocState()
    start[0], start[1] = m.start.xy_m
    goal[0], goal[1] = m.goal_xy_m
    ss.setStartAndGoalStates(start, goal)
    ss.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    ss.setPlanner({"RRT*": og.RRTstar, "BIT*": og.BITstar, "PRM*": og.PRMstar}[planner_name](si))
    t = time.perf_counter()
    solved = ss.solve(budget_s)
    elapsed = time.perf_counter() - t
    if not solved or not ss.haveExactSolutionPath():
        return None, elapsed
    def points() -> np.ndarray:
        path = ss.getSolutionPath()
        return np.array([[path.getState(i)[0], path.getState(i)[1]] for i in range(path.getStateCount())])

    raw = points()
    ss.simplifySolution()
    simplified = points()
    # OMPL warns that a simplified path "may slightly touch an invalid region": keep it only if it obeys the rule
    ok = all(valid_xy(p) for p in simplified[1:-1]) and all(
        segment_clear(a, b, length_m=robot.length_m, breadth_m=robot.breadth_m, clearance_m=clearance,
                      polygons=polygons) for a, b in zip(simplified[:-1], simplified[1:], strict=True))
    return (simplified if ok else raw), elapsed


def compare_with_ompl(n_maps: int, budget_s: float) -> list[dict[str, Any]]:
    """One row per map: ours and the best OMPL path side by side."""
    import os

    os.environ.setdefault("OMPL_LOG_LEVEL", "ERROR")
    robot = RobotParams()
    rows: list[dict[str, Any]] = []
    for seed in range(n_maps):
        m = generate_map(seed)
        planner = PlannerParams()

        def ours(_: int, m: PlanningMap = m, planner: PlannerParams = planner) -> PlanResult | None:
            try:
                return plan_paths(m.obstacles, m.map_size_m, m.start, m.goal_xy_m, robot, planner)
            except NoPathError:
                return None

        t_ours = median_ms(ours, 3)
        plan = ours(0)
        best: tuple[float, np.ndarray] | None = None
        t_ompl = 0.0
        for name in ("RRT*", "BIT*", "PRM*"):
            path, elapsed = ompl_plan(m, name, budget_s)
            t_ompl += elapsed
            if path is not None and (best is None or path_length_m(path) < best[0]):
                best = (path_length_m(path), path)
        row: dict[str, Any] = {"seed": seed, "gaps": m.barrier_gaps_m, "ours": plan is not None,
                               "ompl": best is not None, "ours_ms": t_ours, "ompl_s": t_ompl}
        if plan is not None and best is not None:
            ompl_rot = rotation_summary(best[1], m.start.theta_rad)[1]
            row.update(length_ratio=plan.shape_aware_length_m / best[0],
                       rotation_ratio=plan.shape_aware_rotation_deg / max(ompl_rot, 1e-9),
                       ours_rot=plan.shape_aware_rotation_deg, ompl_rot=ompl_rot)
        rows.append(row)
        print(f"map {seed:2d} gaps {','.join(f'{g:.2f}' for g in m.barrier_gaps_m) or '-':10s} "
              f"ours {'path' if row['ours'] else 'none':4s} {t_ours:6.1f} ms | OMPL {'path' if row['ompl'] else 'none':4s} "
              f"{t_ompl:4.1f} s" + (f" | length x{row['length_ratio']:.3f}, rotation {row['ours_rot']:5.0f} vs "
                                    f"{row['ompl_rot']:5.0f} deg" if "length_ratio" in row else ""))
    both = [r for r in rows if "length_ratio" in r]
    disagree = [r["seed"] for r in rows if r["ours"] != r["ompl"]]
    if both:
        ratios = np.array([r["length_ratio"] for r in both])
        rot = np.array([r["rotation_ratio"] for r in both])
        print(f"{len(both)} maps with both paths: length ratio median {np.median(ratios):.3f}, max {ratios.max():.3f}; "
              f"rotation ratio median {np.median(rot):.2f}, max {rot.max():.2f}; ours median "
              f"{np.median([r['ours_ms'] for r in rows]):.1f} ms, max {max(r['ours_ms'] for r in rows):.1f} ms; "
              f"OMPL {budget_s:g} s per planner x 3")
    print(f"success differs on maps {disagree or 'none'}")
    return rows


def main() -> None:
    import argparse

    from skimage.graph import MCP_Geometric

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", type=int, default=20, help="generated maps compared with OMPL")
    parser.add_argument("--ompl-time", type=float, default=1.0, help="seconds per OMPL planner and map")
    parser.add_argument("--skip-grid", action="store_true", help="only the OMPL comparison")
    args = parser.parse_args()
    if args.maps:
        compare_with_ompl(args.maps, args.ompl_time)
    if args.skip_grid:
        return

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
    print(f"shape-aware gaps: {t_gaps:.2f} s ({len(bridges)} closed gaps), body layers: {t_layers:.2f} s")
    if sa is not None:
        print(f"8-heading lattice search (the fallback): {t_sa * 1e3:7.1f} ms, {sa.expansions} state expansions, "
              f"cost {sa.cost_cells * CELL_M:.3f} m; state arrays {state_bytes / 1e6:.0f} MB + open list")
    polys, _ = body_polygons(obstacles, bridges, map_size)
    start_pose = Pose2D(*grid.world_from_cell(*start), math.pi / 4)
    goal_xy = grid.world_from_cell(*goal)
    gaps, _ = compute_gaps(obstacles, map_size, robot, planner)

    def any_angle() -> Any:
        roadmap = build_roadmap(start_pose.xy_m, start_pose.theta_rad, goal_xy, polys,
                                polys[:len(obstacles) + len(bridges)], map_size,
                                [(np.array(g.points_m[0]), np.array(g.points_m[1])) for g in gaps
                                 if g.passable and g.width_m < 2 * (robot.circumradius_m + planner.margin_m / 2)
                                 + GAP_NODE_SLACK_M],
                                turn_radius_m=robot.circumradius_m + planner.margin_m / 2)
        found = anyangle_search(roadmap, start_pose.theta_rad, length_m=robot.length_m, breadth_m=robot.breadth_m,
                                clearance_m=planner.margin_m / 2, turn_cost_m_per_rad=0.0)
        return roadmap, found

    any_angle()
    t_aa, (roadmap, found) = best_of(any_angle)
    if found is None:
        print("any-angle shape-aware search: no path on this map")
    else:
        heap_bytes = 32 * found.peak_open  # open list entries are (f, g, node, parent)
        node_bytes = roadmap.nodes_xy_m.nbytes + 8 * 4 * len(roadmap.nodes_xy_m)  # + closed, parent, g, buckets
        print(f"any-angle shape-aware search (roadmap + lazy A*): {t_aa * 1e3:7.1f} ms (goal <= 250 ms), "
              f"{found.nodes} roadmap nodes, {found.expansions} closed, {found.edge_checks} exact edge checks, "
              f"length {found.length_m:.3f} m (lattice {sa.cost_cells * CELL_M if sa else math.nan:.3f} m); "
              f"memory: roadmap {node_bytes / 1e6:.1f} MB + polygon index {roadmap.polygons.items.nbytes / 1e6:.2f} MB "
              f"+ open list peak {found.peak_open} entries = {heap_bytes / 1e6:.1f} MB (lattice: {state_bytes / 1e6:.0f} MB); "
              f"ratio to Dijkstra {t_aa / t_dij:.2f}, to plain A* {t_aa / t_astar:.2f}, to the lattice "
              f"{t_aa / t_sa if sa else math.nan:.2f}")


if __name__ == "__main__":
    main()
