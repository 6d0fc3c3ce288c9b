"""KLT on rendered frames: features on the marker, forward-backward check, median displacement."""

from __future__ import annotations

import cv2
import numpy as np

from sanav_replay.config import TrackerParams
from sanav_replay.sim.camera import OverheadCamera
from sanav_replay.tracking.klt import _median_rows, select_features, track_points
from sanav_replay.world import Pose2D, load_scenario


def _frames(dx_m: float, dtheta: float) -> tuple[OverheadCamera, np.ndarray, np.ndarray, Pose2D, Pose2D]:
    cam = OverheadCamera(load_scenario("case1"), seed=2)
    a, b = Pose2D(1.0, 1.2, 0.3), Pose2D(1.0 + dx_m, 1.2 + dx_m / 2, 0.3 + dtheta)
    return cam, cam.render(a, 0.0)[:, :, 0], cam.render(b, 1 / 30)[:, :, 0], a, b


def test_median_displacement_follows_the_robot_even_when_it_turns() -> None:
    params = TrackerParams()
    cam, g0, g1, a, b = _frames(0.006, 0.05)
    pts = select_features(g0, cam.robot_box_px(a), params)
    assert len(pts) >= params.klt_min_points
    c0 = tuple(cam.project(a.xy_m)[0])
    tr = track_points(g0, g1, pts, c0, params)
    assert len(tr.points_px) >= params.klt_min_points
    assert np.all(tr.fb_error_px < params.klt_fb_max_error_px)
    truth = cam.project(b.xy_m)[0]
    assert np.hypot(tr.center_px[0] - truth[0], tr.center_px[1] - truth[1]) < 0.3


def test_points_on_an_occluded_robot_fail_the_round_trip() -> None:
    params = TrackerParams()
    cam, g0, g1, a, _ = _frames(0.006, 0.0)
    x, y, w, h = cam.robot_box_px(a)
    g1 = g1.copy()
    rng = np.random.default_rng(0)
    g1[y - 12:y + h + 12, x - 12:x + w + 12] = np.clip(70 + rng.normal(0, 3, (h + 24, w + 24)), 0, 255)
    pts = select_features(g0, (x, y, w, h), params)
    tr = track_points(g0, g1, pts, tuple(cam.project(a.xy_m)[0]), params)
    assert len(tr.points_px) < params.klt_min_points


def test_no_points_no_centre() -> None:
    g = np.zeros((100, 100), np.uint8)
    tr = track_points(g, g, np.zeros((0, 2), np.float32), (50.0, 50.0), TrackerParams())
    assert tr.center_px is None and tr.points_px.shape == (0, 2)


def _features_on_full_frame(gray: np.ndarray, bbox_px: tuple[int, int, int, int], params: TrackerParams) -> np.ndarray:
    """The plain formulation select_features must equal: Shi-Tomasi on the whole frame."""
    x, y, w, h = bbox_px
    mask = np.zeros(gray.shape[:2], dtype=np.uint8)
    radius = max(1, int(round(0.95 * min(w, h) / 2.0)))
    cv2.circle(mask, (int(round(x + w / 2.0)), int(round(y + h / 2.0))), radius, 255, thickness=-1)
    pts = cv2.goodFeaturesToTrack(gray, maxCorners=params.klt_max_corners, qualityLevel=params.klt_quality_level,
                                  minDistance=params.klt_min_distance_px, mask=mask, blockSize=5)
    return np.zeros((0, 2), np.float32) if pts is None else pts.reshape(-1, 2).astype(np.float32)


def test_features_on_the_crop_equal_the_full_frame_bit_for_bit() -> None:
    params = TrackerParams()
    cam, g0, _, a, _ = _frames(0.006, 0.0)
    rng = np.random.default_rng(3)
    noisy = np.clip(g0 + rng.normal(0, 12, g0.shape), 0, 255).astype(np.uint8)
    boxes = [cam.robot_box_px(a), (-20, -20, 40, 40), (620, 460, 40, 40), (0, 200, 38, 38), (300, 0, 60, 58),
             (5000, 5000, 30, 30), (1, 1, 2, 2)]
    boxes += [(int(rng.integers(-30, 640)), int(rng.integers(-30, 480)), int(s), int(s)) for s in rng.integers(6, 80, 60)]
    for gray in (g0, noisy, noisy[:, :600].copy()):
        for box in boxes:
            assert np.array_equal(select_features(gray, box, params), _features_on_full_frame(gray, box, params)), box


def test_median_rows_is_numpy_median_bit_for_bit() -> None:
    rng = np.random.default_rng(0)
    for n in list(range(1, 12)) + [40, 41]:
        for _ in range(50):
            v = np.round(rng.normal(0, 2, (n, 2)) * 8) / 8 * rng.choice([1.0, -0.0, 1e-3], size=(n, 2))
            ours = np.array(_median_rows(v))
            assert ours.tobytes() == np.median(v, axis=0).tobytes()


def test_a_filled_circle_drawn_on_a_crop_is_the_whole_frames_circle_cropped() -> None:
    """select_features draws its disc mask on the crop only: OpenCV's filled circle at an
    integer centre must be the same pixels shifted, clipped at any crop edge."""
    rng = np.random.default_rng(11)
    for _ in range(3000):
        cx, cy, r = int(rng.integers(-60, 700)), int(rng.integers(-60, 540)), int(rng.integers(1, 90))
        full = np.zeros((480, 640), np.uint8)
        cv2.circle(full, (cx, cy), r, 255, thickness=-1)
        x0, y0 = int(rng.integers(0, 640)), int(rng.integers(0, 480))
        x1, y1 = int(rng.integers(x0 + 1, 641)), int(rng.integers(y0 + 1, 481))
        crop = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.circle(crop, (cx - x0, cy - y0), r, 255, thickness=-1)
        assert np.array_equal(crop, full[y0:y1, x0:x1]), (cx, cy, r, x0, y0, x1, y1)
