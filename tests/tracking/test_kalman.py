"""Kalman filters: shapes (the filterpy 2.0.0 trap), convergence, heading from motion, RTS."""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import KalmanFilter

from sanav_replay.config import RobotParams, TrackerParams
from sanav_replay.kinematics import wheels_from_body
from sanav_replay.tracking.kalman import CvKalman, UnicycleEkf, rts_smooth
from sanav_replay.world import Pose2D


def test_filterpy_2_needs_column_vectors() -> None:
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    kf.update(np.array([1.0, 2.0]))
    trap = kf.x.shape  # filterpy 2.0.0 broadcasts a 1-D z; 1.4.5 reshaped it
    cv = CvKalman(TrackerParams(), np.array([0.0, 0.0]))
    cv.predict(0.03)
    cv.update(np.array([1.0, 2.0]))
    cv.update_velocity(np.array([0.1, 0.0]), 0.01)
    assert cv.kf.x.shape == (4, 1) and cv.xy_m.shape == (2,)
    assert trap in ((4, 1), (4, 2))


def test_cv_filter_tracks_constant_velocity_with_uneven_dt() -> None:
    rng = np.random.default_rng(0)
    cv = CvKalman(TrackerParams(), np.array([0.0, 0.0]))
    t, truth = 0.0, np.zeros(2)
    v = np.array([0.15, -0.05])
    errs, raw = [], []
    for _ in range(300):
        dt = 1 / 30 * (1 + 0.3 * rng.standard_normal())
        dt = max(dt, 0.005)
        t += dt
        truth = truth + v * dt
        cv.predict(dt)
        z = truth + rng.normal(0, 0.01, 2)
        cv.update(z)
        errs.append(np.hypot(*(cv.xy_m - truth)))
        raw.append(np.hypot(*(z - truth)))
    assert np.mean(errs[100:]) < 0.7 * np.mean(raw[100:])  # better than the measurements
    assert np.allclose(cv.velocity_m_s, v, atol=0.03)


def test_coasting_grows_covariance() -> None:
    cv = CvKalman(TrackerParams(), np.array([1.0, 1.0]))
    traces = []
    for _ in range(10):
        cv.predict(1 / 30)
        traces.append(np.trace(cv.cov_xy))
    assert np.all(np.diff(traces) > 0)


def test_unicycle_heading_becomes_observable_from_motion() -> None:
    robot = RobotParams()
    params = TrackerParams()
    truth = Pose2D(0.5, 0.5, 0.7)
    ekf = UnicycleEkf(params, robot, Pose2D(0.5, 0.5, 0.0), heading_sigma_rad=math.pi)
    rates = wheels_from_body(0.15, 0.2, robot)
    rng = np.random.default_rng(1)
    from sanav_replay.kinematics import odometry_step

    for _ in range(150):
        dt = 1 / 30
        r = robot.wheel_radius_m
        truth = odometry_step(truth, r * rates[0] * dt, r * rates[1] * dt, robot.axle_length_m)
        ekf.predict(dt, rates)
        ekf.update(np.array(truth.xy_m) + rng.normal(0, 0.005, 2))
    err = (ekf.pose.theta_rad - truth.theta_rad + math.pi) % (2 * math.pi) - math.pi
    assert abs(err) < 0.1
    assert ekf.cov[2, 2] < 0.05**2 * 4


def test_rts_equals_filterpy_smoother() -> None:
    rng = np.random.default_rng(2)
    params = TrackerParams()
    cv = CvKalman(params, np.array([0.0, 0.0]))
    steps, Fs, Qs, xs, Ps = [], [], [], [], []
    pos = np.zeros(2)
    for k in range(60):
        dt = 0.03 + 0.01 * (k % 3)
        pos = pos + np.array([0.1, 0.05]) * dt
        cv.predict(dt)
        if k % 7 != 3:  # some frames without a measurement
            cv.update(pos + rng.normal(0, 0.01, 2))
        steps.append(cv.record())
        Fs.append(steps[-1].F.copy())
        Qs.append(cv.kf.Q.copy() if k else np.zeros((4, 4)))
        xs.append(steps[-1].x.reshape(4, 1))
        Ps.append(steps[-1].P)
    ours, ours_P = rts_smooth(steps)
    ref, ref_P, _, _ = KalmanFilter(dim_x=4, dim_z=2).rts_smoother(np.array(xs), np.array(Ps), np.array(Fs), np.array(Qs))
    assert np.allclose(ours, ref.reshape(60, 4), atol=1e-9)
    assert np.allclose(ours_P, ref_P, atol=1e-12)


def test_displacement_prediction_follows_a_sudden_stop_the_velocity_update_lags() -> None:
    """A robot at 0.2 m/s that stops dead (as before an in-place turn), seen at 10 fps with exact
    per-frame displacements: the displacement-driven prediction ends where the robot stopped;
    the constant-velocity prediction with the displacement as a velocity measurement overshoots
    by a good part of one frame's travel."""
    p = TrackerParams()
    dt, sigma = 0.1, 0.0006
    disp, vel = CvKalman(p, np.zeros(2)), CvKalman(p, np.zeros(2))
    truth = np.zeros(2)
    for k in range(40):
        d = np.array([0.2 * dt, 0.0]) if k < 20 else np.zeros(2)
        truth = truth + d
        disp.predict_displacement(dt, d, sigma)
        vel.predict(dt)
        vel.update_velocity(d / dt, sigma / dt)
        if k == 20:
            assert np.linalg.norm(disp.xy_m - truth) < 1e-9
            assert np.linalg.norm(vel.xy_m - truth) > 0.005
    assert disp.kf.x.shape == (4, 1) and np.allclose(disp.velocity_m_s, 0.0)
    # the covariance grows by the displacement's error per step, and shrinks with a fix
    before = disp.cov_xy[0, 0]
    disp.predict_displacement(dt, np.zeros(2), sigma)
    assert math.isclose(disp.cov_xy[0, 0], before + sigma**2)
    disp.update(truth, 0.006)
    assert disp.cov_xy[0, 0] < before + sigma**2
