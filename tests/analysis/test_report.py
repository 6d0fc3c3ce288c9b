"""Reports: every link resolves, the HTML embeds its figures, tables round-trip, text is aligned."""

from __future__ import annotations

import base64
import re
from html.parser import HTMLParser
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd
import pytest

from analysis.figures import FigureFile
from analysis.report import ReportFiles, summary_text, write_report
from analysis.stats import AnalysisStats
from analysis.tables import TableName
from sanav_replay.errors import BadInputError

if TYPE_CHECKING:
    from conftest import Rendered


class _Refs(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.src: list[str] = []
        self.href: list[str] = []
        self.tags: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        for k, v in attrs:
            if k == "src" and v is not None:
                self.src.append(v)
            if k == "href" and v is not None:
                self.href.append(v)


@pytest.fixture(scope="module")
def report(rendered: Rendered, tmp_path_factory: pytest.TempPathFactory) -> ReportFiles:
    # the figures were rendered in another folder: the report copies them in
    return write_report(tmp_path_factory.mktemp("report"), rendered.synthetic.tables, rendered.stats,
                        rendered.figures)


def test_all_files_exist(report: ReportFiles) -> None:
    for path in report.all_files():
        assert path.is_file() and path.stat().st_size > 0, path
        assert path.is_relative_to(report.out_dir)
    stems = {p.stem for p in report.csv}
    assert {t.value for t in TableName} <= stems
    assert {"error_stats", "paired_tests", "plan_repeatability", "trajectory_repeatability",
            "velocity_stats", "overview", "table_5_1"} <= stems
    assert {p.stem for p in report.parquet} == stems


def test_html_embeds_figures_and_links_only_existing_files(report: ReportFiles, rendered: Rendered) -> None:
    parser = _Refs()
    parser.feed(report.html.read_text(encoding="utf-8"))
    # every figure rendered is on the page (Table 5.1 is a text table, one row per node)
    assert len(parser.src) == len(rendered.figures) == parser.tags.count("img")
    for src in parser.src:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    assert parser.href, "the HTML links its data files"
    for href in parser.href:
        assert not re.match(r"^[a-z]+:", href) and not href.startswith("/"), href  # relative only
        assert (report.out_dir / href).is_file(), href
    assert "<script" not in report.html.read_text(encoding="utf-8")


def test_markdown_links_point_to_files(report: ReportFiles) -> None:
    text = report.markdown.read_text(encoding="utf-8")
    targets = re.findall(r"\]\(([^)\s]+)\)", text)
    assert any(t.startswith("figures/") for t in targets) and any(t.startswith("tables/") for t in targets)
    for target in targets:
        assert (report.out_dir / target).is_file(), target
    assert "no CI (n=1)" in text and "Wilcoxon" in text


def test_tables_round_trip(report: ReportFiles, rendered: Rendered) -> None:
    out = report.out_dir / "tables"
    for name in ("node_errors", "error_stats", "paired_tests"):
        csv, pq = pd.read_csv(out / f"{name}.csv"), pd.read_parquet(out / f"{name}.parquet")
        assert len(csv) == len(pq) > 0 and list(csv.columns) == list(pq.columns)
    ne = pd.read_parquet(out / "node_errors.parquet")
    pd.testing.assert_frame_equal(ne, rendered.synthetic.tables.node_errors)
    assert AnalysisStats.from_json(report.stats_json.read_text(encoding="utf-8")) == rendered.stats


def test_summary_text_is_aligned(rendered: Rendered) -> None:
    text = summary_text(rendered.stats)
    lines = text.splitlines()
    table = lines[: 2 + len(rendered.stats.overview)]
    assert len({len(line) for line in table}) == 1  # right-aligned last column: equal widths
    assert set(table[1]) == {"-", " "}
    gaps = [m.start() for m in re.finditer(r"  ", table[1])]
    for line in table:
        for g in gaps:
            assert line[g:g + 2] == "  "  # every row has the column gaps where the rule has them
    assert table[2].split()[0] == "case1" and "no CI (n=1)" in table[4]
    assert any(line.startswith("note: widegap: 1 trial") for line in lines)


def test_missing_figure_is_refused(rendered: Rendered, tmp_path: Path) -> None:
    ghost = FigureFile("ghost", tmp_path / "ghost.png", "not there")
    with pytest.raises(BadInputError, match="figure ghost is missing"):
        write_report(tmp_path / "r", rendered.synthetic.tables, rendered.stats, [ghost])
