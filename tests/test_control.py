"""Closed loop: the path follower drives CASE I and II to the goal without touching an obstacle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sanav_replay.config import ControllerParams, PlannerParams, RobotParams, SmoothingParams
from sanav_replay.control import PathFollower
from sanav_replay.kinematics import drive_wheel_rate_rad_s, dynamixel_from_rad_s
from sanav_replay.planning.grid import clearances_m, footprint_corners, pack_polygons, wall_polygons
from sanav_replay.planning.shape_aware import plan_paths
from sanav_replay.planning.smoothing import smooth_path
from sanav_replay.sim import robot as sim_robot
from sanav_replay.world import Pose2D, load_scenario

ROBOT = RobotParams()
DT_S = 1.0 / 30.0


def _drive(name: str, cell: float, seed: int) -> tuple[float, float, int, int]:
    sc = load_scenario(name)
    planner = PlannerParams(cell_size_m=cell)
    plan = plan_paths(sc.obstacles, sc.map_size_m, sc.start, sc.goal_xy_m, ROBOT, planner)
    path = smooth_path(plan.shape_aware_xy_m, sc.obstacles, sc.map_size_m, ROBOT, planner, SmoothingParams(),
                       goal_xy_m=sc.goal_xy_m)
    follower = PathFollower(path, ROBOT, ControllerParams())
    robot = sim_robot.SimulatedRobot(ROBOT, sc.noise, sc.start, seed=seed)
    packed = pack_polygons([o.corners_m() for o in sc.obstacles] + wall_polygons(sc.map_size_m))
    min_clear, max_units = math.inf, 0
    steps = 0
    for steps in range(int(sc.duration_s / DT_S)):  # noqa: B007 (the count is returned)
        cmd = follower.command(robot.pose)  # the follower is fed the true pose
        max_units = max(max_units, cmd.left_units % 1024, cmd.right_units % 1024)
        if cmd.done:
            break
        robot.step(cmd.left_rad_s, cmd.right_rad_s, DT_S)
        body = footprint_corners(robot.pose.xy_m, robot.pose.theta_rad, ROBOT.length_m, ROBOT.breadth_m)
        min_clear = min(min_clear, float(clearances_m(body[None], *packed)[0]))
    assert cmd.done, f"{name}: goal not reached in {sc.duration_s} s"
    dist = math.hypot(robot.pose.x_m - sc.goal_xy_m[0], robot.pose.y_m - sc.goal_xy_m[1])
    return dist, min_clear, max_units, steps


@pytest.mark.parametrize("name,cell", [("case1", 0.12), ("case2", 0.12), ("case2", 0.15)])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_reaches_the_goal_without_collision(name: str, cell: float, seed: int) -> None:
    dist, min_clear, max_units, _ = _drive(name, cell, seed)
    assert dist <= ControllerParams().goal_tolerance_m + 1e-9
    assert min_clear > 0.0  # the footprint never overlaps an obstacle or a wall
    assert max_units <= ROBOT.speed_units  # no wheel faster than the chapter's 300 units


def test_command_units_and_modes() -> None:
    xy = np.column_stack([np.linspace(0.5, 1.5, 51), np.full(51, 1.0)])
    from sanav_replay.planning.smoothing import SmoothedPath
    path = SmoothedPath(xy, np.zeros(51), np.zeros(51), xy[::10], np.zeros(51, dtype=bool))
    follower = PathFollower(path, ROBOT, ControllerParams())
    # facing backwards: turn in place first, wheels opposite at most the drive rate
    cmd = follower.command(Pose2D(0.5, 1.0, math.pi))
    assert cmd.mode == "align" and cmd.v_m_s == 0.0 and not cmd.done
    assert cmd.left_rad_s == pytest.approx(-cmd.right_rad_s)
    assert max(abs(cmd.left_rad_s), abs(cmd.right_rad_s)) <= drive_wheel_rate_rad_s(ROBOT) + 1e-9
    # on the path, facing along it: straight at 300 units on both wheels
    cmd = follower.command(Pose2D(0.5, 1.0, 0.0))
    assert cmd.mode == "follow" and cmd.left_units == cmd.right_units == 300
    assert cmd.left_units == dynamixel_from_rad_s(cmd.left_rad_s, ROBOT)[0]
    assert not cmd.saturated
    assert follower.command(Pose2D(1.48, 1.0, 0.0)).done


def _advance_plain(f: PathFollower, p: np.ndarray) -> tuple[int, float, np.ndarray]:
    """The sequential scan PathFollower._advance must reproduce: every segment of the window, in order."""
    last = len(f._xy) - 1
    stop = min(f._next_cusp(), last)
    reach = f._arc[f._index] + 4.0 * f.params.lookahead_m + 0.1
    end = min(int(np.searchsorted(f._arc, reach)) + 1, stop)
    best_d, best = math.inf, (f._index, 0.0, f._xy[f._index])
    for i in range(f._index, max(end, f._index + 1)):
        if i >= last:
            break
        d, t, q = f._closest_on_segment(i, p)
        if d < best_d - 1e-12:
            best_d, best = d, (i, t, q)
    return best


def test_windowed_progress_search_equals_the_sequential_scan_bit_for_bit() -> None:
    from sanav_replay.planning.smoothing import SmoothedPath

    rng = np.random.default_rng(1)
    robot = RobotParams()
    # a wiggly path with repeated (zero-length) samples and collinear runs: ties everywhere
    xy = np.cumsum(np.round(rng.normal(0.01, 0.01, (300, 2)), 3), axis=0)
    xy[50:53] = xy[50]
    xy[100:140, 1] = xy[100, 1]
    n = len(xy)
    tip = np.zeros(n, dtype=bool)
    tip[[120, 250]] = True
    path = SmoothedPath(xy_m=xy, heading_rad=np.zeros(n), curvature_1_m=np.zeros(n), nodes_xy_m=xy[[0, -1]],
                        turn_in_place=tip)
    f = PathFollower(path, robot, ControllerParams())
    for k in range(400):
        f._index = int(rng.integers(0, n))
        p = xy[min(f._index + int(rng.integers(0, 30)), n - 1)] + np.round(rng.normal(0, 0.02, 2), 3 if k % 2 else 9)
        start = f._index
        want = _advance_plain(f, p)
        got = f._advance(p)
        assert (got[0], got[1], got[2].tobytes()) == (want[0], want[1], np.asarray(want[2]).tobytes())
        assert f._index == max(start, want[0])
