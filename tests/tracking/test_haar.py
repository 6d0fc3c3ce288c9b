"""Integral images and Haar features against brute force and OpenCV."""

from __future__ import annotations

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sanav_replay.tracking.haar import (
    ALL_KINDS,
    enumerate_haar_features,
    evaluate_features,
    integral_images,
    window_norm_factors,
)


def test_a_24x24_window_has_162336_basic_features() -> None:
    assert len(enumerate_haar_features((24, 24))) == 162_336
    feats = enumerate_haar_features((24, 24), ALL_KINDS)
    assert feats.rects.shape[1] == 3  # at most 3 rects: 4-rect features are converted
    x, y, w, h = (feats.rects[..., i] for i in range(4))
    used = feats.weights != 0
    assert np.all(x[used] + w[used] <= 24) and np.all(y[used] + h[used] <= 24)


def test_integral_matches_opencv() -> None:
    img = np.random.default_rng(0).integers(0, 256, (30, 40)).astype(np.uint8)
    ii, sq = integral_images(img)
    s, q = cv2.integral2(img, sdepth=cv2.CV_64F, sqdepth=cv2.CV_64F)
    assert np.array_equal(ii, s.astype(np.int64)) and np.array_equal(sq, q.astype(np.int64))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_features_equal_brute_force_sums(seed: int) -> None:
    rng = np.random.default_rng(seed)
    patches = rng.integers(0, 256, (5, 24, 24)).astype(np.uint8)
    feats = enumerate_haar_features((24, 24), ALL_KINDS)
    feats = feats.subset(rng.choice(len(feats), 40, replace=False))
    ii, sq = integral_images(patches)
    norm, valid = window_norm_factors(ii, sq, (24, 24))
    vals = evaluate_features(ii, norm, feats)
    for n in range(5):
        inner = patches[n, 1:23, 1:23].astype(np.float64)
        std = inner.std()
        assert abs(norm[n] - 1.0 / (inner.size * std)) < 1e-6 * norm[n]
        assert valid[n] == (std > 10.0)
        for f in range(len(feats)):
            total = sum(
                float(wgt) * float(patches[n, y:y + h, x:x + w].astype(np.int64).sum())
                for (x, y, w, h), wgt in zip(feats.rects[f], feats.weights[f], strict=True)
            )
            assert vals[f, n] == np.float32(np.float32(total) * norm[n])


def test_window_offsets_equal_cropped_patches() -> None:
    img = np.random.default_rng(1).integers(0, 256, (50, 60)).astype(np.uint8)
    offs = np.array([[0, 0], [5, 7], [36, 26]])
    feats = enumerate_haar_features((24, 24)).subset(range(0, 160000, 997))
    ii, sq = integral_images(img)
    n1, _ = window_norm_factors(ii, sq, (24, 24), offs)
    v1 = evaluate_features(ii, n1, feats, offs)
    crops = np.array([img[y:y + 24, x:x + 24] for x, y in offs])
    ii2, sq2 = integral_images(crops)
    n2, _ = window_norm_factors(ii2, sq2, (24, 24))
    assert np.array_equal(n1, n2) and np.array_equal(v1, evaluate_features(ii2, n2, feats))
