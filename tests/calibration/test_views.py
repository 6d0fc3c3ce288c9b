"""Intrinsics on real photographs (OpenCV's sample views) and on boards rendered through a
strongly distorting lens, each against OpenCV's tutorial recipe on the same images; a planted
bad view named and dropped; --board auto; the coverage warnings."""

from __future__ import annotations

import numpy as np
import pytest

from sanav_replay.calibration import calibrate_intrinsics, detect_board, detect_board_size
from tests.calibration.boards import STRONG_BARREL, barrel_copy, recipe_rms, render_board_view

BOARD = (9, 6)


@pytest.fixture(scope="module")
def opencv_result(opencv_views: list[np.ndarray]):  # type: ignore[no-untyped-def]
    return calibrate_intrinsics(opencv_views, BOARD, 0.025)


def test_opencv_photos_are_no_worse_than_the_tutorial_recipe(opencv_views: list[np.ndarray], opencv_result) -> None:  # type: ignore[no-untyped-def]
    ours = opencv_result
    rms, K, idx = recipe_rms(opencv_views, BOARD)
    n = len(idx)
    assert len(ours.used) == n == len(opencv_views) == 10
    assert ours.rms_px <= rms  # 0.18 px against the recipe's 0.43 px
    assert ours.rms_px < 0.25
    # the same camera: focal length and centre agree with the recipe's within 1 % / 10 px
    assert ours.camera_matrix[0, 0] == pytest.approx(K[0, 0], rel=0.01)
    assert np.abs(ours.camera_matrix[:2, 2] - K[:2, 2]).max() < 10
    assert ours.dropped == () and all(v.used for v in ours.views)
    assert {v.detector for v in ours.views} == {"classic"}
    # the refinement window follows the imaged squares (22-37 px here), not a fixed 5x5
    assert len({v.half_window_px for v in ours.views}) > 1
    assert all(2 <= v.half_window_px < v.square_px / 2 for v in ours.views)


def test_rendered_strong_distortion_recovers_the_lens_and_beats_or_ties_the_recipe() -> None:
    images = [render_board_view(STRONG_BARREL, (7, 5), p)[0] for p in range(12)]
    ours = calibrate_intrinsics(images, (7, 5), 0.04)
    rms, _K, idx = recipe_rms(images, (7, 5))
    n = len(idx)
    assert len(ours.used) >= n
    assert ours.rms_px <= rms + 1e-3
    assert ours.camera_matrix[0, 0] == pytest.approx(STRONG_BARREL.K[0, 0], rel=0.005)
    assert np.abs(ours.camera_matrix[:2, 2] - STRONG_BARREL.K[:2, 2]).max() < 3.0
    assert ours.dist_coeffs[0] == pytest.approx(STRONG_BARREL.D[0], abs=0.03)


@pytest.mark.slow
def test_rendered_large_blurred_squares() -> None:
    views = [render_board_view(STRONG_BARREL, (4, 3), p, square_m=0.08, blur_sigma=2.0, noise_sigma=6.0)
             for p in range(12)]
    images = [img for img, _ in views]
    rms, _K, idx = recipe_rms(images, (4, 3))
    n = len(idx)
    ours = calibrate_intrinsics(images, (4, 3), 0.08)
    # the sector-based detector finds views the classic one misses
    assert len(ours.used) > n and "sector" in {v.detector for v in ours.views}
    # on the views both find, no worse than the recipe
    same = calibrate_intrinsics([images[i] for i in idx], (4, 3), 0.08)
    assert len(same.used) == n
    assert same.rms_px <= rms + 1e-3
    assert max(v.square_px for v in ours.views) > 60  # large squares, refined with large windows
    assert max(2 * v.half_window_px + 1 for v in ours.views) > 11
    # corners within a fraction of a pixel of the truth (either corner order)
    for img, truth in views[:4]:
        found = detect_board(img, (4, 3), window=ours.window)
        if found is not None:
            err = min(np.abs(found.corners_px - truth).max(), np.abs(found.corners_px[::-1] - truth).max())
            assert err < 0.5


def test_a_planted_bad_view_is_named_and_dropped(opencv_views: list[np.ndarray], opencv_result) -> None:  # type: ignore[no-untyped-def]
    bad = barrel_copy(opencv_views[0])
    assert detect_board(bad, BOARD) is not None  # its board is found: only its geometry is wrong
    images = [*opencv_views, bad]
    names = [f"left{i}.jpg" for i in range(len(opencv_views))] + ["barrel.jpg"]
    result = calibrate_intrinsics(images, BOARD, 0.025, names=names)
    assert result.dropped == (len(opencv_views),)
    planted = next(v for v in result.views if v.name == "barrel.jpg")
    others = [v.rms_px for v in result.views if v.used]
    assert not planted.used and planted.rms_px > 5 * max(others)
    assert result.rms_px == pytest.approx(opencv_result.rms_px, rel=0.05)
    kept = calibrate_intrinsics(images, BOARD, 0.025, names=names, keep_all_views=True)
    assert kept.dropped == () and kept.rms_px > 3 * result.rms_px


def test_board_auto_finds_the_size(opencv_views: list[np.ndarray]) -> None:
    assert detect_board_size(opencv_views) == (9, 6)
    rendered = [render_board_view(STRONG_BARREL, (7, 5), p)[0] for p in range(3)]
    assert detect_board_size(rendered) == (7, 5)
    assert detect_board_size([np.full((240, 320, 3), 120, np.uint8)]) is None


def test_too_few_or_too_alike_views_warn_what_to_shoot(opencv_views: list[np.ndarray]) -> None:
    few = calibrate_intrinsics(opencv_views[:3], BOARD, 0.025)
    text = " | ".join(few.warnings)
    assert "only 3 views used" in text
    assert "no board corners in the" in text and "shoot views with the board in those parts" in text
    one = calibrate_intrinsics(opencv_views[:1], BOARD, 0.025, min_views=1)
    assert any("focal length is uncertain" in w or "image centre is uncertain" in w for w in one.warnings)
    assert not any(w.startswith("only") for w in calibrate_intrinsics(opencv_views, BOARD, 0.025).warnings)


def test_the_sector_detector_finds_a_board_the_classic_one_misses() -> None:
    import cv2

    img, truth = render_board_view(STRONG_BARREL, (4, 3), 7, square_m=0.08, blur_sigma=2.0, noise_sigma=6.0)
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    assert not cv2.findChessboardCorners(gray, (4, 3), None)[0]
    assert detect_board(img, (4, 3), sector_fallback=False) is None
    found = detect_board(img, (4, 3))
    assert found is not None and found.detector == "sector" and found.square_px > 60
    err = min((np.linalg.norm(c - truth, axis=1) for c in (found.corners_px, found.corners_px[::-1])),
              key=lambda e: float(np.median(e)))
    assert np.median(err) < 0.3  # sub-pixel, but for a corner next to the image edge (the board is cut there)
