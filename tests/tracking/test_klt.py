"""KLT on rendered frames: features on the marker, forward-backward check, median displacement."""

from __future__ import annotations

import numpy as np

from sanav_replay.config import TrackerParams
from sanav_replay.sim.camera import OverheadCamera
from sanav_replay.tracking.klt import select_features, track_points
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
