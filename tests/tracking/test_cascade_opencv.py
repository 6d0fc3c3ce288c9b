"""Our cascade, exported to OpenCV XML, accepts exactly the windows cv2.CascadeClassifier accepts.

Synthetic patches follow the brief's robot-marker spec, drawn with cv2.circle: light disc
(gray 165) of radius R, dark ring (30) between 0.5 R and 0.71 R, dark dot of 0.21 R, on a
dark body (35) / floor (70), with noise.
"""

from __future__ import annotations

import numpy as np
import pytest

from sanav_replay.errors import BadInputError
from sanav_replay.tracking.boost import BoostParams, Cascade, train_cascade
from sanav_replay.tracking.cascade_xml import cascade_from_xml, cascade_to_xml, load_cv_cascade

SHIFT = 8


def marker_patches(n: int, rng: np.random.Generator, size: int = 25) -> np.ndarray:
    import cv2

    out = []
    for _ in range(n):
        img = np.full((size, size), 70, np.uint8)
        c = (12 + rng.uniform(-1.5, 1.5), 12 + rng.uniform(-1.5, 1.5))
        body = 12.0 * rng.uniform(0.95, 1.05)
        a = rng.uniform(0, np.pi / 2)
        corners = np.array([[np.cos(a + k * np.pi / 2), np.sin(a + k * np.pi / 2)] for k in range(4)]) * body * 1.41 + c
        cv2.fillPoly(img, [np.round(corners * 256).astype(np.int32)], 35, cv2.LINE_AA, SHIFT)
        r = 9.6 * rng.uniform(0.92, 1.08)
        for frac, gray in ((1.0, 165), (0.085 / 0.12, 30), (0.06 / 0.12, 165), (0.025 / 0.12, 30)):
            cv2.circle(img, (int(c[0] * 256), int(c[1] * 256)), int(r * frac * 256), gray, -1, cv2.LINE_AA, SHIFT)
        out.append(np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8))
    return np.array(out)


def clutter_patches(n: int, rng: np.random.Generator, size: int = 25) -> np.ndarray:
    import cv2

    out = []
    for k in range(n):
        img = np.full((size, size), 70, np.uint8)
        if k % 3 == 0:  # an obstacle edge / corner
            x, y = rng.integers(-10, 20, 2)
            cv2.rectangle(img, (int(x), int(y)), (int(x) + 15, int(y) + 25), 235, -1)
        elif k % 3 == 1:  # an off-centre marker
            m = marker_patches(1, rng, size=48)[0]
            dx, dy = rng.integers(8, 20, 2) * rng.choice([-1, 1], 2)
            img = m[12 + dy // 2:12 + dy // 2 + size, 12 + dx // 2:12 + dx // 2 + size].copy()
            if img.shape != (size, size):
                img = np.full((size, size), 70, np.uint8)
        else:
            img = rng.integers(0, 256, (size, size)).astype(np.uint8)
        out.append(np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8))
    return np.array(out)


class _ArraySource:
    def __init__(self, windows: np.ndarray) -> None:
        self.windows = windows

    def mine(self, cascade: Cascade | None, count: int, rng: np.random.Generator) -> tuple[np.ndarray, int, int]:
        if cascade is None:
            return self.windows[:count], len(self.windows), len(self.windows)
        res = cascade.evaluate_patches(self.windows)
        return self.windows[res.passed][:count], len(self.windows), int(res.passed.sum())


PARAMS = BoostParams(features_per_stage=1500, num_stages=5, max_weak_per_stage=8, negatives_per_stage=400,
                     min_negatives=3, min_hit_rate=0.99, max_false_alarm=0.4)


@pytest.fixture(scope="module")
def trained() -> tuple[Cascade, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(42)
    pos = marker_patches(400, rng)
    neg = clutter_patches(600, rng)
    cascade, reports = train_cascade(pos[:, :24, :24], _ArraySource(neg[:, :24, :24]), PARAMS, seed=7)
    assert len(reports) >= 2 and len(cascade.features) >= 2
    test_rng = np.random.default_rng(43)
    return cascade, marker_patches(300, test_rng), clutter_patches(300, test_rng)


def test_opencv_accepts_exactly_our_windows_with_the_same_level_weights(trained) -> None:
    cascade, pos, neg = trained
    patches = np.concatenate([pos, neg])  # 25 x 25: OpenCV needs the window strictly inside the image
    ours = cascade.evaluate_patches(patches[:, :24, :24])
    clf = load_cv_cascade(cascade_to_xml(cascade))
    theirs, weights = [], []
    for p in patches:
        rects, _levels, w = clf.detectMultiScale3(p, scaleFactor=1.1, minNeighbors=0, minSize=(24, 24),
                                                  maxSize=(24, 24), outputRejectLevels=True)
        theirs.append(len(rects) > 0)
        weights.append(float(w[0]) if len(rects) else np.nan)
    theirs_arr = np.array(theirs)
    assert np.array_equal(ours.passed, theirs_arr)
    assert ours.passed[: len(pos)].mean() > 0.9 and ours.passed[len(pos):].mean() < 0.3
    both = ours.passed & theirs_arr
    assert np.array_equal(ours.last_sum[both], np.array(weights)[both])  # bit for bit


def test_xml_round_trip(trained) -> None:
    cascade, pos, neg = trained
    back = cascade_from_xml(cascade_to_xml(cascade))
    patches = np.concatenate([pos, neg])[:, :24, :24]
    assert np.array_equal(back.evaluate_patches(patches).passed, cascade.evaluate_patches(patches).passed)
    assert cascade_to_xml(back) == cascade_to_xml(cascade)


def test_training_is_deterministic() -> None:
    rng = np.random.default_rng(5)
    pos, neg = marker_patches(150, rng)[:, :24, :24], clutter_patches(200, rng)[:, :24, :24]
    small = BoostParams(features_per_stage=500, num_stages=3, max_weak_per_stage=4, negatives_per_stage=200,
                        min_negatives=3)
    a, _ = train_cascade(pos, _ArraySource(neg), small, seed=3)
    b, _ = train_cascade(pos, _ArraySource(neg), small, seed=3)
    assert cascade_to_xml(a) == cascade_to_xml(b)


def test_bad_xml_is_rejected() -> None:
    with pytest.raises(BadInputError, match="not a Haar stump cascade"):
        cascade_from_xml("<opencv_storage><cascade><featureType>LBP</featureType></cascade></opencv_storage>")
    with pytest.raises(BadInputError, match="OpenCV could not load"):
        load_cv_cascade("<?xml version=\"1.0\"?><opencv_storage><cascade></cascade></opencv_storage>")
