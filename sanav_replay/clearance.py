"""Executed clearance of a run: how close the robot's body came to every obstacle and the wall.

Pure NumPy, no I/O; floor frame, metres, radians. The body is the oriented footprint L x B
(``robot.length_m`` along the heading, ``robot.breadth_m`` across) centred on the pose. It is
swept along the trajectory: between two consecutive valid frames the pose is interpolated
(x, y linearly, the heading along the shorter turn) so that no body point moves more than
``resolution_m`` between two samples (``|dxy| + R |dtheta|`` bounds that motion, R the
circumradius). At every sample the distance from the footprint to each obstacle rectangle
(convex polygon distance, 0 when they touch or overlap) and to the map boundary (the nearest
footprint corner to a wall line, 0 when a corner is on or outside it) is measured, and the
minima over the run are kept, with the frame and time of the closest approach.

Source: ``ground_truth`` (simulator poses against the scenario's true obstacles) when the log
has both; else ``kf_track`` (the Kalman track's position with the unicycle EKF's heading, the
controller's pose, against the sensed obstacles).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from sanav_replay.config import PlannerParams, RobotParams
from sanav_replay.world import Obstacle

SOURCE_GROUND_TRUTH = "ground_truth"
SOURCE_KF_TRACK = "kf_track"
BOUNDARY = "boundary"

RESOLUTION_M = 0.005
"""Default bound on body-point motion between two swept samples (m)."""

_CHUNK_PAIRS = 65536
"""Footprint-obstacle pairs measured per NumPy batch (bounds the temporaries to ~40 MB)."""


@dataclass(frozen=True)
class ObstacleClearance:
    """The closest approach of the body to one obstacle (or to the map boundary)."""

    obstacle_id: int
    """The obstacle's id; -1 for the map boundary."""
    clearance_m: float
    frame: int
    """Frame index (into the poses given) of the closest approach."""
    time_s: float
    """Time of the closest approach, seconds after the first pose."""


@dataclass(frozen=True, eq=False)
class ExecutedClearance:
    """A run's executed clearance (see the module doc); all distances metres."""

    source: str
    """``ground_truth`` or ``kf_track``."""
    closest_clearance_m: float
    """Least distance from the swept body to any obstacle or the boundary (NaN: no valid pose)."""
    closest_to: str
    """What it came closest to: ``obstacle <id>`` or ``boundary`` ('' without a valid pose)."""
    closest_frame: int
    """Frame index of the closest approach (-1 without a valid pose)."""
    closest_time_s: float
    """Its time, seconds after the first pose."""
    obstacle_clearance_m: float
    """Least distance to any obstacle (inf without obstacles)."""
    boundary: ObstacleClearance
    """Closest approach to the map boundary (obstacle_id -1)."""
    per_obstacle: tuple[ObstacleClearance, ...]
    """Closest approach to each obstacle, in the order given."""
    required_m: float
    """The clearance the run had to keep: planner.margin_m / 2."""
    frames_used: int
    """Frames with a finite pose."""
    per_frame_m: np.ndarray
    """(T,) clearance of the footprint at each frame's pose (obstacles and boundary; NaN where the
    pose is not finite); the swept minimum between frames is in ``closest_clearance_m``."""

    @property
    def ok(self) -> bool:
        """Kept at least ``required_m`` (a run without a valid pose is not judged: True)."""
        return not math.isfinite(self.closest_clearance_m) or self.closest_clearance_m >= self.required_m

    def to_dict(self) -> dict[str, Any]:
        """The summary (no per-frame series); non-finite floats as None."""
        def num(x: float) -> float | None:
            return x if math.isfinite(x) else None

        def item(c: ObstacleClearance) -> dict[str, Any]:
            return {"obstacle_id": c.obstacle_id, "clearance_m": num(c.clearance_m), "frame": c.frame,
                    "time_s": num(c.time_s)}

        return {
            "source": self.source, "closest_clearance_m": num(self.closest_clearance_m),
            "closest_to": self.closest_to, "closest_frame": self.closest_frame,
            "closest_time_s": num(self.closest_time_s), "obstacle_clearance_m": num(self.obstacle_clearance_m),
            "boundary": item(self.boundary), "per_obstacle": [item(c) for c in self.per_obstacle],
            "required_m": self.required_m, "ok": self.ok, "frames_used": self.frames_used,
        }


def _poses(poses_xyt: ArrayLike) -> np.ndarray:
    arr = np.asarray(poses_xyt, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"poses must have shape (T, 3) (x_m, y_m, theta_rad), got {arr.shape}")
    return arr


def swept_samples(poses_xyt: ArrayLike, length_m: float, breadth_m: float, *,
                  resolution_m: float = RESOLUTION_M) -> tuple[np.ndarray, np.ndarray]:
    """The poses at which the body is measured: ((S, 3) x, y, theta; (S,) fractional frame index).

    Every finite frame pose is a sample; between two consecutive finite poses a and b,
    ``n = ceil((|xy_b - xy_a| + R |dtheta|) / resolution_m)`` samples at fractions k / n,
    k = 0 .. n - 1, of the way from a to b (heading along the shorter turn).
    """
    if resolution_m <= 0:
        raise ValueError(f"resolution_m must be positive, got {resolution_m}")
    p = _poses(poses_xyt)
    valid = np.flatnonzero(np.all(np.isfinite(p), axis=1))
    if len(valid) == 0:
        return np.zeros((0, 3)), np.zeros(0)
    q = p[valid]
    dxy = np.diff(q[:, :2], axis=0)
    dth = np.remainder(np.diff(q[:, 2]) + math.pi, 2 * math.pi) - math.pi
    radius = math.hypot(length_m, breadth_m) / 2.0
    n = np.maximum(1, np.ceil((np.hypot(dxy[:, 0], dxy[:, 1]) + radius * np.abs(dth)) / resolution_m)).astype(np.int64)
    seg = np.repeat(np.arange(len(n)), n)
    frac = np.arange(len(seg)) - np.repeat(np.cumsum(n) - n, n)
    f = (frac / n[seg])[:, None]
    inner = np.column_stack([q[seg, :2] + f * dxy[seg], q[seg, 2] + f[:, 0] * dth[seg]])
    samples = np.vstack([inner, q[-1:]])
    index = np.concatenate([valid[seg] + f[:, 0] * (valid[seg + 1] - valid[seg]), valid[-1:]]).astype(np.float64)
    return samples, index


def footprints(poses_xyt: np.ndarray, length_m: float, breadth_m: float) -> np.ndarray:
    """(S, 4, 2) CCW corners of the L x B body at each (x, y, theta) pose, length along the heading."""
    c, s = np.cos(poses_xyt[:, 2]), np.sin(poses_xyt[:, 2])
    local = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * [length_m / 2.0, breadth_m / 2.0]
    x = poses_xyt[:, None, 0] + local[None, :, 0] * c[:, None] - local[None, :, 1] * s[:, None]
    y = poses_xyt[:, None, 1] + local[None, :, 0] * s[:, None] + local[None, :, 1] * c[:, None]
    return np.stack([x, y], axis=-1)


def _point_edge_min(points: np.ndarray, polys: np.ndarray) -> np.ndarray:
    """Least distance from each of the (P, V, 2) points to the edges of the (P, W, 2) polygons, (P,)."""
    a = polys
    ab = np.roll(polys, -1, axis=1) - a                                  # (P, W, 2)
    ap = points[:, :, None, :] - a[:, None, :, :]                         # (P, V, W, 2)
    den = np.einsum("pwj,pwj->pw", ab, ab)
    t = np.clip(np.einsum("pvwj,pwj->pvw", ap, ab) / np.where(den > 0, den, 1.0)[:, None, :], 0.0, 1.0)
    d = ap - t[..., None] * ab[:, None, :, :]
    return np.sqrt(np.einsum("pvwj,pvwj->pvw", d, d).min(axis=(1, 2)))


def _separated(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(P,) True where the convex (P, V, 2) and (P, W, 2) polygons have a separating axis."""
    out = np.zeros(len(a), dtype=bool)
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=1) - poly
        normals = np.stack([-edges[..., 1], edges[..., 0]], axis=-1)      # (P, E, 2)
        pa = np.einsum("pvj,pej->pve", a, normals)
        pb = np.einsum("pvj,pej->pve", b, normals)
        gap = (pa.max(axis=1) < pb.min(axis=1)) | (pb.max(axis=1) < pa.min(axis=1))
        out |= gap.any(axis=1)
    return out


def pair_distances_m(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(P,) distance between the convex polygons a[i] (P, V, 2) and b[i] (P, W, 2), 0 where they
    touch or overlap: the least vertex-edge distance either way, unless no axis separates them."""
    out = np.empty(len(a))
    for lo in range(0, len(a), _CHUNK_PAIRS):
        x, y = a[lo:lo + _CHUNK_PAIRS], b[lo:lo + _CHUNK_PAIRS]
        d = np.minimum(_point_edge_min(x, y), _point_edge_min(y, x))
        out[lo:lo + _CHUNK_PAIRS] = np.where(_separated(x, y), d, 0.0)
    return out


def polygon_distances_m(shapes: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """(S, K) distances between each of (S, V, 2) convex shapes and each of (K, W, 2) convex
    polygons (0 where they touch or overlap)."""
    s_count, k_count = len(shapes), len(obstacles)
    if s_count == 0 or k_count == 0:
        return np.empty((s_count, k_count))
    a = np.repeat(shapes, k_count, axis=0)
    b = np.tile(obstacles, (s_count, 1, 1))
    return pair_distances_m(a, b).reshape(s_count, k_count)


def point_polygon_distances_m(points: np.ndarray, polys: np.ndarray) -> np.ndarray:
    """(N, K) distance from each of (N, 2) points to each of (K, W, 2) convex CCW polygons, 0 inside."""
    a = polys[None, :, :, :]
    ab = np.roll(polys, -1, axis=1)[None] - a                              # (1, K, W, 2)
    ap = points[:, None, None, :] - a                                       # (N, K, W, 2)
    den = np.einsum("nkwj,nkwj->nkw", ab, ab)
    t = np.clip(np.einsum("nkwj,nkwj->nkw", ap, ab) / np.where(den > 0, den, 1.0), 0.0, 1.0)
    d = ap - t[..., None] * ab
    inside = np.all(ab[..., 0] * ap[..., 1] - ab[..., 1] * ap[..., 0] >= 0.0, axis=2)
    return np.where(inside, 0.0, np.sqrt(np.einsum("nkwj,nkwj->nkw", d, d).min(axis=2, initial=np.inf)))


def boundary_distances_m(shapes: np.ndarray, map_size_m: tuple[float, float]) -> np.ndarray:
    """(S,) distance of each shape's nearest corner to the map's walls (x=0, x=U, y=0, y=V),
    0 where a corner is on or outside the map."""
    u, v = map_size_m
    x, y = shapes[..., 0], shapes[..., 1]
    return np.asarray(np.clip(np.minimum.reduce([x, u - x, y, v - y]).min(axis=1), 0.0, None))


def _pruned_distances_m(samples: np.ndarray, shapes: np.ndarray, obs: np.ndarray, map_size_m: tuple[float, float],
                        length_m: float, breadth_m: float, frame_rows: np.ndarray) -> np.ndarray:
    """(S, K) body-obstacle distances, exact where they can be a minimum the result reports (each
    obstacle's least over the samples; each frame's least over the obstacles and the boundary),
    inf elsewhere. With dp the distance from the body's centre to the obstacle, the body's
    distance lies in [dp - R, dp - r] (R, r the circumscribed and inscribed radii), so a pair whose
    lower bound exceeds the least upper bound of its obstacle (or of its frame) cannot be one."""
    out = np.full((len(samples), len(obs)), np.inf)
    if len(obs) == 0:
        return out
    dp = point_polygon_distances_m(samples[:, :2], obs)
    lower = np.maximum(dp - math.hypot(length_m, breadth_m) / 2.0, 0.0)
    upper = np.maximum(dp - min(length_m, breadth_m) / 2.0, 0.0)
    need = lower <= upper.min(axis=0, keepdims=True)
    frame_best = np.minimum(upper.min(axis=1), boundary_distances_m(shapes, map_size_m))
    need |= frame_rows[:, None] & (lower <= frame_best[:, None])
    rows, cols = np.nonzero(need)
    out[rows, cols] = pair_distances_m(shapes[rows], obs[cols])
    return out


def executed_clearance(poses_xyt: ArrayLike, stamps_s: ArrayLike, obstacles: Sequence[Obstacle],
                       map_size_m: tuple[float, float], *, length_m: float, breadth_m: float,
                       required_m: float, source: str, resolution_m: float = RESOLUTION_M) -> ExecutedClearance:
    """The executed clearance of a run (module doc): ``poses_xyt`` (T, 3) x_m, y_m, theta_rad per
    frame (NaN rows are skipped), ``stamps_s`` (T,) frame times in seconds (times are reported
    from the first one), ``required_m`` the clearance to keep (planner.margin_m / 2)."""
    p = _poses(poses_xyt)
    stamps = np.asarray(stamps_s, dtype=np.float64).reshape(-1)
    if len(stamps) != len(p):
        raise ValueError(f"stamps_s has {len(stamps)} values for {len(p)} poses")
    samples, index = swept_samples(p, length_m, breadth_m, resolution_m=resolution_m)
    obs = np.array([o.corners_m() for o in obstacles]).reshape(-1, 4, 2)
    per_frame = np.full(len(p), np.nan)
    nan_item = ObstacleClearance(-1, math.nan, -1, math.nan)
    if len(samples) == 0:
        return ExecutedClearance(source, math.nan, "", -1, math.nan, math.inf, nan_item,
                                 tuple(ObstacleClearance(o.id, math.nan, -1, math.nan) for o in obstacles),
                                 required_m, 0, per_frame)
    shapes = footprints(samples, length_m, breadth_m)
    frame_rows = index == np.round(index)
    dist = np.column_stack([_pruned_distances_m(samples, shapes, obs, map_size_m, length_m, breadth_m, frame_rows),
                            boundary_distances_m(shapes, map_size_m)])
    t0 = stamps[0] if len(stamps) else 0.0

    def at(sample: int) -> tuple[int, float]:
        f = index[sample]
        lo = int(math.floor(f))
        hi = min(lo + 1, len(stamps) - 1)
        return int(round(f)), float(stamps[lo] + (f - lo) * (stamps[hi] - stamps[lo]) - t0)

    items = []
    for k in range(dist.shape[1]):
        j = int(np.argmin(dist[:, k]))
        frame, time_s = at(j)
        items.append(ObstacleClearance(obstacles[k].id if k < len(obstacles) else -1, float(dist[j, k]), frame, time_s))
    nearest = dist.min(axis=1)
    best = int(np.argmin(nearest))
    best_k = int(np.argmin(dist[best]))
    frame, time_s = at(best)
    exact = np.flatnonzero(frame_rows)
    exact = exact[np.all(np.isfinite(p[index[exact].astype(np.int64)]), axis=1)]
    per_frame[index[exact].astype(np.int64)] = nearest[exact]
    return ExecutedClearance(
        source=source, closest_clearance_m=float(nearest[best]),
        closest_to=BOUNDARY if best_k == len(obstacles) else f"obstacle {obstacles[best_k].id}",
        closest_frame=frame, closest_time_s=time_s,
        obstacle_clearance_m=float(dist[:, :-1].min()) if len(obstacles) else math.inf,
        boundary=items[-1], per_obstacle=tuple(items[:-1]), required_m=required_m,
        frames_used=int(np.all(np.isfinite(p), axis=1).sum()), per_frame_m=per_frame,
    )


def run_clearance(*, stamps_s: ArrayLike, map_size_m: tuple[float, float], robot: RobotParams,
                  planner: PlannerParams, truth_xyt: np.ndarray | None = None,
                  truth_obstacles: Sequence[Obstacle] | None = None, track_xyt: np.ndarray | None = None,
                  sensed_obstacles: Sequence[Obstacle] | None = None) -> ExecutedClearance | None:
    """A run's executed clearance from the best source it has: ground truth (``truth_xyt``
    (T, 3) against ``truth_obstacles``) when both are there and a pose is finite, else the
    track (``track_xyt`` (T, 3): KF position, EKF heading) against ``sensed_obstacles``;
    None when neither is known. Body L x B from ``robot``, required clearance margin / 2."""
    kwargs: dict[str, Any] = {"length_m": robot.length_m, "breadth_m": robot.breadth_m,
                              "required_m": planner.margin_m / 2.0}
    if (truth_xyt is not None and truth_obstacles is not None
            and np.all(np.isfinite(truth_xyt), axis=1).any()):
        return executed_clearance(truth_xyt, stamps_s, truth_obstacles, map_size_m, source=SOURCE_GROUND_TRUTH,
                                  **kwargs)
    if track_xyt is not None and sensed_obstacles is not None:
        return executed_clearance(track_xyt, stamps_s, sensed_obstacles, map_size_m, source=SOURCE_KF_TRACK,
                                  **kwargs)
    return None


def predicted_clearance_m(pose_xyt: tuple[float, float, float], v_m_s: float, omega_rad_s: float,
                          horizon_s: float, obstacles: Sequence[Obstacle], map_size_m: tuple[float, float], *,
                          length_m: float, breadth_m: float, steps: int = 4,
                          at_least_m: float | None = None) -> tuple[float, float]:
    """(now, ahead): the body's clearance (m) to the obstacles and the boundary at ``pose_xyt``, and
    the least clearance over the next ``horizon_s`` seconds if the robot drives the twist (v, omega)
    from there (unicycle, integrated exactly at ``steps`` equal steps; a turn sweeps its corners
    through the swept samples between them). ``at_least_m``: when a cheap bound (the centre's
    distance less the circumradius and the path length |v| horizon) shows ``ahead`` is at least
    this, that bound is returned for both instead (lower bounds; a frame far from everything
    costs a few microseconds)."""
    x0, y0, th0 = pose_xyt
    if at_least_m is not None:
        bound = _centre_clearance_m(x0, y0, obstacles, map_size_m) - math.hypot(length_m, breadth_m) / 2.0
        if bound - abs(v_m_s) * horizon_s >= at_least_m:
            return bound, bound - abs(v_m_s) * horizon_s
    t = np.linspace(0.0, horizon_s, steps + 1)
    th = th0 + omega_rad_s * t
    if abs(omega_rad_s) > 1e-9:
        x = x0 + v_m_s / omega_rad_s * (np.sin(th) - math.sin(th0))
        y = y0 - v_m_s / omega_rad_s * (np.cos(th) - math.cos(th0))
    else:
        x, y = x0 + v_m_s * t * math.cos(th0), y0 + v_m_s * t * math.sin(th0)
    samples, index = swept_samples(np.column_stack([x, y, th]), length_m, breadth_m)
    shapes = footprints(samples, length_m, breadth_m)
    obs = np.array([o.corners_m() for o in obstacles]).reshape(-1, 4, 2)
    d = np.minimum(polygon_distances_m(shapes, obs).min(axis=1, initial=math.inf),
                   boundary_distances_m(shapes, map_size_m))
    return float(d[0]), float(d[1:].min()) if len(d) > 1 else float(d[0])


def _centre_clearance_m(x: float, y: float, obstacles: Sequence[Obstacle], map_size_m: tuple[float, float]) -> float:
    """Distance (m) from the point (x, y) to the nearest obstacle rectangle or map wall (plain
    floats: this runs every frame)."""
    u, v = map_size_m
    best = min(x, u - x, y, v - y)
    for o in obstacles:
        c, s = math.cos(o.angle_rad), math.sin(o.angle_rad)
        dx, dy = x - o.center_xy_m[0], y - o.center_xy_m[1]
        lx = abs(dx * c + dy * s) - o.size_xy_m[0] / 2.0
        ly = abs(-dx * s + dy * c) - o.size_xy_m[1] / 2.0
        best = min(best, math.hypot(max(lx, 0.0), max(ly, 0.0)))
    return best
