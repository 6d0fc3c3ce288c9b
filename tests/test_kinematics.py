"""Differential-drive kinematics (SPEC's corrected equations) and Dynamixel conversions."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sanav_replay.config import RobotParams
from sanav_replay.kinematics import (
    DYNAMIXEL_DIRECTION_BIT,
    body_from_wheels,
    drive_speed_m_s,
    drive_wheel_rate_rad_s,
    dynamixel_from_rad_s,
    integrate_exact,
    max_wheel_rate_rad_s,
    odometry_step,
    rad_s_from_dynamixel,
    turning_radius_m,
    wheels_from_body,
)
from sanav_replay.world import Pose2D

ROBOT = RobotParams()
rates = st.floats(min_value=-20.0, max_value=20.0, allow_nan=False)


@given(rates, rates)
def test_wheels_body_round_trip(w_left: float, w_right: float) -> None:
    v, omega = body_from_wheels(w_left, w_right, ROBOT)
    back = wheels_from_body(v, omega, ROBOT)
    assert back == pytest.approx((w_left, w_right), abs=1e-9)


def test_body_from_wheels_uses_the_axle_length() -> None:
    r, axle = ROBOT.wheel_radius_m, ROBOT.axle_length_m
    v, omega = body_from_wheels(1.0, 3.0, ROBOT)
    assert v == pytest.approx(r * 2.0)
    assert omega == pytest.approx(r * 2.0 / axle)  # CCW positive when the right wheel is faster


def _integrate_odometry(w_left: float, w_right: float, t_s: float, steps: int) -> Pose2D:
    pose = Pose2D(0.5, 0.4, 0.3)
    dt = t_s / steps
    r = ROBOT.wheel_radius_m
    for _ in range(steps):
        pose = odometry_step(pose, w_left * r * dt, w_right * r * dt, ROBOT.axle_length_m)
    return pose


def test_straight_run_integrates_to_the_closed_form() -> None:
    w = drive_wheel_rate_rad_s(ROBOT)
    pose = _integrate_odometry(w, w, 10.0, 1000)
    d = drive_speed_m_s(ROBOT) * 10.0
    assert (pose.x_m, pose.y_m, pose.theta_rad) == pytest.approx(
        (0.5 + d * math.cos(0.3), 0.4 + d * math.sin(0.3), 0.3), abs=1e-9
    )


@pytest.mark.parametrize(("w_left", "w_right"), [(2.0, 3.5), (3.5, 2.0), (-1.0, 1.0), (3.0, -0.5)])
def test_circle_integrates_to_the_closed_form(w_left: float, w_right: float) -> None:
    t_s = 12.0
    pose = _integrate_odometry(w_left, w_right, t_s, 2000)
    v, omega = body_from_wheels(w_left, w_right, ROBOT)
    exact = integrate_exact(Pose2D(0.5, 0.4, 0.3), v, omega, t_s)
    assert (pose.x_m, pose.y_m, pose.theta_rad) == pytest.approx((exact.x_m, exact.y_m, exact.theta_rad), abs=1e-6)
    # and the path is a circle of the turning radius (eq. 5.9) about the ICC
    radius = turning_radius_m(w_left * ROBOT.wheel_radius_m, w_right * ROBOT.wheel_radius_m, ROBOT.axle_length_m)
    assert radius == pytest.approx(v / omega)
    icc = (0.5 - radius * math.sin(0.3), 0.4 + radius * math.cos(0.3))
    assert math.hypot(pose.x_m - icc[0], pose.y_m - icc[1]) == pytest.approx(abs(radius), abs=1e-6)


def test_turning_radius_straight_is_infinite() -> None:
    assert turning_radius_m(0.2, 0.2, ROBOT.axle_length_m) == math.inf


def test_speed_setting_300_gives_about_33_rpm() -> None:
    rpm = drive_wheel_rate_rad_s(ROBOT) * 60.0 / (2.0 * math.pi)
    assert rpm == pytest.approx(33.3, abs=0.1)
    assert drive_speed_m_s(ROBOT) == pytest.approx(0.178, abs=0.001)
    assert dynamixel_from_rad_s(drive_wheel_rate_rad_s(ROBOT), ROBOT) == (300, False)


def test_dynamixel_direction_bit() -> None:
    forward = rad_s_from_dynamixel(300, ROBOT)
    assert forward > 0
    assert rad_s_from_dynamixel(300 + DYNAMIXEL_DIRECTION_BIT, ROBOT) == pytest.approx(-forward)
    assert dynamixel_from_rad_s(-forward, ROBOT) == (1324, False)
    assert dynamixel_from_rad_s(0.0, ROBOT) == (0, False)
    assert rad_s_from_dynamixel(1024, ROBOT) == 0.0


def test_dynamixel_saturates_at_the_motor_limit() -> None:
    limit = max_wheel_rate_rad_s(ROBOT)
    assert dynamixel_from_rad_s(2 * limit, ROBOT) == (1023, True)
    assert dynamixel_from_rad_s(-2 * limit, ROBOT) == (2047, True)
    assert dynamixel_from_rad_s(limit, ROBOT) == (1023, False)


@pytest.mark.parametrize("units", [-1, 2048])
def test_dynamixel_rejects_out_of_range_values(units: int) -> None:
    with pytest.raises(ValueError, match="outside 0..2047"):
        rad_s_from_dynamixel(units, ROBOT)


@given(st.integers(min_value=0, max_value=2047))
def test_dynamixel_round_trip(units: int) -> None:
    back, saturated = dynamixel_from_rad_s(rad_s_from_dynamixel(units, ROBOT), ROBOT)
    assert not saturated
    assert back == (0 if units == DYNAMIXEL_DIRECTION_BIT else units)
