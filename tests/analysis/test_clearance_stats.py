"""Executed clearance in the statistics and the report, on real logs: the runs and frames tables
carry what the log's clearance is, the trial-level summary and the figure along the path."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from analysis.collect import tables_from_log
from analysis.figures import render_figures
from analysis.report import summary_text, write_report
from analysis.stats import AnalysisStats, compute_stats
from analysis.tables import AnalysisTables, FramesCol, RunsCol
from sanav_replay.replay import load_log

SAMPLE_LOGS = Path(__file__).resolve().parents[2] / "sample_logs"
LOGS = ("case1_trial1.mcap", "case1_trial2.mcap")


def test_tables_stats_figure_and_report_carry_the_clearance(tmp_path: Path) -> None:
    parts = [tables_from_log(SAMPLE_LOGS / name) for name in LOGS]
    tables = AnalysisTables.concat(*(t for t, _ in parts))
    expected = [load_log(SAMPLE_LOGS / name, images=False).clearance() for name in LOGS]
    assert all(c is not None and c.source == "ground_truth" for c in expected)
    runs = tables.runs.sort_values(RunsCol.TRIAL.value)
    assert list(runs[RunsCol.CLEARANCE_M]) == [c.closest_clearance_m for c in expected if c is not None]
    assert list(runs[RunsCol.CLEARANCE_SOURCE]) == ["ground_truth"] * 2
    assert np.allclose(runs[RunsCol.CLEARANCE_REQUIRED_M], 0.025)
    per_frame = tables.frames[tables.frames[FramesCol.TRIAL] == 1][FramesCol.CLEARANCE_M].to_numpy()
    assert expected[0] is not None and np.array_equal(per_frame, expected[0].per_frame_m, equal_nan=True)
    # the swept minimum lies at or below every frame's own clearance
    assert expected[0].closest_clearance_m <= np.nanmin(per_frame) + 1e-12

    stats = compute_stats(tables)
    o = stats.scenario_overview("case1")
    assert [c.trial for c in o.clearance] == [1, 2]
    assert o.clearance_summary.n == 2
    assert o.clearance_summary.min == pytest.approx(min(runs[RunsCol.CLEARANCE_M]))
    assert o.trials_too_close == tuple(c.trial for c in o.clearance if c.clearance_m < 0.025)
    assert AnalysisStats.from_json(stats.to_json()) == stats
    assert json.loads(stats.to_json())["overview"][0]["clearance"][0]["source"] == "ground_truth"
    assert f"{o.clearance_summary.min:.3f}" in summary_text(stats)

    figures = render_figures(tables, tmp_path / "figures", maps={"case1": parts[0][1]}, stats=stats)
    fig = next(f for f in figures if f.name == "case1_clearance")
    assert fig.path.is_file() and fig.path.stat().st_size > 15_000
    md = write_report(tmp_path, tables, stats, figures).markdown.read_text()
    section = md[md.index("### Executed clearance"):]
    assert "figures/case1_clearance.png" in md
    for c in o.clearance:
        assert c.clearance_m is not None and not math.isnan(c.clearance_m)
        assert f"| {c.trial} | ground_truth | {c.clearance_m:.4f} |" in section
