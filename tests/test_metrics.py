"""Per-run tracking metrics: eq. 5.14, node matching, ground truth, velocity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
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


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 2.0), st.floats(-0.2, 0.2))
def test_nodes_reached_is_the_prefix_up_to_the_stop(stop_x: float, offset_y: float) -> None:
    track = np.column_stack([np.linspace(0.0, stop_x, 50), np.full(50, offset_y)])
    k = metrics.nodes_reached(LINE, track, reached_goal=False)
    assert k == int(np.sum(LINE[:, 0] <= stop_x + metrics.REACH_TOLERANCE_M))
    assert metrics.nodes_reached(LINE, track, reached_goal=True) == len(LINE)


def test_nodes_reached_ignores_later_segments_nearby_and_off_path_samples() -> None:
    # a U-turn path: out along y = 0, back along y = 0.25; the robot stops half-way out
    nodes = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 0.25], [1.0, 0.25], [0.0, 0.25]])
    track = np.column_stack([np.linspace(0.0, 1.1, 30), np.zeros(30)])
    assert metrics.nodes_reached(nodes, track, reached_goal=False) == 2  # not the return leg's nodes
    far = np.array([[5.0, 5.0], [np.nan, np.nan]])
    assert metrics.nodes_reached(nodes, far, reached_goal=False) == 0
    assert metrics.nodes_reached(nodes[:1], track, reached_goal=False) == 1
