"""The shape-aware planner on 60 seeded maps (benchmarks.mapgen): never misses a path, certificates hold.

Independent witnesses: a brute-force search on a fine 0.02 m heading lattice (8 headings,
turn in place only where the circumscribed circle fits) decides whether a path exists;
shapely (not the planner's geometry) checks every planned path's clearance and every
no-path certificate's gap widths against the scenario's obstacles by id.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point, Polygon, box
from shapely.ops import nearest_points

from benchmarks.mapgen import PlanningMap, generate_map
from sanav_replay.config import PlannerParams, RobotParams
from sanav_replay.planning.grid import grid_from_obstacles
from sanav_replay.planning.shape_aware import (
    CONTACT_M,
    PlanNoPathError,
    PlanResult,
    body_layers,
    compute_gaps,
    heading_index,
    plan_paths,
    reachable_cells,
)
from sanav_replay.world import Obstacle, Pose2D

ROBOT = RobotParams()
PLANNER = PlannerParams()
SEEDS = range(60)
BRUTE_CELL_M = 0.02


def _brute_force_reaches(m: PlanningMap) -> bool:
    planner = PlannerParams(cell_size_m=BRUTE_CELL_M)
    grid = grid_from_obstacles(m.obstacles, m.map_size_m, BRUTE_CELL_M)
    _, bridges = compute_gaps(m.obstacles, m.map_size_m, ROBOT, planner)
    layers = body_layers(grid, m.obstacles, bridges, ROBOT, planner)
    s = grid.cell_from_world(m.start.xy_m)
    g = grid.cell_from_world(m.goal_xy_m)
    return bool(reachable_cells(layers, [(s[0], s[1], heading_index(m.start.theta_rad))])[g])


def _shapes(m: PlanningMap) -> dict[int, Polygon]:
    return {o.id: Polygon(o.corners_m()) for o in m.obstacles}


def _walls(m: PlanningMap) -> dict[str, shapely.Geometry]:
    u, v = m.map_size_m
    return {"bottom": LineString([(0, 0), (u, 0)]), "right": LineString([(u, 0), (u, v)]),
            "top": LineString([(0, v), (u, v)]), "left": LineString([(0, 0), (0, v)])}


def _check_path_with_shapely(plan: PlanResult, m: PlanningMap) -> None:
    nodes = plan.shape_aware_xy_m
    assert np.allclose(nodes[0], m.start.xy_m) and np.allclose(nodes[-1], m.goal_xy_m)
    everything = shapely.union_all(list(_shapes(m).values()))
    room = box(0, 0, *m.map_size_m)
    c = PLANNER.margin_m / 2
    heading = m.start.theta_rad
    for a, b in zip(nodes[:-1], nodes[1:], strict=True):
        d = b - a
        new = math.atan2(d[1], d[0])
        turn = abs((new - heading + math.pi) % (2 * math.pi) - math.pi)
        if turn > 1e-6:  # turning in place at a: the circumscribed circle keeps margin/2
            assert everything.distance(Point(a)) >= ROBOT.circumradius_m + c - 1e-6
            assert room.exterior.distance(Point(a)) >= ROBOT.circumradius_m + c - 1e-6
        ux, uy = math.cos(new), math.sin(new)
        hl, hb = ROBOT.length_m / 2, ROBOT.breadth_m / 2
        corners = [a - hl * np.array([ux, uy]) - hb * np.array([-uy, ux]),
                   b + hl * np.array([ux, uy]) - hb * np.array([-uy, ux]),
                   b + hl * np.array([ux, uy]) + hb * np.array([-uy, ux]),
                   a - hl * np.array([ux, uy]) + hb * np.array([-uy, ux])]
        swept = Polygon(corners)
        assert everything.distance(swept) >= c - 1e-6
        assert room.contains(swept) and room.exterior.distance(swept) >= c - 1e-6
        heading = new
    # closed gaps (recomputed with shapely) are never crossed
    shapes = _shapes(m)
    ids = sorted(shapes)
    path = LineString(nodes)
    for i, ia in enumerate(ids):
        for ib in ids[i + 1:]:
            gap = shapes[ia].distance(shapes[ib])
            if CONTACT_M < gap <= ROBOT.footprint_m + PLANNER.margin_m:
                pa, pb = nearest_points(shapes[ia], shapes[ib])
                assert not path.crosses(LineString([pa, pb])), (ia, ib, gap)


def _check_certificate(err: PlanNoPathError, m: PlanningMap) -> None:
    cert = err.certificate
    shapes = _shapes(m)
    walls = _walls(m)
    for gap in cert.closed_gaps:
        other = walls[gap.boundary] if gap.obstacle_b == 0 else shapes[gap.obstacle_b]
        width = shapes[gap.obstacle_a].distance(other)
        assert width == pytest.approx(gap.width_m, abs=1e-9)
        assert CONTACT_M < width <= ROBOT.footprint_m + PLANNER.margin_m  # really closed, and not a contact
        assert gap.describe().split(" m ")[0] in str(err)  # the message names it
    assert cert.closed_gaps or cert.turn_blocked or "too close" in str(err)


def test_generated_maps_never_miss_a_path() -> None:
    found = through_barrier = no_path = 0
    for seed in SEEDS:
        m = generate_map(seed)
        exists = _brute_force_reaches(m)
        try:
            plan = plan_paths(m.obstacles, m.map_size_m, m.start, m.goal_xy_m, ROBOT, PLANNER)
        except PlanNoPathError as err:
            assert not exists, f"map {seed}: brute force finds a path, the planner says {err}"
            _check_certificate(err, m)
            no_path += 1
            continue
        if exists:  # the any-angle search itself found it, not the lattice fallback
            assert plan.method in ("any-angle", "plain A*"), (seed, plan.method)
        _check_path_with_shapely(plan, m)
        found += 1
        through_barrier += bool(m.barrier_gaps_m)
    # the test is not vacuous: both outcomes occur, and paths through the barrier's gaps
    assert found >= 25 and no_path >= 10 and through_barrier >= 10, (found, no_path, through_barrier)


def test_map_generator_is_seeded_and_offsets_gaps_from_the_grid() -> None:
    a, b = generate_map(11), generate_map(11)
    assert a == b
    xs = {round(generate_map(s).obstacles[0].center_xy_m[0] / 0.12 % 1.0, 3) for s in range(1, 40, 2)}
    assert len(xs) > 10  # barrier positions are not aligned to the 0.12 m cells
    widths = [w for s in range(1, 120, 2) for w in generate_map(s).barrier_gaps_m]
    assert min(widths) >= 0.30 and max(widths) <= 0.50
    assert any(w < 0.35 for w in widths) and any(w > 0.35 for w in widths)


@settings(max_examples=40, deadline=None)
@given(x=st.floats(1.4, 2.2), y=st.floats(0.8, 1.6), width=st.floats(0.351, 0.47), thick=st.floats(0.05, 0.8),
       tilt_deg=st.floats(-25.0, 25.0), start_y=st.floats(0.4, 2.0), goal_y=st.floats(0.4, 2.0))
def test_a_barrier_gap_wider_than_m_plus_margin_is_always_passed(x: float, y: float, width: float, thick: float,
                                                                 tilt_deg: float, start_y: float,
                                                                 goal_y: float) -> None:
    """Any open gap, at any offset to the grid, tilted, as long as a corridor: the any-angle search passes it."""
    tilt = math.radians(tilt_deg)
    along = np.array([-math.sin(tilt), math.cos(tilt)])  # the barrier's direction
    centre = np.array([x, y])
    half = 1.6  # each piece 3.2 m long: reaches through both walls
    pieces = []
    for k, side in enumerate((-1.0, 1.0)):
        c = centre + side * (width / 2 + half) * along
        pieces.append(Obstacle(k + 1, (float(c[0]), float(c[1])), (thick, 2 * half), tilt))
    start, goal = Pose2D(0.4, start_y, 0.0), (3.2, goal_y)
    everything = shapely.union_all([Polygon(p.corners_m()) for p in pieces])
    assume(min(everything.distance(Point(start.xy_m)), everything.distance(Point(goal))) > 0.3)
    plan = plan_paths(tuple(pieces), (3.6, 2.4), start, goal, ROBOT, PLANNER)
    assert plan.method in ("any-angle", "plain A*")  # never the lattice fallback
    m = PlanningMap(-1, tuple(pieces), start, goal, (width,))
    _check_path_with_shapely(plan, m)
