"""Differential-drive kinematics with SPEC's corrected equations (chapter 5.3).

Wheel radius ``r``, axle length ``L`` (wheel separation), wheel rates ``w_L, w_R`` in rad/s:

    v     = r (w_R + w_L) / 2          (5.7)
    omega = r (w_R - w_L) / L          (5.8; the text's 5.6 divides by 2 instead of L)

Odometry from the wheel travels ``d_L, d_R`` (metres) over one step:

    dD     = (d_R + d_L) / 2
    dtheta = (d_R - d_L) / L           (5.12 has the sign reversed and divides by 2)
    x += dD cos(theta + dtheta / 2);  y += dD sin(theta + dtheta / 2);  theta += dtheta
                                       (5.13 writes cos(dtheta) where the heading belongs)

Turning radius about the ICC: ``R = (L/2) (v_R + v_L) / (v_R - v_L)`` (5.9).

Dynamixel EX-106 in wheel mode takes a speed value 0..2047: 0..1023 turns one way
(counter-clockwise), 1024..2047 the other, ~0.111 rpm per unit (300 units ~ 33.3 rpm).
"""

from __future__ import annotations

import math

from sanav_replay.config import RobotParams
from sanav_replay.world import Pose2D

DYNAMIXEL_DIRECTION_BIT = 1024
"""Speed values at or above this turn clockwise (wheel mode)."""

RPM_TO_RAD_S = 2.0 * math.pi / 60.0


def body_from_wheels(w_left_rad_s: float, w_right_rad_s: float, robot: RobotParams) -> tuple[float, float]:
    """(v m/s, omega rad/s) from wheel rates (rad/s), eqs. 5.7-5.8."""
    r = robot.wheel_radius_m
    v = r * (w_right_rad_s + w_left_rad_s) / 2.0
    omega = r * (w_right_rad_s - w_left_rad_s) / robot.axle_length_m
    return v, omega


def wheels_from_body(v_m_s: float, omega_rad_s: float, robot: RobotParams) -> tuple[float, float]:
    """(w_left, w_right) rad/s from (v, omega): the inverse of :func:`body_from_wheels`."""
    r = robot.wheel_radius_m
    half = omega_rad_s * robot.axle_length_m / 2.0
    return (v_m_s - half) / r, (v_m_s + half) / r


def turning_radius_m(v_left_m_s: float, v_right_m_s: float, axle_length_m: float) -> float:
    """Signed radius of the ICC from the wheel ground speeds (eq. 5.9); inf when straight."""
    diff = v_right_m_s - v_left_m_s
    if diff == 0.0:
        return math.inf
    return (axle_length_m / 2.0) * (v_right_m_s + v_left_m_s) / diff


def odometry_step(pose: Pose2D, d_left_m: float, d_right_m: float, axle_length_m: float) -> Pose2D:
    """Advance a pose by the wheel travels of one step (midpoint heading, SPEC's correction)."""
    d_center = (d_right_m + d_left_m) / 2.0
    d_theta = (d_right_m - d_left_m) / axle_length_m
    mid = pose.theta_rad + d_theta / 2.0
    return Pose2D(
        pose.x_m + d_center * math.cos(mid),
        pose.y_m + d_center * math.sin(mid),
        pose.theta_rad + d_theta,
    )


def integrate_exact(pose: Pose2D, v_m_s: float, omega_rad_s: float, dt_s: float) -> Pose2D:
    """Closed-form unicycle motion at constant (v, omega) for dt seconds."""
    if abs(omega_rad_s) < 1e-12:
        return Pose2D(
            pose.x_m + v_m_s * dt_s * math.cos(pose.theta_rad),
            pose.y_m + v_m_s * dt_s * math.sin(pose.theta_rad),
            pose.theta_rad,
        )
    theta1 = pose.theta_rad + omega_rad_s * dt_s
    radius = v_m_s / omega_rad_s
    return Pose2D(
        pose.x_m + radius * (math.sin(theta1) - math.sin(pose.theta_rad)),
        pose.y_m - radius * (math.cos(theta1) - math.cos(pose.theta_rad)),
        theta1,
    )


def rad_s_from_dynamixel(units: int, robot: RobotParams) -> float:
    """Wheel rate (rad/s, counter-clockwise positive) from a wheel-mode speed value 0..2047."""
    if not 0 <= units <= 2047:
        raise ValueError(f"Dynamixel speed value {units} is outside 0..2047")
    magnitude = units % DYNAMIXEL_DIRECTION_BIT
    sign = -1.0 if units >= DYNAMIXEL_DIRECTION_BIT else 1.0
    return sign * magnitude * robot.rpm_per_unit * RPM_TO_RAD_S


def dynamixel_from_rad_s(rate_rad_s: float, robot: RobotParams) -> tuple[int, bool]:
    """Wheel-mode speed value for a wheel rate, saturated at the motor limit.

    Returns ``(units, saturated)``; negative rates set the direction bit (1024).
    """
    magnitude = abs(rate_rad_s) / (robot.rpm_per_unit * RPM_TO_RAD_S)
    limit = robot.max_speed_units
    saturated = magnitude > limit
    units = min(int(round(magnitude)), limit)
    if rate_rad_s < 0 and units > 0:
        units += DYNAMIXEL_DIRECTION_BIT
    return units, saturated


def max_wheel_rate_rad_s(robot: RobotParams) -> float:
    """The motor limit as a wheel rate (rad/s)."""
    return robot.max_speed_units * robot.rpm_per_unit * RPM_TO_RAD_S


def drive_wheel_rate_rad_s(robot: RobotParams) -> float:
    """The chapter's constant driving rate: ``speed_units`` as rad/s (300 units ~ 3.49 rad/s)."""
    return robot.speed_units * robot.rpm_per_unit * RPM_TO_RAD_S


def drive_speed_m_s(robot: RobotParams) -> float:
    """Linear speed at the constant driving rate: r * w (0.178 m/s for the defaults).

    The chapter quotes 16.6 cm/s and 1.107 rad/s; with r = 0.051 m and 33.3 rpm the wheels
    give 0.178 m/s, and 1.107 rad/s would need a 0.30 m wheel base. We use the wheel figures.
    """
    return robot.wheel_radius_m * drive_wheel_rate_rad_s(robot)
