"""RobotTracker on simulated runs: CASE I / CASE II against ground truth, occlusion, leaving the view.

The robot is driven along a simple polyline through each case's free gap by a waypoint
controller on the TRUE pose (the wheel commands are computed before the tracker sees the
frame, so they are "pre-computed" from the tracker's point of view); the tracker gets the
rendered frames and the commands of the previous step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from sanav_replay import metrics
from sanav_replay.config import RobotParams, TrackerParams
from sanav_replay.kinematics import drive_speed_m_s, wheels_from_body
from sanav_replay.sim.camera import OverheadCamera
from sanav_replay.sim.robot import SimulatedRobot
from sanav_replay.tracking.detector import RobotDetector
from sanav_replay.tracking.tracker import RobotTracker, TrackStep
from sanav_replay.world import Pose2D, load_scenario

PATHS = {
    "case1": np.array([[0.4, 1.2], [1.2, 2.15], [2.4, 2.15], [3.2, 1.2]]),
    "case2": np.array([[0.4, 0.5], [1.3, 1.68], [2.5, 1.68], [3.2, 0.6]]),
}


@dataclass
class Trial:
    steps: list[TrackStep]
    truth_xy_m: np.ndarray
    stamps_s: np.ndarray
    nodes_xy_m: np.ndarray
    map_size_m: tuple[float, float]
    hidden: np.ndarray


def _command(pose: Pose2D, target: np.ndarray, robot: RobotParams) -> tuple[float, float]:
    dx, dy = target[0] - pose.x_m, target[1] - pose.y_m
    err = (math.atan2(dy, dx) - pose.theta_rad + math.pi) % (2 * math.pi) - math.pi
    v_max = drive_speed_m_s(robot)
    if abs(err) > 0.35:
        return wheels_from_body(0.0, math.copysign(1.2, err), robot)
    return wheels_from_body(v_max, float(np.clip(2.5 * err, -1.5, 1.5)), robot)


def run_trial(case: str, seed: int, *, params: TrackerParams | None = None, max_frames: int = 2000,
              hide: tuple[float, float] | None = None, hide_mode: str = "paint",
              initial_pose: bool = True) -> Trial:
    scenario = load_scenario(case)
    robot_params = RobotParams()
    camera = OverheadCamera(scenario, seed=seed)
    robot = SimulatedRobot(robot_params, scenario.noise, scenario.start, seed=seed + 1000)
    params = params or TrackerParams()
    tracker = RobotTracker(params, camera.true_calibration(), robot_params, RobotDetector.from_params(params),
                           scenario.start if initial_pose else None)
    nodes = PATHS[case]
    times = camera.frame_times_s(max_frames)
    target, cmd, prev_cmd = 1, (0.0, 0.0), None
    steps, truth, hidden = [], [], []
    rng = np.random.default_rng(seed)
    for k, t in enumerate(times):
        if k:
            robot.step(cmd[0], cmd[1], float(times[k] - times[k - 1]))
        pose = robot.pose
        is_hidden = hide is not None and hide[0] <= t < hide[1]
        frame = camera.render(None if is_hidden and hide_mode == "absent" else pose, float(t))
        gray = frame[:, :, 0].copy()
        if is_hidden and hide_mode == "paint":
            x, y, w, h = camera.robot_box_px(pose)
            pad = 10
            patch = gray[max(y - pad, 0):y + h + pad, max(x - pad, 0):x + w + pad]
            patch[:] = np.clip(scenario.lighting.floor_gray + rng.normal(0, 3, patch.shape), 0, 255).astype(np.uint8)
        steps.append(tracker.step(gray, int(round(t * 1e9)), prev_cmd))
        truth.append(pose.xy_m)
        hidden.append(is_hidden)
        if math.hypot(nodes[target][0] - pose.x_m, nodes[target][1] - pose.y_m) < 0.03:
            target += 1
            if target == len(nodes):
                break
        cmd = _command(pose, nodes[target], robot_params)
        prev_cmd = cmd
    n = len(steps)
    return Trial(steps, np.array(truth), times[:n], nodes, scenario.map_size_m, np.array(hidden))


def _tracks(trial: Trial) -> tuple[np.ndarray, np.ndarray]:
    klt = np.array([s.klt_xy_m if s.klt_xy_m is not None else (math.nan, math.nan) for s in trial.steps])
    kf = np.array([s.kf_xy_m for s in trial.steps])
    return klt, kf


def test_short_case1_run_tracks_within_a_percent() -> None:
    trial = run_trial("case1", seed=5, max_frames=150)
    klt, kf = _tracks(trial)
    assert all(s.status in ("ok", "redetected") for s in trial.steps)
    e_klt = metrics.truth_error(klt, trial.truth_xy_m, trial.map_size_m)
    e_kf = metrics.truth_error(kf, trial.truth_xy_m, trial.map_size_m)
    assert e_klt.max_m < 0.03 and e_kf.max_m < 0.03
    assert e_kf.rmse_m < e_klt.rmse_m * 1.2


def test_tracker_is_deterministic() -> None:
    a = run_trial("case2", seed=3, max_frames=40)
    b = run_trial("case2", seed=3, max_frames=40)
    for sa, sb in zip(a.steps, b.steps, strict=True):
        assert sa.status == sb.status
        assert np.array_equal(sa.kf_xy_m, sb.kf_xy_m) and np.array_equal(sa.pose_cov, sb.pose_cov)
        assert np.array_equal(sa.klt_points_px, sb.klt_points_px)


def test_finds_robot_without_initial_pose() -> None:
    trial = run_trial("case2", seed=4, max_frames=30, initial_pose=False)
    assert trial.steps[0].status == "redetected"
    assert np.hypot(*(trial.steps[-1].kf_xy_m - trial.truth_xy_m[-1])) < 0.03


@pytest.mark.parametrize("mode", ["paint", "absent"])
def test_occlusion_coasts_then_recovers(mode: str) -> None:
    trial = run_trial("case1", seed=7, max_frames=260, hide=(3.0, 5.0), hide_mode=mode)
    status = np.array([s.status for s in trial.steps])
    hidden = trial.hidden
    # lost while hidden (allow the first frame or two for KLT to notice), never while visible
    assert np.mean(status[hidden] == "lost") > 0.9
    assert np.all(status[~hidden] != "lost")
    lost_idx = np.flatnonzero(status == "lost")
    var = np.array([np.trace(trial.steps[i].kf_cov_xy) for i in lost_idx])
    assert np.all(np.diff(var) > 0), "covariance must grow while coasting"
    first_back = int(np.flatnonzero(~hidden & (np.arange(len(hidden)) > lost_idx[-1]))[0])
    assert status[first_back] == "redetected"
    _, kf = _tracks(trial)
    err = np.hypot(*(kf - trial.truth_xy_m).T)
    assert np.all(np.isfinite(err))
    assert err[hidden].max() < 0.25, "the coasting estimate must stay near the robot (no garbage)"
    assert err[first_back + 5:].max() < 0.03
    pose_err = [np.hypot(s.pose_estimate.x_m - x, s.pose_estimate.y_m - y)
                for s, (x, y) in zip(trial.steps, trial.truth_xy_m, strict=True)]
    assert max(pose_err) < 0.15  # the unicycle EKF coasts on the wheel commands


@pytest.mark.slow
@pytest.mark.parametrize("case", ["case1", "case2"])
def test_node_errors_against_ground_truth(case: str) -> None:
    for seed in (11, 12, 13):
        trial = run_trial(case, seed=seed)
        klt, kf = _tracks(trial)
        e_klt = metrics.truth_node_errors(trial.nodes_xy_m, klt, trial.truth_xy_m, trial.map_size_m)
        e_kf = metrics.truth_node_errors(trial.nodes_xy_m, kf, trial.truth_xy_m, trial.map_size_m)
        print(case, seed, "KLT %", np.round(e_klt.error_pct, 3), "KF %", np.round(e_kf.error_pct, 3))
        assert np.all(e_klt.error_pct <= 2.0)
        assert np.all(e_kf.error_pct <= 1.0)
        r_klt = metrics.truth_error(klt, trial.truth_xy_m, trial.map_size_m)
        r_kf = metrics.truth_error(kf, trial.truth_xy_m, trial.map_size_m)
        assert r_kf.rmse_m < r_klt.rmse_m
