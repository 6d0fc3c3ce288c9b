"""The report on real logs: the NO-PATH section shows the map (start, goal, the blocking gap) and
no empty tables; Table 5.1 fits the page (one row per node); completion columns are there."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from analysis.collect import tables_from_log
from analysis.figures import render_figures
from analysis.report import write_report
from analysis.stats import compute_stats
from analysis.tables import AnalysisTables

SAMPLE_LOGS = Path(__file__).resolve().parents[2] / "sample_logs"


@pytest.fixture(scope="module")
def report_md(tmp_path_factory: pytest.TempPathFactory) -> str:
    out = tmp_path_factory.mktemp("report")
    parts = [tables_from_log(SAMPLE_LOGS / name) for name in ("nopath_trial1.mcap", "case1_trial1.mcap")]
    tables = AnalysisTables.concat(*(t for t, _ in parts))
    maps = {t.scenarios()[0]: g for t, g in parts}
    nopath_map = maps["nopath"]
    assert nopath_map.goal_xy_m == (3.2, 1.2) and nopath_map.start_xy_m is not None
    assert nopath_map.blocked_gaps and all(g.width_m < 0.35 for g in nopath_map.blocked_gaps)
    stats = compute_stats(tables)
    files = write_report(out, tables, stats, render_figures(tables, out / "figures", maps=maps, stats=stats))
    return files.markdown.read_text()


@pytest.fixture(scope="module")
def case1_nodes() -> int:
    """Nodes of the recorded shape-aware plan of case1_trial1 (the planner decides how many)."""
    from sanav_replay.replay import load_log

    return len(load_log(SAMPLE_LOGS / "case1_trial1.mcap").plans["shape_aware"])


def _section(md: str, scenario: str) -> str:
    start = md.index(f"## Scenario {scenario}")
    nxt = md.find("\n## ", start + 1)
    return md[start:nxt if nxt > 0 else None]


def test_no_path_section_shows_the_map_and_no_empty_tables(report_md: str) -> None:
    sec = _section(report_md, "nopath")
    assert "### No path" in sec and "The planner found no feasible path" in sec
    assert re.search(r"gaps? of 0\.21 m between obstacles", sec)
    assert "figures/nopath_paths.png" in sec
    assert "Error % per node" not in sec and "KF over KLT" not in sec and "nopath_velocity" not in sec
    assert "nopath: no path: the obstacles, the start, the goal" in sec  # the map's caption
    assert "nopath KF vs KLT" not in report_md and "nopath: trials 1 have no node errors" not in report_md


def test_table_5_1_has_one_row_per_node(report_md: str, case1_nodes: int) -> None:
    start = report_md.index("### Heading change per node (Table 5.1)")
    block = report_md[start:report_md.index("\n## ", start)]
    header = block.splitlines()[2]
    assert header == "| node | case1 |"  # one column per scenario with a plan, however many nodes
    assert case1_nodes >= 2
    assert len([line for line in block.splitlines() if line.startswith("| ")]) == 1 + case1_nodes
    assert "headings.png" not in report_md  # the wide image is left out of the page


def test_comparison_tables_carry_completion(report_md: str, case1_nodes: int) -> None:
    sec = _section(report_md, "case1")
    reached = int(re.search(r"(?:goal|stopped), (\d+)/(\d+) nodes", sec).group(1))  # type: ignore[union-attr]
    assert "| trial | completion |" in sec and 1 <= reached <= case1_nodes
    assert f"{'goal' if reached == case1_nodes else 'stopped'}, {reached}/{case1_nodes} nodes" in sec
    assert "| trial | completion | n |" in sec  # velocity per trial
    summary = report_md[report_md.index("## Summary"):report_md.index("## Scenario")]
    assert summary.splitlines()[2].startswith("| scenario | trials | completion |")
    assert "| nopath | 1 | 0/1 goal |" in summary
