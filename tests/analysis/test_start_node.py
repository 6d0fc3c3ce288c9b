"""The start node's error is 0 by construction (the plan begins at the robot): it is shown but
never scored -- no mean, test or interval counts it, and a run that reached no node past the
start shows '-' where a mean would be."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analysis.collect import tables_from_log
from analysis.report import NA, write_report
from analysis.stats import AnalysisStats, compute_stats
from analysis.tables import START_NODE, AnalysisTables, NodeErrorsCol, RunsCol, Tracker
from sanav_replay.replay import NodeErrors

if TYPE_CHECKING:
    from conftest import Synthetic

SAMPLE_LOG = Path(__file__).resolve().parents[2] / "sample_logs" / "case1_trial1.mcap"


def _scored_view(stats: AnalysisStats) -> dict[str, Any]:
    """Everything the statistics say except the start node's own (shown, unscored) rows."""
    d = stats.to_dict()
    d["errors"] = [e for e in d["errors"] if e["node"] != START_NODE]
    return d


def test_the_start_error_is_zero_in_a_real_run() -> None:
    tables, _ = tables_from_log(SAMPLE_LOG)
    ne = tables.node_errors
    start = ne[ne[NodeErrorsCol.NODE] == START_NODE][NodeErrorsCol.ERROR_PCT.value].to_numpy()
    assert start.tolist() == [0.0, 0.0]  # KLT and KF: the premise of not scoring it
    assert (ne[ne[NodeErrorsCol.NODE] > START_NODE][NodeErrorsCol.ERROR_PCT.value] > 0).all()


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(planted=st.lists(st.floats(0.0, 500.0, allow_nan=False), min_size=1, max_size=14))
def test_a_planted_start_error_changes_no_statistic(synthetic: Synthetic, planted: list[float]) -> None:
    base = compute_stats(synthetic.tables)
    ne = synthetic.tables.node_errors.copy()
    rows = np.flatnonzero(ne[NodeErrorsCol.NODE].to_numpy() == START_NODE)
    values = np.resize(np.asarray(planted), rows.size)
    ne.loc[ne.index[rows], NodeErrorsCol.ERROR_PCT.value] = values
    stats = compute_stats(replace(synthetic.tables, node_errors=ne))
    assert _scored_view(stats) == _scored_view(base)
    # ... and the start is still shown, with the planted values, unscored
    start = stats.error("case1", Tracker.KLT, START_NODE)
    assert not start.scored and start.summary.mean is None and start.summary.ci95_low is None
    mine = ne[(ne[NodeErrorsCol.SCENARIO] == "case1") & (ne[NodeErrorsCol.TRACKER] == "klt")
              & (ne[NodeErrorsCol.NODE] == START_NODE)]
    assert start.summary.max == pytest.approx(float(mine[NodeErrorsCol.ERROR_PCT.value].max()))


def _only_start(tables: AnalysisTables, scenario: str, trial: int) -> AnalysisTables:
    """``tables`` with one trial stopped on the start node (every later node not reached)."""
    ne = tables.node_errors.copy()
    ne[NodeErrorsCol.REACHED.value] = True
    cut = (ne[NodeErrorsCol.SCENARIO] == scenario) & (ne[NodeErrorsCol.TRIAL] == trial) & (
        ne[NodeErrorsCol.NODE] > START_NODE)
    ne.loc[cut, NodeErrorsCol.REACHED.value] = False
    ne.loc[cut, NodeErrorsCol.ERROR_PCT.value] = np.nan
    runs = tables.runs.copy()
    runs[RunsCol.NODES_TOTAL.value] = [int(((ne[NodeErrorsCol.RUN_ID] == r) & (ne[NodeErrorsCol.TRACKER] == "kf")).sum())
                                       for r in runs[RunsCol.RUN_ID]]
    runs[RunsCol.NODES_REACHED.value] = runs[RunsCol.NODES_TOTAL.value]
    hit = (runs[RunsCol.SCENARIO] == scenario) & (runs[RunsCol.TRIAL] == trial)
    runs.loc[hit, RunsCol.NODES_REACHED.value] = 1
    runs[RunsCol.REACHED_GOAL.value] = ~hit
    return replace(tables, node_errors=ne, runs=runs)


def test_a_run_that_reached_only_the_start_has_no_mean(synthetic: Synthetic, tmp_path: Path) -> None:
    tables = _only_start(synthetic.tables, "case1", 3)
    stats = compute_stats(tables)
    p = stats.paired_for("case1")
    assert p.trials == (1, 2) and p.n_pairs == 18  # trial 3 scores nothing: no 0.00 mean for it
    assert stats.error("case1", Tracker.KLT).summary.n == 2
    files = write_report(tmp_path, tables, stats, ())
    md = files.markdown.read_text()
    row = next(line for line in md.splitlines() if line.startswith("| 3 | stopped, 1/10 nodes"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2:] == [NA, NA, NA], row  # KLT mean, KF mean, KLT-KF: '-', not 0.00
    assert "0 by construction" in md and "left out of every mean, test and interval" in md
    assert "0 (start, not scored)" in md


def test_the_replay_table_scores_no_start_node() -> None:
    from sanav_replay.commands.replay import _mean_max

    only_start = NodeErrors((0.0,), (0.0,), 0.0, 0.0, nodes_total=4)
    assert only_start.scored_pct("klt") == () and _mean_max(only_start.scored_pct("kf")) == "-"
    three = NodeErrors((0.0, 2.0, 4.0), (0.0, 1.0, 1.0), 0.0, 0.0, nodes_total=4)
    assert _mean_max(three.scored_pct("klt")) == "3.00/4.00"  # not 2.00, the mean with the start in
    window = NodeErrors((2.0, 4.0), (1.0, 1.0), 0.0, 0.0, nodes_total=4, first_node=1)
    assert window.scored_pct("klt") == (2.0, 4.0)  # a window's first node is not the start


def test_tables_keep_the_start_row(synthetic: Synthetic) -> None:
    ne: pd.DataFrame = synthetic.tables.node_errors
    assert (ne[NodeErrorsCol.NODE] == START_NODE).sum() == 2 * 7  # 7 trials x 2 trackers: shown
