"""Compare what a replay computed with what the log recorded (pure functions, no I/O).

Obstacles are matched by intersection-over-union of their floor rectangles, plans by
exact equality and by the symmetric Hausdorff distance (metres), commands and tracks by
their largest and root-mean-square differences over the frames both have.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from sanav_replay.world import Obstacle


@dataclass(frozen=True)
class ObstacleComparison:
    recorded_count: int | None
    """None when the log recorded no obstacles to compare (an imported recording)."""
    replayed_count: int
    matched: int
    mean_iou: float
    """Mean IoU over matched pairs (1.0 = identical rectangles; NaN when none matched)."""
    min_iou: float


@dataclass(frozen=True)
class PathComparison:
    kind: str
    recorded_nodes: int
    replayed_nodes: int
    identical: bool
    hausdorff_m: float
    """Symmetric Hausdorff distance; NaN when either side has no path."""


@dataclass(frozen=True)
class SeriesComparison:
    name: str
    frames_compared: int
    max_abs_diff: float
    rms_diff: float
    unit: str


def _polygon_area(pts: np.ndarray) -> float:
    if len(pts) < 3:
        return 0.0
    x, y = pts[:, 0], pts[:, 1]
    return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2.0)


def _clip_convex(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: ``subject`` clipped by the convex polygon ``clip`` (float64).

    (cv2.intersectConvexConvex works in float32 and returns 0 for nearly coincident
    rectangles, e.g. one obstacle detected twice with a 1e-5 rad different angle.)
    """
    clip = np.asarray(clip, float)
    if _signed_area(clip) < 0:
        clip = clip[::-1]
    out = [tuple(p) for p in np.asarray(subject, float)]
    for k in range(len(clip)):
        a, b = clip[k], clip[(k + 1) % len(clip)]
        edge = b - a

        def inside(p: tuple[float, float], a: np.ndarray = a, edge: np.ndarray = edge) -> bool:
            return bool(edge[0] * (p[1] - a[1]) - edge[1] * (p[0] - a[0]) >= 0.0)

        def cross(p: tuple[float, float], q: tuple[float, float], a: np.ndarray = a,
                  edge: np.ndarray = edge) -> tuple[float, float]:
            d = (q[0] - p[0], q[1] - p[1])
            den = edge[0] * d[1] - edge[1] * d[0]
            t = (edge[0] * (a[1] - p[1]) - edge[1] * (a[0] - p[0])) / den if den else 0.0
            return (p[0] + t * d[0], p[1] + t * d[1])

        points, out = out, []
        for i, cur in enumerate(points):
            prev = points[i - 1]
            if inside(cur):
                if not inside(prev):
                    out.append(cross(prev, cur))
                out.append(cur)
            elif inside(prev):
                out.append(cross(prev, cur))
        if not out:
            break
    return np.asarray(out, float).reshape(-1, 2)


def _signed_area(pts: np.ndarray) -> float:
    x, y = pts[:, 0], pts[:, 1]
    return float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2.0


def rectangle_iou(a: Obstacle, b: Obstacle) -> float:
    """Intersection over union of two rotated rectangles in the floor frame."""
    inter = _polygon_area(_clip_convex(a.corners_m(), b.corners_m()))
    area_a = a.size_xy_m[0] * a.size_xy_m[1]
    area_b = b.size_xy_m[0] * b.size_xy_m[1]
    union = area_a + area_b - float(inter)
    return float(inter) / union if union > 0 else 0.0


def compare_obstacles(
    recorded: tuple[Obstacle, ...], replayed: tuple[Obstacle, ...], *, min_iou: float = 0.1
) -> ObstacleComparison:
    """Greedy one-to-one matching by IoU (best pairs first)."""
    pairs = sorted(
        ((rectangle_iou(r, p), i, j) for i, r in enumerate(recorded) for j, p in enumerate(replayed)),
        reverse=True,
    )
    used_r: set[int] = set()
    used_p: set[int] = set()
    ious: list[float] = []
    for iou, i, j in pairs:
        if iou < min_iou or i in used_r or j in used_p:
            continue
        used_r.add(i)
        used_p.add(j)
        ious.append(iou)
    return ObstacleComparison(
        recorded_count=len(recorded),
        replayed_count=len(replayed),
        matched=len(ious),
        mean_iou=float(np.mean(ious)) if ious else float("nan"),
        min_iou=float(np.min(ious)) if ious else float("nan"),
    )


def _directed_hausdorff_m(a: np.ndarray, b: np.ndarray) -> float:
    """max over points of ``a`` of the distance to the nearest point of ``b`` (N, 2), (M, 2):
    the value of ``scipy.spatial.distance.directed_hausdorff(a, b)[0]`` bit for bit (the same
    squared sums, one square root), without importing scipy.spatial (~0.2 s) for two paths."""
    d = np.asarray(a, dtype=np.float64)[:, None, :] - np.asarray(b, dtype=np.float64)[None, :, :]
    return float(np.sqrt(np.max(np.min(d[..., 0] ** 2 + d[..., 1] ** 2, axis=1))))


def compare_paths(kind: str, recorded: np.ndarray | None, replayed: np.ndarray | None) -> PathComparison:
    """Compare two polylines (N,2) metres; either may be missing (no path)."""
    n_rec = 0 if recorded is None else len(recorded)
    n_rep = 0 if replayed is None else len(replayed)
    if recorded is None or replayed is None or n_rec == 0 or n_rep == 0:
        return PathComparison(kind, n_rec, n_rep, n_rec == n_rep == 0, float("nan"))
    identical = recorded.shape == replayed.shape and bool(np.array_equal(recorded, replayed))
    h = max(_directed_hausdorff_m(recorded, replayed), _directed_hausdorff_m(replayed, recorded))
    return PathComparison(kind, n_rec, n_rep, identical, float(h))


def compare_series(name: str, recorded: np.ndarray, replayed: np.ndarray, *, unit: str) -> SeriesComparison:
    """Compare two per-frame series (T,) or (T,D) over their common prefix, ignoring NaN rows."""
    n = min(len(recorded), len(replayed))
    if n == 0:
        return SeriesComparison(name, 0, float("nan"), float("nan"), unit)
    a = np.asarray(recorded[:n], dtype=float).reshape(n, -1)
    b = np.asarray(replayed[:n], dtype=float).reshape(n, -1)
    ok = ~(np.isnan(a).any(axis=1) | np.isnan(b).any(axis=1))
    if not ok.any():
        return SeriesComparison(name, 0, float("nan"), float("nan"), unit)
    diff = np.linalg.norm(a[ok] - b[ok], axis=1)
    return SeriesComparison(name, int(ok.sum()), float(diff.max()), float(np.sqrt(np.mean(diff**2))), unit)


def as_dict(obj: Any) -> dict[str, Any]:
    return asdict(obj)
