"""Integral images and Haar-like features, evaluated exactly as OpenCV's cascade detector does.

A window is ``w x h`` pixels (24 x 24 by default). A feature is at most three weighted
upright rectangles ``(x, y, w, h, weight)`` in window pixels; its value on a window is

    f = (sum_r weight_r * S_r) * n,      S_r = sum of the pixels inside rectangle r

where ``n`` is OpenCV's variance normalisation of the window: over the inner region
``normrect = (1, 1, w - 2, h - 2)`` with area A, pixel sum s and squared sum q,

    n = 1 / sqrt(A q - s^2)   (= 1 / (A * std))

computed in double and rounded to float32, and the weighted sum and product done in float32
(OpenCV ``HaarEvaluator::OptFeature::calc`` and ``setWindow``). OpenCV rejects a window
outright when ``A * n >= 0.1``, i.e. when the inner standard deviation is at most 10 gray
levels; :func:`window_norm_factors` reports that as ``valid = False``.

Feature kinds use the "whole minus part" form with three rectangles at most (so a
four-rectangle checkerboard becomes whole * -1 + two diagonal quadrants * +2):

- ``edge_h``  (2 x 1 cells): whole * -1 + left half * +2
- ``edge_v``  (1 x 2 cells): whole * -1 + top half * +2
- ``line_h``  (3 x 1 cells): whole * -1 + middle third * +3
- ``line_v``  (1 x 3 cells): whole * -1 + middle third * +3
- ``quad``    (2 x 2 cells): whole * -1 + top-left and bottom-right quadrants * +2
- ``center``  (3 x 3 cells): whole * -1 + centre cell * +9  (centre-surround, OpenCV "ALL")

With the five basic kinds a 24 x 24 window has 162,336 features (Viola & Jones).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

BASIC_KINDS: tuple[str, ...] = ("edge_h", "edge_v", "line_h", "line_v", "quad")
ALL_KINDS: tuple[str, ...] = (*BASIC_KINDS, "center")

# kind -> (cells across, cells down, [(cx, cy, cw, ch, weight), ...] in cell units)
_KIND_LAYOUT: dict[str, tuple[int, int, list[tuple[int, int, int, int, float]]]] = {
    "edge_h": (2, 1, [(0, 0, 2, 1, -1.0), (0, 0, 1, 1, 2.0)]),
    "edge_v": (1, 2, [(0, 0, 1, 2, -1.0), (0, 0, 1, 1, 2.0)]),
    "line_h": (3, 1, [(0, 0, 3, 1, -1.0), (1, 0, 1, 1, 3.0)]),
    "line_v": (1, 3, [(0, 0, 1, 3, -1.0), (0, 1, 1, 1, 3.0)]),
    "quad": (2, 2, [(0, 0, 2, 2, -1.0), (0, 0, 1, 1, 2.0), (1, 1, 1, 1, 2.0)]),
    "center": (3, 3, [(0, 0, 3, 3, -1.0), (1, 1, 1, 1, 9.0)]),
}


@dataclass(frozen=True, eq=False)
class HaarFeatureSet:
    """F features: ``rects`` (F, 3, 4) int32 (x, y, w, h) in window pixels, ``weights`` (F, 3)
    float32 (a zero weight marks an unused third rectangle, whose rect is all zeros)."""

    rects: np.ndarray
    weights: np.ndarray
    window_px: tuple[int, int]
    """(width, height) of the detection window."""

    def __len__(self) -> int:
        return int(self.rects.shape[0])

    def subset(self, indices: Sequence[int] | np.ndarray) -> HaarFeatureSet:
        idx = np.asarray(indices, dtype=np.int64)
        return HaarFeatureSet(self.rects[idx].copy(), self.weights[idx].copy(), self.window_px)

    def concat(self, other: HaarFeatureSet) -> HaarFeatureSet:
        return HaarFeatureSet(
            np.concatenate([self.rects, other.rects]), np.concatenate([self.weights, other.weights]),
            self.window_px,
        )


def enumerate_haar_features(
    window_px: tuple[int, int] = (24, 24), kinds: Sequence[str] = BASIC_KINDS
) -> HaarFeatureSet:
    """Every feature of the given kinds at every position and integer cell size in the window."""
    win_w, win_h = window_px
    all_rects: list[np.ndarray] = []
    all_weights: list[np.ndarray] = []
    for kind in kinds:
        if kind not in _KIND_LAYOUT:
            raise ValueError(f"unknown Haar feature kind {kind!r}; choose from {', '.join(ALL_KINDS)}")
        nx, ny, layout = _KIND_LAYOUT[kind]
        # cell sizes (cw, ch) and positions (x, y) with x + nx*cw <= W, y + ny*ch <= H
        params = [
            (x, y, cw, ch)
            for cw in range(1, win_w // nx + 1)
            for ch in range(1, win_h // ny + 1)
            for y in range(0, win_h - ny * ch + 1)
            for x in range(0, win_w - nx * cw + 1)
        ]
        p = np.array(params, dtype=np.int32).reshape(-1, 4)
        rects = np.zeros((len(p), 3, 4), dtype=np.int32)
        weights = np.zeros((len(p), 3), dtype=np.float32)
        for r, (cx, cy, cwn, chn, wgt) in enumerate(layout):
            rects[:, r, 0] = p[:, 0] + cx * p[:, 2]
            rects[:, r, 1] = p[:, 1] + cy * p[:, 3]
            rects[:, r, 2] = cwn * p[:, 2]
            rects[:, r, 3] = chn * p[:, 3]
            weights[:, r] = wgt
        all_rects.append(rects)
        all_weights.append(weights)
    return HaarFeatureSet(np.concatenate(all_rects), np.concatenate(all_weights), (win_w, win_h))


def integral_images(images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Integral and squared integral images of (N, H, W) or (H, W) uint8 images.

    Returns int64 arrays of shape (..., H + 1, W + 1) with a zero first row and column:
    ``ii[y, x] = sum(img[:y, :x])`` (OpenCV's ``cv2.integral`` layout).
    """
    img = np.asarray(images)
    if img.dtype != np.uint8:
        raise ValueError(f"integral_images expects uint8 images, got {img.dtype}")
    a = img.astype(np.int64)
    pad = [(0, 0)] * (a.ndim - 2) + [(1, 0), (1, 0)]
    ii = np.pad(a.cumsum(-1).cumsum(-2), pad)
    sq = np.pad((a * a).cumsum(-1).cumsum(-2), pad)
    return ii, sq


def _rect_sums(ii_flat: np.ndarray, stride: int, offsets: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """Sums of (R, 4) rects at window offsets (M,) flat indices -> (M, R) int64."""
    x, y, w, h = rects[:, 0], rects[:, 1], rects[:, 2], rects[:, 3]
    tl = y * stride + x
    tr = tl + w
    bl = tl + h * stride
    br = bl + w
    o = offsets[:, None]
    return ii_flat[..., o + br] - ii_flat[..., o + tr] - ii_flat[..., o + bl] + ii_flat[..., o + tl]


def window_norm_factors(
    ii: np.ndarray, sq: np.ndarray, window_px: tuple[int, int], offsets_xy: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's variance normalisation factor n (float32) and the window's validity (std > 10).

    With stacked patches (N, H+1, W+1) the window is at (0, 0) of each patch; with one big
    integral image (H+1, W+1) give the window origins ``offsets_xy`` (M, 2) as (x, y).
    """
    win_w, win_h = window_px
    norm_rect = np.array([[1, 1, win_w - 2, win_h - 2]], dtype=np.int64)
    area = float((win_w - 2) * (win_h - 2))
    if offsets_xy is None:
        stride = ii.shape[-1]
        s = _rect_sums(ii.reshape(ii.shape[0], -1), stride, np.zeros(1, np.int64), norm_rect)[:, 0, 0]
        q = _rect_sums(sq.reshape(sq.shape[0], -1), stride, np.zeros(1, np.int64), norm_rect)[:, 0, 0]
    else:
        stride = ii.shape[-1]
        offs = offsets_xy[:, 1].astype(np.int64) * stride + offsets_xy[:, 0].astype(np.int64)
        s = _rect_sums(ii.reshape(-1), stride, offs, norm_rect)[:, 0]
        q = _rect_sums(sq.reshape(-1), stride, offs, norm_rect)[:, 0]
    # OpenCV: nf = area*q - s^2 in double; n = (float)(1/sqrt(nf)); valid iff area*n < 0.1
    nf = area * q.astype(np.float64) - s.astype(np.float64) ** 2
    positive = nf > 0.0
    n = np.ones(nf.shape, dtype=np.float32)
    n[positive] = (1.0 / np.sqrt(nf[positive])).astype(np.float32)
    valid = positive & (area * n.astype(np.float64) < 0.1)
    return n, valid


def evaluate_features(
    ii: np.ndarray,
    norm: np.ndarray,
    features: HaarFeatureSet,
    offsets_xy: np.ndarray | None = None,
    chunk: int = 256,
) -> np.ndarray:
    """Feature values (F, N) float32, bit-identical to OpenCV's ``calc() * varianceNormFactor``.

    ``ii`` is (N, H+1, W+1) stacked patch integrals (window at their origin) or one
    (H+1, W+1) integral with window origins ``offsets_xy`` (N, 2). ``norm`` (N,) float32.
    """
    stride = ii.shape[-1]
    flat: np.ndarray
    if offsets_xy is None:
        flat = ii.reshape(ii.shape[0], -1)
        n_windows = ii.shape[0]
        offs = np.zeros(1, dtype=np.int64)
    else:
        flat = ii.reshape(-1)
        n_windows = offsets_xy.shape[0]
        offs = offsets_xy[:, 1].astype(np.int64) * stride + offsets_xy[:, 0].astype(np.int64)
    out = np.empty((len(features), n_windows), dtype=np.float32)
    rects = features.rects.astype(np.int64)
    for start in range(0, len(features), chunk):
        stop = min(start + chunk, len(features))
        r = rects[start:stop].reshape(-1, 4)
        sums = _rect_sums(flat, stride, offs, r)  # (N, 1, R) or (M, R)
        sums = sums.reshape(n_windows, stop - start, 3).astype(np.float32)
        w = features.weights[start:stop]
        # float32 in OpenCV's order: w0*s0 + w1*s1, then += w2*s2 (sums are exact integers)
        val = w[None, :, 0] * sums[:, :, 0] + w[None, :, 1] * sums[:, :, 1]
        val = val + w[None, :, 2] * sums[:, :, 2]
        out[start:stop] = (val * norm[:, None]).T
    return out
