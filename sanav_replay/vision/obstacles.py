"""Obstacle detection on an overhead frame (chapter 5.5, pipeline step 2).

    BGR -> gray -> binary threshold (gray > threshold) -> erosion (k x k rectangle)
        -> [opening: dilation with the same kernel, ``restore_eroded``]
        -> Euclidean clustering: white pixels closer than ``cluster_distance_px`` form one obstacle

Clustering is exact and cheap: the nearest two pixels of two 8-connected components always
lie on their borders (a pixel with all four 4-neighbours white can step closer), so it is
enough to compare border (contour) points. Components whose bounding boxes are farther
apart than the distance are skipped; the others are tested with a KD-tree on one
component's contour points and joined with union-find.

Obstacles are the shapes the camera sees, never grown over open floor: each connected
component is its own obstacle, a ``cv2.minAreaRect`` in raw pixels (of pixel centres) and
-- with a calibration -- a rotated rectangle in floor metres (the component's points go
through ``calibration.floor_from_pixel`` and ``cv2.minAreaRect`` runs in floor millimetres;
each side then grows by one local pixel size because a white pixel covers half a pixel
beyond its centre on either side). A component that is not a rectangle (boxes that touch,
an L) is cut into pieces whose rectangles cover less open floor: :func:`split_component`
makes guillotine cuts across the component's rectangle while a cut removes more than
:data:`SPLIT_MIN_GAIN` of its area (and more than the pixel rounding along its perimeter),
at most :data:`SPLIT_MAX_DEPTH` times deep. The clusters only *group* obstacles
(:attr:`DetectedObstacle.cluster`): obstacles of one cluster are closer than
``cluster_distance_px``, so the gap rule closes the gaps between them (no body fits
through 25 px: ~0.16 m at the shipped camera), while the open floor around them stays open.

Ids are 1..K in the order of the obstacles' bounding-box top-left corner (row y, then column x),
so identical images give identical ids.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from sanav_replay.calibration import Calibration
from sanav_replay.config import DetectionParams
from sanav_replay.errors import BadInputError
from sanav_replay.world import Obstacle

SPLIT_MIN_GAIN = 0.10
"""A component is cut in two only when the pieces' rectangles cover at least this fraction of
its rectangle's area less (the chapter's 10 % criterion: a rectangle is the shape it covers
within 10 %)."""

SPLIT_MAX_DEPTH = 4
"""Cuts per component at most this deep (up to 16 pieces)."""

CUT_EDGE_MIN_PX = 6.0
"""Hull edges at least this long (px) give a direction to try cuts along."""


@dataclass(frozen=True)
class DetectedObstacle:
    """One detected obstacle (a connected component of white pixels, or a piece of one)."""

    id: int
    """1..K, the same as its value in ``ObstacleDetection.labels``."""
    bbox_px: tuple[int, int, int, int]
    """Axis-aligned (x, y, w, h) in raw pixels (w, h count pixels)."""
    rotated_px: tuple[tuple[float, float], tuple[float, float], float]
    """``cv2.minAreaRect`` of the cluster's pixel centres: ((cx, cy), (w, h), angle_deg)."""
    area_px: int
    """White pixels in the cluster."""
    floor: Obstacle | None
    """Rotated rectangle in floor metres (None without a calibration); angle in (-45, 45] deg."""
    cluster: int = 0
    """The smallest id among the obstacles of its cluster (components closer than ``cluster_distance_px``)."""


@dataclass(frozen=True)
class ObstacleDetection:
    """The obstacles and the intermediate images (for viewing)."""

    obstacles: tuple[DetectedObstacle, ...]
    gray: np.ndarray
    """uint8 (H, W) gray image."""
    threshold: np.ndarray
    """uint8 (H, W), 255 where gray > threshold."""
    eroded: np.ndarray
    """uint8 (H, W), the threshold image after erosion."""
    labels: np.ndarray
    """int32 (H, W): 0 background, k = pixels of obstacle id k (on the mask that was clustered)."""

    def clusters(self) -> dict[int, tuple[int, ...]]:
        """Cluster (its smallest obstacle id) -> the ids of the obstacles it groups."""
        groups: dict[int, list[int]] = {}
        for o in self.obstacles:
            groups.setdefault(o.cluster, []).append(o.id)
        return {k: tuple(v) for k, v in groups.items()}


def to_gray(image: np.ndarray) -> np.ndarray:
    """uint8 (H, W) gray from a uint8 BGR (H, W, 3), gray (H, W) or (H, W, 1) image."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        dtype = getattr(image, "dtype", type(image).__name__)
        raise BadInputError(f"image must be a uint8 array, got {dtype}", hint="pass 8-bit BGR or gray frames")
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 1:
        return image[:, :, 0]
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    raise BadInputError(
        f"image must be (H, W, 3) BGR or (H, W) gray, got shape {image.shape}", hint="drop the alpha channel"
    )


class _UnionFind:
    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, i: int) -> int:
        while self.parent[i] != i:
            self.parent[i] = self.parent[self.parent[i]]
            i = self.parent[i]
        return i

    def union(self, a: int, b: int) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.parent[max(ra, rb)] = min(ra, rb)


def cluster_components(mask: np.ndarray, distance_px: float) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], np.ndarray]:
    """Exact Euclidean clustering of the white pixels of ``mask`` (uint8 0/255).

    Returns ``(cc_labels (H, W) int32, cluster_of_component (n,) int, border points per
    component (list of (m, 2) int32 (x, y) arrays), boxes (n, 4) int (x0, y0, x1, y1) inclusive)``.
    Component 0 is the background; two components share a cluster iff a chain of components
    links them with pixel-centre gaps < distance_px.
    """
    n, cc = cv2.connectedComponentsWithAlgorithm(mask, 8, cv2.CV_32S, cv2.CCL_SPAGHETTI)
    cluster = np.arange(n)
    border: list[np.ndarray] = [np.empty((0, 2), dtype=np.int32) for _ in range(n)]
    boxes = np.zeros((n, 4), dtype=np.int64)
    if n <= 1:
        return cc, cluster, border, boxes
    contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    pieces: list[list[np.ndarray]] = [[] for _ in range(n)]
    for contour in contours:
        pts = contour.reshape(-1, 2)
        pieces[int(cc[pts[0, 1], pts[0, 0]])].append(pts)
    for k in range(1, n):
        border[k] = np.concatenate(pieces[k])
        boxes[k, :2] = border[k].min(axis=0)
        boxes[k, 2:] = border[k].max(axis=0)
    # candidate pairs: bounding boxes (of pixel centres) closer than the distance
    x0, y0, x1, y1 = (boxes[1:, i] for i in range(4))
    gap_x = np.maximum(0, np.maximum(x0[None, :] - x1[:, None], x0[:, None] - x1[None, :]))
    gap_y = np.maximum(0, np.maximum(y0[None, :] - y1[:, None], y0[:, None] - y1[None, :]))
    close = np.hypot(gap_x, gap_y) < distance_px
    ii, jj = np.nonzero(np.triu(close, k=1))
    uf = _UnionFind(n)
    trees: dict[int, Any] = {}  # cKDTree, imported only when two components are close (~0.2 s import)
    for i, j in zip((ii + 1).tolist(), (jj + 1).tolist(), strict=True):
        if uf.find(i) == uf.find(j):
            continue
        small, large = (i, j) if len(border[i]) <= len(border[j]) else (j, i)
        if large not in trees:
            from scipy.spatial import cKDTree

            trees[large] = cKDTree(border[large])
        dist, _ = trees[large].query(border[small], k=1, distance_upper_bound=distance_px)
        if np.any(dist < distance_px):
            uf.union(i, j)
    cluster = np.array([uf.find(k) for k in range(n)])
    return cc, cluster, border, boxes


def _normalized_rect(rect: tuple[Sequence[float], Sequence[float], float]) -> tuple[float, float, float, float, float]:
    """(cx, cy, size_x, size_y, angle_rad) of a cv2.minAreaRect with the angle in (-pi/4, pi/4]."""
    (cx, cy), (w, h), angle_deg = rect
    while angle_deg > 45.0:
        angle_deg -= 90.0
        w, h = h, w
    while angle_deg <= -45.0:
        angle_deg += 90.0
        w, h = h, w
    return cx, cy, w, h, math.radians(angle_deg)


def _floor_obstacle(obstacle_id: int, points_px: np.ndarray, calibration: Calibration) -> Obstacle:
    xy_mm = calibration.floor_from_pixel(points_px.astype(np.float64)) * 1000.0
    cx, cy, w, h, angle = _normalized_rect(cv2.minAreaRect(xy_mm.astype(np.float32)))
    centre_px = points_px.mean(axis=0)
    pixel_m = calibration.metres_per_pixel_at(centre_px)
    return Obstacle(
        id=obstacle_id,
        center_xy_m=(cx / 1000.0, cy / 1000.0),
        size_xy_m=(w / 1000.0 + pixel_m, h / 1000.0 + pixel_m),
        angle_rad=angle,
    )


def _covered_px(points: np.ndarray) -> float:
    """Area (px^2) of the rectangle a set of pixel centres (m, 2) covers: minAreaRect grown by 1 px."""
    (_, _), (w, h), _ = cv2.minAreaRect(points.astype(np.float32))
    return (w + 1.0) * (h + 1.0)


def _cut_angles(points: np.ndarray) -> list[float]:
    """Directions (rad, modulo 90 deg) worth cutting along: the ``minAreaRect``'s and the hull's long edges."""
    (_, _), _, angle_deg = cv2.minAreaRect(points.astype(np.float32))
    hull = cv2.approxPolyDP(cv2.convexHull(points.astype(np.int32)), 2.0, True).reshape(-1, 2).astype(np.float64)
    angles = [math.radians(angle_deg) % (math.pi / 2)]
    edges = np.roll(hull, -1, axis=0) - hull
    for (dx, dy) in edges[np.hypot(edges[:, 0], edges[:, 1]) >= CUT_EDGE_MIN_PX]:
        a = math.atan2(dy, dx) % (math.pi / 2)
        if all(min(abs(a - b), math.pi / 2 - abs(a - b)) > math.radians(3.0) for b in angles):
            angles.append(a)
    return angles


def _best_cut(points: np.ndarray, min_piece: int) -> tuple[np.ndarray, float] | None:
    """The guillotine cut that leaves the least covered area, along the directions of :func:`_cut_angles`.

    Each piece is measured by its extent in the cut's frame (an upper bound of its own
    rectangle). Returns (mask of the first piece, covered area of both) or None when no cut
    leaves two pieces of ``min_piece`` pixels.
    """
    best: tuple[np.ndarray, float] | None = None
    n = len(points)
    lo, hi = max(min_piece, 1), n - max(min_piece, 1)
    if lo > hi:
        return None
    for a in _cut_angles(points):
        axes = np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
        proj = points.astype(np.float64) @ axes.T
        for k in (0, 1):
            order = np.argsort(proj[:, k], kind="stable")
            along, across = proj[order, k], proj[order, 1 - k]
            lo_min, lo_max = np.minimum.accumulate(across), np.maximum.accumulate(across)
            hi_min = np.minimum.accumulate(across[::-1])[::-1]
            hi_max = np.maximum.accumulate(across[::-1])[::-1]
            # cut after index i (pieces [0, i], [i + 1, n)); only between distinct projections
            i = np.arange(lo - 1, hi)
            distinct = along[i + 1] - along[i] > 1e-9
            if not distinct.any():
                continue
            i = i[distinct]
            first = (along[i] - along[0] + 1.0) * (lo_max[i] - lo_min[i] + 1.0)
            second = (along[-1] - along[i + 1] + 1.0) * (hi_max[i + 1] - hi_min[i + 1] + 1.0)
            j = int(np.argmin(first + second))
            total = float(first[j] + second[j])
            if best is None or total < best[1]:
                mask = np.zeros(n, dtype=bool)
                mask[order[: i[j] + 1]] = True
                best = (mask, total)
    return best


def _cut_threshold_px(points: np.ndarray) -> tuple[float, float]:
    """(covered area of the points' rectangle, the least gain a cut must make), px^2."""
    (_, _), (w, h), _ = cv2.minAreaRect(points.astype(np.float32))
    whole = (w + 1.0) * (h + 1.0)
    return whole, max(SPLIT_MIN_GAIN * whole, 2.0 * (w + h + 2.0))


def _may_split(border_px: np.ndarray, area_px: int) -> bool:
    """Can any cut gain enough? Pieces cover at least their pixels, so not unless the rectangle
    round the component's contour covers that much more than its pixels (the cheap test first)."""
    whole, need = _cut_threshold_px(border_px)
    return whole - area_px >= need


def split_component(points: np.ndarray, min_piece: int, depth: int = SPLIT_MAX_DEPTH) -> list[np.ndarray]:
    """Pixel centres (m, 2) of one component -> pieces whose rectangles do not cover open floor.

    A piece is cut again while the best cut (:func:`_best_cut`) covers at least
    :data:`SPLIT_MIN_GAIN` of the piece's rectangle less, and more than one pixel along its
    perimeter (the rounding of a rasterised rectangle's edges, which no cut should chase).
    """
    if depth <= 0 or len(points) < 2 * max(min_piece, 1):
        return [points]
    whole, need = _cut_threshold_px(points)
    if whole - len(points) < need:
        return [points]
    cut = _best_cut(points, min_piece)
    if cut is None:
        return [points]
    mask, _ = cut
    pieces_area = _covered_px(points[mask]) + _covered_px(points[~mask])
    if whole - pieces_area < need:
        return [points]
    return split_component(points[mask], min_piece, depth - 1) + split_component(points[~mask], min_piece, depth - 1)


def detect_obstacles(
    image: np.ndarray, params: DetectionParams, calibration: Calibration | None = None
) -> ObstacleDetection:
    """Detect bright obstacles in a raw frame; floor rectangles when a calibration is given."""
    gray = to_gray(image)
    if calibration is not None:
        calibration.check_image(gray)
    _, thresh = cv2.threshold(gray, params.threshold, 255, cv2.THRESH_BINARY)
    k = max(int(params.erode_kernel_px), 1)
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
    eroded = cv2.erode(thresh, kernel) if k > 1 else thresh.copy()
    mask = cv2.dilate(eroded, kernel) if (params.restore_eroded and k > 1) else eroded
    cc, cluster, border, boxes = cluster_components(mask, float(params.cluster_distance_px))

    # every component large enough is an obstacle (or several pieces of one); sorted by top-left
    found = []
    for comp in range(1, len(cluster)):
        x0, y0 = boxes[comp, :2]
        x1, y1 = boxes[comp, 2:]
        inside = cc[y0 : y1 + 1, x0 : x1 + 1] == comp
        area = int(np.count_nonzero(inside))
        if area < params.min_area_px:
            continue
        whole_box = (int(x0), int(y0), int(x1 - x0 + 1), int(y1 - y0 + 1))
        pieces: list[np.ndarray] = []
        if _may_split(border[comp], area):
            ys, xs = np.nonzero(inside)
            pixels = np.column_stack((xs + x0, ys + y0)).astype(np.int32)
            pieces = split_component(pixels, max(int(params.min_area_px), 1))
        if len(pieces) <= 1:  # the component's own contour: as measured before pieces existed
            found.append(((int(y0), int(x0), 0), int(cluster[comp]), inside, whole_box, area, border[comp]))
            continue
        for p, piece in enumerate(pieces):
            px0, py0 = piece.min(axis=0)
            px1, py1 = piece.max(axis=0)
            sub = np.zeros((int(py1 - py0 + 1), int(px1 - px0 + 1)), dtype=bool)
            sub[piece[:, 1] - py0, piece[:, 0] - px0] = True
            box = (int(px0), int(py0), sub.shape[1], sub.shape[0])
            found.append(((int(py0), int(px0), p + 1), int(cluster[comp]), sub, box, len(piece), piece))
    found.sort(key=lambda item: item[0])

    labels = np.zeros(mask.shape, dtype=np.int32)
    first_of_cluster: dict[int, int] = {}
    obstacles = []
    for oid, (_, group, inside, bbox, area, pts) in enumerate(found, start=1):
        x, y, w, h = bbox
        labels[y : y + h, x : x + w][inside] = oid
        (rcx, rcy), (rw, rh), rang = cv2.minAreaRect(pts.astype(np.float32))
        obstacles.append(
            DetectedObstacle(
                id=oid,
                bbox_px=bbox,
                rotated_px=((float(rcx), float(rcy)), (float(rw), float(rh)), float(rang)),
                area_px=area,
                floor=_floor_obstacle(oid, pts, calibration) if calibration is not None else None,
                cluster=first_of_cluster.setdefault(group, oid),
            )
        )
    return ObstacleDetection(obstacles=tuple(obstacles), gray=gray, threshold=thresh, eroded=eroded, labels=labels)


# -- the chapter's success criterion -----------------------------------------------------------
@dataclass(frozen=True)
class ObstacleError:
    """How far a detected floor rectangle is from the true obstacle, relative to its size."""

    position_rel: float
    """Centre distance / the true obstacle's shorter side."""
    size_rel: float
    """Largest |detected side - true side| / true side (sides paired by orientation)."""
    angle_deg: float
    """Absolute rectangle angle difference modulo 90 deg."""

    def correct(self, tolerance: float) -> bool:
        """The chapter's criterion: position and size within ``tolerance`` (0.10)."""
        return self.position_rel <= tolerance and self.size_rel <= tolerance


def obstacle_error(detected: Obstacle, truth: Obstacle) -> ObstacleError:
    """Relative position and size error of ``detected`` against ``truth`` (both floor metres)."""
    dc = math.hypot(detected.center_xy_m[0] - truth.center_xy_m[0], detected.center_xy_m[1] - truth.center_xy_m[1])
    diff = math.degrees(detected.angle_rad - truth.angle_rad) % 180.0
    # sides of the detection swap roles when its rectangle is rotated by ~90 deg relative to the truth
    swapped = 45.0 < diff < 135.0
    dw, dh = detected.size_xy_m[::-1] if swapped else detected.size_xy_m
    tw, th = truth.size_xy_m
    size_rel = max(abs(dw - tw) / tw, abs(dh - th) / th)
    angle = diff % 90.0
    return ObstacleError(dc / min(tw, th), size_rel, min(angle, 90.0 - angle))
