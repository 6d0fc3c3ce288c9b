"""Executed clearance: the swept L x B body against obstacles and the wall, checked with shapely."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import Polygon, box
from shapely.ops import unary_union

from sanav_replay import clearance as c
from sanav_replay.world import Obstacle, load_scenario

MAP = (3.6, 2.4)
L, B = 0.30, 0.30


def _body(x: float, y: float, theta: float, length: float = L, breadth: float = B) -> Polygon:
    rect = box(x - length / 2, y - breadth / 2, x + length / 2, y + breadth / 2)
    return affinity.rotate(rect, theta, origin=(x, y), use_radians=True)


def _obstacle(o: Obstacle) -> Polygon:
    return Polygon(o.corners_m())


def _wall_distance(body: Polygon) -> float:
    return float(body.distance(box(0, 0, *MAP).exterior)) if box(0, 0, *MAP).contains(body) else 0.0


def test_a_known_approach_to_one_box() -> None:
    ob = Obstacle(7, (2.0, 1.2), (0.4, 0.4))
    xs = np.linspace(0.5, 1.6, 12)
    poses = np.column_stack([xs, np.full_like(xs, 1.2), np.zeros_like(xs)])
    r = c.executed_clearance(poses, np.arange(12) * 0.1, [ob], MAP, length_m=L, breadth_m=B,
                             required_m=0.025, source=c.SOURCE_GROUND_TRUTH)
    # the front face at x + 0.15 approaches the box face at 1.8: 1.8 - 1.75 = 0.05 m at the last frame
    assert r.closest_clearance_m == pytest.approx(0.05)
    assert (r.closest_to, r.closest_frame, r.closest_time_s) == ("obstacle 7", 11, pytest.approx(1.1))
    assert r.per_obstacle[0].obstacle_id == 7 and r.boundary.clearance_m == pytest.approx(0.5 - 0.15)
    assert r.ok and r.frames_used == 12 and r.source == "ground_truth"
    assert r.per_frame_m[0] == pytest.approx(0.35)  # the wall at x=0 is nearest at the start
    too_close = c.executed_clearance(poses, np.arange(12) * 0.1, [ob], MAP, length_m=L, breadth_m=B,
                                     required_m=0.06, source=c.SOURCE_GROUND_TRUTH)
    assert not too_close.ok and too_close.to_dict()["ok"] is False


def test_overlap_and_outside_are_zero_and_nan_poses_are_skipped() -> None:
    ob = Obstacle(1, (1.0, 1.0), (0.2, 0.2))
    poses = np.array([[1.0, 1.0, 0.3], [np.nan, np.nan, np.nan], [0.05, 1.0, 0.0]])
    r = c.executed_clearance(poses, [0.0, 0.1, 0.2], [ob], MAP, length_m=L, breadth_m=B, required_m=0.025,
                             source=c.SOURCE_KF_TRACK)
    assert r.per_obstacle[0].clearance_m == 0.0 and r.boundary.clearance_m == 0.0
    assert r.frames_used == 2 and math.isnan(r.per_frame_m[1]) and r.per_frame_m[0] == 0.0
    empty = c.executed_clearance(np.full((3, 3), np.nan), [0, 1, 2], [ob], MAP, length_m=L, breadth_m=B,
                                 required_m=0.025, source=c.SOURCE_KF_TRACK)
    assert math.isnan(empty.closest_clearance_m) and empty.ok and empty.to_dict()["closest_clearance_m"] is None
    with pytest.raises(ValueError, match=r"shape \(T, 3\)"):
        c.executed_clearance(np.zeros((3, 2)), [0, 1, 2], [ob], MAP, length_m=L, breadth_m=B, required_m=0.0,
                             source="x")


def test_a_turn_in_place_is_swept() -> None:
    # a 0.4 x 0.2 body turning 90 deg next to a box: the corners swing out between the two frames
    ob = Obstacle(2, (1.0, 1.33), (0.4, 0.2))
    poses = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, math.pi / 2]])
    r = c.executed_clearance(poses, [0.0, 1.0], [ob], MAP, length_m=0.4, breadth_m=0.2, required_m=0.0,
                             source=c.SOURCE_GROUND_TRUTH, resolution_m=0.001)
    at_frames = min(_body(1.0, 1.0, th, 0.4, 0.2).distance(_obstacle(ob)) for th in (0.0, math.pi / 2))
    radius = math.hypot(0.2, 0.1)
    assert at_frames == pytest.approx(0.03)
    assert r.closest_clearance_m == pytest.approx(1.23 - 1.0 - radius, abs=1e-3)
    assert r.closest_clearance_m < at_frames


obstacle_st = st.builds(
    Obstacle, id=st.integers(0, 20),
    center_xy_m=st.tuples(st.floats(0.2, 3.4), st.floats(0.2, 2.2)),
    size_xy_m=st.tuples(st.floats(0.02, 0.8), st.floats(0.02, 0.8)),
    angle_rad=st.floats(-math.pi, math.pi),
)
pose_st = st.tuples(st.floats(0.3, 3.3), st.floats(0.3, 2.1), st.floats(-math.pi, math.pi))


@settings(max_examples=60, deadline=None)
@given(poses=st.lists(pose_st, min_size=1, max_size=6), obstacles=st.lists(obstacle_st, min_size=1, max_size=4),
       length=st.floats(0.05, 0.5), breadth=st.floats(0.05, 0.5))
def test_matches_shapely_at_every_sample(poses: list[tuple[float, float, float]], obstacles: list[Obstacle],
                                         length: float, breadth: float) -> None:
    p = np.array(poses)
    r = c.executed_clearance(p, np.arange(len(p)) * 0.1, obstacles, MAP, length_m=length, breadth_m=breadth,
                             required_m=0.025, source=c.SOURCE_GROUND_TRUTH, resolution_m=0.05)
    samples, _ = c.swept_samples(p, length, breadth, resolution_m=0.05)
    bodies = [_body(x, y, th, length, breadth) for x, y, th in samples]
    for o, item in zip(obstacles, r.per_obstacle, strict=True):
        assert item.clearance_m == pytest.approx(min(b.distance(_obstacle(o)) for b in bodies), abs=1e-9)
    assert r.boundary.clearance_m == pytest.approx(min(_wall_distance(b) for b in bodies), abs=1e-9)
    for i, (x, y, th) in enumerate(poses):  # at the frames themselves
        body = _body(x, y, th, length, breadth)
        want = min([body.distance(_obstacle(o)) for o in obstacles] + [_wall_distance(body)])
        assert r.per_frame_m[i] == pytest.approx(want, abs=1e-9)
    assert r.closest_clearance_m == pytest.approx(min(r.boundary.clearance_m, *(i.clearance_m for i in r.per_obstacle)))


@settings(max_examples=40, deadline=None)
@given(start=pose_st, steps=st.lists(st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)), min_size=1, max_size=5),
       obstacles=st.lists(obstacle_st, min_size=1, max_size=3))
def test_a_translation_sweeps_the_hull_within_the_resolution(
        start: tuple[float, float, float], steps: list[tuple[float, float]], obstacles: list[Obstacle]) -> None:
    """Without rotation the swept body is the union of the hulls of consecutive footprints."""
    xy = np.array(start[:2]) + np.cumsum([[0.0, 0.0], *steps], axis=0)
    p = np.column_stack([xy, np.full(len(xy), start[2])])
    res = 0.004
    r = c.executed_clearance(p, np.arange(len(p)), obstacles, MAP, length_m=L, breadth_m=B, required_m=0.0,
                             source=c.SOURCE_GROUND_TRUTH, resolution_m=res)
    bodies = [_body(x, y, th) for x, y, th in p]
    swept = unary_union([bodies[0], *(a.union(b).convex_hull for a, b in zip(bodies, bodies[1:], strict=False))])
    for o, item in zip(obstacles, r.per_obstacle, strict=True):
        exact = swept.distance(_obstacle(o))
        assert exact - 1e-9 <= item.clearance_m <= exact + res / 2 + 1e-9


def test_a_shipped_scenario_start_pose() -> None:
    sc = load_scenario("case2")
    pose = np.array([[sc.start.x_m, sc.start.y_m, sc.start.theta_rad]])
    r = c.executed_clearance(pose, [0.0], sc.obstacles, sc.map_size_m, length_m=L, breadth_m=B, required_m=0.025,
                             source=c.SOURCE_GROUND_TRUTH)
    body = _body(sc.start.x_m, sc.start.y_m, sc.start.theta_rad)
    for o, item in zip(sc.obstacles, r.per_obstacle, strict=True):
        assert item.clearance_m == pytest.approx(body.distance(_obstacle(o)), abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(x0=st.floats(0.3, 1.2), v=st.floats(0.0, 0.3), omega=st.floats(-1.5, 1.5), horizon=st.floats(0.05, 1.0))
def test_the_predicted_body_is_the_unicycle_swept_ahead(x0: float, v: float, omega: float, horizon: float) -> None:
    """(now, ahead) against shapely on the unicycle's poses over the horizon (exact arcs)."""
    ob = Obstacle(3, (2.0, 1.2), (0.3, 0.5), 0.3)
    now, ahead = c.predicted_clearance_m((x0, 1.1, 0.2), v, omega, horizon, [ob], MAP, length_m=L, breadth_m=B)

    def pose(t: float) -> tuple[float, float, float]:
        th = 0.2 + omega * t
        if abs(omega) < 1e-9:
            return x0 + v * t * math.cos(0.2), 1.1 + v * t * math.sin(0.2), th
        return x0 + v / omega * (math.sin(th) - math.sin(0.2)), 1.1 - v / omega * (math.cos(th) - math.cos(0.2)), th

    def clearance(t: float) -> float:
        body = _body(*pose(t))
        return min(body.distance(_obstacle(ob)), _wall_distance(body))

    assert now == pytest.approx(clearance(0.0), abs=1e-9)
    dense = min(clearance(t) for t in np.linspace(0.0, horizon, 400)[1:])
    # ahead: the swept samples between 4 exact poses, every body point within 5 mm of the true arc
    assert dense - 0.006 <= ahead <= dense + 0.006
    # the cheap bound never changes the decision: ahead >= 0.025 either way
    for need in (0.025, 0.2):
        _, quick = c.predicted_clearance_m((x0, 1.1, 0.2), v, omega, horizon, [ob], MAP, length_m=L, breadth_m=B,
                                           at_least_m=need)
        assert (quick >= need) == (ahead >= need) and quick <= ahead + 1e-12
