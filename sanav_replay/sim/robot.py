"""The simulated differential-drive robot: wheel commands in, ground-truth pose out.

Each step the commanded wheel rates (rad/s) are clipped to the motor limit, perturbed by
seeded relative speed noise and slip, and the pose advances along the exact arc of the
resulting constant (v, omega) over ``dt`` (:func:`~sanav_replay.kinematics.integrate_exact`):

    w_actual = clip(w_cmd) * (1 + sigma_w * N(0, 1)) * (1 - s),   s ~ Exp(mean = slip), s <= 0.5

With ``Noise(wheel_speed_sigma=0, slip=0)`` the motion is exactly the closed form.
"""

from __future__ import annotations

import math

import numpy as np

from sanav_replay.config import RobotParams
from sanav_replay.kinematics import body_from_wheels, integrate_exact, max_wheel_rate_rad_s
from sanav_replay.world import Noise, Pose2D

MAX_SLIP = 0.5
"""Largest fraction of wheel travel lost to slip in one step."""


class SimulatedRobot:
    """Ground-truth robot motion; deterministic for a seed and a command sequence."""

    def __init__(self, robot: RobotParams, noise: Noise, start: Pose2D, *, seed: int) -> None:
        self.robot = robot
        self.noise = noise
        self.pose: Pose2D = start
        """Ground-truth pose in the floor frame."""
        self.t_s = 0.0
        """Simulated time since the start (sum of the step durations)."""
        self.wheel_travel_m = (0.0, 0.0)
        """Cumulative actual (left, right) wheel travel in metres (what ideal encoders would count)."""
        self.last_wheel_rates_rad_s = (0.0, 0.0)
        """Actual (left, right) wheel rates of the last step, after limit, noise and slip."""
        self._rng = np.random.default_rng(seed)
        self._limit_rad_s = max_wheel_rate_rad_s(robot)

    def _actual(self, command_rad_s: float) -> float:
        rate = min(max(command_rad_s, -self._limit_rad_s), self._limit_rad_s)
        # draw every step whatever the noise levels, so the stream does not depend on them
        speed_noise = float(self._rng.standard_normal())
        slip_draw = float(self._rng.exponential(1.0))
        rate *= 1.0 + self.noise.wheel_speed_sigma * speed_noise
        rate *= 1.0 - min(self.noise.slip * slip_draw, MAX_SLIP)
        return rate

    def step(self, left_rad_s: float, right_rad_s: float, dt_s: float) -> Pose2D:
        """Drive the wheels at the commanded rates for ``dt_s`` seconds; return the new true pose."""
        if not (dt_s >= 0.0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be finite and >= 0, got {dt_s}")
        w_l = self._actual(left_rad_s)
        w_r = self._actual(right_rad_s)
        v, omega = body_from_wheels(w_l, w_r, self.robot)
        self.pose = integrate_exact(self.pose, v, omega, dt_s)
        r = self.robot.wheel_radius_m
        self.wheel_travel_m = (self.wheel_travel_m[0] + w_l * r * dt_s, self.wheel_travel_m[1] + w_r * r * dt_s)
        self.last_wheel_rates_rad_s = (w_l, w_r)
        self.t_s += dt_s
        return self.pose
