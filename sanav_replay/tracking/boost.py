"""Gentle AdaBoost with decision stumps and the attentional cascade (Viola & Jones 2001/2004).

Evaluation follows OpenCV's ``predictOrderedStump`` exactly, so a cascade evaluated here and
the same cascade exported by :mod:`sanav_replay.tracking.cascade_xml` and run by
``cv2.CascadeClassifier`` accept the same windows:

    stage sum   S = sum_k (f_k < t_k ? left_k : right_k)     (double accumulation of float32 leaves)
    window passes stage s iff S >= T_s; a window is detected iff it passes every stage.

Training (one stage): Gentle AdaBoost on labels y in {-1, +1}. Each round fits the regression
stump minimising the weighted squared error sum_i w_i (y_i - h(x_i))^2; for a split the best
leaves are the weighted means of y, so the error is
``sum w - (Swy_L^2 / Sw_L + Swy_R^2 / Sw_R)`` and the search maximises the bracket over all
thresholds of all sampled features (features sorted once per stage, cumulative sums per round).
Weights update ``w_i <- w_i exp(-y_i h(x_i))``. After each round the stage threshold is set
so that the stage keeps ``min_hit_rate`` of the positives; the stage is complete when its
false-alarm rate on the current negatives is at most ``max_false_alarm``. Each new stage is
trained on negatives the cascade so far still accepts (hard-negative mining, see
:class:`NegativeSource`), so the cascade's false-alarm rate is the product of the stages'.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np

from sanav_replay.tracking.haar import (
    ALL_KINDS,
    HaarFeatureSet,
    enumerate_haar_features,
    evaluate_features,
    integral_images,
    window_norm_factors,
)

OPENCV_THRESHOLD_EPS = np.float32(1e-5)
"""OpenCV subtracts this (float32) from every stage threshold it reads (cascadedetect.cpp)."""


def effective_stage_threshold(threshold: float) -> np.float64:
    """The threshold OpenCV actually compares with: (float)T - 1e-5f, promoted to double."""
    return np.float64(np.float32(np.float32(threshold) - OPENCV_THRESHOLD_EPS))


@dataclass(frozen=True)
class Stump:
    """One weak classifier: ``left`` when feature value < ``threshold`` else ``right``."""

    feature: int
    """Index into the cascade's feature set."""
    threshold: float
    """A float32 value (compared against float32 feature values)."""
    left: float
    right: float


@dataclass(frozen=True)
class Stage:
    stumps: tuple[Stump, ...]
    threshold: float
    """As written to the XML (float32); a window passes the stage iff the sum of its stumps'
    leaves >= :func:`effective_stage_threshold` (threshold - 1e-5, as OpenCV reads it)."""


@dataclass(frozen=True, eq=False)
class Cascade:
    """A trained attentional cascade over Haar features of a ``features.window_px`` window."""

    features: HaarFeatureSet
    stages: tuple[Stage, ...]
    metadata: dict[str, Any] = field(default_factory=dict)
    """Free-form facts written into the XML (e.g. the marker fraction of the window)."""

    @property
    def window_px(self) -> tuple[int, int]:
        return self.features.window_px

    def evaluate_integrals(
        self, ii: np.ndarray, sq: np.ndarray, offsets_xy: np.ndarray | None = None
    ) -> CascadeResult:
        """Run the cascade on windows (stacked patch integrals, or one integral + offsets)."""
        norm, valid = window_norm_factors(ii, sq, self.window_px, offsets_xy)
        n = norm.shape[0]
        depth = np.zeros(n, dtype=np.int32)
        last_sum = np.zeros(n, dtype=np.float64)
        active = np.flatnonzero(valid)
        for s, stage in enumerate(self.stages):
            if active.size == 0:
                break
            feats = self.features.subset([st.feature for st in stage.stumps])
            if offsets_xy is None:
                vals = evaluate_features(ii[active], norm[active], feats)
            else:
                vals = evaluate_features(ii, norm[active], feats, offsets_xy[active])
            total = np.zeros(active.size, dtype=np.float64)
            for k, st in enumerate(stage.stumps):
                thr = np.float32(st.threshold)
                total += np.where(vals[k] < thr, np.float64(np.float32(st.left)), np.float64(np.float32(st.right)))
            keep = total >= effective_stage_threshold(stage.threshold)
            last_sum[active] = total
            depth[active[keep]] = s + 1
            active = active[keep]
        passed = depth == len(self.stages)
        return CascadeResult(passed & valid, depth, last_sum, valid)

    def evaluate_patches(self, patches: np.ndarray) -> CascadeResult:
        """Run the cascade on (N, h, w) uint8 patches, the window at each patch's origin."""
        ii, sq = integral_images(patches)
        return self.evaluate_integrals(ii, sq)


@dataclass(frozen=True, eq=False)
class CascadeResult:
    passed: np.ndarray
    """(N,) bool: accepted by every stage (and not rejected for low contrast)."""
    depth: np.ndarray
    """(N,) int: number of stages passed."""
    last_sum: np.ndarray
    """(N,) float64: the sum of the last stage evaluated (OpenCV's level weight when passed)."""
    valid: np.ndarray
    """(N,) bool: window contrast high enough for OpenCV to evaluate it (std > 10)."""


@dataclass(frozen=True)
class BoostParams:
    """Cascade training parameters (part of a training recipe)."""

    window_px: tuple[int, int] = (24, 24)
    feature_kinds: tuple[str, ...] = ALL_KINDS
    features_per_stage: int = 6000
    """Features sampled (without replacement, seeded) from the full set for each stage."""
    num_stages: int = 14
    min_hit_rate: float = 0.997
    """Per-stage fraction of training positives a stage must keep."""
    max_false_alarm: float = 0.5
    """Per-stage fraction of the stage's negatives it may still accept."""
    max_weak_per_stage: int = 60
    negatives_per_stage: int = 3000
    min_negatives: int = 50
    """Stop adding stages when mining finds fewer false alarms than this."""


@dataclass(frozen=True)
class StageReport:
    stage: int
    weak_count: int
    hit_rate: float
    false_alarm: float
    negatives: int
    mined_false_alarm_rate: float
    """Fraction of the scanned negative windows the cascade accepted before this stage."""


class NegativeSource(Protocol):
    """Where hard negatives come from (scanned images, see training_data.WindowMiner)."""

    def mine(self, cascade: Cascade | None, count: int, rng: np.random.Generator) -> tuple[np.ndarray, int, int]:
        """Up to ``count`` (n, h, w) uint8 windows the cascade accepts, the number of windows
        scanned and how many of those the cascade accepted (before any cap on what is kept)."""
        ...


def _best_stumps(
    xs: np.ndarray, order: np.ndarray, split_ok: np.ndarray, w: np.ndarray, y: np.ndarray, chunk: int = 512
) -> tuple[int, int, float]:
    """Best Gentle-AdaBoost split over all features: (feature row, split position k, gain)."""
    wy = w * y
    total_w, total_wy = float(w.sum()), float(wy.sum())
    best = (-1, -1, -math.inf)
    tiny = 1e-300
    for start in range(0, xs.shape[0], chunk):
        o = order[start:start + chunk]
        cw = np.cumsum(w[o], axis=1)[:, :-1]
        cwy = np.cumsum(wy[o], axis=1)[:, :-1]
        rw = total_w - cw
        rwy = total_wy - cwy
        gain = cwy * cwy / np.maximum(cw, tiny) + rwy * rwy / np.maximum(rw, tiny)
        gain[~split_ok[start:start + chunk]] = -math.inf
        flat = int(np.argmax(gain))
        f, k = divmod(flat, gain.shape[1])
        if gain[f, k] > best[2]:
            best = (start + f, k, float(gain[f, k]))
    return best


def train_stage(
    x_pos: np.ndarray,
    x_neg: np.ndarray,
    params: BoostParams,
) -> tuple[list[tuple[int, float, float, float]], float, float, float]:
    """Train one stage on feature values (F, P) and (F, Q) float32.

    Returns ([(feature row, threshold, left, right), ...], stage threshold, hit rate, false alarm).
    """
    return train_stage_inplace(np.concatenate([x_pos, x_neg], axis=1), x_pos.shape[1], params)


SORT_ROWS = 256
"""Features sorted at a time (the int64 argsort scratch stays ~SORT_ROWS x samples x 8 bytes)."""


def train_stage_inplace(xs: np.ndarray, n_pos: int, params: BoostParams,
                        ) -> tuple[list[tuple[int, float, float, float]], float, float, float]:
    """:func:`train_stage` on (F, P + Q) float32 values, positives first, sorted IN PLACE (``xs``
    is consumed): the values and their order are the only (F, N) arrays held, and a stump's
    left side is the samples sorted before its split (the same set ``x < threshold`` selects:
    splits lie between distinct values)."""
    n_neg = xs.shape[1] - n_pos
    y = np.concatenate([np.ones(n_pos), -np.ones(n_neg)])
    w = np.concatenate([np.full(n_pos, 0.5 / n_pos), np.full(n_neg, 0.5 / n_neg)])
    order = np.empty(xs.shape, dtype=np.int32)
    for start in range(0, xs.shape[0], SORT_ROWS):
        rows = slice(start, start + SORT_ROWS)
        order[rows] = np.argsort(xs[rows], axis=1, kind="stable")
        xs[rows] = np.take_along_axis(xs[rows], order[rows], axis=1)
    xs_sorted = xs
    split_ok = xs_sorted[:, 1:] > xs_sorted[:, :-1]
    stumps: list[tuple[int, float, float, float]] = []
    sums = np.zeros(n_pos + n_neg, dtype=np.float64)
    k_keep = int(math.floor((1.0 - params.min_hit_rate) * n_pos))
    stage_thr = -math.inf
    hit = fa = 1.0
    for _ in range(params.max_weak_per_stage):
        f, k, _gain = _best_stumps(xs_sorted, order, split_ok, w, y)
        if f < 0:
            break
        lo, hi = xs_sorted[f, k], xs_sorted[f, k + 1]
        thr = np.float32((np.float64(lo) + np.float64(hi)) / 2.0)
        if not thr > lo:  # midpoint rounded onto lo: take the next float32 up (still <= hi)
            thr = np.nextafter(lo, np.float32(np.inf))
        is_left = np.zeros(n_pos + n_neg, dtype=bool)
        is_left[order[f, :k + 1]] = True  # exactly the samples with value < thr
        wl, wr = w[is_left], w[~is_left]
        left = np.float32(float((wl * y[is_left]).sum() / max(wl.sum(), 1e-300)))
        right = np.float32(float((wr * y[~is_left]).sum() / max(wr.sum(), 1e-300)))
        h = np.where(is_left, np.float64(left), np.float64(right))
        w = w * np.exp(-y * h)
        w /= w.sum()
        sums += h
        stumps.append((f, float(thr), float(left), float(right)))
        # stage threshold keeping min_hit_rate of positives: S >= T passes
        pos_sorted = np.sort(sums[:n_pos])
        stage_thr32 = np.float32(pos_sorted[k_keep])
        if np.float64(stage_thr32) > pos_sorted[k_keep]:
            stage_thr32 = np.nextafter(stage_thr32, np.float32(-np.inf))
        stage_thr = float(stage_thr32)
        eff = effective_stage_threshold(stage_thr)
        hit = float(np.mean(sums[:n_pos] >= eff))
        fa = float(np.mean(sums[n_pos:] >= eff))
        if fa <= params.max_false_alarm:
            break
    return stumps, stage_thr, hit, fa


def train_cascade(
    positives: np.ndarray,
    negatives: NegativeSource,
    params: BoostParams,
    *,
    seed: int,
    progress: Callable[[StageReport], None] | None = None,
    metadata: dict[str, Any] | None = None,
) -> tuple[Cascade, list[StageReport]]:
    """Train an attentional cascade on (P, h, w) uint8 positive windows.

    Deterministic for a given (positives, negative source, params, seed). Positives that a
    stage rejects are dropped from later stages (as opencv_traincascade does when it draws
    only positives the cascade still accepts).
    """
    if positives.ndim != 3 or positives.shape[1:] != (params.window_px[1], params.window_px[0]):
        raise ValueError(
            f"positives must be (N, {params.window_px[1]}, {params.window_px[0]}) uint8, got {positives.shape}"
        )
    rng = np.random.default_rng(seed)
    full = enumerate_haar_features(params.window_px, params.feature_kinds)
    ii_p, sq_p = integral_images(positives)
    norm_p, valid_p = window_norm_factors(ii_p, sq_p, params.window_px)
    pos_idx = np.flatnonzero(valid_p)
    used: dict[int, int] = {}  # full-set index -> cascade feature index
    used_list: list[int] = []
    stages: list[Stage] = []
    reports: list[StageReport] = []
    meta = dict(metadata or {})
    for s in range(params.num_stages):
        cascade = Cascade(full.subset(used_list), tuple(stages), meta) if stages else None
        neg, scanned, accepted = negatives.mine(cascade, params.negatives_per_stage, rng)
        mined_rate = accepted / max(scanned, 1)
        if len(neg) < params.min_negatives:
            break
        sample = np.sort(rng.choice(len(full), size=min(params.features_per_stage, len(full)), replace=False))
        feats = full.subset(sample)
        ii_n, sq_n = integral_images(neg)
        norm_n, _ = window_norm_factors(ii_n, sq_n, params.window_px)
        xs = np.empty((len(feats), len(pos_idx) + len(neg)), dtype=np.float32)  # one (F, N) matrix
        xs[:, :len(pos_idx)] = evaluate_features(ii_p[pos_idx], norm_p[pos_idx], feats)
        xs[:, len(pos_idx):] = evaluate_features(ii_n, norm_n, feats)
        del ii_n, sq_n
        raw, thr, hit, fa = train_stage_inplace(xs, len(pos_idx), params)
        del xs
        stumps = []
        for row, t, left, right in raw:
            gi = int(sample[row])
            if gi not in used:
                used[gi] = len(used_list)
                used_list.append(gi)
            stumps.append(Stump(used[gi], t, left, right))
        stages.append(Stage(tuple(stumps), thr))
        # keep only the positives the new cascade still accepts
        current = Cascade(full.subset(used_list), tuple(stages), meta)
        res = current.evaluate_integrals(ii_p[pos_idx], sq_p[pos_idx])
        pos_idx = pos_idx[res.passed]
        report = StageReport(s, len(stumps), hit, fa, len(neg), mined_rate)
        reports.append(report)
        if progress is not None:
            progress(report)
    if not stages:
        raise ValueError("no stage could be trained: the negative source yielded too few windows")
    return Cascade(full.subset(used_list), tuple(stages), meta), reports


def boost_params_to_dict(params: BoostParams) -> dict[str, Any]:
    d = asdict(params)
    d["window_px"] = list(params.window_px)
    d["feature_kinds"] = list(params.feature_kinds)
    return d


def boost_params_from_dict(data: dict[str, Any]) -> BoostParams:
    d = dict(data)
    if "window_px" in d:
        d["window_px"] = tuple(int(v) for v in d["window_px"])
    if "feature_kinds" in d:
        d["feature_kinds"] = tuple(str(v) for v in d["feature_kinds"])
    return BoostParams(**d)
