"""The floor homography refuses points that cannot give one: too few, collinear (a relative,
scale-free test), outside the image, an outlier; the same checks for a board on the floor."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sanav_replay.calibration import (
    MAX_FLOOR_CONDITION,
    collinear_triple,
    dlt_condition,
    fit_floor,
    undistort_pixels,
)
from sanav_replay.errors import CalibrationError

K = np.array([[520.0, 0.0, 320.0], [0.0, 520.0, 240.0], [0.0, 0.0, 1.0]])
D = np.array([-0.2, 0.05, 0.0, 0.0, 0.0])
SIZE = (640, 480)
# a camera 2.5 m above the floor looking down, image x along floor x, image y along floor -y
H_TRUE = np.array([[0.0048, 0.0, -0.1], [0.0, -0.0048, 2.4], [0.0, 0.00001, 1.0]])


def _pixels(xy: np.ndarray) -> np.ndarray:
    """Raw pixels of floor points through H_TRUE and the lens."""
    import cv2

    Hinv = np.linalg.inv(H_TRUE)
    p = np.column_stack([xy, np.ones(len(xy))]) @ Hinv.T
    und = p[:, :2] / p[:, 2:]
    norm = (und - K[:2, 2]) / K[0, 0]
    proj, _ = cv2.projectPoints(np.column_stack([norm, np.ones(len(norm))]), np.zeros(3), np.zeros(3), K, D)
    return proj.reshape(-1, 2)


MARKS = np.array([[0.1, 0.3], [2.8, 0.3], [2.8, 2.2], [0.1, 2.2], [1.4, 1.2], [0.8, 1.8], [2.2, 0.8]])


def test_good_points_fit_within_a_millimetre() -> None:
    fit = fit_floor(_pixels(MARKS), MARKS, K, D, image_size_px=SIZE)
    assert fit.residual_m.max() < 1e-3 and np.nanmax(fit.loo_residual_m) < 1e-3
    assert 1 <= fit.condition < 100 and not fit.mirrored


def test_five_collinear_points_are_refused() -> None:
    line = np.column_stack([np.linspace(0.2, 2.6, 5), np.linspace(0.4, 2.0, 5)])
    with pytest.raises(CalibrationError, match="5 of the 5 floor points lie on one line"):
        fit_floor(_pixels(line), line, K, D, image_size_px=SIZE)


def test_four_points_with_three_collinear_are_refused_at_any_scale() -> None:
    pts = np.array([[0.2, 0.4], [1.4, 0.4], [2.6, 0.4], [1.4, 2.0]])
    with pytest.raises(CalibrationError, match="floor point 1, floor point 2 and floor point 3 are collinear"):
        fit_floor(_pixels(pts), pts, K, D, image_size_px=SIZE)
    # the test is relative: the same shape a thousand times smaller is still collinear
    small = pts / 1000.0
    assert collinear_triple(small) == collinear_triple(pts) is not None


@settings(max_examples=30, deadline=None)
@given(st.floats(1e-3, 1e3), st.floats(-50.0, 50.0), st.floats(-50.0, 50.0))
def test_the_collinearity_test_is_scale_and_offset_free(scale: float, dx: float, dy: float) -> None:
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.005], [1.0, 1.5]])
    assert collinear_triple(pts * scale + [dx, dy]) is not None
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert collinear_triple(square * scale + [dx, dy]) is None


def test_an_outlier_is_named_with_its_residual() -> None:
    uv = _pixels(MARKS)
    xy = MARKS.copy()
    xy[4] = xy[4][::-1]  # x and y swapped for one mark
    with pytest.raises(CalibrationError, match=r"floor point 5 \(pixel .* has residual \d+\.\d mm, over the 20 mm limit; "
                                               r"\d+ mm from where the other points put it"):
        fit_floor(uv, xy, K, D, image_size_px=SIZE)
    # the limit is the user's: a looser one accepts it
    fit_floor(uv, xy, K, D, image_size_px=SIZE, max_residual_m=2.0)


def test_swapped_coordinates_plus_an_outlier_are_refused() -> None:
    uv = _pixels(MARKS)
    xy = MARKS[:, ::-1].copy()
    xy[2] += [0.3, -0.2]
    with pytest.raises(CalibrationError, match="floor point 3 .* over the 20 mm limit"):
        fit_floor(uv, xy, K, D, image_size_px=SIZE)
    # swapped alone fits, but comes out mirror-imaged (which the command warns about)
    assert fit_floor(uv, MARKS[:, ::-1], K, D, image_size_px=SIZE).mirrored


def test_pixels_outside_the_image_are_refused() -> None:
    uv = _pixels(MARKS)
    uv[1] = [700.0, 20.0]
    with pytest.raises(CalibrationError, match=r"floor point 2 \(pixel 700.0, 20.0\) is outside the 640x480 image"):
        fit_floor(uv, MARKS, K, D, image_size_px=SIZE)


def test_fewer_than_four_points_are_refused() -> None:
    with pytest.raises(CalibrationError, match="needs >= 4 point pairs, got 3"):
        fit_floor(_pixels(MARKS[:3]), MARKS[:3], K, D, image_size_px=SIZE)


def test_the_condition_number_grows_without_bound_towards_a_degenerate_set() -> None:
    # four marks on a line and two off it, moved towards it: the equations become singular
    base = np.column_stack([np.linspace(0.2, 2.6, 4), np.full(4, 1.0)])
    conds = []
    for off in (1.0, 1e-2, 1e-4, 1e-6):
        pts = np.vstack([base, [[0.8, 1.0 + off], [2.0, 1.0 - off]]])
        conds.append(dlt_condition(undistort_pixels(_pixels(pts), K, D), pts))
    assert conds == sorted(conds) and conds[0] < 1000 < MAX_FLOOR_CONDITION < conds[-1]
    # with 2 % of the spread off the line, fit_floor has already refused them as collinear
    pts = np.vstack([base, [[0.8, 1.0 + 1e-2], [2.0, 1.0 - 1e-2]]])
    with pytest.raises(CalibrationError, match="6 of the 6 floor points lie on one line"):
        fit_floor(_pixels(pts), pts, K, D, image_size_px=SIZE)
