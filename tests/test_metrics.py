"""Per-run tracking metrics: eq. 5.14, node matching, ground truth, velocity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from sanav_replay import metrics
from sanav_replay.errors import BadInputError

MAP = (3.6, 2.4)


def test_eq_5_14_on_a_known_offset() -> None:
    nodes = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    xs = np.linspace(0, 2, 201)
    track = np.column_stack([xs, np.full_like(xs, 0.03)])
    e = metrics.path_node_errors(nodes, track, MAP)
    assert np.allclose(e.error_m, 0.03)
    assert np.allclose(e.error_pct, 100 * 0.03 / math.sqrt(3.6 * 2.4))
    assert list(e.matched_frame) == [0, 100, 200]
    assert np.allclose(metrics.node_errors_pct(nodes, track, MAP), e.error_pct)


def test_matching_searches_forward_on_a_path_that_comes_back() -> None:
    # out along x and back: node 2 (x=0.5 on the way back) must not match the outward pass
    out = np.column_stack([np.linspace(0, 1, 101), np.zeros(101)])
    back = np.column_stack([np.linspace(1, 0, 101), np.full(101, 0.1)])
    track = np.vstack([out, back])
    nodes = np.array([[0.5, 0.0], [1.0, 0.05], [0.5, 0.1]])
    m = metrics.match_nodes_to_track(nodes, track)
    assert m[0] == 50 and m[2] > 101 and np.all(np.diff(m) >= 0)
    assert metrics.path_node_errors(nodes, track, MAP).error_m[2] == pytest.approx(0.0, abs=1e-12)


def test_nan_frames_are_skipped() -> None:
    track = np.column_stack([np.linspace(0, 1, 11), np.zeros(11)])
    track[5] = np.nan
    m = metrics.match_nodes_to_track(np.array([[0.5, 0.0]]), track)
    assert m[0] in (4, 6)
    assert metrics.match_nodes_to_track(np.array([[0.5, 0.0]]), np.full((3, 2), np.nan))[0] == -1


def test_truth_errors() -> None:
    truth = np.column_stack([np.linspace(0, 1, 50), np.zeros(50)])
    track = truth + [0.0, 0.02]
    track[10] = np.nan
    e = metrics.truth_error(track, truth, MAP)
    assert e.rmse_m == pytest.approx(0.02) and e.frames_used == 49
    assert e.rmse_pct == pytest.approx(100 * 0.02 / math.sqrt(3.6 * 2.4))
    assert metrics.rmse_m(track, truth) == pytest.approx(0.02)
    n = metrics.truth_node_errors(np.array([[0.5, 0.0]]), track, truth, MAP)
    assert n.error_m[0] == pytest.approx(0.02)
    with pytest.raises(ValueError, match="same shape"):
        metrics.truth_error(track[:3], truth, MAP)


@settings(max_examples=30, deadline=None)
@given(speed=st.floats(0.01, 1.0), n=st.integers(3, 50))
def test_velocity_profile_recovers_constant_speed(speed: float, n: int) -> None:
    rng = np.random.default_rng(n)
    t = np.cumsum(np.r_[0.0, rng.uniform(0.02, 0.05, n - 1)])
    track = np.column_stack([speed * t, np.zeros(n)])
    v = metrics.velocity_profile(track, t)
    assert np.allclose(v.speed_m_s, speed) and np.allclose(v.step_m, speed * np.diff(t))
    assert v.mean_speed_m_s == pytest.approx(speed)


def test_shapes_are_validated() -> None:
    with pytest.raises(ValueError, match=r"shape \(N, 2\)"):
        metrics.path_node_errors(np.zeros(3), np.zeros((3, 2)), MAP)
    with pytest.raises(ValueError, match="positive"):
        metrics.map_scale_m((0.0, 1.0))


def test_heading_changes_come_from_planning() -> None:
    from sanav_replay.planning.smoothing import node_heading_changes_deg

    nodes = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [2.0, 1.0]])
    assert np.array_equal(metrics.node_heading_changes_deg(nodes), np.asarray(node_heading_changes_deg(nodes)))
    # node 0 turns from the start heading: facing +y, the first segment (+x) is a 90 deg CW turn
    assert metrics.node_heading_changes_deg(nodes, np.pi / 2)[0] == pytest.approx(-90.0)


def test_distance_to_polyline() -> None:
    line = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 1.0]])  # a repeated vertex
    pts = np.array([[0.5, 0.2], [2.0, 0.5], [-3.0, -4.0], [1.0, 2.0]])
    assert metrics.distance_to_polyline_m(pts, line, chunk=2) == pytest.approx([0.2, 1.0, 5.0, 1.0])
    assert metrics.distance_to_polyline_m(pts[:1], line[:1]) == pytest.approx([math.hypot(0.5, 0.2)])
    with pytest.raises(BadInputError, match="empty polyline"):
        metrics.distance_to_polyline_m(pts, np.zeros((0, 2)))


LINE = np.column_stack([np.linspace(0.0, 2.0, 11), np.zeros(11)])  # nodes every 0.2 m along x


BOUNDARY_M = 1e-9
"""The progress is an arc length summed from segment lengths and projections (rounding ~1e-16 m):
a node within this of ``stop + tolerance`` may fall either side, and the oracle allows both."""


@settings(max_examples=60, deadline=None)
@example(0.15, 0.0)  # 0.15 + 0.05 lands on the node at 0.2 m; the progress rounds just below it
@given(st.floats(0.0, 2.0), st.floats(-0.2, 0.2))
def test_nodes_reached_is_the_prefix_up_to_the_stop(stop_x: float, offset_y: float) -> None:
    track = np.column_stack([np.linspace(0.0, stop_x, 50), np.full(50, offset_y)])
    k = metrics.nodes_reached(LINE, track, reached_goal=False)
    reach = stop_x + metrics.REACH_TOLERANCE_M
    assert int(np.sum(LINE[:, 0] <= reach - BOUNDARY_M)) <= k <= int(np.sum(LINE[:, 0] <= reach + BOUNDARY_M))
    assert metrics.nodes_reached(LINE, track, reached_goal=True) == len(LINE)


@pytest.mark.parametrize(("stop_m", "reached"), [(0.25, 2), (0.25 - 2 ** -20, 1), (0.75, 3), (0.0, 1)])
def test_a_node_exactly_at_progress_plus_tolerance_is_reached(stop_m: float, reached: int) -> None:
    # dyadic values: 0.25 + 0.25 is exactly the node at 0.5 m, no rounding either way
    nodes = np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0], [1.5, 0.0]])
    track = np.array([[0.0, 0.0], [stop_m / 2, 0.0], [stop_m, 0.0]])
    assert metrics.nodes_reached(nodes, track, reached_goal=False, tolerance_m=0.25) == reached


def test_nodes_reached_on_a_diagonal_path_uses_euclidean_arc_length() -> None:
    # nodes every 0.5 m along a 3-4-5 diagonal: an L1 arc length would put node 1 at 0.7 m
    nodes = np.array([[0.0, 0.0], [0.3, 0.4], [0.6, 0.8]])
    track = np.array([[0.0, 0.0], [0.15, 0.2], [0.285, 0.38]])  # 0.475 m along: node 1 within 0.05 m
    assert metrics.nodes_reached(nodes, track, reached_goal=False) == 2
    short = np.array([[0.0, 0.0], [0.24, 0.32]])  # 0.40 m along: 0.1 m short of node 1
    assert metrics.nodes_reached(nodes, short, reached_goal=False) == 1


def test_nodes_reached_counts_only_samples_within_on_path_m() -> None:
    line = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    inside = np.array([[0.0, 0.0], [1.0, metrics.ON_PATH_M - 0.01]])
    outside = np.array([[0.0, 0.0], [1.0, metrics.ON_PATH_M + 0.01]])
    assert metrics.nodes_reached(line, inside, reached_goal=False) == 2
    exactly = np.array([[0.0, 0.0], [1.0, metrics.ON_PATH_M]])  # hypot(0, y) is |y|: exactly ON_PATH_M
    assert metrics.nodes_reached(line, exactly, reached_goal=False) == 2
    assert metrics.nodes_reached(line, outside, reached_goal=False) == 1
    assert metrics.nodes_reached(line, np.zeros((0, 2)), reached_goal=False) == 0
    assert metrics.nodes_reached(np.zeros((0, 2)), inside, reached_goal=False) == 0
    one = np.array([[1.0, 1.0]])
    assert metrics.nodes_reached(one, np.array([[1.04, 1.0]]), reached_goal=False) == 1
    assert metrics.nodes_reached(one, np.array([[1.06, 1.0]]), reached_goal=False) == 0


def test_eq_5_14_on_diagonal_offsets_is_euclidean() -> None:
    # a path along (0.6, 0.8), the track 0.05 m to its left: an offset of (-0.04, 0.03), which an L1
    # distance would make 0.07 m and a max norm 0.04 m
    nodes = np.array([[0.0, 0.0], [0.6, 0.8], [1.2, 1.6]])
    s = np.linspace(0.0, 1.0, 201)[:, None]
    truth = s * np.array([1.2, 1.6])
    track = truth + np.array([-0.04, 0.03])
    e = metrics.path_node_errors(nodes, track, MAP)
    assert e.error_m == pytest.approx([0.05, 0.05, 0.05], abs=1e-12)
    assert e.error_pct == pytest.approx(100 * 0.05 / math.sqrt(3.6 * 2.4), rel=1e-9)
    assert list(e.matched_frame) == [0, 100, 200]
    assert e.max_pct == pytest.approx(100 * 0.05 / math.sqrt(3.6 * 2.4))
    assert e.mean_pct == pytest.approx(100 * 0.05 / math.sqrt(3.6 * 2.4))
    t = metrics.truth_node_errors(nodes, track, truth, MAP)
    assert t.error_m == pytest.approx([0.05, 0.05, 0.05], abs=1e-12) and list(t.matched_frame) == [0, 100, 200]
    te = metrics.truth_error(track, truth, MAP)
    assert te.rmse_m == pytest.approx(0.05, abs=1e-12) and te.max_m == pytest.approx(0.05, abs=1e-12)
    assert te.rmse_pct == pytest.approx(100 * 0.05 / math.sqrt(3.6 * 2.4), rel=1e-9)
    assert metrics.rmse_m(track, truth) == pytest.approx(0.05, abs=1e-12)


def test_a_revisited_node_is_matched_to_its_own_pass() -> None:
    # a square loop back to the start: the last node is node 0's place, passed again at the end
    corners = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]])
    track = np.vstack([np.linspace(a, b, 11)[:-1] for a, b in zip(corners[:-1], corners[1:], strict=True)]
                      + [corners[-1:]])
    m = metrics.match_nodes_to_track(corners, track)
    assert list(m) == [0, 10, 20, 30, 40]  # the last node never takes node 0's frame
    assert metrics.path_node_errors(corners, track, MAP).error_m == pytest.approx(np.zeros(5), abs=1e-12)


def test_matching_never_looks_past_the_next_nodes_closest_approach() -> None:
    # node 0 is closer to the return pass (0.04 m) than to the outward one (0.06 m), but the
    # track reaches node 1 in between: node 0 belongs to the outward pass
    out = np.column_stack([np.linspace(0, 1, 101), np.zeros(101)])
    back = np.column_stack([np.linspace(1, 0, 101), np.full(101, 0.1)])
    track = np.vstack([out, back])
    nodes = np.array([[0.5, 0.06], [1.0, 0.05], [0.2, 0.1]])
    m = metrics.match_nodes_to_track(nodes, track)
    assert m[0] == 50 and m[1] in (100, 101) and m[2] == 101 + 80
    assert metrics.path_node_errors(nodes, track, MAP).error_m[0] == pytest.approx(0.06, abs=1e-12)


def test_a_robot_standing_still_gives_each_node_its_own_frame() -> None:
    # the track waits at node 1 for 5 frames: node 1 takes the first, node 2 a later frame
    track = np.array([[0.0, 0.0], [0.5, 0.0]] + [[1.0, 0.0]] * 5 + [[1.5, 0.0], [2.0, 0.0]])
    nodes = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    m = metrics.match_nodes_to_track(nodes, track)
    assert list(m) == [0, 2, 8] and len(set(m)) == len(m)
    gaps = track.copy()
    gaps[2:4] = np.nan  # the first two still frames lost: frame indices are the track's own
    assert list(metrics.match_nodes_to_track(nodes, gaps)) == [0, 4, 8]


def test_nodes_reached_ignores_later_segments_nearby_and_off_path_samples() -> None:
    # a U-turn path: out along y = 0, back along y = 0.25; the robot stops half-way out
    nodes = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 0.25], [1.0, 0.25], [0.0, 0.25]])
    track = np.column_stack([np.linspace(0.0, 1.1, 30), np.zeros(30)])
    assert metrics.nodes_reached(nodes, track, reached_goal=False) == 2  # not the return leg's nodes
    far = np.array([[5.0, 5.0], [np.nan, np.nan]])
    assert metrics.nodes_reached(nodes, far, reached_goal=False) == 0
    assert metrics.nodes_reached(nodes[:1], track, reached_goal=False) == 1


def test_map_scale_is_the_geometric_mean_size_of_any_positive_map() -> None:
    assert metrics.map_scale_m((0.5, 2.0)) == 1.0 and metrics.map_scale_m((2.0, 0.5)) == 1.0
    assert metrics.map_scale_m((3.6, 2.4)) == pytest.approx(math.sqrt(8.64), rel=1e-15)
    for bad in ((0.0, 1.0), (1.0, 0.0), (-1.0, 2.0), (2.0, -1.0)):
        with pytest.raises(ValueError, match="positive"):
            metrics.map_scale_m(bad)


def test_a_frame_with_one_nan_coordinate_is_skipped() -> None:
    track = np.array([[0.0, 0.0], [0.5, np.nan], [np.nan, 0.0], [0.6, 0.0], [1.0, 0.0]])
    m = metrics.match_nodes_to_track(np.array([[0.5, 0.0], [1.0, 0.0]]), track)
    assert list(m) == [3, 4]


def test_nodes_reached_skips_samples_with_one_nan_coordinate() -> None:
    one = np.array([[1.0, 1.0]])
    track = np.array([[1.02, 1.0], [0.5, np.nan], [np.nan, 1.0]])
    assert metrics.nodes_reached(one, track, reached_goal=False) == 1
    line = np.array([[0.0, 0.0], [1.0, 0.0]])
    assert metrics.nodes_reached(line, np.array([[0.0, 0.0], [1.0, np.nan]]), reached_goal=False) == 1


def test_a_single_node_exactly_the_tolerance_away_is_reached() -> None:
    one = np.array([[1.0, 1.0]])
    assert metrics.nodes_reached(one, np.array([[1.25, 1.0]]), reached_goal=False, tolerance_m=0.25) == 1
    assert metrics.nodes_reached(one, np.array([[1.25 + 2 ** -20, 1.0]]), reached_goal=False,
                                 tolerance_m=0.25) == 0


def test_nodes_reached_over_a_repeated_node() -> None:
    # a zero-length segment (two nodes at one place) neither divides by zero nor hides progress
    nodes = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    track = np.column_stack([np.linspace(0.0, 1.5, 16), np.zeros(16)])
    assert metrics.nodes_reached(nodes, track, reached_goal=False) == 3
    assert metrics.nodes_reached(nodes, track[:1] + [1.0, 0.1], reached_goal=False) == 3


def test_an_overshoot_past_a_corner_is_progress_only_to_the_corner() -> None:
    # the projection is clipped to its segment: 0.25 m past the corner at (1, 0) is still arc 1.0
    nodes = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    track = np.array([[0.0, 0.0], [0.5, 0.0], [1.25, 0.0]])
    assert metrics.nodes_reached(nodes, track, reached_goal=False, tolerance_m=0.8) == 2
    assert metrics.nodes_reached(nodes, track, reached_goal=False, tolerance_m=1.0) == 3
