"""Path following (pipeline step 5): a smoothed path and a pose in, wheel commands out.

Control law (floor frame, metres, radians). Let ``p_ref`` be the closest point of the
path ahead of the follower's progress, ``theta_ref`` and ``kappa_ref`` the path heading
and curvature there, ``e_y`` the signed lateral error of the robot (left of the path
positive) and ``e_theta = wrap(theta_ref - theta)``. The follower commands a curvature

    kappa_cmd = kappa_ref + (2 / lambda) e_theta - (1 / lambda^2) e_y,   lambda = lookahead_m / 2

which is curvature feed-forward plus the linear path-following feedback that makes the
lateral error decay critically damped over a distance ``lambda`` travelled
(``e_y'' + (2/lambda) e_y' + e_y / lambda^2 = 0`` per metre, to first order). Unlike pure
pursuit it does not cut the inside of corners, which matters in gaps that leave the body
only a few centimetres. The robot drives at the chapter's constant speed
``v = kinematics.drive_speed_m_s`` on straight pieces and slows down into corners,
``v = v_drive / (1 + corner_slowdown_m * max |kappa_ref|)`` over the ``lookahead_m`` ahead (a
slower corner leaves the held command of one frame less distance to drift off the spline), with
``omega = v kappa_cmd``; the wheel rates
``kinematics.wheels_from_body(v, omega)`` are then scaled down together (the curvature is
kept) so that neither wheel exceeds the constant drive rate (300 Dynamixel units), and the
Dynamixel values saturate at the motor limit.

Turning in place (v = 0, ``omega = heading_gain * e`` limited to the drive rate) is used
where the path has a sharp corner (:attr:`SmoothedPath.turn_in_place`), before the first
move when the robot does not face along the path, and whenever the heading error to the
point ``lookahead_m`` ahead exceeds ``turn_in_place_deg``; a turn ends within
``turn_align_deg``. ``done`` is set once the robot centre is within
``goal_tolerance_m`` of the path's end (or has passed the end).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sanav_replay.config import ControllerParams, RobotParams
from sanav_replay.kinematics import (
    drive_speed_m_s,
    drive_wheel_rate_rad_s,
    dynamixel_from_rad_s,
    wheels_from_body,
)
from sanav_replay.planning.smoothing import SmoothedPath
from sanav_replay.world import Pose2D


@dataclass(frozen=True)
class WheelCommand:
    """One control output: body twist, wheel rates and the motors' speed values."""

    v_m_s: float
    omega_rad_s: float
    left_rad_s: float
    right_rad_s: float
    left_units: int
    """Dynamixel wheel-mode value 0..2047 (>= 1024: the wheel turns backwards)."""
    right_units: int
    saturated: bool
    """A wheel rate exceeded the motor limit and was clipped."""
    done: bool
    mode: str = "follow"
    """'align' (turn in place before moving), 'turn' (turn in place on the path), 'follow', 'done'."""
    progress_index: int = 0
    """Index of the path sample the follower has reached."""


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class PathFollower:
    """Follows one :class:`SmoothedPath`; holds its progress along the path as explicit state."""

    def __init__(self, path: SmoothedPath, robot: RobotParams, params: ControllerParams) -> None:
        if len(path.xy_m) == 0:
            raise ValueError("cannot follow an empty path")
        self.path = path
        self.robot = robot
        self.params = params
        self._xy = np.asarray(path.xy_m, dtype=np.float64)
        self._heading = np.asarray(path.heading_rad, dtype=np.float64)
        self._curv = np.where(np.isfinite(path.curvature_1_m), path.curvature_1_m, 0.0)
        self._abs_curv = np.abs(self._curv)
        self._tip = np.asarray(path.turn_in_place, dtype=bool)
        seg = np.diff(self._xy, axis=0)
        self._seg_len = np.hypot(seg[:, 0], seg[:, 1])
        self._arc = np.concatenate(([0.0], np.cumsum(self._seg_len)))
        # per segment, for the vectorised scan of _advance: start, direction, squared length
        self._a_x, self._a_y = self._xy[:-1, 0].copy(), self._xy[:-1, 1].copy()
        self._ab_x, self._ab_y = seg[:, 0].copy(), seg[:, 1].copy()
        self._has_length = self._seg_len > 0
        self._l2 = np.where(self._has_length, self._seg_len * self._seg_len, 1.0)
        # _cusp_after[i]: the first turn-in-place sample after i (the last sample when none)
        cusp_after = np.full(len(self._xy), len(self._xy) - 1, dtype=np.int64)
        nxt = len(self._xy) - 1
        for i in range(len(self._xy) - 2, -1, -1):
            if self._tip[i + 1]:
                nxt = i + 1
            cusp_after[i] = nxt
        self._cusp_after = cusp_after.tolist()
        self._index = 0
        self._aligned = False
        self._turning = False
        self._done = False
        self._v = drive_speed_m_s(robot)
        self._w_drive = drive_wheel_rate_rad_s(robot)
        # in place the wheels run at +-w_drive at most: omega_max = 2 r w_drive / axle
        self._omega_max = 2.0 * robot.wheel_radius_m * self._w_drive / robot.axle_length_m
        self._lambda = max(params.lookahead_m / 2.0, 1e-3)

    @property
    def progress_index(self) -> int:
        return self._index

    def _wheels(self, v: float, omega: float, done: bool, mode: str) -> WheelCommand:
        left, right = wheels_from_body(v, omega, self.robot)
        peak = max(abs(left), abs(right))
        if peak > self._w_drive > 0.0:
            # scale both wheels: the curvature omega / v is kept, the faster wheel runs at the drive rate
            scale = self._w_drive / peak
            left, right, v, omega = left * scale, right * scale, v * scale, omega * scale
        left_units, sat_l = dynamixel_from_rad_s(left, self.robot)
        right_units, sat_r = dynamixel_from_rad_s(right, self.robot)
        return WheelCommand(v, omega, left, right, left_units, right_units, sat_l or sat_r, done, mode, self._index)

    def _turn(self, error: float, mode: str) -> WheelCommand:
        omega = math.copysign(min(self.params.heading_gain * abs(error), self._omega_max), error)
        return self._wheels(0.0, omega, False, mode)

    def _next_cusp(self) -> int:
        return int(self._cusp_after[self._index])

    def _closest_on_segment(self, i: int, p: np.ndarray) -> tuple[float, float, np.ndarray]:
        """(distance, parameter t in [0, 1], closest point) of ``p`` to segment i."""
        a, b = self._xy[i], self._xy[i + 1]
        length = self._seg_len[i]
        t = 0.0 if length <= 0 else min(max(float((p - a) @ (b - a)) / (length * length), 0.0), 1.0)
        q = a + t * (b - a)
        return float(np.hypot(*(p - q))), t, q

    def _advance(self, p: np.ndarray) -> tuple[int, float, np.ndarray]:
        """Move the progress to the closest path point ahead (never past the next cusp).

        Returns (segment index, parameter on it, closest point).
        """
        last = len(self._xy) - 1
        if last == 0:
            return 0, 0.0, self._xy[0]
        stop = min(self._next_cusp(), last)
        # search a window of a few look-ahead lengths ahead of the current progress
        reach = self._arc[self._index] + 4.0 * self.params.lookahead_m + 0.1
        end = min(int(self._arc.searchsorted(reach)) + 1, stop)
        best_d, best = math.inf, (self._index, 0.0, self._xy[self._index])
        i0, i1 = self._index, min(max(end, self._index + 1), last)
        if i1 > i0:
            # The scan keeps the first segment closer than the best so far by more than 1e-12 m.
            # Distances of all segments at once (numpy) decide every comparison they are clearly
            # on one side of; the winners and any near-tie are recomputed exactly, segment by
            # segment, so the result is the one of the plain sequential scan bit for bit.
            ab_x, ab_y = self._ab_x[i0:i1], self._ab_y[i0:i1]
            pa_x, pa_y = p[0] - self._a_x[i0:i1], p[1] - self._a_y[i0:i1]
            t = np.minimum(np.maximum((pa_x * ab_x + pa_y * ab_y) / self._l2[i0:i1], 0.0), 1.0)
            t[~self._has_length[i0:i1]] = 0.0
            approx = np.hypot(pa_x - t * ab_x, pa_y - t * ab_y).tolist()
            margin = 1e-10  # >> the rounding difference of the two evaluations (~1e-15 m)
            for k, d_approx in enumerate(approx):
                threshold = best_d - 1e-12
                if d_approx < threshold + margin:
                    d, t_i, q = self._closest_on_segment(i0 + k, p)
                    if d < threshold:
                        best_d, best = d, (i0 + k, t_i, q)
        self._index = max(self._index, best[0])
        return best

    def command(self, pose: Pose2D) -> WheelCommand:
        """The wheel command for the robot's current pose (floor frame)."""
        p = np.array([pose.x_m, pose.y_m])
        last = len(self._xy) - 1
        goal = self._xy[last]
        if self._done:
            return self._wheels(0.0, 0.0, True, "done")
        if not self._aligned:
            error = _wrap(float(self._heading[0]) - pose.theta_rad)
            if abs(error) > math.radians(self.params.turn_align_deg):
                return self._turn(error, "align")
            self._aligned = True
        seg, t, q = self._advance(p)
        # a sharp corner reached: turn in place to its outgoing heading, then go on past it
        cusp = self._next_cusp()
        if cusp <= last and self._tip[cusp] and (self._turning or float(np.hypot(*(p - self._xy[cusp]))) <= max(
                self.params.goal_tolerance_m / 2.0, 0.01)):
            error = _wrap(float(self._heading[cusp]) - pose.theta_rad)
            if abs(error) > math.radians(self.params.turn_align_deg):
                self._turning = True
                return self._turn(error, "turn")
            self._turning = False
            self._index = cusp
            seg, t, q = self._advance(p)
        to_goal = float(np.hypot(*(p - goal)))
        passed_end = seg >= last - 1 and t >= 1.0 and float((p - goal) @ (goal - self._xy[max(last - 1, 0)])) > 0
        if to_goal <= self.params.goal_tolerance_m or passed_end or last == 0:
            self._done = True
            self._index = last
            return self._wheels(0.0, 0.0, True, "done")

        # reference on the path: heading of the segment, curvature interpolated
        j = min(seg + 1, last)
        theta_ref = math.atan2(self._xy[j, 1] - self._xy[seg, 1], self._xy[j, 0] - self._xy[seg, 0])
        kappa_ref = (1 - t) * self._curv[seg] + t * self._curv[j]
        normal = np.array([-math.sin(theta_ref), math.cos(theta_ref)])
        e_y = float((p - q) @ normal)
        e_theta = _wrap(theta_ref - pose.theta_rad)

        # large heading error to the look-ahead point: turn in place first
        s_ahead = min(self._arc[seg] + t * self._seg_len[seg] + self.params.lookahead_m, self._arc[min(cusp, last)])
        k = min(int(self._arc.searchsorted(s_ahead)), last)
        target = self._xy[k]
        if float(np.hypot(*(target - p))) > 1e-6:
            bearing = _wrap(math.atan2(target[1] - p[1], target[0] - p[0]) - pose.theta_rad)
            if abs(bearing) > math.radians(self.params.turn_in_place_deg):
                return self._turn(bearing, "turn")

        lam = self._lambda
        kappa_cmd = kappa_ref + (2.0 / lam) * e_theta - e_y / (lam * lam)
        v = self._v
        if self.params.corner_slowdown_m > 0:
            v /= 1.0 + self.params.corner_slowdown_m * float(self._abs_curv[seg:k + 1].max(initial=0.0))
        return self._wheels(v, v * kappa_cmd, False, "follow")
