"""Per-run tracking metrics (chapter 5.6): pure NumPy functions on arrays, floor metres.

Part of the core: replay computes them per run, and ``analysis/`` builds its statistics on them
(the core never imports ``analysis``).

Eq. 5.14: the error at path node i is ``100 * ||p_path,i - p_track,i|| / sqrt(U V)`` (% of
the map's geometric-mean size), U x V the map size.

Matching a node to the track (the chapter does not say how): node i is matched to the
frame where the track makes its closest approach to the node while passing it, searching
forward in time from the previous node's match: with m_0 = 0,

    b_i = argmin_{t >= m_{i-1}} ||track_t - node_{i+1}||      (b_N = last frame)
    m_i = argmin_{m_{i-1} <= t <= b_i} ||track_t - node_i||

so a track that passes node i+1 later cannot be matched to node i after that, and a path
that crosses itself does not match a node to a later pass. Frames where the track is NaN
(lost, not yet initialised) are skipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from sanav_replay.errors import BadInputError


def _xy(values: ArrayLike, what: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{what} must have shape (N, 2), got {arr.shape}")
    return arr


def map_scale_m(map_size_m: tuple[float, float]) -> float:
    """sqrt(U * V), the denominator of eq. 5.14."""
    u, v = map_size_m
    if u <= 0 or v <= 0:
        raise ValueError(f"map size must be positive, got {map_size_m}")
    return math.sqrt(u * v)


def match_nodes_to_track(nodes_xy_m: ArrayLike, track_xy_m: ArrayLike) -> np.ndarray:
    """Frame index (N,) matched to every node (see the module doc); -1 when the track is empty."""
    nodes, track = _xy(nodes_xy_m, "nodes_xy_m"), _xy(track_xy_m, "track_xy_m")
    valid = np.all(np.isfinite(track), axis=1)
    out = np.full(len(nodes), -1, dtype=np.int64)
    if not valid.any():
        return out
    t_all = np.flatnonzero(valid)
    pts = track[valid]
    start = 0  # index into t_all
    for i in range(len(nodes)):
        if i + 1 < len(nodes):
            d_next = np.hypot(*(pts[start:] - nodes[i + 1]).T)
            stop = start + int(np.argmin(d_next))
        else:
            stop = len(pts) - 1
        d = np.hypot(*(pts[start:stop + 1] - nodes[i]).T)
        m = start + int(np.argmin(d))
        out[i] = t_all[m]
        start = m
    return out


@dataclass(frozen=True, eq=False)
class NodeErrors:
    """Eq. 5.14 per path node."""

    matched_frame: np.ndarray
    """(N,) frame index matched to each node (-1: no track)."""
    error_m: np.ndarray
    """(N,) distance between the node and the matched track point, metres."""
    error_pct: np.ndarray
    """(N,) the same as % of sqrt(U V)."""

    @property
    def max_pct(self) -> float:
        return float(np.nanmax(self.error_pct)) if len(self.error_pct) else math.nan

    @property
    def mean_pct(self) -> float:
        return float(np.nanmean(self.error_pct)) if len(self.error_pct) else math.nan


def path_node_errors(nodes_xy_m: ArrayLike, track_xy_m: ArrayLike, map_size_m: tuple[float, float]) -> NodeErrors:
    """Eq. 5.14 of a track (KLT or KF) against the path nodes (e.g. the shape-aware path)."""
    nodes, track = _xy(nodes_xy_m, "nodes_xy_m"), _xy(track_xy_m, "track_xy_m")
    m = match_nodes_to_track(nodes, track)
    err = np.full(len(nodes), math.nan)
    ok = m >= 0
    err[ok] = np.hypot(*(track[m[ok]] - nodes[ok]).T)
    return NodeErrors(m, err, 100.0 * err / map_scale_m(map_size_m))


def node_errors_pct(nodes_xy_m: ArrayLike, track_xy_m: ArrayLike, map_size_m: tuple[float, float]) -> np.ndarray:
    """(N,) eq. 5.14 error % per node (shorthand for ``path_node_errors(...).error_pct``)."""
    return path_node_errors(nodes_xy_m, track_xy_m, map_size_m).error_pct


def truth_node_errors(nodes_xy_m: ArrayLike, track_xy_m: ArrayLike, truth_xy_m: ArrayLike,
                      map_size_m: tuple[float, float]) -> NodeErrors:
    """Tracking error at the nodes against simulator ground truth: the node is matched on the
    TRUE trajectory (closest approach, as above) and the error is ||track - truth|| there."""
    nodes, track, truth = _xy(nodes_xy_m, "nodes_xy_m"), _xy(track_xy_m, "track_xy_m"), _xy(truth_xy_m, "truth_xy_m")
    if track.shape != truth.shape:
        raise ValueError(f"track {track.shape} and truth {truth.shape} must have the same shape")
    m = match_nodes_to_track(nodes, truth)
    err = np.full(len(nodes), math.nan)
    ok = m >= 0
    err[ok] = np.hypot(*(track[m[ok]] - truth[m[ok]]).T)
    return NodeErrors(m, err, 100.0 * err / map_scale_m(map_size_m))


@dataclass(frozen=True, eq=False)
class TruthError:
    """Track against ground truth over all frames where the track is finite."""

    per_frame_m: np.ndarray
    """(T,) distance track - truth, NaN where the track is NaN."""
    rmse_m: float
    rmse_pct: float
    """RMSE as % of sqrt(U V)."""
    max_m: float
    frames_used: int


def truth_error(track_xy_m: ArrayLike, truth_xy_m: ArrayLike, map_size_m: tuple[float, float]) -> TruthError:
    track, truth = _xy(track_xy_m, "track_xy_m"), _xy(truth_xy_m, "truth_xy_m")
    if track.shape != truth.shape:
        raise ValueError(f"track {track.shape} and truth {truth.shape} must have the same shape")
    d = np.hypot(*(track - truth).T)
    ok = np.isfinite(d)
    rmse = float(np.sqrt(np.mean(d[ok] ** 2))) if ok.any() else math.nan
    return TruthError(d, rmse, 100.0 * rmse / map_scale_m(map_size_m),
                      float(d[ok].max()) if ok.any() else math.nan, int(ok.sum()))


def rmse_m(track_xy_m: ArrayLike, truth_xy_m: ArrayLike) -> float:
    """RMSE (m) of a track against ground truth over the frames where the track is finite."""
    track, truth = _xy(track_xy_m, "track_xy_m"), _xy(truth_xy_m, "truth_xy_m")
    d = np.hypot(*(track - truth).T)
    ok = np.isfinite(d)
    return float(np.sqrt(np.mean(d[ok] ** 2))) if ok.any() else math.nan


@dataclass(frozen=True, eq=False)
class VelocityProfile:
    """Velocity vs frames from a track: displacement between consecutive frames."""

    step_m: np.ndarray
    """(T-1,) displacement from frame k to k+1, metres (= speed in m per frame)."""
    dt_s: np.ndarray
    """(T-1,) time between the frames."""
    speed_m_s: np.ndarray
    """(T-1,) step_m / dt_s (NaN where dt <= 0)."""
    mean_speed_m_s: float


def velocity_profile(track_xy_m: ArrayLike, stamps_s: ArrayLike) -> VelocityProfile:
    track = _xy(track_xy_m, "track_xy_m")
    t = np.asarray(stamps_s, dtype=np.float64).reshape(-1)
    if t.shape[0] != track.shape[0]:
        raise ValueError(f"stamps_s has {t.shape[0]} values for {track.shape[0]} track points")
    step = np.hypot(*np.diff(track, axis=0).T)
    dt = np.diff(t)
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.where(dt > 0, step / np.where(dt > 0, dt, 1.0), math.nan)
    ok = np.isfinite(speed)
    return VelocityProfile(step, dt, speed, float(np.mean(speed[ok])) if ok.any() else math.nan)


def node_heading_changes_deg(nodes_xy_m: ArrayLike, initial_heading_rad: float | None = None) -> np.ndarray:
    """Signed heading change per node (Table 5.1), degrees, CCW positive; node 0 turns from
    ``initial_heading_rad`` (the start heading) when given. Owned by the planning package."""
    from sanav_replay.planning.smoothing import node_heading_changes_deg as owner

    return np.asarray(owner(np.asarray(nodes_xy_m, dtype=np.float64), initial_heading_rad))


def distance_to_polyline_m(points_xy_m: np.ndarray, polyline_xy_m: np.ndarray, *,
                           chunk: int = 1024) -> np.ndarray:
    """Distance (m) of each point (N, 2) to the polyline (M, 2), M >= 1: min over its segments.

    For segment a -> b: t = clip(((p - a) . (b - a)) / |b - a|^2, 0, 1), distance |p - a - t (b - a)|.
    """
    p = np.asarray(points_xy_m, dtype=float).reshape(-1, 2)
    q = np.asarray(polyline_xy_m, dtype=float).reshape(-1, 2)
    if q.shape[0] == 0:
        raise BadInputError("distance to an empty polyline", hint="the reference path needs >= 1 sample")
    if q.shape[0] == 1:
        return np.asarray(np.linalg.norm(p - q[0], axis=1))
    a, ab = q[:-1], q[1:] - q[:-1]
    ab2 = np.einsum("ij,ij->i", ab, ab)
    safe = np.where(ab2 > 0.0, ab2, 1.0)
    out = np.empty(p.shape[0])
    for s in range(0, p.shape[0], chunk):
        ap = p[s:s + chunk, None, :] - a[None, :, :]                      # (n, M-1, 2)
        t = np.clip(np.einsum("nmj,mj->nm", ap, ab) / safe, 0.0, 1.0) * (ab2 > 0.0)
        diff = ap - t[..., None] * ab[None, :, :]
        out[s:s + chunk] = np.sqrt(np.min(np.einsum("nmj,nmj->nm", diff, diff), axis=1))
    return out


REACH_TOLERANCE_M = 0.05
"""A node counts as reached when the run's progress along the node polyline comes within this
of it (m)."""

ON_PATH_M = 0.30
"""Trajectory samples farther than this from the node polyline (m) do not count as progress."""


def nodes_reached(nodes_xy_m: ArrayLike, executed_xy_m: ArrayLike, *, reached_goal: bool,
                  tolerance_m: float = REACH_TOLERANCE_M) -> int:
    """How many leading path nodes a run got as far as (nodes 0 .. k-1 reached, the rest not).

    A run that reached the goal reached every node. Otherwise every finite sample of the
    executed trajectory (ground truth when known, else the KF track) is projected onto its
    NEAREST segment of the node polyline; the run's progress is the largest arc length of
    those projections within ``ON_PATH_M`` of the polyline, and node i is reached iff its arc
    length s_i <= progress + tolerance_m. Nodes not reached are never scored.
    """
    nodes = _xy(nodes_xy_m, "nodes_xy_m")
    if reached_goal or len(nodes) == 0:
        return len(nodes)
    track = _xy(executed_xy_m, "executed_xy_m")
    track = track[np.all(np.isfinite(track), axis=1)]
    if len(track) == 0:
        return 0
    s_nodes = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(nodes, axis=0).T))])
    if len(nodes) == 1:
        near = np.hypot(*(track - nodes[0]).T).min() <= tolerance_m
        return int(near)
    a, ab = nodes[:-1], np.diff(nodes, axis=0)
    ab2 = np.einsum("ij,ij->i", ab, ab)
    safe = np.where(ab2 > 0.0, ab2, 1.0)
    ap = track[:, None, :] - a[None, :, :]                                        # (T, M-1, 2)
    t = np.clip(np.einsum("tmj,mj->tm", ap, ab) / safe, 0.0, 1.0) * (ab2 > 0.0)
    dist = np.hypot(*np.moveaxis(ap - t[..., None] * ab[None, :, :], -1, 0))      # (T, M-1)
    arc = s_nodes[:-1][None, :] + t * np.sqrt(ab2)[None, :]
    nearest = np.argmin(dist, axis=1)
    rows = np.arange(len(track))
    close = dist[rows, nearest] <= ON_PATH_M
    if not close.any():
        return 0
    progress = float(arc[rows, nearest][close].max())
    return int(np.sum(s_nodes <= progress + tolerance_m))
