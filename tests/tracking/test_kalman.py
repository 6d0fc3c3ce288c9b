"""Kalman filters: shapes (the filterpy 2.0.0 trap), convergence, heading from motion, RTS."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st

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


# --- the in-house filters are filterpy's numerics, bit for bit ------------------------------

_finite = st.floats(min_value=-5.0, max_value=5.0, allow_nan=False)
_step = st.tuples(st.floats(min_value=1e-3, max_value=0.2), _finite, _finite, st.integers(0, 3),
                  st.floats(min_value=1e-3, max_value=0.5))


@settings(max_examples=60, deadline=None)
@given(st.lists(_step, min_size=1, max_size=25))
def test_cv_filter_is_filterpys_kalman_filter_bit_for_bit(steps: list[tuple[float, float, float, int, float]]) -> None:
    from filterpy.common import Q_continuous_white_noise

    params = TrackerParams()
    ours = CvKalman(params, np.array([0.3, -0.2]))
    ref = KalmanFilter(dim_x=4, dim_z=2)
    ref.x, ref.P, ref.H, ref.R = ours.kf.x.copy(), ours.kf.P.copy(), ours.kf.H.copy(), ours.kf.R.copy()
    for dt, zx, zy, kind, sigma in steps:
        ours.predict(dt)
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        ref.F = F
        ref.Q = Q_continuous_white_noise(dim=2, dt=dt, spectral_density=params.kalman_process_noise,
                                         block_size=2, order_by_dim=False)
        ref.predict()
        z = np.array([[zx], [zy]])
        if kind == 1:
            ours.update(z[:, 0])
            ref.update(z)
        elif kind == 2:
            ours.update(z[:, 0], sigma)
            ref.update(z, R=np.eye(2) * sigma**2)
        elif kind == 3:
            ours.update_velocity(z[:, 0], sigma)
            ref.update(z, R=np.eye(2) * sigma**2, H=np.array([[0.0, 0, 1.0, 0], [0, 0, 0, 1.0]]))
        assert np.array_equal(ours.kf.Q, ref.Q)
        assert np.array_equal(ours.kf.x, ref.x) and np.array_equal(ours.kf.P, ref.P)


@settings(max_examples=60, deadline=None)
@given(st.lists(_step, min_size=1, max_size=25))
def test_unicycle_ekf_is_filterpys_ekf_bit_for_bit(steps: list[tuple[float, float, float, int, float]]) -> None:
    from filterpy.kalman import ExtendedKalmanFilter

    from sanav_replay.kinematics import odometry_step

    params, robot = TrackerParams(), RobotParams()

    class Reference(ExtendedKalmanFilter):  # type: ignore[misc]
        def predict_x(self, u: np.ndarray) -> None:
            pose = odometry_step(Pose2D(float(self.x[0, 0]), float(self.x[1, 0]), float(self.x[2, 0])),
                                 float(u[0]), float(u[1]), robot.axle_length_m)
            self.x = np.array([[pose.x_m], [pose.y_m], [pose.theta_rad]])

    ours = UnicycleEkf(params, robot, Pose2D(0.5, 0.4, 0.2), 0.3)
    ref = Reference(dim_x=3, dim_z=2)
    ref.x, ref.P, ref.R = ours.ekf.x.copy(), ours.ekf.P.copy(), ours.ekf.R.copy()
    for dt, wl, wr, kind, sigma in steps:
        ours.predict(dt, (wl, wr))
        ref.F, ref.Q = ours.ekf.F.copy(), ours.ekf.Q.copy()  # the model's Jacobian and noise (ours)
        r = robot.wheel_radius_m
        ref.predict(u=np.array([r * wl * dt, r * wr * dt]))
        assert np.array_equal(ours.ekf.x, ref.x) and np.array_equal(ours.ekf.P, ref.P)
        if kind:
            z = np.array([[0.5 + 0.1 * wl], [0.4 + 0.1 * wr]])
            R = None if kind == 1 else np.eye(2) * sigma**2
            ours.update(z[:, 0], None if kind == 1 else sigma)
            ref.update(z, UnicycleEkf._H, UnicycleEkf._hx, R=R)
            ref.x[2, 0] = (float(ref.x[2, 0]) + math.pi) % (2.0 * math.pi) - math.pi
            assert np.array_equal(ours.ekf.x, ref.x) and np.array_equal(ours.ekf.P, ref.P)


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


def _y_sinv_y(y: np.ndarray, S: np.ndarray) -> float:
    return float(y @ np.linalg.inv(S) @ y)


def test_cv_gating_distance_is_y_sinv_y_with_r() -> None:
    # R (0.1 m) dominates the 1 cm position sigma: a distance without R would be many times larger
    params = TrackerParams(kalman_measurement_noise_m=0.1, kalman_initial_position_sigma_m=0.01,
                           kalman_initial_speed_sigma_m_s=0.01)
    cv = CvKalman(params, np.array([1.0, 2.0]), np.array([0.3, -0.1]))
    cv.predict(0.05)
    cv.update(np.array([1.02, 1.99]), sigma_m=0.02)
    cv.predict(0.2)
    z = np.array([1.3, 1.8])
    y = z - cv.xy_m
    S = cv.kf.P[:2, :2] + np.eye(2) * 0.1**2
    assert S[0, 0] > 5 * cv.kf.P[0, 0]
    assert cv.mahalanobis2(z) == pytest.approx(_y_sinv_y(y, S), rel=1e-12)
    # filterpy's own: the Mahalanobis distance of the same update (it reports sqrt(y' S^-1 y))
    ref = KalmanFilter(dim_x=4, dim_z=2)
    ref.x, ref.P, ref.H, ref.R = cv.kf.x.copy(), cv.kf.P.copy(), cv.kf.H.copy(), cv.kf.R.copy()
    ref.update(z.reshape(2, 1))
    assert cv.mahalanobis2(z) == pytest.approx(ref.mahalanobis**2, rel=1e-9)


def test_unicycle_gating_distance_is_y_sinv_y_with_r() -> None:
    params = TrackerParams(kalman_measurement_noise_m=0.1, kalman_initial_position_sigma_m=0.02)
    robot = RobotParams()
    ekf = UnicycleEkf(params, robot, Pose2D(0.5, 0.5, 0.7), 0.3)
    ekf.predict(0.5, (4.0, 6.0))  # a turn: P couples x, y and theta
    z = np.array([0.7, 0.9])
    y = z - ekf.xy_m
    S = ekf.cov[:2, :2] + np.eye(2) * 0.1**2
    assert abs(S[0, 1]) > 1e-6
    assert ekf.mahalanobis2(z) == pytest.approx(_y_sinv_y(y, S), rel=1e-12)
    assert ekf.mahalanobis2(ekf.xy_m) == pytest.approx(0.0, abs=1e-20)
