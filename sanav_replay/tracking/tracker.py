"""RobotTracker: Viola-Jones detection + KLT tracking + Kalman filtering, one call per frame.

Per frame (``step``):

1. predict both filters to the frame's stamp (dt from the timestamps): the constant-velocity
   filter and the unicycle EKF driven by the wheel commands sent on the previous step;
2. KLT: forward-backward LK of the previous frame's marker features on a crop around the
   previous position; the measurement is the previous centre + median displacement;
3. re-detect with the cascade when fewer than ``klt_min_points`` survive, ``redetect_interval_s``
   after the last detection, and every frame while lost (in a crop around the prediction, the
   whole frame once lost for longer than ``vj_full_frame_after_lost_s``); a
   detection's window centre replaces the KLT measurement and new features are selected;
4. gate the measurement (Mahalanobis distance to the published filter's prediction at most
   ``kalman_gate_sigma``) and update both filters with it, in floor metres
   (``Calibration.floor_from_pixel``). No accepted measurement: status ``lost`` and the
   filters coast (their covariance grows).

Status: ``redetected`` (the cascade found the robot this frame), ``ok`` (KLT alone),
``lost`` (no measurement). ``pose_estimate`` is always the unicycle EKF (the controller's
pose, heading observable from the motion); ``kf_*`` is the filter named by
``kalman_model``. Before the first detection without an initial pose, positions are NaN.
Deterministic: no clock, no randomness; the same frames give the same steps bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sanav_replay.calibration import Calibration
from sanav_replay.config import RobotParams, TrackerParams
from sanav_replay.tracking.detector import Detection, RobotDetector
from sanav_replay.tracking.kalman import CvKalman, FilterStep, UnicycleEkf
from sanav_replay.tracking.klt import (
    PrevCrop,
    crop_for_next,
    select_features,
    track_points_from_crop,
)
from sanav_replay.tracking.training_data import MARKER_DISC_DIAMETER_M
from sanav_replay.vision.jpeg import GrayImage
from sanav_replay.world import Pose2D

_NAN2 = np.array([math.nan, math.nan])
_STAMP_TOL_S = 1e-6
"""Slack on time comparisons (frame stamps are integer ns; 1 s at 10 fps is 10 x 0.1 s)."""


@dataclass(frozen=True, eq=False)
class TrackStep:
    """The tracker's output for one frame (pixels raw, metres floor frame)."""

    status: str
    """'ok' | 'lost' | 'redetected'."""
    detection_bbox_px: tuple[int, int, int, int] | None
    detection_score: float
    """Neighbour count of the accepted detection (0 when none)."""
    klt_points_px: np.ndarray
    """(N, 2) float32 surviving / newly selected KLT features in this frame."""
    klt_xy_px: tuple[float, float] | None
    """The raw measurement (KLT estimate or re-detected centre), pixels; None when lost."""
    klt_xy_m: np.ndarray | None
    """The same in floor metres (2,)."""
    kf_xy_m: np.ndarray
    kf_cov_xy: np.ndarray
    kf_velocity_xy_m_s: np.ndarray
    pose_estimate: Pose2D
    pose_cov: np.ndarray
    """(3, 3) covariance of (x, y, theta) of the unicycle EKF."""


class RobotTracker:
    """Stateful tracker; build one per run and call :meth:`step` for every frame in order."""

    def __init__(self, params: TrackerParams, calibration: Calibration, robot: RobotParams,
                 detector: RobotDetector, initial_pose: Pose2D | None = None, *,
                 keep_history: bool = True, initial_heading_rad: float | None = None) -> None:
        """``initial_heading_rad``: the heading the robot is placed at when its position is not
        known in advance (the task's start heading; the marker is rotation-symmetric, so the camera
        cannot see it): the filters start there at the first fix with
        ``kalman_initial_heading_sigma_rad`` instead of 0 +- pi."""
        self.params = params
        self.calibration = calibration
        self.robot = robot
        self.detector = detector
        self.keep_history = keep_history
        """Append every frame's filter states to ``history_cv`` / ``history_ekf`` (for RTS smoothing;
        fixed at construction: without it the filters keep no copies of their predictions)."""
        self._cv: CvKalman | None = None
        self._ekf: UnicycleEkf | None = None
        self._heading_known = initial_pose is not None
        self._initial_heading = initial_heading_rad
        if initial_pose is not None:
            self._start_filters(np.array(initial_pose.xy_m), initial_pose.theta_rad,
                                params.kalman_initial_heading_sigma_rad)
        self._prev_crop: PrevCrop | None = None
        """The previous frame's crop the next KLT step reads (None: no points to track)."""
        self._points = np.zeros((0, 2), dtype=np.float32)
        self._center_px: tuple[float, float] | None = None
        self._center_m: np.ndarray | None = None
        """``_center_px`` in floor metres (the measurement it was)."""
        self._last_stamp_ns: int | None = None
        self._last_detection_ns: int | None = None
        self._last_measured_ns: int | None = None
        self._prev_stamp_ns: int | None = None
        self.history_cv: list[FilterStep] = []
        self.history_ekf: list[FilterStep] = []

    # -- filters ------------------------------------------------------------------------------
    def _start_filters(self, xy_m: np.ndarray, theta_rad: float, heading_sigma: float) -> None:
        self._cv = CvKalman(self.params, xy_m, keep_priors=self.keep_history)
        self._ekf = UnicycleEkf(self.params, self.robot, Pose2D(float(xy_m[0]), float(xy_m[1]), theta_rad),
                                heading_sigma, keep_priors=self.keep_history)

    def _gate_ok(self, z_m: np.ndarray) -> bool:
        f = self._published()
        if f is None:
            return True
        return f.mahalanobis2(z_m) <= self.params.kalman_gate_sigma**2

    def _published(self) -> CvKalman | UnicycleEkf | None:
        return self._ekf if self.params.kalman_model == "unicycle" else self._cv

    def _predicted_px(self, shape: tuple[int, ...]) -> tuple[float, float] | None:
        """The published filter's position in raw pixels, None when far outside the frame."""
        pub = self._published()
        if pub is None:
            return None
        uv = self.calibration.pixel_from_floor(pub.xy_m)[0]
        h, w = shape[:2]
        return (float(uv[0]), float(uv[1])) if -w < uv[0] < 2 * w and -h < uv[1] < 2 * h else None

    def _marker_diameter_px(self, uv: tuple[float, float]) -> float:
        return MARKER_DISC_DIAMETER_M / self.calibration.metres_per_pixel_at(uv)

    # -- the step -------------------------------------------------------------------------------
    def step(self, gray: GrayImage, stamp_ns: int,
             wheel_rates_rad_s: tuple[float, float] | None) -> TrackStep:
        """Track the robot in one gray (H, W) uint8 frame captured at ``stamp_ns``."""
        if gray.ndim != 2 or gray.dtype != np.uint8:
            raise ValueError(f"step expects a (H, W) uint8 gray frame, got {gray.shape} {gray.dtype}")
        p = self.params
        dt = 0.0 if self._last_stamp_ns is None else max(0.0, (int(stamp_ns) - self._last_stamp_ns) * 1e-9)
        self._prev_stamp_ns = self._last_stamp_ns
        self._last_stamp_ns = int(stamp_ns)
        # KLT from the previous frame
        klt_px: tuple[float, float] | None = None
        klt_m: np.ndarray | None = None  # klt_px in floor metres, and metres per pixel there
        klt_mpp = math.nan
        klt_velocity_m_s: np.ndarray | None = None
        klt_points = np.zeros((0, 2), dtype=np.float32)
        if self._prev_crop is not None and self._center_px is not None and len(self._points):
            tr = track_points_from_crop(self._prev_crop, gray, self._points, self._center_px, p)
            if len(tr.points_px) >= p.klt_min_points and tr.center_px is not None:
                klt_px, klt_points = tr.center_px, tr.points_px
                klt_m, klt_mpp = self.calibration.floor_and_scale_at(klt_px)
                if dt > 0.0 and self._center_m is not None:
                    klt_velocity_m_s = (klt_m - self._center_m) / dt
        displacement = p.kalman_klt_input == "displacement" and klt_velocity_m_s is not None
        if self._cv is not None and self._ekf is not None:
            if displacement and klt_px is not None and klt_velocity_m_s is not None:
                sigma_m = p.kalman_klt_displacement_noise_px * klt_mpp
                self._cv.predict_displacement(dt, klt_velocity_m_s * dt, sigma_m)
            else:
                self._cv.predict(dt)
            self._ekf.predict(dt, wheel_rates_rad_s)
        since_detection_s = (math.inf if self._last_detection_ns is None
                             else (int(stamp_ns) - self._last_detection_ns) * 1e-9)
        # lost for: from the last frame with a measurement to the previous frame (0: it had one)
        lost_s = (0.0 if self._last_measured_ns is None or self._prev_stamp_ns is None
                  else (self._prev_stamp_ns - self._last_measured_ns) * 1e-9)
        crop_while_lost = lost_s <= p.vj_full_frame_after_lost_s + _STAMP_TOL_S

        # Viola-Jones when KLT is short of points, periodically, and while lost
        detection: Detection | None = None
        z_m: np.ndarray | None = None  # the measurement in floor metres (of meas_px below)
        if klt_px is None or since_detection_s >= p.redetect_interval_s - _STAMP_TOL_S:
            near = klt_px or (self._predicted_px(gray.shape) if crop_while_lost else None)
            if near is None and crop_while_lost:
                near = self._center_px
            ref = near or (gray.shape[1] / 2.0, gray.shape[0] / 2.0)
            for det in self.detector.detect(gray, self._marker_diameter_px(ref), center_px=near):
                z_det = self.calibration.floor_from_pixel(det.center_px)[0]
                if self._gate_ok(z_det):
                    detection, z_m = det, z_det
                    break

        meas_px: tuple[float, float] | None = None
        status = "lost"
        if detection is not None:
            meas_px, status = detection.center_px, "redetected"
            klt_points = select_features(gray, detection.bbox_px, p)
            self._last_detection_ns = int(stamp_ns)
        elif klt_m is not None and self._gate_ok(klt_m):
            meas_px, status, z_m = klt_px, "ok", klt_m
        if meas_px is not None:
            assert z_m is not None
            if self._cv is None or self._ekf is None:
                if self._initial_heading is not None:
                    self._start_filters(z_m, self._initial_heading, p.kalman_initial_heading_sigma_rad)
                else:
                    self._start_filters(z_m, 0.0, math.pi)
            else:
                # KLT is precise frame to frame (-> velocity of the 'cv' filter), a detection is
                # an absolute position with its own error (see kalman.py)
                if klt_velocity_m_s is not None and not displacement:
                    mpp = klt_mpp if detection is None else self.calibration.metres_per_pixel_at(meas_px)
                    self._cv.update_velocity(klt_velocity_m_s, p.kalman_klt_displacement_noise_px * mpp / dt)
                if detection is not None:
                    self._cv.update(z_m, p.kalman_detection_noise_m)
                    self._ekf.update(z_m, p.kalman_detection_noise_m)
                else:
                    self._ekf.update(z_m)
            self._points = klt_points
            self._center_px, self._center_m = meas_px, z_m
            self._last_measured_ns = int(stamp_ns)
        else:
            self._points = np.zeros((0, 2), dtype=np.float32)
            klt_points = self._points
        self._prev_crop = (crop_for_next(gray, self._center_px, p)
                           if self._center_px is not None and len(self._points) else None)
        return self._output(status, detection, klt_points, meas_px, z_m)

    def _output(self, status: str, detection: Detection | None, points: np.ndarray,
                meas_px: tuple[float, float] | None, z_m: np.ndarray | None) -> TrackStep:
        if self._cv is None or self._ekf is None:
            nan3 = np.full((3, 3), math.inf)
            return TrackStep(status, None, 0.0, points, meas_px, z_m, _NAN2.copy(), np.full((2, 2), math.inf),
                             _NAN2.copy(), Pose2D(math.nan, math.nan, math.nan), nan3)
        if self.keep_history:
            self.history_cv.append(self._cv.record())
            self.history_ekf.append(self._ekf.record())
        if self.params.kalman_model == "unicycle":
            xy, cov, vel = self._ekf.xy_m, self._ekf.cov[:2, :2].copy(), self._ekf.velocity_m_s
        else:
            xy, cov, vel = self._cv.xy_m, self._cv.cov_xy, self._cv.velocity_m_s
        return TrackStep(
            status=status,
            detection_bbox_px=None if detection is None else detection.bbox_px,
            detection_score=0.0 if detection is None else detection.score,
            klt_points_px=points.astype(np.float32),
            klt_xy_px=meas_px,
            klt_xy_m=z_m,
            kf_xy_m=xy, kf_cov_xy=cov, kf_velocity_xy_m_s=vel,
            pose_estimate=self._ekf.pose, pose_cov=self._ekf.cov,
        )
