"""The chapter's gap rule tested directly on ``compute_gaps`` (SPEC "The shape rule, exactly").

A gap d between two obstacles, or an obstacle and a wall, is passable iff d > M + margin,
M = max(L, B); a closed gap gets a bridge polygon filling the space between the two. The
tables put gaps a millimetre below, at and above the limit, and on both sides of the
geometric tolerance (GEOM_EPS_M), so a limit moved by half the margin, a ``>`` turned into
``>=`` or ``M = min(L, B)`` fails here, not only in end-to-end plans.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
import shapely.ops
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon, box

from sanav_replay.config import PlannerParams, RobotParams
from sanav_replay.planning.grid import (
    GEOM_EPS_M,
    WALL_NAMES,
    closest_points_m,
    polygon_distance_m,
    wall_polygons,
)
from sanav_replay.planning.shape_aware import CONTACT_M, Gap, compute_gaps
from sanav_replay.world import Obstacle

MAP = (3.6, 2.4)
"""Not square: a wall distance taken along the wrong axis changes which walls are in reach."""

PAIR_MAP = (4.0, 2.4)
"""Where the pairs of :func:`_pair` are more than gap_report_max_m from every wall."""

SIDE = 0.2
"""Side of the test obstacles (m)."""

ROBOT = RobotParams()  # 0.30 x 0.30 m
PLANNER = PlannerParams()  # margin 0.05 m: limit 0.35 m
LIMIT = ROBOT.footprint_m + PLANNER.margin_m


def _pair(gap_m: float, *, ids: tuple[int, int] = (1, 2), dy_m: float = 0.0) -> tuple[Obstacle, Obstacle]:
    """Two SIDE x SIDE boxes on PAIR_MAP, ``gap_m`` apart along x (b shifted by dy), over 1 m from the walls."""
    a = Obstacle(ids[0], (1.3, 1.2), (SIDE, SIDE))
    b = Obstacle(ids[1], (1.3 + SIDE + gap_m, 1.2 + dy_m), (SIDE, SIDE))
    return a, b


def _between(gaps: tuple[Gap, ...]) -> list[Gap]:
    return [g for g in gaps if g.obstacle_b != 0]


def _same_polygon(got: np.ndarray, want: Polygon) -> bool:
    p = Polygon(got)
    return bool(p.is_valid and p.symmetric_difference(want).area < 1e-12 and abs(p.area - want.area) < 1e-12)


@pytest.mark.parametrize(("offset_m", "passable"), [
    (-0.001, False),             # a millimetre narrower than M + margin
    (-2 * GEOM_EPS_M, False),    # just below the tolerance band
    (0.0, False),                # exactly M + margin: d > limit is false
    (0.5 * GEOM_EPS_M, False),   # inside the tolerance: still the limit
    (2 * GEOM_EPS_M, True),      # just past the tolerance
    (0.001, True),               # a millimetre wider
])
def test_a_gap_is_passable_iff_wider_than_m_plus_margin(offset_m: float, passable: bool) -> None:
    gaps, bridges = compute_gaps(_pair(LIMIT + offset_m), PAIR_MAP, ROBOT, PLANNER)
    (gap,) = _between(gaps)
    assert gap.width_m == pytest.approx(LIMIT + offset_m, abs=1e-12)
    assert gap.passable is passable
    assert [b.gap for b in bridges] == ([] if passable else [gap])


@pytest.mark.parametrize(("length_m", "breadth_m"), [(0.40, 0.20), (0.20, 0.40)])
@pytest.mark.parametrize(("offset_m", "passable"), [(-0.001, False), (0.0, False), (0.001, True)])
def test_the_limit_is_the_larger_side_of_a_robot_that_is_not_square(
        length_m: float, breadth_m: float, offset_m: float, passable: bool) -> None:
    robot = RobotParams(length_m=length_m, breadth_m=breadth_m)
    assert robot.footprint_m == 0.40
    limit = 0.40 + PLANNER.margin_m
    gaps, bridges = compute_gaps(_pair(limit + offset_m), PAIR_MAP, robot, PLANNER)
    (gap,) = _between(gaps)
    assert gap.passable is passable and len(bridges) == (0 if passable else 1)


@pytest.mark.parametrize("margin_m", [0.0, 0.02, 0.10])
def test_the_whole_margin_counts(margin_m: float) -> None:
    planner = PlannerParams(margin_m=margin_m)
    limit = ROBOT.footprint_m + margin_m
    for offset, passable in ((-0.001, False), (0.001, True)):
        (gap,) = _between(compute_gaps(_pair(limit + offset), PAIR_MAP, ROBOT, planner)[0])
        assert gap.passable is passable, (margin_m, offset)


# one obstacle 0.2 m from one wall and more than gap_report_max_m (1 m) from the other three
WALL_CASES = {
    "bottom": ((1.8, 0.2 + SIDE / 2), box(1.7, 0.0, 1.9, 0.2), ((1.8, 0.2), (1.8, 0.0))),
    "right": ((3.4 - SIDE / 2, 1.2), box(3.4, 1.1, 3.6, 1.3), ((3.4, 1.2), (3.6, 1.2))),
    "top": ((1.8, 2.2 - SIDE / 2), box(1.7, 2.2, 1.9, 2.4), ((1.8, 2.2), (1.8, 2.4))),
    "left": ((0.2 + SIDE / 2, 1.2), box(0.0, 1.1, 0.2, 1.3), ((0.2, 1.2), (0.0, 1.2))),
}


@pytest.mark.parametrize("wall", WALL_NAMES)
def test_a_narrow_gap_to_each_wall_is_found_and_bridged(wall: str) -> None:
    centre, bridge_want, points = WALL_CASES[wall]
    ob = Obstacle(7, centre, (SIDE, SIDE))
    gaps, bridges = compute_gaps((ob,), MAP, ROBOT, PLANNER)
    assert len(gaps) == 1
    (gap,) = gaps
    assert (gap.obstacle_a, gap.obstacle_b, gap.boundary) == (7, 0, wall)
    assert gap.width_m == pytest.approx(0.2, abs=1e-12) and not gap.passable
    assert np.allclose(gap.points_m, points, atol=1e-12)
    assert gap.describe() == f"0.20 m between obstacle 7 and the {wall} wall"
    (bridge,) = bridges
    assert bridge.gap == gap
    assert _same_polygon(bridge.polygon_m, bridge_want)


@pytest.mark.parametrize("wall", WALL_NAMES)
def test_a_wide_gap_to_a_wall_is_reported_open_and_not_bridged(wall: str) -> None:
    centre, _, _ = WALL_CASES[wall]
    shift = {"bottom": (0, 0.3), "right": (-0.3, 0), "top": (0, -0.3), "left": (0.3, 0)}[wall]
    ob = Obstacle(7, (centre[0] + shift[0], centre[1] + shift[1]), (SIDE, SIDE))
    gaps, bridges = compute_gaps((ob,), MAP, ROBOT, PLANNER)
    assert [(g.boundary, round(g.width_m, 9), g.passable) for g in gaps] == [(wall, 0.5, True)]
    assert not bridges


def test_the_bridge_fills_the_rectangle_between_facing_sides() -> None:
    a, b = _pair(0.30)
    gaps, (bridge,) = compute_gaps((a, b), PAIR_MAP, ROBOT, PLANNER)
    (gap,) = _between(gaps)
    assert _same_polygon(bridge.polygon_m, box(1.4, 1.1, 1.7, 1.3))
    # the closest points are the middle of the facing sides
    assert np.allclose(gap.points_m, ((1.4, 1.2), (1.7, 1.2)), atol=1e-12)
    poly = Polygon(bridge.polygon_m)
    for ob in (a, b):
        assert poly.distance(Polygon(ob.corners_m())) < 1e-12            # touches both ...
        assert poly.intersection(Polygon(ob.corners_m())).area < 1e-12   # ... without covering them


def test_the_bridge_of_offset_boxes_is_the_hull_of_the_near_vertices_and_their_feet() -> None:
    # b is 0.1 m higher: every facing vertex is within the 0.35 m limit of the other box
    a, b = _pair(0.30, dy_m=0.1)
    _, (bridge,) = compute_gaps((a, b), PAIR_MAP, ROBOT, PLANNER)
    want = shapely.convex_hull(shapely.MultiPoint([(1.4, 1.1), (1.4, 1.3), (1.7, 1.2), (1.4, 1.2),
                                                   (1.7, 1.4), (1.7, 1.3)]))
    assert _same_polygon(bridge.polygon_m, want)


def test_near_vertices_beyond_the_limit_stay_out_of_the_bridge() -> None:
    # a 0.12 m gap: the far corners of each box are 0.32 m (< 0.35) from the other and join in
    a, b = _pair(0.12)
    _, (bridge,) = compute_gaps((a, b), PAIR_MAP, ROBOT, PLANNER)
    assert _same_polygon(bridge.polygon_m, box(1.2, 1.1, 1.72, 1.3))
    # a 0.16 m gap: the far corners are 0.36 m away: the bridge is only the gap
    a, b = _pair(0.16)
    _, (bridge,) = compute_gaps((a, b), PAIR_MAP, ROBOT, PLANNER)
    assert _same_polygon(bridge.polygon_m, box(1.4, 1.1, 1.56, 1.3))


@pytest.mark.parametrize(("gap_m", "reported"), [
    (CONTACT_M - 0.0001, False), (CONTACT_M, False), (CONTACT_M + 0.0001, True),
])
def test_obstacles_in_contact_have_no_gap(gap_m: float, reported: bool) -> None:
    gaps, bridges = compute_gaps(_pair(gap_m), PAIR_MAP, ROBOT, PLANNER)
    assert len(_between(gaps)) == int(reported) and len(bridges) == int(reported)


def test_the_smaller_id_is_named_first_with_its_closest_point() -> None:
    a, b = _pair(0.30, ids=(5, 2))
    (gap,) = _between(compute_gaps((a, b), PAIR_MAP, ROBOT, PLANNER)[0])
    assert (gap.obstacle_a, gap.obstacle_b) == (2, 5)
    assert np.allclose(gap.points_m, ((1.7, 1.2), (1.4, 1.2)), atol=1e-12)  # first point on obstacle 2
    assert gap.describe() == "0.30 m between obstacles 2 and 5"


@pytest.mark.parametrize(("report_m", "gap_m", "reported"), [
    (0.0, 0.30, True),     # closed gaps are always reported (and bridged) ...
    (0.0, 0.36, False),    # ... open ones only up to gap_report_max_m
    (0.6, 0.599, True),
    (0.6, 0.601, False),
    (1.0, 0.999, True),
    (1.0, 1.001, False),
])
def test_gap_report_max_m_at_its_limits(report_m: float, gap_m: float, reported: bool) -> None:
    planner = PlannerParams(gap_report_max_m=report_m)
    gaps, bridges = compute_gaps(_pair(gap_m), PAIR_MAP, ROBOT, planner)
    assert len(_between(gaps)) == int(reported)
    assert len(bridges) == int(reported and gap_m <= LIMIT)


def test_pairs_far_apart_in_one_axis_are_not_gaps_even_when_close_in_the_other() -> None:
    # the bounding-box prune must test both axes: same x, 1.5 m apart in y
    a = Obstacle(1, (1.0, 0.5), (SIDE, SIDE))
    b = Obstacle(2, (1.0, 2.0), (SIDE, SIDE))
    c = Obstacle(3, (2.5, 0.5), (SIDE, SIDE))
    gaps, _ = compute_gaps((a, b, c), MAP, ROBOT, PLANNER)
    assert _between(gaps) == []


@st.composite
def _rect(draw: st.DrawFn, ident: int) -> Obstacle:
    return Obstacle(ident, (draw(st.floats(0.6, 3.0)), draw(st.floats(0.6, 1.8))),
                    (draw(st.floats(0.05, 0.5)), draw(st.floats(0.05, 0.5))), draw(st.floats(-3.2, 3.2)))


@settings(max_examples=150, deadline=None)
@given(_rect(1), _rect(2), st.floats(0.1, 0.5), st.floats(0.1, 0.5), st.floats(0.0, 0.1))
def test_every_pair_and_wall_against_shapely(a: Obstacle, b: Obstacle, length_m: float, breadth_m: float,
                                             margin_m: float) -> None:
    robot, planner = RobotParams(length_m=length_m, breadth_m=breadth_m), PlannerParams(margin_m=margin_m)
    limit = max(length_m, breadth_m) + margin_m
    horizon = max(planner.gap_report_max_m, limit)
    gaps, bridges = compute_gaps((a, b), MAP, robot, planner)
    pa, pb = Polygon(a.corners_m()), Polygon(b.corners_m())
    walls = {"bottom": box(-9, -9, 9, 0), "right": box(MAP[0], -9, 9, 9), "top": box(-9, MAP[1], 9, 9),
             "left": box(-9, -9, 0, 9)}
    want: dict[tuple[int, str], float] = {}
    d = pa.distance(pb)
    if CONTACT_M < d <= horizon:
        want[(2, "")] = d
    for ob, poly in ((a, pa), (b, pb)):
        for name, wall in walls.items():
            dw = poly.distance(wall)
            if CONTACT_M < dw <= horizon:
                want[(ob.id, name)] = dw
    near_edge = [w for w in want.values() if abs(w - limit) < 1e-7 or abs(w - horizon) < 1e-7
                 or abs(w - CONTACT_M) < 1e-7]
    if near_edge:  # a draw on a boundary: shapely's rounding decides, not the rule
        return
    got = {((g.obstacle_b if g.obstacle_b else g.obstacle_a), g.boundary): g for g in gaps}
    assert set(got) == set(want)
    for key, width in want.items():
        assert got[key].width_m == pytest.approx(width, abs=1e-9)
        assert got[key].passable is (width > limit)
    assert sorted((b_.gap.obstacle_a, b_.gap.boundary) for b_ in bridges) == sorted(
        (g.obstacle_a, g.boundary) for g in gaps if not g.passable)
    for bridge in bridges:  # a bridge spans its gap: it covers the segment between the closest points
        # (a corner facing a wall bridges with a segment: its hull has two vertices)
        poly = shapely.MultiPoint(bridge.polygon_m).convex_hull
        seg = shapely.LineString(bridge.gap.points_m)
        assert poly.buffer(1e-9).covers(seg)
        # the rule's hull rebuilt with shapely: vertices of each within the limit of the other, their feet
        this = pa if bridge.gap.obstacle_a == a.id else pb
        other = walls[bridge.gap.boundary] if bridge.gap.boundary else (pb if this is pa else pa)
        pts = [*bridge.gap.points_m]
        for src, dst in ((this, other), (other, this)):
            for v in shapely.points(np.asarray(src.exterior.coords)[:-1]):
                if dst.distance(v) <= limit:
                    pts += [(v.x, v.y), shapely.ops.nearest_points(dst, v)[0].coords[0]]
        want = shapely.MultiPoint(pts).convex_hull
        assert poly.symmetric_difference(want).area < 1e-9


@pytest.mark.parametrize(("length_m", "breadth_m", "radius_m"), [(0.3, 0.4, 0.25), (0.4, 0.3, 0.25), (0.6, 0.8, 0.5)])
def test_the_turning_circle_is_half_the_diagonal(length_m: float, breadth_m: float, radius_m: float) -> None:
    robot = RobotParams(length_m=length_m, breadth_m=breadth_m)
    assert robot.circumradius_m == pytest.approx(radius_m, rel=1e-12)
    assert robot.footprint_m == max(length_m, breadth_m)


def _left_of(width_m: float) -> Obstacle:
    """An obstacle whose computed distance to the left wall is exactly ``width_m`` (searched over
    ulps of its centre): the rule's comparisons are tested at equality itself."""
    wall = wall_polygons(MAP)[3]
    for k in range(-400, 401):  # a thin box: its centre's ulp is the width's
        ob = Obstacle(7, (width_m + 0.002 + k * math.ulp(width_m), 1.2), (0.004, SIDE))
        if polygon_distance_m(ob.corners_m(), wall) == width_m:
            return ob
    raise AssertionError(f"no placement gives exactly {width_m!r}")


def _side_reaching(d: float) -> float:
    """The robot side M (margin 0) with M + GEOM_EPS_M == d exactly, searched over ulps."""
    side = d - GEOM_EPS_M
    for _ in range(100):
        if side + GEOM_EPS_M == d:
            return side
        side = math.nextafter(side, 1.0 if side + GEOM_EPS_M < d else 0.0)
    raise AssertionError(f"no side gives exactly {d!r}")


def test_comparisons_at_exact_equality() -> None:
    # contact: d == CONTACT_M touches the wall (no gap); an ulp more is a gap
    assert compute_gaps((_left_of(CONTACT_M),), MAP, ROBOT, PLANNER) == ((), ())
    (gap,) = compute_gaps((_left_of(math.nextafter(CONTACT_M, 1.0)),), MAP, ROBOT, PLANNER)[0]
    assert gap.boundary == "left" and gap.width_m > CONTACT_M
    # gap_report_max_m: a gap exactly that wide is reported, with the limit an ulp less it is not
    pair = _pair(0.6)
    d = polygon_distance_m(pair[0].corners_m(), pair[1].corners_m())
    assert len(_between(compute_gaps(pair, PAIR_MAP, ROBOT, PlannerParams(gap_report_max_m=d))[0])) == 1
    below = PlannerParams(gap_report_max_m=math.nextafter(d, 0.0))
    assert _between(compute_gaps(pair, PAIR_MAP, ROBOT, below)[0]) == []
    # passable iff d > M + margin + GEOM_EPS_M: a robot whose limit plus the tolerance is exactly d
    pair = _pair(0.4)
    d = polygon_distance_m(pair[0].corners_m(), pair[1].corners_m())
    side = _side_reaching(d)
    at = RobotParams(length_m=side, breadth_m=side / 2)
    (gap,) = _between(compute_gaps(pair, PAIR_MAP, at, PlannerParams(margin_m=0.0))[0])
    assert not gap.passable
    below = RobotParams(length_m=math.nextafter(side, 0.0), breadth_m=side / 2)
    if below.footprint_m + GEOM_EPS_M < d:
        (gap,) = _between(compute_gaps(pair, PAIR_MAP, below, PlannerParams(margin_m=0.0))[0])
        assert gap.passable


def test_three_in_a_row_give_every_pair_within_the_horizon() -> None:
    # gaps 0.3 (closed) and 0.4 (open) m; obstacles 1 and 3 are 0.9 m apart (reported, open)
    a = Obstacle(1, (1.3, 1.2), (SIDE, SIDE))
    b = Obstacle(2, (1.3 + SIDE + 0.3, 1.2), (SIDE, SIDE))
    c = Obstacle(3, (1.3 + 2 * SIDE + 0.7, 1.2), (SIDE, SIDE))
    gaps, bridges = compute_gaps((a, b, c), PAIR_MAP, ROBOT, PLANNER)
    got = sorted((g.obstacle_a, g.obstacle_b, round(g.width_m, 9), g.passable) for g in _between(gaps))
    assert got == [(1, 2, 0.3, False), (1, 3, 0.9, True), (2, 3, 0.4, True)]
    assert [(br.gap.obstacle_a, br.gap.obstacle_b) for br in bridges] == [(1, 2)]


@pytest.mark.parametrize("order", ["a first", "b first"])
@pytest.mark.parametrize("axis", ["x", "y"])
def test_a_gap_exactly_gap_report_max_m_wide_is_found_whichever_side(axis: str, order: str) -> None:
    # the bounding-box prune keeps a pair whose boxes are exactly the horizon apart, on either axis
    a = Obstacle(1, (1.3, 0.9), (SIDE, SIDE))
    shift = (SIDE + 0.6, 0.0) if axis == "x" else (0.0, SIDE + 0.6)
    b = Obstacle(2, (1.3 + shift[0], 0.9 + shift[1]), (SIDE, SIDE))
    pair = (a, b) if order == "a first" else (b, a)
    d = polygon_distance_m(a.corners_m(), b.corners_m())
    tall = (4.0, 3.0)
    (gap,) = _between(compute_gaps(pair, tall, ROBOT, PlannerParams(gap_report_max_m=d))[0])
    assert gap.width_m == d
    assert _between(compute_gaps(pair, tall, ROBOT, PlannerParams(gap_report_max_m=math.nextafter(d, 0)))[0]) == []


def test_a_gap_to_a_wall_exactly_gap_report_max_m_wide_is_found() -> None:
    ob = _left_of(0.6)
    (gap,) = compute_gaps((ob,), MAP, ROBOT, PlannerParams(gap_report_max_m=0.6))[0]
    assert (gap.boundary, gap.width_m) == ("left", 0.6)


@pytest.mark.parametrize("upper_first", [True, False])
def test_a_vertical_pair_far_from_the_origin_in_x_is_found(upper_first: bool) -> None:
    # x and y bounds must not be mixed in the prune: x is small, y large, the gap 0.15 m in y
    low = Obstacle(1, (0.6, 1.8), (SIDE, SIDE))
    high = Obstacle(2, (0.6, 1.8 + SIDE + 0.15), (SIDE, SIDE))
    pair = (high, low) if upper_first else (low, high)
    (gap,) = _between(compute_gaps(pair, PAIR_MAP, ROBOT, PLANNER)[0])
    assert (gap.obstacle_a, gap.obstacle_b, round(gap.width_m, 9), gap.passable) == (1, 2, 0.15, False)


def test_a_vertex_exactly_at_the_limit_plus_tolerance_joins_the_bridge() -> None:
    # a 0.16 m gap; the far corners are 0.36 m from the other box: a robot whose M + margin +
    # GEOM_EPS_M equals that distance exactly takes them into the bridge, one an ulp smaller does not
    a, b = _pair(0.16)
    ca, cb = a.corners_m(), b.corners_m()
    far = ca[0]  # (1.2, 1.1): the far lower corner of a
    _, foot = closest_points_m(far[None, :], cb)
    reach = float(np.hypot(*(foot - far)))
    side = _side_reaching(reach)
    at = RobotParams(length_m=side, breadth_m=side)
    _, (bridge,) = compute_gaps((a, b), PAIR_MAP, at, PlannerParams(margin_m=0.0))
    assert Polygon(bridge.polygon_m).area == pytest.approx(0.56 * 0.2, rel=1e-9)  # both boxes and the gap
    short = RobotParams(length_m=math.nextafter(side, 0.0), breadth_m=side / 2)
    _, (bridge,) = compute_gaps((a, b), PAIR_MAP, short, PlannerParams(margin_m=0.0))
    assert Polygon(bridge.polygon_m).area == pytest.approx(0.16 * 0.2, rel=1e-9)  # the gap alone
