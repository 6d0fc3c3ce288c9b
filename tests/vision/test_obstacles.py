"""Obstacle detection: the chapter's pipeline on rendered frames and on synthetic images."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from sanav_replay.config import DetectionParams
from sanav_replay.errors import BadInputError, ImageSizeError
from sanav_replay.sim.camera import OverheadCamera
from sanav_replay.vision.obstacles import cluster_components, detect_obstacles, obstacle_error
from sanav_replay.world import Pose2D, builtin_scenario_names, load_scenario

PARAMS = DetectionParams()


def _robot_poses(name: str) -> list[Pose2D]:
    scenario = load_scenario(name)
    start, goal = scenario.start, scenario.goal_xy_m
    # the start, the goal, and right next to an obstacle (robot edge 3 cm from it)
    ob = scenario.obstacles[0]
    beside = Pose2D(ob.bounds_m()[0] - 0.15 - 0.03, ob.center_xy_m[1], 0.7)
    return [start, Pose2D(goal[0], goal[1], 2.0), beside]


@pytest.mark.parametrize("name", builtin_scenario_names())
def test_every_obstacle_is_detected_within_ten_percent(name: str) -> None:
    scenario = load_scenario(name)
    for seed in (0, 1, 2):
        cam = OverheadCamera(scenario, seed=seed)
        calib = cam.true_calibration()
        for k, pose in enumerate(_robot_poses(name)):
            t = 4.0 + 9.7 * k + 3.1 * seed  # different drift and shadow positions
            det = detect_obstacles(cam.render(pose, t), PARAMS, calib)
            assert len(det.obstacles) == len(scenario.obstacles), f"seed {seed} t {t}: phantom or missed obstacle"
            matched = set()
            for found in det.obstacles:
                assert found.floor is not None
                truth = min(scenario.obstacles, key=lambda o: np.hypot(
                    o.center_xy_m[0] - found.floor.center_xy_m[0], o.center_xy_m[1] - found.floor.center_xy_m[1]))
                matched.add(truth.id)
                err = obstacle_error(found.floor, truth)
                assert err.correct(PARAMS.success_tolerance), (seed, t, truth, found.floor, err)
                assert err.position_rel < 0.05 and err.size_rel < 0.05
                assert err.angle_deg < 2.0
            assert matched == {o.id for o in scenario.obstacles}
            # the robot is never part of any obstacle
            x, y, w, h = cam.robot_box_px(pose)
            assert not det.labels[y : y + h, x : x + w].any()


def test_ids_are_ordered_by_top_left_and_intermediates_are_returned() -> None:
    cam = OverheadCamera(load_scenario("case2"), seed=0)
    det = detect_obstacles(cam.render(Pose2D(0.4, 0.5), 0.0), PARAMS)
    keys = [(o.bbox_px[1], o.bbox_px[0]) for o in det.obstacles]
    assert keys == sorted(keys) and [o.id for o in det.obstacles] == [1, 2, 3, 4]
    assert all(o.floor is None for o in det.obstacles)
    assert det.gray.shape == det.threshold.shape == det.eroded.shape == det.labels.shape == (480, 640)
    assert det.gray.dtype == det.threshold.dtype == det.eroded.dtype == np.uint8
    assert det.labels.dtype == np.int32
    assert set(np.unique(det.threshold)) <= {0, 255}
    assert np.all(det.threshold[det.eroded > 0] == 255)  # erosion only removes
    assert np.count_nonzero(det.eroded) < np.count_nonzero(det.threshold)
    for o in det.obstacles:
        assert np.count_nonzero(det.labels == o.id) == o.area_px
        x, y, w, h = o.bbox_px
        ys, xs = np.nonzero(det.labels == o.id)
        assert (xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1) == (x, y, w, h)


def test_rotated_obstacle_is_a_rotated_rectangle() -> None:
    scenario = load_scenario("case2")
    cam = OverheadCamera(scenario, seed=0)
    det = detect_obstacles(cam.render(None, 0.0), PARAMS, cam.true_calibration())
    rotated = next(o for o in det.obstacles if o.floor is not None and abs(o.floor.angle_rad) > 0.2)
    assert np.degrees(rotated.floor.angle_rad) == pytest.approx(30.0, abs=1.0)
    assert rotated.floor.size_xy_m == pytest.approx((0.3, 0.3), rel=0.05)


def _two_boxes(dx: int, dy: int) -> np.ndarray:
    """Two 40x40 white boxes; the nearest pixel centres are (dx, dy) apart."""
    img = np.full((200, 240), 60, np.uint8)
    img[40:80, 40:80] = 240
    img[79 + dy : 119 + dy, 79 + dx : 119 + dx] = 240
    return img


@pytest.mark.parametrize(("dx", "dy", "merged"), [
    (20, 0, True), (24, 0, True), (25, 0, False), (30, 0, False),
    (17, 17, True),    # 24.04 px apart: Euclidean, closer than 25
    (18, 18, False),   # 25.46 px: within 25 on each axis, but not Euclidean
])
def test_clusters_merge_closer_than_25_px(dx: int, dy: int, merged: bool) -> None:
    det = detect_obstacles(_two_boxes(dx, dy), PARAMS)
    assert len(det.obstacles) == (1 if merged else 2)
    if merged:
        assert det.obstacles[0].area_px == 2 * 40 * 40
        assert det.obstacles[0].bbox_px == (40, 40, 79 + dx, 79 + dy)


def test_cluster_distance_is_a_parameter() -> None:
    assert len(detect_obstacles(_two_boxes(30, 0), replace(PARAMS, cluster_distance_px=31.0)).obstacles) == 1


def test_specks_and_small_clusters_are_rejected() -> None:
    img = np.full((200, 200), 60, np.uint8)
    img[10, 10] = img[50, 120] = 255  # single-pixel noise: removed by the erosion
    img[100:105, 100:105] = 255  # 25 px < min_area_px 30
    img[150:157, 20:27] = 255  # 49 px: kept
    det = detect_obstacles(img, PARAMS)
    assert [o.area_px for o in det.obstacles] == [49]
    assert det.obstacles[0].bbox_px == (20, 150, 7, 7)
    assert detect_obstacles(img, replace(PARAMS, min_area_px=20)).obstacles[0].area_px == 25


def test_threshold_is_a_parameter() -> None:
    cam = OverheadCamera(load_scenario("case1"), seed=0)
    frame = cam.render(None, 0.0)
    assert detect_obstacles(frame, replace(PARAMS, threshold=250)).obstacles == ()


def test_bad_images_are_rejected() -> None:
    cam = OverheadCamera(load_scenario("case1"), seed=0)
    calib = cam.true_calibration()
    with pytest.raises(BadInputError, match="must be a uint8 array, got float32"):
        detect_obstacles(np.zeros((480, 640, 3), np.float32), PARAMS)
    with pytest.raises(BadInputError, match=r"got shape \(480, 640, 4\)"):
        detect_obstacles(np.zeros((480, 640, 4), np.uint8), PARAMS)
    with pytest.raises(ImageSizeError, match="image is 320x240 px"):
        detect_obstacles(np.zeros((240, 320, 3), np.uint8), PARAMS, calib)
    gray = cv2.cvtColor(cam.render(None, 0.0), cv2.COLOR_BGR2GRAY)
    assert len(detect_obstacles(gray, PARAMS, calib).obstacles) == 2


def _brute_force_partition(mask: np.ndarray, distance: float) -> set[frozenset[tuple[int, int]]]:
    ys, xs = np.nonzero(mask)
    pts = np.column_stack([xs, ys])
    parent = list(range(len(pts)))

    def find(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    for i, j in cKDTree(pts).query_pairs(distance - 1e-9):
        parent[find(i)] = find(j)
    groups: dict[int, set[tuple[int, int]]] = {}
    for k, (x, y) in enumerate(pts):
        groups.setdefault(find(k), set()).add((int(x), int(y)))
    return {frozenset(g) for g in groups.values()}


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 70), st.integers(0, 70), st.integers(1, 12), st.integers(1, 12)),
                min_size=1, max_size=6), st.sampled_from([6.0, 10.0, 25.0]))
def test_clustering_equals_brute_force(boxes: list[tuple[int, int, int, int]], distance: float) -> None:
    mask = np.zeros((80, 80), np.uint8)
    for x, y, w, h in boxes:
        mask[y : y + h, x : x + w] = 255
    cc, cluster, _, _ = cluster_components(mask, distance)
    ys, xs = np.nonzero(mask)
    groups: dict[int, set[tuple[int, int]]] = {}
    for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
        groups.setdefault(int(cluster[cc[y, x]]), set()).add((x, y))
    assert {frozenset(g) for g in groups.values()} == _brute_force_partition(mask, distance)
