"""Grid rasterisation, world <-> cell conversion and the heading-change table."""

from __future__ import annotations

import numpy as np
import pytest

from sanav_replay.planning.grid import (
    convex_hull,
    format_heading_change,
    grid_from_obstacles,
    node_heading_changes_deg,
    polygon_distance_m,
    rotation_summary,
)
from sanav_replay.world import Obstacle


def test_touching_an_edge_does_not_occupy() -> None:
    # a box exactly on cell edges [0.24, 0.48] x [0.24, 0.36] on 0.12 m cells
    grid = grid_from_obstacles([Obstacle(1, (0.36, 0.30), (0.24, 0.12))], (1.2, 1.2), 0.12)
    assert np.argwhere(grid.occupied).tolist() == [[2, 2], [2, 3]]
    # a slight shift overlaps the next cells' interiors
    grid = grid_from_obstacles([Obstacle(1, (0.361, 0.30), (0.24, 0.12))], (1.2, 1.2), 0.12)
    assert [2, 4] in np.argwhere(grid.occupied).tolist()


def test_rotated_obstacle_and_row_zero_at_y_zero() -> None:
    grid = grid_from_obstacles([Obstacle(1, (0.6, 0.1), (0.1, 0.1), np.radians(45))], (1.2, 0.6), 0.15)
    assert grid.shape == (4, 8)
    assert grid.occupied[0].any() and not grid.occupied[3].any()


def test_world_cell_round_trip() -> None:
    grid = grid_from_obstacles([], (3.6, 2.4), 0.12)
    assert grid.cell_from_world((1.2, 1.2)) == (10, 10)  # on an edge: the cell above/right
    assert grid.cell_from_world((3.6, 2.4)) == (19, 29)  # far map edge: the last cell
    for row, col in [(0, 0), (7, 13), (19, 29)]:
        assert grid.cell_from_world(grid.world_from_cell(row, col)) == (row, col)
    assert grid.world_from_cell(10, 3) == pytest.approx((0.42, 1.26))


def test_polygon_distance() -> None:
    a = np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])
    assert polygon_distance_m(a, a + [1.32, 0]) == pytest.approx(0.32)
    assert polygon_distance_m(a, a + [1.0, 1.0]) == 0.0  # touching corners
    assert polygon_distance_m(np.array([[-1, 0.5], [2, 0.5]]), a) == 0.0  # a crossing segment


def test_heading_changes_table_5_1_notation() -> None:
    nodes = np.array([[0, 0], [1, 0], [2, 1], [2, 2], [3, 2], [3, 2]], dtype=float)
    changes = node_heading_changes_deg(nodes)
    assert changes.tolist() == pytest.approx([0, 45, 45, -90, 0, 0])
    assert [format_heading_change(c) for c in changes] == ["0", "45 CCW", "45 CCW", "90 CW", "0", "0"]
    assert format_heading_change(13.2) == "13 CCW"
    assert rotation_summary(nodes, initial_heading_rad=np.pi / 2) == (4, pytest.approx(270.0))


def test_hull_of_points_an_ulp_apart_keeps_every_corner() -> None:
    # a bridge's points: a rectangle's corners and the same corners computed again (feet on the
    # other polygon), an ulp off; the chain must not lose a corner to them
    x = 1.3 + 0.2 + 0.16 - 0.1  # 1.5599999999999998, not 1.56
    pts = np.array([[1.4, 1.1], [1.56, 1.1], [1.4, 1.3], [1.56, 1.3], [x, 1.1], [x, 1.3], [1.4, 1.2],
                    [1.56, 1.2]])
    assert x != 1.56
    hull = convex_hull(pts)
    assert len(hull) == 4
    area = 0.5 * abs(np.dot(hull[:, 0], np.roll(hull[:, 1], -1)) - np.dot(hull[:, 1], np.roll(hull[:, 0], -1)))
    assert area == pytest.approx(0.16 * 0.2, rel=1e-9)
    assert convex_hull(np.array([[0.0, 0.0], [1e-12, 0.0], [1.0, 0.0]])).shape == (2, 2)
