"""Shape-aware planning and smoothing: geometry checked exactly on every scenario and random maps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sanav_replay.config import PlannerParams, RobotParams, SmoothingParams
from sanav_replay.errors import NoPathError
from sanav_replay.planning.astar import astar
from sanav_replay.planning.grid import grid_from_obstacles, rotation_summary
from sanav_replay.planning.shape_aware import (
    PlanNoPathError,
    body_layers,
    compute_gaps,
    heading_index,
    plan_paths,
    shape_aware_search,
)
from sanav_replay.planning.smoothing import smooth_path
from sanav_replay.world import Obstacle, Pose2D, load_scenario

ROBOT = RobotParams()
CELLS = (0.12, 0.15)

# ---------------------------------------------------------------- an independent exact geometry check


def _footprints(centers: np.ndarray, headings: np.ndarray) -> np.ndarray:
    """(P, 4, 2) body corners at poses."""
    hl, hb = ROBOT.length_m / 2, ROBOT.breadth_m / 2
    local = np.array([[-hl, -hb], [hl, -hb], [hl, hb], [-hl, hb]])
    c, s = np.cos(headings)[:, None], np.sin(headings)[:, None]
    x = local[None, :, 0] * c - local[None, :, 1] * s + centers[:, None, 0]
    y = local[None, :, 0] * s + local[None, :, 1] * c + centers[:, None, 1]
    return np.stack([x, y], axis=-1)


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances from points p (..., 2) to segments a-b (..., 2) (broadcast)."""
    d = b - a
    t = np.clip(np.sum((p - a) * d, axis=-1) / np.maximum(np.sum(d * d, axis=-1), 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * d), axis=-1)


def _convex_gaps(fps: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance from each footprint (P, 4, 2) to a convex polygon; -1 where interiors overlap."""
    separated = np.zeros(len(fps), dtype=bool)
    for edges_of in (fps, np.broadcast_to(poly, (len(fps),) + poly.shape)):
        e = np.roll(edges_of, -1, axis=1) - edges_of
        normals = np.stack([-e[..., 1], e[..., 0]], axis=-1)  # (P, E, 2)
        pp = np.einsum("pvk,pek->pev", fps, normals)
        qq = np.einsum("vk,pek->pev", poly, normals)
        separated |= np.any((pp.max(-1) < qq.min(-1)) | (qq.max(-1) < pp.min(-1)), axis=1)
    best = np.full(len(fps), np.inf)
    poly_next = np.roll(poly, -1, axis=0)
    for i in range(len(poly)):  # footprint corners to polygon edges
        best = np.minimum(best, _seg_dist(fps, poly[i], poly_next[i]).min(axis=1))
    fps_next = np.roll(fps, -1, axis=1)
    for v in poly:  # polygon corners to footprint edges
        best = np.minimum(best, _seg_dist(v[None, None, :], fps, fps_next).min(axis=1))
    return np.where(separated, best, -1.0)


def _clearances(centers: np.ndarray, headings: np.ndarray, obstacles: tuple[Obstacle, ...],
                size: tuple[float, float]) -> np.ndarray:
    fps = _footprints(centers, headings)
    u, v = size
    out = np.minimum.reduce([fps[..., 0].min(1), fps[..., 1].min(1), u - fps[..., 0].max(1), v - fps[..., 1].max(1)])
    for o in obstacles:
        out = np.minimum(out, _convex_gaps(fps, o.corners_m()))
    return out


def _assert_smoothed_path_clear(path_xy: np.ndarray, heading: np.ndarray, obstacles: tuple[Obstacle, ...],
                                size: tuple[float, float], margin: float) -> None:
    # every sample exactly, and 4 interpolated poses between samples (chord deviation < 0.5 mm)
    at_samples = _clearances(path_xy, heading, obstacles, size)
    assert at_samples.min() >= margin / 2 - 1e-6, int(np.argmin(at_samples))
    unwrapped = np.unwrap(heading)
    for t in (0.2, 0.4, 0.6, 0.8):
        p = (1 - t) * path_xy[:-1] + t * path_xy[1:]
        h = (1 - t) * unwrapped[:-1] + t * unwrapped[1:]
        between = _clearances(p, h, obstacles, size)
        assert between.min() >= margin / 2 - 5e-4, (t, int(np.argmin(between)))


def _crosses(path_xy: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Does the polyline cross the segment ab (the closest points across a gap)?"""
    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> float:
        return float((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))
    for p, q in zip(path_xy[:-1], path_xy[1:], strict=True):
        if orient(p, q, a) * orient(p, q, b) <= 0 and orient(a, b, p) * orient(a, b, q) <= 0:
            return True
    return False


def _plan_and_smooth(obstacles: tuple[Obstacle, ...], size: tuple[float, float], start: Pose2D,
                     goal: tuple[float, float], cell: float):  # type: ignore[no-untyped-def]
    planner = PlannerParams(cell_size_m=cell)
    plan = plan_paths(obstacles, size, start, goal, ROBOT, planner)
    smoothed = smooth_path(plan.shape_aware_xy_m, obstacles, size, ROBOT, planner, SmoothingParams(), goal_xy_m=goal)
    return plan, smoothed, planner


def _check_plan(plan, smoothed, obstacles, size, planner) -> None:  # type: ignore[no-untyped-def]
    assert np.all(np.diff(smoothed.xy_m, axis=0).__abs__().sum(axis=1) >= 0)
    steps = np.hypot(*np.diff(smoothed.xy_m, axis=0).T)
    assert steps.max() <= SmoothingParams().sample_spacing_m + 1e-9
    # the plan runs from the true start to the true goal
    assert np.allclose(plan.shape_aware_xy_m[0], plan.start.xy_m, atol=1e-12)
    assert np.allclose(plan.shape_aware_xy_m[-1], plan.goal_xy_m, atol=1e-12)
    _assert_smoothed_path_clear(smoothed.xy_m, smoothed.heading_rad, obstacles, size, planner.margin_m)
    for gap in plan.gaps:
        if not gap.passable:
            a, b = np.array(gap.points_m)
            assert not _crosses(smoothed.xy_m, a, b), gap
            assert not _crosses(plan.shape_aware_xy_m, a, b), gap


# ---------------------------------------------------------------- shipped scenarios


@pytest.mark.parametrize("cell", CELLS)
def test_case1_replans_round_the_narrow_gap(cell: float) -> None:
    sc = load_scenario("case1")
    plan, smoothed, planner = _plan_and_smooth(sc.obstacles, sc.map_size_m, sc.start, sc.goal_xy_m, cell)
    assert plan.replanned
    assert plan.reason == ("plain A* path passes the 0.32 m gap between obstacles 1 and 2, narrower than "
                           "robot 0.30 m + margin 0.05 m")
    assert plan.shape_aware_xy_m[:, 1].max() > 1.9  # round the top, through the 0.50 m gap
    _check_plan(plan, smoothed, sc.obstacles, sc.map_size_m, planner)


@pytest.mark.parametrize("name", ["case1", "case2"])
@pytest.mark.parametrize("cell", CELLS)
def test_plain_astar_crosses_the_narrow_gap(name: str, cell: float) -> None:
    sc = load_scenario(name)
    grid = grid_from_obstacles(sc.obstacles, sc.map_size_m, cell)
    plain = astar(grid.occupied, grid.cell_from_world(sc.start.xy_m), grid.cell_from_world(sc.goal_xy_m))
    gaps, _ = compute_gaps(sc.obstacles, sc.map_size_m, ROBOT, PlannerParams(cell_size_m=cell))
    narrow = next(g for g in gaps if (g.obstacle_a, g.obstacle_b) == (1, 2))
    assert narrow.width_m == pytest.approx(0.32) and not narrow.passable
    assert _crosses(grid.world_from_cells(plain.path_rc), *np.array(narrow.points_m))


@pytest.mark.parametrize("cell", CELLS)
def test_case2_takes_the_048_gap(cell: float) -> None:
    sc = load_scenario("case2")
    plan, smoothed, planner = _plan_and_smooth(sc.obstacles, sc.map_size_m, sc.start, sc.goal_xy_m, cell)
    assert plan.replanned and "0.32 m gap between obstacles 1 and 2" in plan.reason
    wide = next(g for g in plan.gaps if (g.obstacle_a, g.obstacle_b) == (2, 3))
    assert wide.passable and wide.width_m == pytest.approx(0.48)
    assert _crosses(smoothed.xy_m, *np.array(wide.points_m))
    _check_plan(plan, smoothed, sc.obstacles, sc.map_size_m, planner)


@pytest.mark.parametrize("cell", CELLS)
def test_widegap_is_taken(cell: float) -> None:
    sc = load_scenario("widegap")
    plan, smoothed, planner = _plan_and_smooth(sc.obstacles, sc.map_size_m, sc.start, sc.goal_xy_m, cell)
    wide = next(g for g in plan.gaps if (g.obstacle_a, g.obstacle_b) == (1, 2))
    assert wide.passable and wide.width_m == pytest.approx(0.48)
    assert _crosses(plan.shape_aware_xy_m, *np.array(wide.points_m))
    assert _crosses(smoothed.xy_m, *np.array(wide.points_m))
    _check_plan(plan, smoothed, sc.obstacles, sc.map_size_m, planner)


@pytest.mark.parametrize("cell", CELLS)
def test_nopath_names_the_gap(cell: float) -> None:
    sc = load_scenario("nopath")
    with pytest.raises(PlanNoPathError, match=r"^goal enclosed: gap of 0\.21 m between obstacles 1 and 2 is narrower "
                                              r"than robot 0\.30 m \+ margin 0\.05 m$") as info:
        plan_paths(sc.obstacles, sc.map_size_m, sc.start, sc.goal_xy_m, ROBOT, PlannerParams(cell_size_m=cell))
    (gap,) = info.value.certificate.closed_gaps
    assert (gap.obstacle_a, gap.obstacle_b) == (1, 2) and gap.width_m == pytest.approx(0.21) and not gap.passable


def test_end_errors() -> None:
    sc = load_scenario("case1")
    planner = PlannerParams()
    with pytest.raises(NoPathError, match="goal outside the map"):
        plan_paths(sc.obstacles, sc.map_size_m, sc.start, (4.0, 1.0), ROBOT, planner)
    with pytest.raises(NoPathError, match="start inside an obstacle: .* obstacle 1"):
        plan_paths(sc.obstacles, sc.map_size_m, Pose2D(1.8, 0.6), sc.goal_xy_m, ROBOT, planner)
    with pytest.raises(NoPathError, match="goal too close to the left wall"):
        plan_paths(sc.obstacles, sc.map_size_m, sc.start, (0.05, 1.0), ROBOT, planner)


# ---------------------------------------------------------------- random maps


@st.composite
def _random_map(draw: st.DrawFn) -> tuple[Obstacle, ...]:
    n = draw(st.integers(1, 5))
    out = []
    for i in range(n):
        cx = draw(st.floats(0.9, 2.7))
        cy = draw(st.floats(0.1, 2.3))
        w = draw(st.floats(0.1, 0.6))
        h = draw(st.floats(0.1, 0.9))
        angle = draw(st.sampled_from([0.0, 15.0, 30.0, 45.0]))
        out.append(Obstacle(i + 1, (cx, cy), (w, h), math.radians(angle)))
    return tuple(out)


@pytest.mark.parametrize("cell", CELLS)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(obstacles=_random_map())
def test_random_maps_keep_the_body_clear(cell: float, obstacles: tuple[Obstacle, ...]) -> None:
    size = (3.6, 2.4)
    start, goal = Pose2D(0.4, 1.2, 0.0), (3.2, 1.2)
    try:
        plan, smoothed, planner = _plan_and_smooth(obstacles, size, start, goal, cell)
    except NoPathError as err:
        assert str(err).startswith(("goal enclosed:", "goal unreachable:", "goal too close", "start too close"))
        return
    _check_plan(plan, smoothed, obstacles, size, planner)


@settings(max_examples=25, deadline=None)
@given(start=st.tuples(st.integers(0, 19), st.integers(0, 29)), goal=st.tuples(st.integers(0, 19), st.integers(0, 29)),
       heading=st.integers(0, 7))
def test_turn_penalty_never_adds_rotation_at_equal_length(start: tuple[int, int], goal: tuple[int, int],
                                                          heading: int) -> None:
    # a point-sized robot on an open 0.12 m map, so both searches see the same free cells
    robot = RobotParams(length_m=0.01, breadth_m=0.01)
    planner = PlannerParams(cell_size_m=0.12, margin_m=0.0)
    obstacles = (Obstacle(1, (1.8, 1.2), (0.5, 0.7)),)
    grid = grid_from_obstacles(obstacles, (3.6, 2.4), 0.12)
    if grid.occupied[start] or grid.occupied[goal] or start == goal:
        return
    plain = astar(grid.occupied, start, goal)
    _, bridges = compute_gaps(obstacles, grid.map_size_m, robot, planner)
    shaped = shape_aware_search(body_layers(grid, obstacles, bridges, robot, planner), start, heading, goal,
                                planner.turn_cost_per_45deg)
    assert shaped is not None
    plain_xy, shaped_xy = grid.world_from_cells(plain.path_rc), grid.world_from_cells(shaped.path_rc)
    theta = heading * math.pi / 4
    assert heading_index(theta) == heading
    length = lambda xy: float(np.hypot(*np.diff(xy, axis=0).T).sum())  # noqa: E731
    if abs(length(plain_xy) - length(shaped_xy)) < 1e-9:
        assert rotation_summary(shaped_xy, theta)[1] <= rotation_summary(plain_xy, theta)[1] + 1e-9


@pytest.mark.parametrize("offset_m", [0.0, 0.001, 0.004])
def test_an_obstacle_touching_a_wall_is_not_a_gap(offset_m: float) -> None:
    # a detected box 0-4 mm off the bottom wall: one wall with it, never a "0.00 m gap"
    ob = Obstacle(3, (1.8, 0.3 + offset_m), (0.4, 0.6))
    gaps, bridges = compute_gaps((ob,), (3.6, 2.4), ROBOT, PlannerParams())
    assert all(not (g.obstacle_a == 3 and g.boundary == "bottom") for g in gaps)
    assert not bridges
    plan = plan_paths((ob,), (3.6, 2.4), Pose2D(0.4, 1.2), (3.2, 1.2), ROBOT, PlannerParams())
    assert "0.00 m" not in plan.reason


def test_a_start_that_can_neither_turn_nor_drive_on_is_no_path() -> None:
    # the start is 0.235 m from a diamond ahead (< 0.237 m turning radius + margin/2): the lattice's
    # centroid path would start elsewhere; from the true pose there is none, and the reason says why
    ob = (Obstacle(1, (0.900390625, 1.1875), (0.375, 0.375), math.radians(45.0)),)
    with pytest.raises(PlanNoPathError, match=r"^start too close to obstacle 1: .* can neither turn in place"):
        plan_paths(ob, (3.6, 2.4), Pose2D(0.4, 1.2, 0.0), (3.2, 1.2), ROBOT, PlannerParams())
    # turned towards open space it goes
    plan = plan_paths(ob, (3.6, 2.4), Pose2D(0.4, 1.2, math.pi / 2), (3.2, 1.2), ROBOT, PlannerParams())
    assert np.allclose(plan.shape_aware_xy_m[0], (0.4, 1.2))
