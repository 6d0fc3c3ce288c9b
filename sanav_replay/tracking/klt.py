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
from sanav_replay.vision.jpeg import GrayImage, pixels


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
    x0 = min(max(int(round(center_px[0] - side / 2)), 0), w - side)
    y0 = min(max(int(round(center_px[1] - side / 2)), 0), h - side)
    return x0, y0, side, side


def _median_rows(values: np.ndarray) -> tuple[float, float]:
    """``np.median(values, axis=0)`` of (N >= 1, 2) finite float64, bit for bit, at a fraction
    of its overhead: the middle of the sorted column, or the mean of the two middle values.
    ``np.mean`` sums from 0.0, ((0.0 + a) + b) / 2, which turns a -0.0 into 0.0."""
    s = np.sort(values, axis=0)
    n = len(s)
    if n % 2:
        mid = s[n // 2]
        return 0.0 + float(mid[0]), 0.0 + float(mid[1])
    lo, hi = s[n // 2 - 1], s[n // 2]
    return (0.0 + float(lo[0]) + float(hi[0])) / 2.0, (0.0 + float(lo[1]) + float(hi[1])) / 2.0


def select_features(gray: GrayImage, bbox_px: tuple[int, int, int, int], params: TrackerParams,
                    radius_fraction: float = 0.95) -> np.ndarray:
    """Shi-Tomasi corners (N, 2) float32 in the disc inscribed in ``bbox_px`` (x, y, w, h)."""
    x, y, w, h = bbox_px
    cx, cy = x + w / 2.0, y + h / 2.0
    radius = max(1, int(round(radius_fraction * min(w, h) / 2.0)))
    centre = (int(round(cx)), int(round(cy)))
    x0, y0, x1, y1 = _feature_crop(centre, radius, gray.shape)
    # the disc drawn on the crop alone: OpenCV's filled circle at an integer centre is the same
    # pixels shifted (tests/tracking/test_klt.py checks both that and the features)
    mask = np.zeros((y1 - y0, x1 - x0), dtype=np.uint8)
    cv2.circle(mask, (centre[0] - x0, centre[1] - y0), radius, 255, thickness=-1)
    pts = cv2.goodFeaturesToTrack(
        pixels(gray, x0, y0, x1, y1), maxCorners=params.klt_max_corners, qualityLevel=params.klt_quality_level,
        minDistance=params.klt_min_distance_px, mask=mask, blockSize=_GFTT_BLOCK_PX,
    )
    if pts is None:
        return np.zeros((0, 2), dtype=np.float32)
    return (pts.reshape(-1, 2) + np.array([x0, y0], dtype=np.float32)).astype(np.float32)


_GFTT_BLOCK_PX = 5
_GFTT_MARGIN_PX = 8
"""Rows/columns of image kept around the feature mask: more than the reach of the Sobel
aperture (1), the 5x5 covariance box (2) and the 3x3 non-maximum dilation (1), so every
masked pixel sees the same neighbourhood as on the full frame."""
_GFTT_COL_ALIGN = 64
"""Crop widths are multiples of this: OpenCV's SIMD loops then cover every crop column, as
they cover every column of a frame whose width is such a multiple (a pixel computed in a
scalar tail may round differently from the same pixel computed in a vector lane)."""


def _feature_crop(centre: tuple[int, int], radius: int, shape: tuple[int, ...]) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) of the part of the frame ``goodFeaturesToTrack`` needs for a disc mask.

    Shi-Tomasi on this crop returns the same corners, in the same order, as on the whole frame:
    the corner response of a masked pixel depends only on pixels within 4 of it, the quality
    threshold is relative to the maximum response inside the mask, ties are ordered row-major
    in both, and the minimum-distance test compares exact integer distances. The whole frame is
    used when the frame's own width is not a multiple of ``_GFTT_COL_ALIGN``.
    """
    h, w = shape[:2]
    reach = radius + _GFTT_MARGIN_PX
    if w % _GFTT_COL_ALIGN:
        return 0, 0, w, h
    y0, y1 = max(centre[1] - reach, 0), min(centre[1] + reach + 1, h)
    if y1 - y0 <= 2 * _GFTT_MARGIN_PX or not -reach < centre[0] < w + reach:
        return 0, 0, w, h  # the disc (almost) misses the frame
    side = min(-(-(2 * reach + 1) // _GFTT_COL_ALIGN) * _GFTT_COL_ALIGN, w)
    x0 = min(max(centre[0] - reach, 0), w - side)
    return x0, y0, x0 + side, y1


_LK_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)
"""Each LK pass stops after 20 iterations or a step under 0.03 px."""


@dataclass(frozen=True, eq=False)
class PrevCrop:
    """The square of the previous frame the next KLT step reads: its top-left corner (px) and
    its pixels (side x side uint8). A tracker keeps this instead of the whole frame."""

    x0: int
    y0: int
    pixels: np.ndarray


def crop_for_next(gray: GrayImage, center_px: tuple[float, float], params: TrackerParams, *,
                  copy: bool = True) -> PrevCrop:
    """The crop around ``center_px`` that :func:`track_points_from_crop` reads from this frame
    when it is the previous one (``copy``: own the pixels, the caller may reuse ``gray``)."""
    x0, y0, side, _ = _crop_rect(center_px, params.klt_crop_px, gray.shape)
    crop = pixels(gray, x0, y0, x0 + side, y0 + side)
    return PrevCrop(x0, y0, crop.copy() if copy else crop)


def lk_pass(prev: np.ndarray, nxt: np.ndarray, points_px: np.ndarray,
            params: TrackerParams) -> tuple[np.ndarray, np.ndarray]:
    """One pyramidal LK pass of ``points_px`` (N, 1, 2) float32 from ``prev`` to ``nxt`` (crops of
    the same size): the new positions (N, 1, 2) and OpenCV's status (N, 1), 1 where tracked."""
    win = (params.klt_window_px, params.klt_window_px)
    p1, status, _ = cv2.calcOpticalFlowPyrLK(prev, nxt, points_px, None, winSize=win,
                                             maxLevel=params.klt_pyramid_levels, criteria=_LK_CRITERIA)
    return np.asarray(p1), np.asarray(status)


def track_points(prev_gray: np.ndarray, gray: np.ndarray, points_px: np.ndarray,
                 prev_center_px: tuple[float, float], params: TrackerParams) -> KltTrack:
    """Forward-backward LK of ``points_px`` (N, 2) from ``prev_gray`` to ``gray`` on a crop."""
    return track_points_from_crop(crop_for_next(prev_gray, prev_center_px, params, copy=False), gray, points_px,
                                  prev_center_px, params)


def track_points_from_crop(prev: PrevCrop, gray: GrayImage, points_px: np.ndarray,
                           prev_center_px: tuple[float, float], params: TrackerParams) -> KltTrack:
    """:func:`track_points` from the previous frame's crop around ``prev_center_px``
    (:func:`crop_for_next` of that frame)."""
    empty = np.zeros((0, 2), dtype=np.float32)
    if len(points_px) == 0:
        return KltTrack(empty, empty, np.zeros(0, np.float32), None)
    x0, y0, a = prev.x0, prev.y0, prev.pixels
    side = a.shape[0]
    b = pixels(gray, x0, y0, x0 + side, y0 + side)
    offset = np.array([x0, y0], dtype=np.float32)
    p0 = (np.asarray(points_px, dtype=np.float32) - offset).reshape(-1, 1, 2)
    p1, st1 = lk_pass(a, b, p0, params)
    p0r, st0 = lk_pass(b, a, p1, params)
    fb = np.abs(p0 - p0r).reshape(-1, 2).max(axis=1)
    q = p1.reshape(-1, 2)
    inside = np.all((q >= 0) & (q <= side - 1), axis=1)
    good = (st1.reshape(-1) == 1) & (st0.reshape(-1) == 1) & (fb < params.klt_fb_max_error_px) & inside
    if not good.any():
        return KltTrack(empty, empty, np.zeros(0, np.float32), None)
    prev_kept = p0.reshape(-1, 2)[good] + offset  # float32, fresh arrays
    new_kept = q[good] + offset
    dx, dy = _median_rows((new_kept - prev_kept).astype(np.float64))
    centre = (float(prev_center_px[0] + dx), float(prev_center_px[1] + dy))
    return KltTrack(prev_kept, new_kept, fb[good].astype(np.float32), centre)
