"""A run that stopped before the goal: nodes it never got to are "not reached" -- counted, shown,
never scored -- and its completion is a column of the tables that compare runs."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis.collect import tables_from_log
from analysis.report import write_report
from analysis.stats import compute_stats
from analysis.tables import AnalysisTables, NodeErrorsCol
from sanav_replay import metrics
from sanav_replay.replay import load_log


@pytest.fixture(scope="module")
def short_runs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Two simulated CASE I trials cut at 10 s (the full run takes ~30 s), not shipped seeds."""
    out = tmp_path_factory.mktemp("partial")
    subprocess.run([sys.executable, "-m", "sanav_replay.cli", "simulate", "--scenario", "case1", "--trials", "2",
                    "--seed", "77", "--fps", "10", "--duration", "10", "--out", str(out), "--quiet"],
                   check=True, timeout=300)
    return sorted(out.glob("*.mcap"))


def test_nodes_not_reached_are_not_scored(short_runs: list[Path]) -> None:
    for log in short_runs:
        tables, _ = tables_from_log(log)
        run = tables.runs.iloc[0]
        assert not run["reached_goal"] and 0 < run["nodes_reached"] < run["nodes_total"]
        ne = tables.node_errors
        for _, rows in ne.groupby(NodeErrorsCol.TRACKER.value):
            reached = rows[NodeErrorsCol.REACHED.value].to_numpy()
            k = int(run["nodes_reached"])
            assert reached[:k].all() and not reached[k:].any()  # a prefix of the path
            err = rows[NodeErrorsCol.ERROR_PCT.value].to_numpy()
            assert np.isfinite(err[:k]).all() and np.isnan(err[k:]).all()
        # what scoring every node would have said: the unreached nodes dominate the error
        rec = load_log(log)
        nodes = rec.plans["shape_aware"]
        every = metrics.node_errors_pct(nodes, rec.klt_xy_m, rec.task.map_size_m)
        scored = ne[ne[NodeErrorsCol.TRACKER] == "klt"][NodeErrorsCol.ERROR_PCT.value].to_numpy()
        assert np.nanmax(every) > 5.0 * np.nanmax(scored[: int(run["nodes_reached"])])
        # the last reached node is within reach of the true stop; the first one not reached is not
        stop = rec.truth[-1, :2]
        assert math.dist(stop, nodes[k]) > metrics.REACH_TOLERANCE_M


def test_not_reached_counted_in_stats_and_shown_in_the_report(short_runs: list[Path], tmp_path: Path) -> None:
    tables = AnalysisTables.concat(*(tables_from_log(p)[0] for p in short_runs))
    stats = compute_stats(tables)
    o = stats.scenario_overview("case1")
    missed = sum(int(r.nodes_total - r.nodes_reached) for r in tables.runs.itertuples())
    assert o.nodes_not_reached == missed > 0
    assert [c.reached_goal for c in o.completion] == [False, False]
    assert any("not reached (not scored)" in n for n in o.notes)
    overall = stats.error("case1", "kf")
    assert overall.not_reached == missed
    last = max(e.node for e in stats.errors if e.node is not None)
    tail = stats.error("case1", "kf", last)
    assert tail.summary.n == 0 and tail.not_reached == 2
    files = write_report(tmp_path / "report", tables, stats)
    md = files.markdown.read_text()
    assert "completion" in md and f"0/2 goal; {missed} nodes not reached" in md
    first = o.completion[0]
    assert f"stopped, {first.nodes_reached}/{first.nodes_total} nodes" in md
