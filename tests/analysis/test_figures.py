"""Figures exist, are real PNGs of the expected pixel size, carry ink, and are reproducible."""

from __future__ import annotations

import struct
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.image import imread
from matplotlib.lines import Line2D

from analysis.figures import (
    DPI,
    BlockedGap,
    MapGeometry,
    draw_paths_on_map,
    fig_error_vs_node,
    fig_paths_on_map,
)
from sanav_replay.errors import BadInputError

if TYPE_CHECKING:
    from conftest import Rendered, Synthetic

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from the PNG's IHDR chunk."""
    head = path.read_bytes()[:24]
    assert head[:8] == PNG_SIGNATURE, f"{path} is not a PNG"
    width, height = struct.unpack(">II", head[16:24])
    return width, height


def ink_fraction(path: Path) -> float:
    """Share of pixels that are not (near) white."""
    rgb = imread(path)[..., :3]
    return float(np.mean(rgb.min(axis=2) < 0.9))


def test_every_figure_is_rendered(rendered: Rendered) -> None:
    names = {f.name for f in rendered.figures}
    expected = {"error_summary"} | {
        f"{s}_{kind}" for s in ("case1", "case2", "widegap") for kind in ("paths", "error_vs_node", "velocity")} | {
        "case1_trial_deviation", "case2_trial_deviation"}  # widegap has one trial: nothing to compare
    assert names == expected
    for f in rendered.figures:
        assert f.path.is_file() and f.caption
        w, h = png_size(f.path)
        assert w >= 400 and h >= 150, (f.name, w, h)
        assert f.path.stat().st_size > 15_000, f.name
        assert 0.01 < ink_fraction(f.path) < 0.9, f.name


def test_figure_sizes_follow_the_layout(rendered: Rendered) -> None:
    by = {f.name: f.path for f in rendered.figures}

    def close(size: tuple[int, int], inches: tuple[float, float]) -> bool:  # matplotlib truncates
        return all(abs(px - inch * DPI) <= 1 for px, inch in zip(size, inches, strict=True))

    # one panel per trial, 3 trials in a row: 4.3 in each; height 3.4 + 0.6 in
    assert close(png_size(by["case1_error_vs_node"]), (3 * 4.3, 4.0))
    assert close(png_size(by["widegap_error_vs_node"]), (6.5, 4.0))  # one trial: the minimum width
    assert close(png_size(by["case1_velocity"]), (8.0, 5.6))
    assert close(png_size(by["case1_paths"]), (8.6, 8.0 * 2.4 / 3.6 + 1.9))


def test_same_tables_same_bytes(synthetic: Synthetic, tmp_path: Path) -> None:
    a = fig_error_vs_node(synthetic.tables.node_errors, tmp_path / "a.png", scenario="case2")
    b = fig_error_vs_node(synthetic.tables.node_errors, tmp_path / "b.png", scenario="case2")
    assert a.read_bytes() == b.read_bytes()


def test_unknown_scenario_and_bad_geometry(synthetic: Synthetic, tmp_path: Path) -> None:
    with pytest.raises(BadInputError, match="no rows for scenario 'case9'"):
        fig_error_vs_node(synthetic.tables.node_errors, tmp_path / "x.png", scenario="case9")
    with pytest.raises(BadInputError, match=r"corners have shape \(3, 2\)"):
        MapGeometry((3.6, 2.4), (np.zeros((3, 2)),))
    with pytest.raises(BadInputError, match="must be positive"):
        MapGeometry((0.0, 2.4))


def test_map_without_obstacles_still_draws(synthetic: Synthetic, tmp_path: Path) -> None:
    out = fig_paths_on_map(synthetic.tables.paths, MapGeometry((3.6, 2.4)), tmp_path / "m.png",
                           scenario="case1", show_truth=True)
    assert ink_fraction(out) > 0.01


def _map_axes(synthetic: Synthetic, geometry: MapGeometry, scenario: str = "case1") -> Axes:
    fig = Figure()
    return draw_paths_on_map(fig.subplots(), synthetic.tables.paths, geometry, scenario=scenario)


def _line(ax: Axes, label: str) -> Line2D:
    return next(line for line in ax.get_lines() if line.get_label() == label)


def test_goal_is_drawn_at_the_tasks_goal_not_the_last_node(synthetic: Synthetic) -> None:
    ax = _map_axes(synthetic, MapGeometry((3.6, 2.4), goal_xy_m=(3.2, 0.6), start_xy_m=(0.4, 1.2)))
    assert np.allclose(np.ravel(_line(ax, "goal").get_xydata()), [3.2, 0.6])
    assert np.allclose(np.ravel(_line(ax, "start").get_xydata()), [0.4, 1.2])
    last_node = synthetic.tables.paths.query("kind == 'shape_aware' and trial == 1").sort_values("seq").iloc[-1]
    assert not np.allclose([last_node["x_m"], last_node["y_m"]], [3.2, 0.6])


def test_trials_paths_are_distinguishable(synthetic: Synthetic) -> None:
    ax = _map_axes(synthetic, MapGeometry((3.6, 2.4)))
    lines = [line for line in ax.get_lines() if str(line.get_label()).startswith("executed (KF), trial")]
    # marker, colour and dash pattern (matplotlib keeps the pattern privately) differ per trial
    styles = [(line.get_marker(), line.get_color(), repr(line._dash_pattern)) for line in lines]  # type: ignore[attr-defined]
    assert len(styles) == 3 and all(len(set(x)) == 3 for x in zip(*styles, strict=True))


def test_blocked_gap_is_drawn_with_its_width(synthetic: Synthetic) -> None:
    gap = BlockedGap((1.8, 1.0), (1.8, 1.21), 0.21, "0.21 m between obstacles 1 and 2")
    ax = _map_axes(synthetic, MapGeometry((3.6, 2.4), blocked_gaps=(gap,)))
    assert np.allclose(_line(ax, "gap too narrow for the robot").get_xydata(), [[1.8, 1.0], [1.8, 1.21]])
    assert "0.21 m" in [t.get_text() for t in ax.texts]
