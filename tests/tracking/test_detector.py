"""The shipped cascade on held-out renders (other seeds, lighting, maps, headings)."""

from __future__ import annotations

import numpy as np
import pytest

from sanav_replay.config import TrackerParams
from sanav_replay.errors import BadInputError
from sanav_replay.tracking.detector import RobotDetector, evaluate_detector
from sanav_replay.tracking.training_data import render_heldout_set


@pytest.fixture(scope="module")
def detector() -> RobotDetector:
    return RobotDetector.from_params(TrackerParams())


def test_shipped_cascade_detects_held_out_frames(detector: RobotDetector) -> None:
    held = render_heldout_set(60, seed=901)
    q = evaluate_detector(detector, held.frames, held.centers_px, held.diameters_px)
    assert q.frames_with_robot > 40
    assert q.detection_rate >= 0.95
    assert q.false_positives_per_100_frames <= 1.0


def test_roi_search_and_box_convention(detector: RobotDetector) -> None:
    held = render_heldout_set(12, seed=902, empty_fraction=0.0)
    for gray, c, d in zip(held.frames, held.centers_px, held.diameters_px, strict=True):
        dets = detector.detect(gray, d, center_px=(c[0] + 15, c[1] - 10))
        assert dets, "robot not found in the ROI"
        x, y, w, h = dets[0].bbox_px
        assert np.hypot(dets[0].center_px[0] - c[0], dets[0].center_px[1] - c[1]) < 0.15 * d
        assert abs(w - d) < 0.25 * d and abs(h - d) < 0.25 * d


def test_missing_cascade_file_is_reported(tmp_path) -> None:
    with pytest.raises(BadInputError, match="does not exist"):
        RobotDetector.from_params(TrackerParams(cascade=str(tmp_path / "none.xml")))


@pytest.mark.slow
def test_shipped_cascade_big_held_out_evaluation(detector: RobotDetector) -> None:
    held = render_heldout_set(1000, seed=903)
    q = evaluate_detector(detector, held.frames, held.centers_px, held.diameters_px)
    print(q)
    assert q.detection_rate >= 0.95 and q.false_positives_per_100_frames <= 1.0
    rng = np.random.default_rng(0)
    near = [None if c is None else (c[0] + rng.uniform(-30, 30), c[1] + rng.uniform(-30, 30)) for c in held.centers_px]
    near = [n if n is not None else (float(rng.uniform(80, 560)), float(rng.uniform(80, 400))) for n in near]
    q_roi = evaluate_detector(detector, held.frames, held.centers_px, held.diameters_px, near)
    print(q_roi)
    assert q_roi.detection_rate >= 0.95 and q_roi.false_positives_per_100_frames <= 1.0
