"""The simulated overhead camera: geometry, appearance under drift and noise, determinism."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from sanav_replay.calibration import find_board_corners
from sanav_replay.sim.camera import MARKER_DISC_RADIUS_M, ROBOT_BODY_SIZE_M, OverheadCamera
from sanav_replay.world import Obstacle, Pose2D, builtin_scenario_names, load_scenario


@pytest.fixture(scope="module")
def case2_camera() -> OverheadCamera:
    return OverheadCamera(load_scenario("case2"), seed=5)


def _raw_polygon_mask(cam: OverheadCamera, corners_m: np.ndarray, erode_px: int) -> np.ndarray:
    """Raw-pixel mask of a floor polygon (edges densified so distortion curves them)."""
    dense = np.concatenate([np.linspace(a, b, 40, endpoint=False) for a, b in zip(corners_m, np.roll(corners_m, -1, 0), strict=True)])
    mask = np.zeros((cam.height_px, cam.width_px), np.uint8)
    cv2.fillPoly(mask, [np.round(cam.project(dense)).astype(np.int32)], 255)
    if erode_px > 0:
        mask = cv2.erode(mask, np.ones((2 * erode_px + 1, 2 * erode_px + 1), np.uint8))
    elif erode_px < 0:
        mask = cv2.dilate(mask, np.ones((-2 * erode_px + 1, -2 * erode_px + 1), np.uint8))
    return mask > 0


def _body_corners(pose: Pose2D) -> np.ndarray:
    return Obstacle(0, pose.xy_m, (ROBOT_BODY_SIZE_M, ROBOT_BODY_SIZE_M), pose.theta_rad).corners_m()


def test_frame_format_and_determinism(case2_camera: OverheadCamera) -> None:
    pose = Pose2D(0.4, 0.5, 0.3)
    a = case2_camera.render(pose, 1.25)
    assert a.shape == (480, 640, 3) and a.dtype == np.uint8
    # frame k is a pure function of (seed, pose, t): call order does not matter
    case2_camera.render(pose, 7.0)
    again = OverheadCamera(load_scenario("case2"), seed=5).render(pose, 1.25)
    assert np.array_equal(a, case2_camera.render(pose, 1.25))
    assert np.array_equal(a, again)
    assert not np.array_equal(a, case2_camera.render(pose, 1.25 + 1 / 30))
    assert not np.array_equal(a, OverheadCamera(load_scenario("case2"), seed=6).render(pose, 1.25))


def test_projection_is_the_true_calibration(case2_camera: OverheadCamera) -> None:
    cal = case2_camera.true_calibration()
    xy = np.array([[0.0, 0.0], [3.6, 2.4], [1.8, 1.2], [0.3, 2.1]])
    assert np.array_equal(case2_camera.project(xy), cal.pixel_from_floor(xy))
    assert cal.floor_from_pixel(case2_camera.project(xy)) == pytest.approx(xy, abs=1e-9)
    # the optical axis hits the floor centre; ~160 px per metre; floor +y is image up
    assert case2_camera.project([1.8, 1.2])[0] == pytest.approx((319.5, 239.5))
    assert 1.0 / cal.metres_per_pixel_at((319.5, 239.5)) == pytest.approx(584.0 / 3.65)
    up = case2_camera.project([[1.8, 1.2], [1.8, 1.3]])
    assert up[1, 1] < up[0, 1]
    # the whole map is in view
    corners = case2_camera.project([[0, 0], [3.6, 0], [3.6, 2.4], [0, 2.4]])
    assert np.all(corners >= 0) and np.all(corners[:, 0] < 640) and np.all(corners[:, 1] < 480)


def test_lens_distortion_is_barrel(case2_camera: OverheadCamera) -> None:
    cal = case2_camera.true_calibration()
    raw = case2_camera.project([0.0, 0.0])[0]
    ideal = cal.undistorted_from_floor([0.0, 0.0])[0]
    centre = np.array([319.5, 239.5])
    assert np.linalg.norm(raw - centre) < np.linalg.norm(ideal - centre) - 5.0


@pytest.mark.parametrize("name", builtin_scenario_names())
def test_obstacles_stay_bright_and_the_robot_dark_under_drift(name: str) -> None:
    scenario = load_scenario(name)
    cam = OverheadCamera(scenario, seed=11)
    interiors = [_raw_polygon_mask(cam, ob.corners_m(), 3) for ob in scenario.obstacles]
    obstacle_any = np.any([_raw_polygon_mask(cam, ob.corners_m(), -3) for ob in scenario.obstacles], axis=0)
    pose = Pose2D(scenario.start.x_m, scenario.start.y_m, 0.5)
    body = _raw_polygon_mask(cam, _body_corners(pose), -2)
    lowest_obstacle, highest_other = 255, 0
    for t in np.linspace(0.0, 60.0, 13):
        frame = cam.render(pose, float(t))
        gray = frame[:, :, 1]
        assert np.array_equal(frame[:, :, 0], gray) and np.array_equal(frame[:, :, 2], gray)
        lowest_obstacle = min(lowest_obstacle, min(int(gray[m].min()) for m in interiors))
        highest_other = max(highest_other, int(gray[~obstacle_any].max()))
        assert int(gray[body].max()) <= 185
    assert lowest_obstacle > 200
    assert highest_other < 200


def test_robot_box_and_marker(case2_camera: OverheadCamera) -> None:
    pose = Pose2D(1.0, 1.0, 1.0)
    x, y, w, h = case2_camera.robot_box_px(pose)
    expected = 2 * MARKER_DISC_RADIUS_M * 584.0 / 3.65
    assert w == pytest.approx(expected, abs=2) and h == pytest.approx(expected, abs=2)
    gray = case2_camera.render(pose, 0.0)[:, :, 0].astype(int)
    empty = case2_camera.render(None, 0.0)[:, :, 0].astype(int)
    cx, cy = case2_camera.project(pose.xy_m)[0]
    r_px = 0.10 * 584.0 / 3.65  # between the ring (0.085 m) and the disc edge (0.12 m)
    assert gray[int(cy), int(cx + r_px)] > 140  # light disc
    assert gray[int(round(cy)), int(round(cx))] < 60  # dark centre dot
    ring = 0.0725 * 584.0 / 3.65
    assert gray[int(round(cy - ring)), int(round(cx))] < 60  # dark ring
    # outside the body square's circumcircle nothing changed
    diff = np.abs(gray - empty) > 0
    yy, xx = np.nonzero(diff)
    reach = math.hypot(ROBOT_BODY_SIZE_M, ROBOT_BODY_SIZE_M) / 2 * 584.0 / 3.65 + 2
    assert np.hypot(xx - cx, yy - cy).max() < reach


def test_frame_times_are_uneven_and_seeded(case2_camera: OverheadCamera) -> None:
    t = case2_camera.frame_times_s(3000)
    dt = np.diff(t)
    assert t[0] == 0.0 and np.all(dt > 0)
    assert dt.mean() == pytest.approx(1 / 30, rel=0.02)
    assert dt.std() / dt.mean() == pytest.approx(0.15, rel=0.1)
    assert np.array_equal(t, OverheadCamera(load_scenario("case2"), seed=5).frame_times_s(3000))
    assert np.array_equal(case2_camera.frame_times_s(10), t[:10])


def test_checkerboard_views_are_found_at_the_true_corners(case2_camera: OverheadCamera) -> None:
    for index in (0, 3, 7):
        img = case2_camera.render_checkerboard((9, 6), 0.025, index)
        assert img.shape == (480, 640, 3)
        corners = find_board_corners(img, (9, 6))
        assert corners is not None
        truth = case2_camera.board_corners_px((9, 6), 0.025, index)
        assert np.abs(corners - truth).max() < 0.3
