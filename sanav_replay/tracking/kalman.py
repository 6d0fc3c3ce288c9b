"""Kalman filters of the robot's floor position (step 7), and RTS smoothing offline.

Frame: floor metres (x along U, y along V), headings CCW from +x; time steps ``dt`` in
seconds come from the frame timestamps (the camera's rate is not constant).

``CvKalman`` — constant velocity, state (x, y, vx, vy), filterpy ``KalmanFilter``:

    F = [[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]]
    Q = continuous white-noise acceleration of spectral density q (m^2/s^3) per axis:
        [[dt^3/3, dt^2/2], [dt^2/2, dt]] * q  (filterpy Q_continuous_white_noise)
    position measurements (re-detections): H = [[1, 0, 0, 0], [0, 1, 0, 0]],  R = sigma_det^2 I
    velocity measurements (one frame's KLT displacement / dt): H = [[0, 0, 1, 0], [0, 0, 0, 1]],
    R = (sigma_klt_px * metres_per_px / dt)^2 I

    or, with ``tracker.kalman_klt_input = "displacement"``, the KLT displacement d drives the
    prediction instead: x_k = x_(k-1) + d, v_k = d / dt, F = [[I, 0], [0, 0]],
    Q = G sigma_d^2 G^T with G = [I; I / dt] (no constant-velocity lag when the robot stops or
    turns in place; frames without KLT still predict at constant velocity)

KLT is precise frame to frame but a re-detection's centre carries a ~1 px error that KLT
then keeps until the next re-detection; feeding KLT as velocity and detections as positions
lets the filter average the detections' errors instead of inheriting each one.

``UnicycleEkf`` — state (x, y, theta), filterpy ``ExtendedKalmanFilter``; the prediction is
the differential-drive odometry of the wheel commands applied during the interval
(:func:`sanav_replay.kinematics.odometry_step`, midpoint heading):

    d_L,R = r w_L,R dt,  dD = (d_R + d_L)/2,  dth = (d_R - d_L)/L,  m = theta + dth/2
    x' = x + dD cos m,  y' = y + dD sin m,  theta' = theta + dth
    F = d(x', y', theta')/d(x, y, theta) = [[1, 0, -dD sin m], [0, 1, dD cos m], [0, 0, 1]]
    Q = V diag((k d_L)^2, (k d_R)^2) V^T + diag(qp^2 dt, qp^2 dt, qh^2 dt),  V = d(x', y', theta')/d(d_L, d_R)

Only positions are measured; the heading becomes observable from the motion (through the
x/y-theta cross-covariance F builds up).

The filter equations are filterpy's (1.4.5), reproduced below (``KalmanFilter``,
``ExtendedKalmanFilter``) with the same numpy operations in the same order, bit for bit
(tests/tracking/test_kalman.py checks it against filterpy, now a test dependency only):
importing filterpy costs ~0.4 s because it imports scipy.stats. Measurements are always
(2, 1) column vectors (filterpy 2.0.0 would silently turn the state into (4, 2) otherwise).

``rts_smooth`` is the Rauch-Tung-Striebel backward pass over a recorded sequence of filter
steps (for the EKF it is the extended smoother, with the recorded Jacobians).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy import dot

from sanav_replay.config import RobotParams, TrackerParams
from sanav_replay.kinematics import odometry_step
from sanav_replay.world import Pose2D


def wrap_angle_rad(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True, eq=False)
class FilterStep:
    """One step of a filter, as needed by the RTS smoother."""

    x: np.ndarray
    """(n,) posterior (after the update, or the prediction when none)."""
    P: np.ndarray
    """(n, n) posterior covariance."""
    x_prior: np.ndarray
    """(n,) prediction for this step."""
    P_prior: np.ndarray
    F: np.ndarray
    """(n, n) transition (Jacobian) from the previous step to this one."""


class KalmanFilter:
    """The linear Kalman filter equations of filterpy's ``KalmanFilter`` (1.4.5), the same numpy
    operations in the same order, so results are bit for bit filterpy's (tested against it):
    importing filterpy costs ~0.4 s (it imports scipy.stats), a third of a short replay.

        predict:  x = F x,  P = F P F' + Q
        update:   y = z - H x,  S = H P H' + R,  K = P H' S^-1,  x = x + K y,
                  P = (I - K H) P (I - K H)' + K R K'   (Joseph form)
    """

    def __init__(self, dim_x: int, dim_z: int) -> None:
        self.x = np.zeros((dim_x, 1))
        self.P = np.eye(dim_x)
        self.F = np.eye(dim_x)
        self.Q = np.eye(dim_x)
        self.H = np.zeros((dim_z, dim_x))
        self.R = np.eye(dim_z)
        self._I = np.eye(dim_x)

    def predict(self) -> None:
        self.x = dot(self.F, self.x)
        self.P = 1.0 * dot(dot(self.F, self.P), self.F.T) + self.Q

    def update(self, z: np.ndarray, R: np.ndarray | None = None, H: np.ndarray | None = None) -> None:
        """``z`` a (dim_z, 1) column."""
        R = self.R if R is None else R
        H = self.H if H is None else H
        y = z - dot(H, self.x)
        PHT = dot(self.P, H.T)
        S = dot(H, PHT) + R
        K = dot(PHT, np.linalg.inv(S))
        self.x = self.x + dot(K, y)
        I_KH = self._I - dot(K, H)
        self.P = dot(dot(I_KH, self.P), I_KH.T) + dot(dot(K, R), K.T)


def white_noise_acceleration_q(dt_s: float, spectral_density: float) -> np.ndarray:
    """Q of a constant-velocity model in 2-D, state (x, y, vx, vy): per axis
    [[dt^3/3, dt^2/2], [dt^2/2, dt]] * q, as filterpy's ``Q_continuous_white_noise(dim=2,
    block_size=2, order_by_dim=False)`` computes it (bit for bit)."""
    q11, q12, q22 = (dt_s**3) / 3.0 * spectral_density, (dt_s**2) / 2.0 * spectral_density, dt_s * spectral_density
    return np.array([[q11, 0.0, q12, 0.0], [0.0, q11, 0.0, q12], [q12, 0.0, q22, 0.0], [0.0, q12, 0.0, q22]])


class ExtendedKalmanFilter:
    """filterpy's ``ExtendedKalmanFilter`` update (1.4.5), bit for bit: the state prediction is
    :meth:`predict_x` (override it), the covariance ``P = F P F' + Q``; the update inverts S
    with ``scipy.linalg.inv`` as filterpy does."""

    def __init__(self, dim_x: int, dim_z: int) -> None:
        self.x = np.zeros((dim_x, 1))
        self.P = np.eye(dim_x)
        self.F = np.eye(dim_x)
        self.Q = np.eye(dim_x)
        self.R = np.eye(dim_z)
        self._I = np.eye(dim_x)

    def predict_x(self, u: np.ndarray | None = None) -> None:
        raise NotImplementedError

    def predict(self, u: np.ndarray | None = None) -> None:
        self.predict_x(u)
        self.P = dot(self.F, self.P).dot(self.F.T) + self.Q

    def update(self, z: np.ndarray, HJacobian: Callable[[np.ndarray], np.ndarray],  # noqa: N803 - filterpy's names
               Hx: Callable[[np.ndarray], np.ndarray], R: np.ndarray | None = None) -> None:  # noqa: N803
        inv = _scipy_inv()
        R = self.R if R is None else R
        H = HJacobian(self.x)
        PHT = dot(self.P, H.T)
        S = dot(H, PHT) + R
        K = PHT.dot(inv(S))
        y = np.subtract(z, Hx(self.x))
        self.x = self.x + dot(K, y)
        I_KH = self._I - dot(K, H)
        self.P = dot(I_KH, self.P).dot(I_KH.T) + dot(K, R).dot(K.T)


_INV: list[Callable[[np.ndarray], np.ndarray]] = []


def _scipy_inv() -> Callable[[np.ndarray], np.ndarray]:
    """``scipy.linalg.inv`` (filterpy's), imported at the first update (~0.07 s)."""
    if not _INV:
        from scipy.linalg import inv

        _INV.append(inv)
    return _INV[0]


def _constant(rows: list[list[float]] | np.ndarray) -> np.ndarray:
    """A read-only float array (shared by every filter; a write would be a bug)."""
    a = np.array(rows, dtype=np.float64)
    a.flags.writeable = False
    return a


_H_POSITION = _constant([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""H of the unicycle EKF: the position (x, y) of the state (x, y, theta)."""
_H_VELOCITY = _constant([[0.0, 0, 1.0, 0], [0, 0, 0, 1.0]])
"""H of a velocity measurement of the constant-velocity filter (x, y, vx, vy)."""


def _check_priors(keep_priors: bool) -> None:
    if not keep_priors:
        raise RuntimeError("this filter was made with keep_priors=False: it keeps no steps to record")


def _column(z_xy: np.ndarray) -> np.ndarray:
    z = np.asarray(z_xy, dtype=np.float64).reshape(2, 1)
    return z


_F_DISPLACEMENT = _constant(np.diag([1.0, 1.0, 0.0, 0.0]))
"""F of :meth:`CvKalman.predict_displacement`: the position carries over, the velocity is replaced."""


class CvKalman:
    """Constant-velocity Kalman filter of the floor position (filterpy KalmanFilter)."""

    def __init__(self, params: TrackerParams, xy_m: np.ndarray, velocity_m_s: np.ndarray | None = None, *,
                 keep_priors: bool = True) -> None:
        """``keep_priors=False``: no copy of each prediction is kept (:meth:`record` is then
        unavailable; a replay that smooths nothing saves the copies)."""
        self.params = params
        self.keep_priors = keep_priors
        kf = KalmanFilter(dim_x=4, dim_z=2)
        v = np.zeros(2) if velocity_m_s is None else np.asarray(velocity_m_s, dtype=np.float64)
        kf.x = np.array([[xy_m[0]], [xy_m[1]], [v[0]], [v[1]]], dtype=np.float64)
        sp, sv = params.kalman_initial_position_sigma_m, params.kalman_initial_speed_sigma_m_s
        kf.P = np.diag([sp**2, sp**2, sv**2, sv**2])
        kf.H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
        kf.R = np.eye(2) * params.kalman_measurement_noise_m**2
        self.kf = kf
        self._F = np.eye(4)
        self._ggt, self._ggt_dt_s = np.zeros((4, 4)), math.nan
        self._x_prior = kf.x[:, 0].copy()
        self._P_prior = kf.P.copy()

    def predict(self, dt_s: float) -> None:
        F = np.eye(4)
        if dt_s > 0.0:
            F[0, 2] = F[1, 3] = dt_s
            self.kf.F = F
            # order_by_dim=False: state ordering (x, y, vx, vy)
            self.kf.Q = white_noise_acceleration_q(dt_s, self.params.kalman_process_noise)
            self.kf.predict()
        self._F = F
        if self.keep_priors:
            self._x_prior = self.kf.x[:, 0].copy()
            self._P_prior = self.kf.P.copy()

    def predict_displacement(self, dt_s: float, d_xy_m: np.ndarray, sigma_m: float) -> None:
        """Prediction from a measured displacement ``d_xy_m`` (m) over ``dt_s`` with std ``sigma_m``
        per axis: x_k = x_(k-1) + d, v_k = d / dt; F = [[I, 0], [0, 0]], Q = G sigma^2 G^T with
        G = [I; I / dt] (the position and velocity share the displacement's error)."""
        if dt_s <= 0.0:
            self.predict(dt_s)
            return
        d = np.asarray(d_xy_m, dtype=np.float64).reshape(2)
        F = _F_DISPLACEMENT
        if dt_s != self._ggt_dt_s:  # G G^T for this dt (frames mostly come at one rate)
            G = np.vstack([np.eye(2), np.eye(2) / dt_s])
            self._ggt, self._ggt_dt_s = G @ G.T, dt_s
        u = np.concatenate([d, d / dt_s]).reshape(4, 1)
        self.kf.x = F @ self.kf.x + u
        self.kf.P = F @ self.kf.P @ F.T + self._ggt * sigma_m**2
        self._F = F
        if self.keep_priors:
            self._x_prior = self.kf.x[:, 0].copy()
            self._P_prior = self.kf.P.copy()

    def mahalanobis2(self, z_xy: np.ndarray) -> float:
        y = _column(z_xy) - self.kf.H @ self.kf.x
        S = self.kf.H @ self.kf.P @ self.kf.H.T + self.kf.R
        return float((y.T @ np.linalg.solve(S, y))[0, 0])

    def update(self, z_xy: np.ndarray, sigma_m: float | None = None) -> None:
        """Position measurement (floor m) with std ``sigma_m`` (default: the filter's R)."""
        R = None if sigma_m is None else np.eye(2) * sigma_m**2
        self.kf.update(_column(z_xy), R=R)
        self._check()

    def update_velocity(self, v_xy_m_s: np.ndarray, sigma_m_s: float) -> None:
        """Velocity measurement (m/s), e.g. a KLT displacement over dt."""
        self.kf.update(_column(v_xy_m_s), R=np.eye(2) * sigma_m_s**2, H=_H_VELOCITY)
        self._check()

    def _check(self) -> None:
        if self.kf.x.shape != (4, 1):  # the filterpy 2.0.0 trap; must never happen here
            raise AssertionError(f"Kalman state has shape {self.kf.x.shape}, expected (4, 1)")

    @property
    def xy_m(self) -> np.ndarray:
        return self.kf.x[:2, 0].copy()

    @property
    def cov_xy(self) -> np.ndarray:
        return self.kf.P[:2, :2].copy()

    @property
    def velocity_m_s(self) -> np.ndarray:
        return self.kf.x[2:, 0].copy()

    def record(self) -> FilterStep:
        _check_priors(self.keep_priors)
        return FilterStep(self.kf.x[:, 0].copy(), self.kf.P.copy(), self._x_prior, self._P_prior, self._F)


class _OdometryEkf(ExtendedKalmanFilter):
    """EKF whose state prediction is the odometry step (``u`` = wheel travels)."""

    axle_length_m: float = 0.175
    x: np.ndarray

    def predict_x(self, u: np.ndarray | None = None) -> None:
        d_left, d_right = (0.0, 0.0) if u is None else (float(u[0]), float(u[1]))
        pose = odometry_step(Pose2D(float(self.x[0, 0]), float(self.x[1, 0]), float(self.x[2, 0])),
                             d_left, d_right, self.axle_length_m)
        self.x = np.array([[pose.x_m], [pose.y_m], [pose.theta_rad]])


class UnicycleEkf:
    """Pose (x, y, theta) EKF predicted from the recorded wheel commands."""

    def __init__(self, params: TrackerParams, robot: RobotParams, pose: Pose2D, heading_sigma_rad: float, *,
                 keep_priors: bool = True) -> None:
        """``keep_priors``: as for :class:`CvKalman`."""
        self.params = params
        self.keep_priors = keep_priors
        self.robot = robot
        ekf = _OdometryEkf(dim_x=3, dim_z=2)
        ekf.axle_length_m = robot.axle_length_m
        ekf.x = np.array([[pose.x_m], [pose.y_m], [pose.theta_rad]])
        sp = params.kalman_initial_position_sigma_m
        ekf.P = np.diag([sp**2, sp**2, heading_sigma_rad**2])
        ekf.R = np.eye(2) * params.kalman_measurement_noise_m**2
        self.ekf = ekf
        self._F = np.eye(3)
        self._x_prior = ekf.x[:, 0].copy()
        self._P_prior = ekf.P.copy()
        self.speed_m_s = 0.0

    def predict(self, dt_s: float, wheel_rates_rad_s: tuple[float, float] | None) -> None:
        if dt_s <= 0.0:
            F = np.eye(3)
        else:
            r, L, k = self.robot.wheel_radius_m, self.robot.axle_length_m, self.params.unicycle_wheel_noise
            w_l, w_r = wheel_rates_rad_s if wheel_rates_rad_s is not None else (0.0, 0.0)
            d_l, d_r = r * w_l * dt_s, r * w_r * dt_s
            d_c, d_th = (d_r + d_l) / 2.0, (d_r - d_l) / L
            m = float(self.ekf.x[2, 0]) + d_th / 2.0
            c, s = math.cos(m), math.sin(m)
            F = np.array([[1.0, 0.0, -d_c * s], [0.0, 1.0, d_c * c], [0.0, 0.0, 1.0]])
            V = np.array([
                [0.5 * c + d_c * s / (2 * L), 0.5 * c - d_c * s / (2 * L)],
                [0.5 * s - d_c * c / (2 * L), 0.5 * s + d_c * c / (2 * L)],
                [-1.0 / L, 1.0 / L],
            ])
            M = np.array([[(k * d_l) ** 2, 0.0], [0.0, (k * d_r) ** 2]])
            qp, qh = self.params.unicycle_position_noise_m_s, self.params.unicycle_heading_noise_rad_s
            qp2 = qp**2 * dt_s
            self.ekf.F = F
            self.ekf.Q = V @ M @ V.T + np.array([[qp2, 0.0, 0.0], [0.0, qp2, 0.0], [0.0, 0.0, qh**2 * dt_s]])
            self.ekf.predict(u=np.array([d_l, d_r]))
            self.speed_m_s = d_c / dt_s
        self._F = F
        if self.keep_priors:
            self._x_prior = self.ekf.x[:, 0].copy()
            self._P_prior = self.ekf.P.copy()

    @staticmethod
    def _H(x: np.ndarray) -> np.ndarray:
        return _H_POSITION

    @staticmethod
    def _hx(x: np.ndarray) -> np.ndarray:
        return x[:2].reshape(2, 1)

    def mahalanobis2(self, z_xy: np.ndarray) -> float:
        H = self._H(self.ekf.x)
        y = _column(z_xy) - self._hx(self.ekf.x)
        S = H @ self.ekf.P @ H.T + self.ekf.R
        return float((y.T @ np.linalg.solve(S, y))[0, 0])

    def update(self, z_xy: np.ndarray, sigma_m: float | None = None) -> None:
        R = None if sigma_m is None else np.eye(2) * sigma_m**2
        self.ekf.update(_column(z_xy), self._H, self._hx, R=R)
        if self.ekf.x.shape != (3, 1):
            raise AssertionError(f"EKF state has shape {self.ekf.x.shape}, expected (3, 1)")
        self.ekf.x[2, 0] = wrap_angle_rad(float(self.ekf.x[2, 0]))

    @property
    def pose(self) -> Pose2D:
        x = self.ekf.x[:, 0]
        return Pose2D(float(x[0]), float(x[1]), float(x[2]))

    @property
    def xy_m(self) -> np.ndarray:
        return self.ekf.x[:2, 0].copy()

    @property
    def cov(self) -> np.ndarray:
        return self.ekf.P.copy()

    @property
    def velocity_m_s(self) -> np.ndarray:
        th = float(self.ekf.x[2, 0])
        return np.array([self.speed_m_s * math.cos(th), self.speed_m_s * math.sin(th)])

    def record(self) -> FilterStep:
        _check_priors(self.keep_priors)
        return FilterStep(self.ekf.x[:, 0].copy(), self.ekf.P.copy(), self._x_prior, self._P_prior, self._F)


def rts_smooth(steps: list[FilterStep], angle_index: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rauch-Tung-Striebel smoothing of a recorded filter run: (xs (N, n), Ps (N, n, n)).

    Backward pass, k = N-2 .. 0, with the prediction of step k+1 recorded by the filter:
        C_k = P_k F_{k+1}^T (P_{k+1}^-)^-1
        xs_k = x_k + C_k (xs_{k+1} - x_{k+1}^-),   Ps_k = P_k + C_k (Ps_{k+1} - P_{k+1}^-) C_k^T
    ``angle_index`` names a state component whose differences are wrapped to [-pi, pi).
    """
    n = len(steps)
    if n == 0:
        return np.zeros((0, 0)), np.zeros((0, 0, 0))
    xs = np.array([s.x for s in steps], dtype=np.float64)
    Ps = np.array([s.P for s in steps], dtype=np.float64)
    for k in range(n - 2, -1, -1):
        nxt = steps[k + 1]
        C = Ps[k] @ nxt.F.T @ np.linalg.pinv(nxt.P_prior)
        dx = xs[k + 1] - nxt.x_prior
        if angle_index is not None:
            dx[angle_index] = wrap_angle_rad(float(dx[angle_index]))
        xs[k] = xs[k] + C @ dx
        Ps[k] = Ps[k] + C @ (Ps[k + 1] - nxt.P_prior) @ C.T
    return xs, Ps
