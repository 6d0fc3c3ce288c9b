"""KLT feature tracking of the robot marker on a crop around it (pyramidal Lucas-Kanade).

Features: ``cv2.goodFeaturesToTrack`` (Shi-Tomasi) inside the disc inscribed in the
detection box — the marker is rotation-symmetric, so its pattern only translates when the
robot turns and the features' displacement is the robot's. Tracking: forward LK from the
previous to the current frame and backward from the current to the previous, both on the
same square crop of ``klt_crop_px`` around the previous position; a point survives when its
round trip ends within ``klt_fb_max_error_px`` of where it started (OpenCV's lk_track
sample). Position: the previous centre plus the median displacement of the survivors.
All coordinates are raw image pixels (x right, y down).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sanav_replay.config import TrackerParams


@dataclass(frozen=True, eq=False)
class KltTrack:
    """One frame of KLT: the survivors before and after, and the estimated centre."""

    prev_points_px: np.ndarray
    """(N, 2) float32 positions in the previous frame of the points that survived."""
    points_px: np.ndarray
    """(N, 2) float32 positions in the current frame."""
    fb_error_px: np.ndarray
    """(N,) forward-backward round-trip error of the survivors."""
    center_px: tuple[float, float] | None
    """Previous centre + median displacement; None when no point survived."""


def _crop_rect(center_px: tuple[float, float], side: int, shape: tuple[int, ...]) -> tuple[int, int, int, int]:
    h, w = shape[:2]
    side = min(side, w, h)
    x0 = int(np.clip(round(center_px[0] - side / 2), 0, w - side))
    y0 = int(np.clip(round(center_px[1] - side / 2), 0, h - side))
    return x0, y0, side, side


def select_features(gray: np.ndarray, bbox_px: tuple[int, int, int, int], params: TrackerParams,
                    radius_fraction: float = 0.95) -> np.ndarray:
    """Shi-Tomasi corners (N, 2) float32 in the disc inscribed in ``bbox_px`` (x, y, w, h)."""
    x, y, w, h = bbox_px
    cx, cy = x + w / 2.0, y + h / 2.0
    mask = np.zeros(gray.shape[:2], dtype=np.uint8)
    radius = max(1, int(round(radius_fraction * min(w, h) / 2.0)))
    cv2.circle(mask, (int(round(cx)), int(round(cy))), radius, 255, thickness=-1)
    pts = cv2.goodFeaturesToTrack(
        gray, maxCorners=params.klt_max_corners, qualityLevel=params.klt_quality_level,
        minDistance=params.klt_min_distance_px, mask=mask, blockSize=5,
    )
    if pts is None:
        return np.zeros((0, 2), dtype=np.float32)
    return pts.reshape(-1, 2).astype(np.float32)


def track_points(prev_gray: np.ndarray, gray: np.ndarray, points_px: np.ndarray,
                 prev_center_px: tuple[float, float], params: TrackerParams) -> KltTrack:
    """Forward-backward LK of ``points_px`` (N, 2) from ``prev_gray`` to ``gray`` on a crop."""
    empty = np.zeros((0, 2), dtype=np.float32)
    if len(points_px) == 0:
        return KltTrack(empty, empty, np.zeros(0, np.float32), None)
    x0, y0, side, _ = _crop_rect(prev_center_px, params.klt_crop_px, gray.shape)
    a = prev_gray[y0:y0 + side, x0:x0 + side]
    b = gray[y0:y0 + side, x0:x0 + side]
    offset = np.array([x0, y0], dtype=np.float32)
    p0 = (points_px.astype(np.float32) - offset).reshape(-1, 1, 2)
    win = (params.klt_window_px, params.klt_window_px)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(a, b, p0, None, winSize=win, maxLevel=params.klt_pyramid_levels,
                                          criteria=crit)
    p0r, st0, _ = cv2.calcOpticalFlowPyrLK(b, a, p1, None, winSize=win, maxLevel=params.klt_pyramid_levels,
                                           criteria=crit)
    p1, p0r = np.asarray(p1), np.asarray(p0r)
    fb = np.abs(p0 - p0r).reshape(-1, 2).max(axis=1)
    q = p1.reshape(-1, 2)
    inside = (q[:, 0] >= 0) & (q[:, 1] >= 0) & (q[:, 0] <= side - 1) & (q[:, 1] <= side - 1)
    good = (st1.reshape(-1) == 1) & (st0.reshape(-1) == 1) & (fb < params.klt_fb_max_error_px) & inside
    prev_kept = p0.reshape(-1, 2)[good] + offset
    new_kept = q[good] + offset
    if len(new_kept) == 0:
        return KltTrack(empty, empty, np.zeros(0, np.float32), None)
    d = np.median((new_kept - prev_kept).astype(np.float64), axis=0)
    centre = (float(prev_center_px[0] + d[0]), float(prev_center_px[1] + d[1]))
    return KltTrack(prev_kept.astype(np.float32), new_kept.astype(np.float32), fb[good].astype(np.float32), centre)
