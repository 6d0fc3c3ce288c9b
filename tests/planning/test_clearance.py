"""The clearance term and planner.tolerance_m, checked with shapely on the scenario's own boxes."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from shapely.geometry import LineString, Polygon

from sanav_replay.config import PlannerParams, RobotParams
from sanav_replay.planning.shape_aware import PlanResult, plan_paths
from sanav_replay.world import Obstacle, Pose2D

ROBOT = RobotParams()
PLANNER = PlannerParams()
MAP = (3.6, 2.4)


def _swept_clearance(nodes: np.ndarray, obstacles: tuple[Obstacle, ...]) -> float:
    """Least distance of the swept body of every straight move to a box or the map's edge (shapely)."""
    u, v = MAP
    edge = LineString([(0, 0), (u, 0), (u, v), (0, v), (0, 0)])
    best = math.inf
    for a, b in zip(nodes[:-1], nodes[1:], strict=True):
        d = b - a
        n = float(np.hypot(*d))
        if n < 1e-9:
            continue
        ux, uy = d / n
        hl, hb = (n + ROBOT.length_m) / 2, ROBOT.breadth_m / 2
        c = (a + b) / 2
        rect = Polygon([c + sx * hl * np.array([ux, uy]) + sy * hb * np.array([-uy, ux])
                        for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
        best = min(best, edge.distance(rect), *(rect.distance(Polygon(o.corners_m())) for o in obstacles))
    return best


def _barrier(gap_m: float, y_gap: float = 1.0, x: float = 1.8) -> tuple[Obstacle, ...]:
    lo, hi = y_gap - gap_m / 2, y_gap + gap_m / 2
    return (Obstacle(1, (x, lo / 2), (0.2, lo)), Obstacle(2, (x, (hi + MAP[1]) / 2), (0.2, MAP[1] - hi)))


def _plan(obstacles: tuple[Obstacle, ...], start: Pose2D, goal: tuple[float, float],
          planner: PlannerParams = PLANNER) -> PlanResult:
    return plan_paths(obstacles, MAP, start, goal, ROBOT, planner)


@pytest.mark.parametrize("gap_m", [0.36, 0.37, 0.39])
def test_a_just_wide_enough_gap_is_passed_through_its_middle(gap_m: float) -> None:
    obstacles = _barrier(gap_m)
    # start and goal off the gap's line: the shortest way would cross it at a slant
    plan = _plan(obstacles, Pose2D(0.5, 1.6, 0.0), (3.1, 0.5))
    centred = (gap_m - ROBOT.breadth_m) / 2
    measured = _swept_clearance(plan.shape_aware_xy_m, obstacles)
    assert measured == pytest.approx(plan.clearance_m, abs=1e-6)
    assert centred - 1.5e-3 <= measured <= centred + 1e-9
    assert plan.room_m == pytest.approx(measured - PLANNER.margin_m / 2, abs=1e-9)
    assert "not kept there" in plan.clearance_text() and f"margin/2 + {plan.room_m:.3f} m" in plan.clearance_text()


def test_without_the_term_the_plan_hugs_the_rule() -> None:
    """Weight 0 is the plan without the term: shorter, at the rule's clearance; the term buys the tolerance."""
    obstacles = (Obstacle(1, (1.8, 1.2), (0.4, 0.8), 0.3), Obstacle(2, (2.6, 0.6), (0.3, 0.3)))
    start, goal = Pose2D(0.5, 1.2, 0.0), (3.2, 1.2)
    tight = _plan(obstacles, start, goal, replace(PLANNER, clearance_weight=0.0))
    also_tight = _plan(obstacles, start, goal, replace(PLANNER, tolerance_m=0.0))
    roomy = _plan(obstacles, start, goal)
    np.testing.assert_array_equal(tight.shape_aware_xy_m, also_tight.shape_aware_xy_m)
    assert _swept_clearance(tight.shape_aware_xy_m, obstacles) == pytest.approx(PLANNER.margin_m / 2, abs=2e-3)
    kept = _swept_clearance(roomy.shape_aware_xy_m, obstacles)
    assert kept >= PLANNER.margin_m / 2 + PLANNER.tolerance_m - 1e-3
    assert "tolerance 0.030 m kept" in roomy.clearance_text()
    assert tight.shape_aware_length_m <= roomy.shape_aware_length_m <= 1.05 * tight.shape_aware_length_m


def test_the_tolerance_is_a_parameter_with_unit_and_range() -> None:
    from sanav_replay.config import PipelineConfig, parameter_info
    from sanav_replay.errors import ConfigError

    info = {p.name: p for p in parameter_info()}
    assert info["planner.tolerance_m"].unit == "m" and info["planner.tolerance_m"].range_text == "0..0.5"
    assert "beyond margin/2" in info["planner.tolerance_m"].meaning
    with pytest.raises(ConfigError, match=r"planner.tolerance_m=-0.01 is out of range: it must be >= 0 m"):
        PipelineConfig().with_overrides(["planner.tolerance_m=-0.01"])
