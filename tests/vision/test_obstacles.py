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
def test_clusters_closer_than_25_px_group_obstacles_but_keep_their_shapes(dx: int, dy: int, merged: bool) -> None:
    det = detect_obstacles(_two_boxes(dx, dy), PARAMS)
    # each box is its own rectangle: nothing covers the floor between them
    assert [o.bbox_px for o in det.obstacles] == [(40, 40, 40, 40), (79 + dx, 79 + dy, 40, 40)]
    assert [o.area_px for o in det.obstacles] == [1600, 1600]
    assert [o.cluster for o in det.obstacles] == ([1, 1] if merged else [1, 2])
    assert det.clusters() == ({1: (1, 2)} if merged else {1: (1,), 2: (2,)})


def test_cluster_distance_is_a_parameter() -> None:
    det = detect_obstacles(_two_boxes(30, 0), replace(PARAMS, cluster_distance_px=31.0))
    assert len(det.obstacles) == 2 and {o.cluster for o in det.obstacles} == {1}


def _covered_floor(det_rects: list[tuple[tuple[float, float], tuple[float, float], float]], mask: np.ndarray) -> int:
    """Background pixels of ``mask`` inside any of the rectangles (grown by half a pixel)."""
    cover = np.zeros(mask.shape, np.uint8)
    for (cx, cy), (w, h), ang in det_rects:
        pts = cv2.boxPoints(((cx, cy), (w + 1.0, h + 1.0), ang))
        cv2.fillConvexPoly(cover, np.round(pts).astype(np.int32), 1)
    return int(np.count_nonzero(cover.astype(bool) & (mask == 0)))


@pytest.mark.parametrize("angle", [0.0, 17.0, 45.0, 71.0])
def test_touching_boxes_are_cut_into_their_own_rectangles(angle: float) -> None:
    """An L of two touching boxes is one component; its pieces are rectangles that cover no open floor."""
    img = np.full((300, 300), 60, np.uint8)
    bar = cv2.boxPoints(((150, 150), (120, 30), angle))
    c, s = np.cos(np.radians(angle)), np.sin(np.radians(angle))
    stem_centre = (150 + 45 * c - 45 * s, 150 + 45 * s + 45 * c)  # a 30 x 60 stem on the bar's end
    stem = cv2.boxPoints((stem_centre, (30, 60), angle))
    cv2.fillConvexPoly(img, np.round(bar).astype(np.int32), 240)
    cv2.fillConvexPoly(img, np.round(stem).astype(np.int32), 240)
    det = detect_obstacles(img, PARAMS)
    assert len(det.obstacles) == 2 and len(det.clusters()) == 1
    # two rectangles (the bar and the stem, or the L cut the other way: the same floor), every pixel in one
    assert sum(o.area_px for o in det.obstacles) == int(np.count_nonzero(det.labels))
    assert np.count_nonzero(det.labels) >= 0.99 * np.count_nonzero(img > PARAMS.threshold)  # the opening's corners
    assert set(np.unique(det.labels)) == {0, 1, 2}
    mask = (img > PARAMS.threshold).astype(np.uint8)
    # the whole component's rectangle would cover ~1/3 of its area of floor; the pieces almost none
    whole = cv2.minAreaRect(np.column_stack(np.nonzero(mask)[::-1]).astype(np.float32))
    assert _covered_floor([whole], mask) > 1500
    assert _covered_floor([o.rotated_px for o in det.obstacles], mask) < 0.10 * int(mask.sum())


def test_a_single_rotated_box_is_never_cut() -> None:
    for angle in range(0, 90, 7):
        for size in ((16, 16), (40, 18), (90, 60)):
            img = np.full((200, 200), 60, np.uint8)
            cv2.fillConvexPoly(img, np.round(cv2.boxPoints(((100, 100), size, angle))).astype(np.int32), 240)
            assert len(detect_obstacles(img, PARAMS).obstacles) == 1, (angle, size)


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
