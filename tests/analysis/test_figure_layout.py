"""The report's figures as a reader sees them, rendered headless (Agg): no text is cut by the
figure's edge, no legend sits on data, and every figure file written is used by the report."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import Collection
from matplotlib.figure import Figure
from matplotlib.legend import Legend
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from matplotlib.text import Text
from matplotlib.transforms import Bbox

import analysis.figures as figures
from analysis.collect import tables_from_log
from analysis.report import ReportFiles, write_report
from analysis.stats import compute_stats
from analysis.tables import AnalysisTables

if TYPE_CHECKING:
    from conftest import Synthetic

SAMPLE_LOGS = Path(__file__).resolve().parents[2] / "sample_logs"
TOLERANCE_PX = 1.0


def cut_texts(fig: Figure) -> list[str]:
    """Artists reaching outside the figure: each axes with everything drawn on and around it
    (title, labels, tick labels, its legend, annotations), the figure's legends and texts."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    bounds = fig.bbox.padded(TOLERANCE_PX)
    artists: list[tuple[str, Bbox | None]] = [
        (ax.get_title() or ax.get_xlabel() or "axes", ax.get_tightbbox(renderer))
        for ax in fig.axes if ax.get_visible()]
    artists += [("figure legend", leg.get_window_extent(renderer)) for leg in fig.legends]
    artists += [(t.get_text(), t.get_window_extent(renderer)) for t in fig.texts
                if isinstance(t, Text) and t.get_visible() and t.get_text().strip()]
    suptitle = fig.get_suptitle()
    if suptitle:
        artists.append((suptitle, fig._suptitle.get_window_extent(renderer)))  # type: ignore[union-attr]
    return [f"{name!r} at {box.bounds} outside {fig.bbox.bounds}" for name, box in artists
            if box is not None and not (bounds.x0 <= box.x0 and box.x1 <= bounds.x1
                                        and bounds.y0 <= box.y0 and box.y1 <= bounds.y1)]


def _data_boxes(ax: Axes) -> Iterator[tuple[str, Bbox | np.ndarray]]:
    """Display-space data of an axes: line vertices, bar rectangles, collection segments."""
    for line in ax.lines:
        if isinstance(line, Line2D) and line.get_visible():
            xy = line.get_xydata()
            pts = ax.transData.transform(np.asarray(xy, dtype=float))
            yield line.get_label(), pts[np.all(np.isfinite(pts), axis=1)]
    for patch in ax.patches:
        if isinstance(patch, Rectangle) and patch.get_visible() and patch.get_zorder() > 0:
            yield patch.get_label(), patch.get_window_extent()
    for coll in ax.collections:
        if isinstance(coll, Collection) and coll.get_visible():
            for path in coll.get_paths():
                pts = coll.get_transform().transform(path.vertices)
                yield coll.get_label(), pts[np.all(np.isfinite(pts), axis=1)]


def legends_on_data(fig: Figure) -> list[str]:
    """Legends whose box covers a data point, a bar or a whisker of any axes."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    legends: list[Legend] = [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend() is not None)]
    out = []
    for leg in legends:
        box = leg.get_window_extent(renderer)
        for ax in fig.axes:
            for label, data in _data_boxes(ax):
                if isinstance(data, Bbox):
                    hit = box.overlaps(data)
                else:
                    hit = bool(np.any((data[:, 0] > box.x0) & (data[:, 0] < box.x1)
                                      & (data[:, 1] > box.y0) & (data[:, 1] < box.y1)))
                if hit:
                    out.append(f"legend at {box.bounds} covers {label!r}")
    return out


@pytest.fixture(scope="module")
def drawn(tmp_path_factory: pytest.TempPathFactory, synthetic: Synthetic) -> tuple[dict[str, Figure], ReportFiles]:
    """Every figure of a report on the sample logs (a no-path run, two with a path) plus the
    synthetic tables (three scenarios, unequal trials), as the Figure objects that were saved."""
    out = tmp_path_factory.mktemp("layout")
    parts = [tables_from_log(SAMPLE_LOGS / n) for n in ("nopath_trial1.mcap", "case1_trial1.mcap",
                                                         "case1_trial2.mcap")]
    tables = AnalysisTables.concat(*(t for t, _ in parts))
    maps = {t.scenarios()[0]: g for t, g in parts}
    saved: dict[str, Figure] = {}
    real_save = figures._save

    def keep(fig: Figure, out_path: Path | str) -> Path:
        saved[Path(out_path).stem] = fig
        return real_save(fig, out_path)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(figures, "_save", keep)
        stats = compute_stats(tables)
        files = write_report(out, tables, stats, figures.render_figures(tables, out / "figures", maps=maps,
                                                                        stats=stats))
        report = dict(saved)
        saved.clear()
        figures.render_figures(synthetic.tables, out / "synthetic", maps=synthetic.maps,
                               stats=compute_stats(synthetic.tables))
    return {**report, **{f"synthetic/{k}": v for k, v in saved.items()}}, files


def test_no_text_is_cut(drawn: tuple[dict[str, Figure], ReportFiles]) -> None:
    saved, _ = drawn
    assert {"error_summary", "case1_paths", "nopath_paths", "case1_error_vs_node", "case1_velocity"} <= set(saved)
    problems = {name: cut for name, fig in saved.items() if (cut := cut_texts(fig))}
    assert not problems


def test_no_legend_covers_data(drawn: tuple[dict[str, Figure], ReportFiles]) -> None:
    saved, _ = drawn
    problems = {name: hits for name, fig in saved.items() if (hits := legends_on_data(fig))}
    assert not problems


def test_every_figure_written_is_in_the_report(drawn: tuple[dict[str, Figure], ReportFiles]) -> None:
    _, files = drawn
    md, html = files.markdown.read_text(), files.html.read_text()
    written = sorted(p.name for p in (files.out_dir / "figures").glob("*.png"))
    assert written and "nopath_velocity.png" not in written and "headings.png" not in written
    for name in written:
        assert f"figures/{name}" in md, name
    assert html.count("<img") == len(written)


def test_the_checks_catch_a_cut_label_and_a_legend_on_data() -> None:
    fig = Figure(figsize=(3.0, 2.0), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.plot([0, 1], [0, 1], label="data")
    ax.plot([0.9], [0.9], marker="o", label="point")
    ax.legend(loc="upper right")
    ax.set_xlabel("a label far too long to fit into a figure only three inches wide, cut at both edges")
    assert cut_texts(fig) and legends_on_data(fig)
