"""Replay-vs-recording comparisons on hand-checkable geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sanav_replay.compare import compare_obstacles, compare_paths, compare_series, rectangle_iou
from sanav_replay.world import Obstacle


def test_iou_of_shifted_unit_squares() -> None:
    a = Obstacle(1, (0.0, 0.0), (1.0, 1.0))
    assert rectangle_iou(a, a) == pytest.approx(1.0)
    assert rectangle_iou(a, Obstacle(2, (0.5, 0.0), (1.0, 1.0))) == pytest.approx(1 / 3)
    assert rectangle_iou(a, Obstacle(3, (5.0, 0.0), (1.0, 1.0))) == 0.0
    # a square rotated 45 degrees inside a bigger one: IoU = area ratio
    inner = Obstacle(4, (0.0, 0.0), (1.0, 1.0), math.pi / 4)
    outer = Obstacle(5, (0.0, 0.0), (2.0, 2.0))
    assert rectangle_iou(inner, outer) == pytest.approx(0.25, abs=1e-6)


def test_obstacle_matching_is_one_to_one() -> None:
    rec = (Obstacle(1, (0, 0), (1, 1)), Obstacle(2, (3, 0), (1, 1)))
    rep = (Obstacle(7, (3.05, 0), (1, 1)),)
    cmp = compare_obstacles(rec, rep)
    assert (cmp.recorded_count, cmp.replayed_count, cmp.matched) == (2, 1, 1)
    assert cmp.mean_iou == pytest.approx(0.95 / 1.05)


def test_paths_identical_and_hausdorff() -> None:
    a = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    assert compare_paths("x", a, a.copy()).identical
    b = a + [0.0, 0.3]
    cmp = compare_paths("x", a, b)
    assert not cmp.identical and cmp.hausdorff_m == pytest.approx(0.3)
    none = compare_paths("x", a, None)
    assert not none.identical and math.isnan(none.hausdorff_m)


def test_series_skip_nan_and_use_common_prefix() -> None:
    rec = np.array([[0.0, 0.0], [1.0, 1.0], [np.nan, 0.0], [2.0, 2.0]])
    rep = np.array([[0.0, 0.0], [1.0, 1.3], [5.0, 5.0]])
    cmp = compare_series("kf", rec, rep, unit="m")
    assert cmp.frames_compared == 2
    assert cmp.max_abs_diff == pytest.approx(0.3)
    assert cmp.rms_diff == pytest.approx(math.sqrt(0.09 / 2))


def test_rectangle_iou_of_nearly_coincident_rectangles() -> None:
    """One obstacle seen twice with angles 1e-4 rad apart (cv2.intersectConvexConvex gave 0)."""
    a = Obstacle(2, (1.8000205078125, 0.6776517944335938), (0.4031216967216287, 0.8071954882255349), -5.18e-05)
    b = Obstacle(2, (1.7999697265625, 0.6776760864257813), (0.40310191431083076, 0.7946416787151276), 5.15e-05)
    assert 0.98 < rectangle_iou(a, b) == pytest.approx(rectangle_iou(b, a))
    assert rectangle_iou(Obstacle(1, (1, 1), (1, 1), 0), Obstacle(1, (1.5, 1), (1, 1), 0)) == pytest.approx(1 / 3)


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 30), st.just(2)), elements=st.floats(-50, 50)),
       arrays(np.float64, st.tuples(st.integers(1, 30), st.just(2)), elements=st.floats(-50, 50)))
def test_directed_hausdorff_is_scipys_bit_for_bit(a: np.ndarray, b: np.ndarray) -> None:
    from scipy.spatial.distance import directed_hausdorff

    from sanav_replay.compare import _directed_hausdorff_m

    assert _directed_hausdorff_m(a, b) == directed_hausdorff(a, b)[0]
