"""The chapter's figures as PNG files, drawn with matplotlib's Agg canvas (no pyplot, no GUI).

Each ``fig_xxx(tables..., out_path, ...)`` draws one figure from the tidy tables of
``analysis.tables`` and returns the path written. ``render_figures`` draws every figure of
every scenario into a folder and returns their captions for the report.

Positions are floor-frame metres (origin at the map's lower-left corner, x along U, y along V).
PNGs carry no software-version metadata, so the same tables give the same bytes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon, Rectangle
from matplotlib.ticker import MaxNLocator

from analysis.stats import AnalysisStats
from analysis.tables import (
    AnalysisTables,
    FramesCol,
    NodeErrorsCol,
    PathKind,
    PathsCol,
    RunsCol,
    TableName,
    Tracker,
    TrackStatus,
    scored_mask,
    validate_table,
)
from sanav_replay.errors import BadInputError

DPI = 110
TRACKER_STYLE = {
    Tracker.KLT: {"color": "#d62728", "marker": "o", "label": "KLT"},
    Tracker.KF: {"color": "#1f77b4", "marker": "s", "label": "Kalman filter (KF)"},
}
TRIAL_COLORS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02", "#a6761d", "#666666")
TRIAL_DASHES: tuple[object, ...] = ("-", (0, (6, 3)), (0, (1, 2)), (0, (6, 2, 1, 2)), (0, (3, 3)))
TRIAL_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
ERROR_AXIS_LABEL = "error (% of $\\sqrt{U\\,V}$, eq. 5.14)"


@dataclass(frozen=True)
class BlockedGap:
    """A gap too narrow for the robot, from the planner's gap report: closest points (floor m)."""

    a_xy_m: tuple[float, float]
    b_xy_m: tuple[float, float]
    width_m: float
    label: str
    """e.g. '0.21 m between obstacles 1 and 2'."""


@dataclass(frozen=True)
class MapGeometry:
    """What the map figure needs besides the paths: map size and obstacle rectangles (floor m)."""

    map_size_m: tuple[float, float]
    """(U, V): map length along x and breadth along y, m."""
    obstacle_corners_m: tuple[np.ndarray, ...] = ()
    """Each obstacle's corners, an array of shape (4, 2) (e.g. ``Obstacle.corners_m()``)."""
    goal_xy_m: tuple[float, float] | None = None
    """The task's goal (drawn there, not at the last plan node: that is a cell centroid)."""
    start_xy_m: tuple[float, float] | None = None
    """Where the robot started (truth, else the first tracked position)."""
    blocked_gaps: tuple[BlockedGap, ...] = ()
    """Gaps the planner reported closed (drawn when there is no path)."""

    def __post_init__(self) -> None:
        u, v = self.map_size_m
        if not (u > 0 and v > 0):
            raise BadInputError(f"map size {self.map_size_m} m must be positive")
        for i, c in enumerate(self.obstacle_corners_m):
            if np.asarray(c).shape != (4, 2):
                raise BadInputError(f"obstacle {i} corners have shape {np.asarray(c).shape}",
                                    hint="expected (4, 2) floor metres, e.g. Obstacle.corners_m()")


@dataclass(frozen=True)
class FigureFile:
    """A rendered figure: a short name (file stem), its path, a caption and its scenario (or None)."""

    name: str
    path: Path
    caption: str
    scenario: str | None = None


def _new_figure(width_in: float, height_in: float) -> Figure:
    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, out_path: Path | str) -> Path:
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png", dpi=DPI, metadata={"Software": None})
    return out


def _rows_of(df: pd.DataFrame, name: TableName, scenario: str) -> pd.DataFrame:
    table = validate_table(df, name)
    rows = table[table["scenario"] == scenario]
    if rows.empty:
        known = ", ".join(dict.fromkeys(table["scenario"])) or "none"
        raise BadInputError(f"{name} table has no rows for scenario {scenario!r}",
                            hint=f"scenarios in it: {known}")
    return rows


def _grid(n: int, max_cols: int = 3) -> tuple[int, int]:
    cols = min(max(n, 1), max_cols)
    return math.ceil(max(n, 1) / cols), cols


def fig_error_vs_node(node_errors: pd.DataFrame, out_path: Path | str, *, scenario: str) -> Path:
    """Figures 5.10/5.11: error % vs node, one subplot per trial (a, b, c, ...), KLT and KF lines."""
    rows = _rows_of(node_errors, TableName.NODE_ERRORS, scenario)
    trials = sorted(int(t) for t in rows[NodeErrorsCol.TRIAL].unique())
    nrows, ncols = _grid(len(trials))
    fig = _new_figure(max(6.5, 4.3 * ncols), 3.4 * nrows + 0.6)
    axes = fig.subplots(nrows, ncols, sharey=True, squeeze=False).ravel()
    for i, (ax, trial) in enumerate(zip(axes, trials, strict=False)):
        sub = rows[rows[NodeErrorsCol.TRIAL] == trial]
        means = []
        for tracker in Tracker:
            t = sub[sub[NodeErrorsCol.TRACKER] == tracker.value].sort_values(NodeErrorsCol.NODE.value)
            style = TRACKER_STYLE[tracker]
            ax.plot(t[NodeErrorsCol.NODE], t[NodeErrorsCol.ERROR_PCT], color=style["color"],
                    marker=style["marker"], markersize=4, linewidth=1.5, label=style["label"])
            scored = t[scored_mask(t)][NodeErrorsCol.ERROR_PCT]  # the start node is drawn, not averaged
            means.append(f"{style['label'].split(' ')[0]} "
                         + (f"{scored.mean():.1f} %" if scored.notna().any() else "-"))
        letter = chr(ord("a") + i) if i < 26 else str(i)
        ax.set_title(f"({letter}) trial {trial}", fontsize=11)
        ax.text(0.98, 0.97, "mean past the start: " + ", ".join(means), transform=ax.transAxes, ha="right", va="top",
                fontsize=8, bbox={"facecolor": "white", "edgecolor": "0.8", "alpha": 0.85})
        ax.set_xlabel("node along the shape-aware path (0 = start)")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, alpha=0.3)
        ax.set_ylim(bottom=0.0)
    for ax in axes[: len(trials)][::ncols]:
        ax.set_ylabel(ERROR_AXIS_LABEL)
    for ax in axes[len(trials):]:
        ax.set_visible(False)
    ymax = float(np.nanmax(rows[NodeErrorsCol.ERROR_PCT])) if rows[NodeErrorsCol.ERROR_PCT].notna().any() else 1.0
    axes[0].set_ylim(0.0, 1.22 * max(ymax, 1e-6))
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=2, frameon=False)
    fig.suptitle(f"{scenario}: tracking error at the path nodes, KLT vs KF", fontsize=12)
    return _save(fig, out_path)


def fig_velocity_vs_frames(frames: pd.DataFrame, out_path: Path | str, *, scenario: str,
                           rolling_frames: int = 15) -> Path:
    """Velocity vs frame index, trials overlaid: m/frame (top) and m/s (bottom, uneven frame rate).

    Raw per-frame values are drawn faint; the bold line is a centred ``rolling_frames`` mean.
    """
    rows = _rows_of(frames, TableName.FRAMES, scenario)
    fig = _new_figure(8.0, 5.6)
    ax_f, ax_s = fig.subplots(2, 1, sharex=True)
    for i, (trial, sub) in enumerate(rows.groupby(FramesCol.TRIAL.value, sort=True)):
        sub = sub.sort_values(FramesCol.FRAME.value)
        color = TRIAL_COLORS[i % len(TRIAL_COLORS)]
        for ax, col in ((ax_f, FramesCol.VELOCITY_M_PER_FRAME), (ax_s, FramesCol.VELOCITY_M_S)):
            # raw per-frame values faint, a centred rolling mean bold (per-frame velocity is noisy)
            ax.plot(sub[FramesCol.FRAME], sub[col], color=color, linewidth=0.6, alpha=0.3,
                    label="_nolegend_")
            rolled = sub[col].rolling(rolling_frames, center=True, min_periods=1).mean()
            ax.plot(sub[FramesCol.FRAME], rolled, color=color, linewidth=1.8, label=f"trial {trial}")
        lost = sub[sub[FramesCol.STATUS] == TrackStatus.LOST.value]
        ax_f.plot(lost[FramesCol.FRAME], lost[FramesCol.VELOCITY_M_PER_FRAME], linestyle="none",
                  marker="x", markersize=3, alpha=0.6, color=color, label="_nolegend_")
    ax_f.set_ylabel("velocity (m/frame)")
    ax_s.set_ylabel("velocity (m/s)")
    ax_s.set_xlabel("frame")
    ax_f.set_title(f"displacement between consecutive frames; faint: raw, bold: {rolling_frames}-frame "
                   "mean, x: track lost", fontsize=9)
    ax_s.set_title("the same displacement over each frame's capture interval", fontsize=9)
    for ax in (ax_f, ax_s):
        ax.grid(True, alpha=0.3)
        ax.set_ylim(bottom=0.0)
    handles, labels = ax_f.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", fontsize=8, ncols=4, frameon=False)  # off the lines
    fig.suptitle(f"{scenario}: robot velocity vs frames (Kalman-filtered track)", fontsize=12)
    return _save(fig, out_path)


def has_clearance(frames: pd.DataFrame, scenario: str) -> bool:
    """Does the frames table hold an executed clearance for any frame of ``scenario``?"""
    if FramesCol.CLEARANCE_M.value not in frames.columns:
        return False
    rows = frames[frames[FramesCol.SCENARIO] == scenario]
    return bool(np.isfinite(rows[FramesCol.CLEARANCE_M].to_numpy(dtype=float)).any())


def fig_clearance_along_path(frames: pd.DataFrame, runs: pd.DataFrame, out_path: Path | str, *,
                             scenario: str) -> Path:
    """Executed clearance (m) of the body at each frame against the distance driven (m, along the
    true path, else the KF track), trials overlaid; the dashed line is margin / 2, the marker each
    trial's closest approach (swept between frames, so it can lie below its frames' curve)."""
    rows = _rows_of(frames, TableName.FRAMES, scenario)
    fig = _new_figure(8.0, 4.2)
    ax = fig.subplots()
    required = set()
    for i, (trial, sub) in enumerate(rows.groupby(FramesCol.TRIAL.value, sort=True)):
        sub = sub.sort_values(FramesCol.FRAME.value)
        truth = sub[[FramesCol.TRUTH_X_M.value, FramesCol.TRUTH_Y_M.value]].to_numpy(dtype=float)
        kf = sub[[FramesCol.KF_X_M.value, FramesCol.KF_Y_M.value]].to_numpy(dtype=float)
        xy = truth if np.isfinite(truth).all(axis=1).any() else kf
        ok = np.isfinite(xy).all(axis=1)
        step = np.zeros(len(xy))
        idx = np.flatnonzero(ok)
        step[idx[1:]] = np.hypot(*np.diff(xy[idx], axis=0).T)
        s_m = np.cumsum(step)
        c = sub[FramesCol.CLEARANCE_M].to_numpy(dtype=float)
        color = TRIAL_COLORS[i % len(TRIAL_COLORS)]
        ax.plot(s_m[ok], c[ok], color=color, linewidth=1.4, label=f"trial {trial}")
        run = runs[(runs[RunsCol.SCENARIO] == scenario) & (runs[RunsCol.TRIAL] == trial)]
        if len(run) and RunsCol.CLEARANCE_M.value in run.columns:
            r = run.iloc[0]
            closest, t_s = float(r[RunsCol.CLEARANCE_M]), float(r[RunsCol.CLEARANCE_T_S])
            required.add(float(r[RunsCol.CLEARANCE_REQUIRED_M]))
            if np.isfinite(closest) and np.isfinite(t_s):
                at = int(np.argmin(np.abs(sub[FramesCol.T_S].to_numpy(dtype=float) - t_s)))
                ax.plot([s_m[at]], [closest], marker="v", color=color, markersize=7, linestyle="none",
                        label=f"_closest {trial}")
                ax.annotate(f"{closest:.3f} m ({r[RunsCol.CLEARANCE_TO]})", (s_m[at], closest), fontsize=7,
                            xytext=(4, -10), textcoords="offset points", color=color)
    for req in sorted(required):
        ax.axhline(req, color="black", linestyle="--", linewidth=1.0, label=f"margin/2 = {req:.3f} m")
    ax.set_xlabel("distance driven (m)")
    ax.set_ylabel("clearance (m)")
    top = 8 * max(required) if required else None  # the close range is what matters; open floor is cut
    ax.set_ylim(0.0, top)
    ax.grid(True, alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", fontsize=8, ncols=4, frameon=False)  # off the lines
    ax.set_title("least distance of the L x B body to any obstacle or the map boundary\n(axis cut at "
                 "8 x margin/2; v: the run's closest approach)", fontsize=9)
    fig.suptitle(f"{scenario}: executed clearance along the path", fontsize=12)
    return _save(fig, out_path)


def _plot_path(ax: Axes, xy: np.ndarray, **kw: object) -> None:
    if len(xy):
        ax.plot(xy[:, 0], xy[:, 1], **kw)  # type: ignore[arg-type]


def fig_paths_on_map(paths: pd.DataFrame, geometry: MapGeometry, out_path: Path | str, *,
                     scenario: str, show_truth: bool = False) -> Path:
    """Figures 5.6/5.7: obstacles, the A* and shape-aware plans and every trial's executed path.

    The plans drawn are the first trial's; a later trial whose shape-aware plan differs gets
    its own dashed line. Equal aspect, axes in metres.
    """
    u, v = geometry.map_size_m
    fig = _new_figure(8.6, 8.0 * v / u + 1.9)
    ax = fig.subplots()
    draw_paths_on_map(ax, paths, geometry, scenario=scenario, show_truth=show_truth)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", fontsize=8, ncols=3, frameon=False)
    return _save(fig, out_path)


def draw_paths_on_map(ax: Axes, paths: pd.DataFrame, geometry: MapGeometry, *, scenario: str,
                      show_truth: bool = False) -> Axes:
    """The map of :func:`fig_paths_on_map` on ``ax``: line labels name what each line is
    ('goal', 'start', 'executed (KF), trial N', 'gap too narrow for the robot')."""
    rows = _rows_of(paths, TableName.PATHS, scenario)

    def xy(kind: PathKind, trial: int) -> np.ndarray:
        p = rows[(rows[PathsCol.KIND] == kind.value) & (rows[PathsCol.TRIAL] == trial)]
        return p.sort_values(PathsCol.SEQ.value)[[PathsCol.X_M.value, PathsCol.Y_M.value]].to_numpy(float)

    u, v = geometry.map_size_m
    ax.add_patch(Rectangle((0, 0), u, v, facecolor="#f7f7f7", edgecolor="black", linewidth=1.5, zorder=0))
    for i, corners in enumerate(geometry.obstacle_corners_m):
        ax.add_patch(Polygon(np.asarray(corners), closed=True, facecolor="0.45", edgecolor="0.2",
                             label="obstacle" if i == 0 else "_nolegend_", zorder=1))
    trials = sorted(int(t) for t in rows[PathsCol.TRIAL].unique())
    first = trials[0]
    astar = xy(PathKind.ASTAR, first)
    plan = xy(PathKind.SHAPE_AWARE, first)
    _plot_path(ax, astar, color="#ff7f0e", linestyle="--", marker=".", linewidth=1.6, label="A* plan", zorder=4.5)
    _plot_path(ax, plan, color="#2ca02c", marker="o", markersize=4, linewidth=2.0,
               label=f"shape-aware plan (trial {first})", zorder=4)
    _plot_path(ax, xy(PathKind.SMOOTHED, first), color="#98df8a", linewidth=4.0, alpha=0.6,
               label="smoothed plan", zorder=2)
    for t in trials[1:]:
        other = xy(PathKind.SHAPE_AWARE, t)
        if len(other) and not np.array_equal(other, plan):
            _plot_path(ax, other, color="#2ca02c", linestyle=":", marker="o", markersize=3, linewidth=1.2,
                       label=f"shape-aware plan (trial {t}, differs)", zorder=4)
    for i, t in enumerate(trials):
        color = TRIAL_COLORS[i % len(TRIAL_COLORS)]
        executed = xy(PathKind.EXECUTED_KF, t)
        # trials usually overlap within millimetres: each gets its own dash pattern and marker,
        # markers staggered along the path so they do not sit on one another
        every = max(1, len(executed) // 12)
        _plot_path(ax, executed, color=color, linewidth=1.4, linestyle=TRIAL_DASHES[i % len(TRIAL_DASHES)],
                   marker=TRIAL_MARKERS[i % len(TRIAL_MARKERS)], markersize=6, markerfacecolor="none",
                   markevery=(min(len(executed) - 1, i * every // max(len(trials), 1)), every) if len(executed) else None,
                   label=f"executed (KF), trial {t}", zorder=5)
        if show_truth:
            _plot_path(ax, xy(PathKind.TRUTH, t), color=color, linewidth=0.8, linestyle=":",
                       label=f"ground truth, trial {t}", zorder=5)
    ref = plan if len(plan) else astar
    start = geometry.start_xy_m if geometry.start_xy_m is not None else (tuple(ref[0]) if len(ref) else None)
    goal = geometry.goal_xy_m if geometry.goal_xy_m is not None else (tuple(ref[-1]) if len(ref) else None)
    if start is not None:
        ax.plot(*start, marker="^", markersize=11, color="black", linestyle="none", label="start", zorder=6)
    if goal is not None:
        ax.plot(*goal, marker="*", markersize=15, color="gold", markeredgecolor="black",
                linestyle="none", label="goal", zorder=6)
    for k, g in enumerate(geometry.blocked_gaps):
        (xa, ya), (xb, yb) = g.a_xy_m, g.b_xy_m
        ax.plot([xa, xb], [ya, yb], color="red", linewidth=3.0, solid_capstyle="butt", zorder=7,
                label="gap too narrow for the robot" if k == 0 else "_nolegend_")
        ax.annotate(f"{g.width_m:.2f} m", ((xa + xb) / 2, (ya + yb) / 2), xytext=(6, 6),
                    textcoords="offset points", fontsize=9, color="red", fontweight="bold", zorder=8,
                    bbox={"facecolor": "white", "edgecolor": "red", "alpha": 0.85, "pad": 1.5})
    ax.set_xlim(-0.05, u + 0.05)
    ax.set_ylim(-0.05, v + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.25)
    ax.set_title(f"{scenario}: " + ("no path: obstacles, start, goal and the blocking gaps"
                                    if geometry.blocked_gaps and not len(plan) else "plans and executed paths")
                 + f" on the {u:g} x {v:g} m map", fontsize=12)
    return ax


def fig_trial_deviation(paths: pd.DataFrame, out_path: Path | str, *, scenario: str) -> Path:
    """How far each later trial's executed (KF) path runs from the first trial's, mm, along the
    path (0 = start, 1 = end): the differences the map cannot show at its scale."""
    from sanav_replay.metrics import distance_to_polyline_m

    rows = _rows_of(paths, TableName.PATHS, scenario)
    ex = rows[rows[PathsCol.KIND] == PathKind.EXECUTED_KF.value]
    tracks = {int(t): g.sort_values(PathsCol.SEQ.value)[[PathsCol.X_M.value, PathsCol.Y_M.value]].to_numpy(float)
              for t, g in ex.groupby(PathsCol.TRIAL.value, sort=True)}
    trials = sorted(tracks)
    if len(trials) < 2:
        raise BadInputError(f"{scenario}: {len(trials)} executed path(s): nothing to compare")
    ref = trials[0]
    fig = _new_figure(8.0, 3.4)
    ax = fig.subplots()
    for i, t in enumerate(trials[1:], start=1):
        d_mm = 1000.0 * distance_to_polyline_m(tracks[t], tracks[ref])
        along = np.linspace(0.0, 1.0, len(d_mm))
        ax.plot(along, d_mm, color=TRIAL_COLORS[i % len(TRIAL_COLORS)],
                linestyle=TRIAL_DASHES[i % len(TRIAL_DASHES)], linewidth=1.5,
                label=f"trial {t} vs trial {ref}: mean {d_mm.mean():.1f}, max {d_mm.max():.1f} mm")
    ax.set_xlabel("fraction of the executed path (0 = start, 1 = end)")
    ax.set_ylabel("cross-track distance (mm)")
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", fontsize=8, frameon=False)  # off the lines
    ax.set_title(f"{scenario}: executed paths against trial {ref}'s", fontsize=12)
    return _save(fig, out_path)


def fig_error_summary(stats: AnalysisStats, out_path: Path | str) -> Path:
    """Overall error per scenario, KLT and KF bars: mean over trials with its 95 % CI whisker (log-t)."""
    # scenarios without any error (no path planned) have no bars to draw
    scenarios = tuple(s for s in stats.scenarios if any(
        stats.error(s, t).summary.n for t in Tracker))
    if not scenarios:
        raise BadInputError("no scenarios with errors in the statistics", hint="compute_stats on non-empty tables")
    fig = _new_figure(max(5.0, 1.6 + 1.6 * len(scenarios)), 4.2)
    ax = fig.subplots()
    x = np.arange(len(scenarios), dtype=float)
    width = 0.36
    for k, tracker in enumerate(Tracker):
        style = TRACKER_STYLE[tracker]
        summaries = [stats.error(s, tracker).summary for s in scenarios]
        means = np.array([np.nan if s.mean is None else s.mean for s in summaries])
        lo = np.array([0.0 if s.ci95_low is None or s.mean is None else s.mean - s.ci95_low for s in summaries])
        hi = np.array([0.0 if s.ci95_high is None or s.mean is None else s.ci95_high - s.mean for s in summaries])
        pos = x + (k - 0.5) * width
        ax.bar(pos, means, width, color=style["color"], alpha=0.85, label=style["label"])
        has_ci = np.array([s.ci95_low is not None for s in summaries])
        if has_ci.any():
            ax.errorbar(pos[has_ci], means[has_ci], yerr=np.vstack([lo, hi])[:, has_ci], fmt="none",
                        ecolor="black", capsize=4, linewidth=1)
        for p, s in zip(pos, summaries, strict=True):
            ax.annotate(f"n={s.n}" + ("" if s.ci95_low is not None else "\nno CI"),
                        (p, 0), xytext=(0, 3), textcoords="offset points", ha="center", va="bottom",
                        fontsize=7, color="white")
    ax.set_xticks(x, list(scenarios))
    ax.set_ylabel(ERROR_AXIS_LABEL)
    ax.set_xlabel("scenario (n = trials)\nwhiskers: 95 % CI over trials, t on the log scale", fontsize=9)
    ax.grid(True, axis="y", alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=2, fontsize=8, frameon=False)  # off the bars
    ax.set_title("Mean tracking error per scenario", fontsize=12)
    return _save(fig, out_path)


def _has_plan(paths: pd.DataFrame, scenario: str) -> bool:
    return bool(((paths[PathsCol.SCENARIO] == scenario) & (paths[PathsCol.KIND] == PathKind.SHAPE_AWARE.value)).any())


def render_figures(tables: AnalysisTables, out_dir: Path | str, *,
                   maps: Mapping[str, MapGeometry] | None = None,
                   stats: AnalysisStats | None = None,
                   scenarios: Sequence[str] | None = None) -> tuple[FigureFile, ...]:
    """Every figure of every scenario into ``out_dir`` (PNG); returns them in report order.

    ``maps`` gives each scenario's obstacles; a scenario without one is drawn on an empty map of
    the size in the runs table (and the caption says so). ``stats`` adds the summary bar chart.
    """
    out = Path(out_dir)
    maps = dict(maps or {})
    figs: list[FigureFile] = []
    if stats is not None and stats.scenarios:
        figs.append(FigureFile("error_summary", fig_error_summary(stats, out / "error_summary.png"),
                               "Mean tracking error per scenario, KLT vs KF, with the 95 % CI over trials (log-scale t-interval)."))
    node_scen = set(tables.node_errors[NodeErrorsCol.SCENARIO])
    frame_scen = set(tables.frames[FramesCol.SCENARIO])
    path_scen = set(tables.paths[PathsCol.SCENARIO])
    for scenario in scenarios or tables.scenarios():
        if scenario in path_scen:
            geometry = maps.get(scenario)
            note = ""
            if geometry is None:
                geometry = MapGeometry(tables.map_size_m(scenario))
                note = " (obstacles not given: map drawn empty)"
            figs.append(FigureFile(
                f"{scenario}_paths",
                fig_paths_on_map(tables.paths, geometry, out / f"{scenario}_paths.png", scenario=scenario),
                (f"{scenario}: no path: the obstacles, the start, the goal and the gaps the planner reports "
                 f"too narrow{note}." if geometry.blocked_gaps and not _has_plan(tables.paths, scenario) else
                 f"{scenario}: A* and shape-aware plans and the executed (KF) paths of every trial{note}."),
                scenario))
            executed = tables.paths[(tables.paths[PathsCol.SCENARIO] == scenario)
                                    & (tables.paths[PathsCol.KIND] == PathKind.EXECUTED_KF.value)]
            if executed[PathsCol.TRIAL].nunique() >= 2:
                figs.append(FigureFile(
                    f"{scenario}_trial_deviation",
                    fig_trial_deviation(tables.paths, out / f"{scenario}_trial_deviation.png", scenario=scenario),
                    f"{scenario}: distance of each trial's executed path from the first trial's (mm).",
                    scenario))
        if scenario in node_scen:
            figs.append(FigureFile(
                f"{scenario}_error_vs_node",
                fig_error_vs_node(tables.node_errors, out / f"{scenario}_error_vs_node.png", scenario=scenario),
                f"{scenario}: error % (eq. 5.14) at each node, KLT vs KF, one panel per trial.", scenario))
        if scenario in frame_scen and has_clearance(tables.frames, scenario) and _has_plan(tables.paths, scenario):
            figs.append(FigureFile(
                f"{scenario}_clearance",
                fig_clearance_along_path(tables.frames, tables.runs, out / f"{scenario}_clearance.png",
                                         scenario=scenario),
                f"{scenario}: executed clearance of the body along the path (m), trials overlaid, against "
                "margin/2 (docs/clearance-report.md).", scenario))
        if scenario in frame_scen and not tables.never_planned(scenario):  # a robot that never moved
            figs.append(FigureFile(
                f"{scenario}_velocity",
                fig_velocity_vs_frames(tables.frames, out / f"{scenario}_velocity.png", scenario=scenario),
                f"{scenario}: velocity vs frames (m/frame and m/s), trials overlaid.", scenario))
    return tuple(figs)
