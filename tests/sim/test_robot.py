"""The simulated robot: exact motion without noise, reproducible noise with a seed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sanav_replay.config import RobotParams
from sanav_replay.kinematics import body_from_wheels, integrate_exact, max_wheel_rate_rad_s
from sanav_replay.sim.robot import SimulatedRobot
from sanav_replay.world import Noise, Pose2D

ROBOT = RobotParams()
START = Pose2D(0.4, 1.2, 0.2)


def _drive(robot: SimulatedRobot, commands: list[tuple[float, float, float]]) -> list[Pose2D]:
    return [robot.step(left, right, dt) for left, right, dt in commands]


def _commands(seed: int, n: int = 200) -> list[tuple[float, float, float]]:
    rng = np.random.default_rng(seed)
    return [(float(a), float(b), float(c)) for a, b, c in
            zip(rng.uniform(-3, 4, n), rng.uniform(-3, 4, n), rng.uniform(0.02, 0.05, n), strict=True)]


def test_zero_noise_equals_the_closed_form() -> None:
    robot = SimulatedRobot(ROBOT, Noise(wheel_speed_sigma=0.0, slip=0.0), START, seed=1)
    expected = START
    for left, right, dt in _commands(0):
        pose = robot.step(left, right, dt)
        v, omega = body_from_wheels(left, right, ROBOT)
        expected = integrate_exact(expected, v, omega, dt)
        assert (pose.x_m, pose.y_m, pose.theta_rad) == (expected.x_m, expected.y_m, expected.theta_rad)
    assert robot.t_s == pytest.approx(sum(c[2] for c in _commands(0)))


def test_zero_noise_circle_closes() -> None:
    robot = SimulatedRobot(ROBOT, Noise(wheel_speed_sigma=0.0, slip=0.0), START, seed=1)
    v, omega = body_from_wheels(2.0, 3.0, ROBOT)
    period = 2 * math.pi / omega
    for _ in range(100):
        robot.step(2.0, 3.0, period / 100)
    assert (robot.pose.x_m, robot.pose.y_m) == pytest.approx(START.xy_m, abs=1e-9)
    assert robot.pose.theta_rad == pytest.approx(START.theta_rad + 2 * math.pi)


def test_noise_is_reproducible_by_seed() -> None:
    commands = _commands(3)
    a = _drive(SimulatedRobot(ROBOT, Noise(), START, seed=7), commands)
    b = _drive(SimulatedRobot(ROBOT, Noise(), START, seed=7), commands)
    c = _drive(SimulatedRobot(ROBOT, Noise(), START, seed=8), commands)
    assert a == b
    assert a[-1] != c[-1]


def test_noise_and_slip_perturb_but_stay_close() -> None:
    commands = [(3.0, 3.0, 0.033)] * 300  # ~10 s straight
    ideal = _drive(SimulatedRobot(ROBOT, Noise(0.0, 0.0, 0.0), START, seed=1), commands)[-1]
    noisy = SimulatedRobot(ROBOT, Noise(wheel_speed_sigma=0.03, slip=0.02), START, seed=1)
    _drive(noisy, commands)
    ideal_d = math.hypot(ideal.x_m - START.x_m, ideal.y_m - START.y_m)
    noisy_d = math.hypot(noisy.pose.x_m - START.x_m, noisy.pose.y_m - START.y_m)
    assert noisy.pose != ideal
    # slip loses ~2 % of the travel on average
    assert 0.95 * ideal_d < noisy_d < 0.995 * ideal_d
    assert abs(noisy.pose.theta_rad - START.theta_rad) < 0.2


def test_commands_saturate_at_the_motor_limit() -> None:
    robot = SimulatedRobot(ROBOT, Noise(wheel_speed_sigma=0.0, slip=0.0), START, seed=1)
    robot.step(100.0, -100.0, 0.1)
    limit = max_wheel_rate_rad_s(ROBOT)
    assert robot.last_wheel_rates_rad_s == pytest.approx((limit, -limit))


def test_negative_dt_is_rejected() -> None:
    robot = SimulatedRobot(ROBOT, Noise(), START, seed=1)
    with pytest.raises(ValueError, match="dt_s must be finite"):
        robot.step(1.0, 1.0, -0.1)
