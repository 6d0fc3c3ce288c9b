"""Closed-loop simulated runs (the pipeline of `sanav simulate`) judged on ground truth with shapely."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from shapely.geometry import Polygon

from benchmarks.groundtruth import executed_clearance
from benchmarks.mapgen import generate_map
from recorder.runs import simulate_trial
from sanav_replay.config import PipelineConfig
from sanav_replay.log import topics as t
from sanav_replay.log.reader import LogReader
from sanav_replay.sim.camera import OverheadCamera
from sanav_replay.vision.obstacles import detect_obstacles
from sanav_replay.world import Obstacle, Pose2D, Scenario, load_scenario

CONFIG = PipelineConfig()
NO_STOP = CONFIG.with_overrides(["controller.clearance_horizon_s=0"])


def _run(scenario: Scenario, out: Path, seed: int, fps: float = 10.0,
         config: PipelineConfig = CONFIG) -> tuple[str, list[Pose2D]]:
    summary = simulate_trial(scenario, out, trial=1, seed=seed, config=config, fps=fps)
    with LogReader(out) as reader:
        poses = [Pose2D(m.msg.x_m, m.msg.y_m, m.msg.theta_rad) for m in reader.messages([t.GROUND_TRUTH_POSE])]
    return summary.state, poses


def test_merged_looking_boxes_keep_the_way_open(tmp_path: Path) -> None:
    """Generated map 6: boxes a few cm apart that one rectangle per cluster would join over the way."""
    m = generate_map(6)
    scenario = Scenario(name="gen6", map_size_m=m.map_size_m, obstacles=m.obstacles, start=m.start,
                        goal_xy_m=m.goal_xy_m, duration_s=60.0)
    camera = OverheadCamera(scenario, seed=6)
    det = detect_obstacles(camera.render(scenario.start, 0.0), CONFIG.detection, camera.true_calibration())
    # the camera sees boxes grouped in clusters, yet every obstacle rectangle stays on its boxes
    assert any(len(ids) > 1 for ids in det.clusters().values())
    truth = [Polygon(o.corners_m()) for o in m.obstacles]
    for found in det.obstacles:
        assert found.floor is not None
        shape = Polygon(found.floor.corners_m())
        on_boxes = sum(shape.intersection(p).area for p in truth)
        assert on_boxes >= 0.85 * shape.area, (found.id, on_boxes / shape.area)
    # with the live clearance stop (the default) the run is safe whatever the follower does: it
    # reaches the goal or stops before its body comes closer than margin/2 (on ground truth)
    state, poses = _run(scenario, tmp_path / "gen6_stop.mcap", seed=6)
    assert state in ("done", "stopped")
    required = CONFIG.planner.margin_m / 2
    assert executed_clearance(poses, m.obstacles, m.map_size_m, CONFIG.robot).clearance_m >= required
    # the way the camera left open is driven to the goal (the stop off: this map's passage leaves
    # 4 mm beyond margin/2, within the follower's error, so the stop may end the run above)
    state, poses = _run(scenario, tmp_path / "gen6.mcap", seed=6, config=NO_STOP)
    assert state == "done"
    goal = m.goal_xy_m
    assert (poses[-1].x_m - goal[0]) ** 2 + (poses[-1].y_m - goal[1]) ** 2 <= CONFIG.controller.goal_tolerance_m ** 2 * 1.5
    clearance = executed_clearance(poses, m.obstacles, m.map_size_m, CONFIG.robot)
    assert clearance.clearance_m > 0.0, clearance


def test_executed_clearance_counts_the_swept_body() -> None:
    """The measure itself: a straight pass and a turn in place next to a box."""
    ob = Obstacle(1, (1.5, 1.0), (0.2, 0.2))
    straight = [Pose2D(0.5 + 0.01 * k, 0.6, 0.0) for k in range(200)]
    got = executed_clearance(straight, [ob], (3.0, 2.0), CONFIG.robot)
    # the body's top edge runs at y = 0.75, the box's bottom is at 0.9 (the bottom wall is 0.45 away)
    assert got.clearance_m == pytest.approx(0.15, abs=1e-9) and got.closest == "obstacle 1"
    # a quarter turn in place below the box: a corner passes straight up, on the 0.212 m circle
    turn = [Pose2D(1.5, 0.5, k * 0.05) for k in range(32)]
    got = executed_clearance(turn, [ob], (3.0, 2.0), CONFIG.robot)
    assert got.clearance_m == pytest.approx(0.9 - 0.5 - CONFIG.robot.circumradius_m, abs=5e-4)
    # leaving the map is touching the wall
    assert executed_clearance([Pose2D(0.1, 1.0, 0.0)], [], (3.0, 2.0), CONFIG.robot).clearance_m == 0.0


def test_turns_in_place_at_a_start_facing_a_wall(tmp_path: Path) -> None:
    """Placed 0.27 m from the left wall facing it, the robot turns on the spot before it drives."""
    start = Pose2D(0.27, 1.2, math.pi - 0.1)
    scenario = Scenario(name="wall", map_size_m=(3.6, 2.4), obstacles=(Obstacle(1, (1.8, 1.6), (0.3, 0.3)),),
                        start=start, goal_xy_m=(3.0, 1.0), duration_s=60.0)
    state, poses = _run(scenario, tmp_path / "wall.mcap", seed=3)
    assert state == "done"
    # until the heading has come round to the goal's side, the centre stays where it was placed
    turned = next(k for k, p in enumerate(poses) if abs(math.remainder(p.theta_rad, 2 * math.pi)) < math.radians(30))
    assert turned > 5
    assert max(math.hypot(p.x_m - start.x_m, p.y_m - start.y_m) for p in poses[:turned]) < 0.005
    clearance = executed_clearance(poses, scenario.obstacles, scenario.map_size_m, CONFIG.robot)
    assert clearance.clearance_m >= CONFIG.planner.margin_m / 2, clearance


@pytest.mark.parametrize("name", ["case1", "case2"])
def test_shipped_scenarios_keep_half_the_margin_on_ground_truth(name: str, tmp_path: Path) -> None:
    """The shipped maps at 10 fps (coarser control than their 30 fps): the body keeps margin/2 all the way."""
    scenario = load_scenario(name)
    state, poses = _run(scenario, tmp_path / f"{name}.mcap", seed=1000)
    assert state == "done"
    clearance = executed_clearance(poses, scenario.obstacles, scenario.map_size_m, CONFIG.robot)
    assert clearance.clearance_m >= CONFIG.planner.margin_m / 2, clearance
