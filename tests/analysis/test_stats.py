"""Statistics against numbers worked out by hand (closed forms in conftest's docstring)."""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from analysis.stats import (
    AnalysisStats,
    Statistic,
    Summary,
    compute_stats,
    heading_table,
    paired_comparison,
    summarize,
    trajectory_repeatability,
    velocity_stats,
)
from analysis.tables import (
    AnalysisTables,
    NodeErrorsCol,
    TableName,
    heading_label,
    headings_table,
    make_table,
    validate_table,
)
from sanav_replay.errors import BadInputError

if TYPE_CHECKING:  # fixtures' types only; never import conftest at run time (name clashes)
    from conftest import Synthetic

T975_DF1 = 12.706204736174694  # scipy.stats.t.ppf(0.975, 1)
T975_DF2 = 4.302652729749462  # scipy.stats.t.ppf(0.975, 2)


def approx(x: float) -> object:
    return pytest.approx(x, rel=1e-12, abs=1e-12)


# --- Summary -----------------------------------------------------------------------------------


def test_summarize_three_values_by_hand() -> None:
    s = summarize([1.0, 2.0, 3.0])
    assert (s.n, s.mean, s.std, s.min, s.max) == (3, 2.0, 1.0, 1.0, 3.0)  # std ddof=1: sqrt((1+0+1)/2)
    half = T975_DF2 * 1.0 / math.sqrt(3)
    assert s.ci95_low == approx(2.0 - half)
    assert s.ci95_high == approx(2.0 + half)
    assert s.get(Statistic.CI95_HIGH) == s.ci95_high and s.get("n") == 3
    assert s.note == ""


def test_summarize_one_sample_has_no_std_or_ci_and_says_so() -> None:
    s = summarize([4.5], unit="trial")
    assert (s.n, s.mean, s.min, s.max) == (1, 4.5, 4.5, 4.5)
    assert s.std is None and s.ci95_low is None and s.ci95_high is None
    assert "one trial: no standard deviation or confidence interval" in s.note


def test_summarize_drops_nan_and_handles_nothing() -> None:
    assert summarize([np.nan, 2.0, 4.0]).mean == 3.0
    assert summarize([np.nan, 2.0, 4.0]).n == 2
    empty = summarize([np.nan])
    assert empty.n == 0 and empty.mean is None and "no samples" in empty.note
    assert summarize([1.0, 3.0], ci=False).ci95_low is None


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3), min_size=0, max_size=12),
       st.lists(st.floats(-1e3, 1e3), min_size=0, max_size=12))
def test_summary_merge_equals_summary_of_union(a: list[float], b: list[float]) -> None:
    merged, whole = summarize(a).merge(summarize(b)), summarize(a + b)
    assert merged.n == whole.n
    for stat in Statistic:
        m, w = merged.get(stat), whole.get(stat)
        assert (m is None) == (w is None), stat
        if m is not None and w is not None:
            assert m == pytest.approx(w, rel=1e-9, abs=1e-9), stat


# --- error statistics on the synthetic tables --------------------------------------------------


@pytest.fixture(scope="module")
def stats(synthetic: Synthetic) -> AnalysisStats:
    return compute_stats(synthetic.tables)


def _log_t(values: list[float], t975: float) -> tuple[float, float]:
    """By hand: the 95 % CI of the geometric mean, exp(mean(log x) +- t s_log / sqrt(n))."""
    lx = np.log(values)
    half = t975 * lx.std(ddof=1) / math.sqrt(len(values))
    return math.exp(lx.mean() - half), math.exp(lx.mean() + half)


def test_per_node_error_case1(stats: AnalysisStats) -> None:
    klt = stats.error("case1", "klt", 1).summary  # trials: 31, 32, 33
    assert (klt.n, klt.mean, klt.std, klt.min, klt.max) == (3, 32.0, 1.0, 31.0, 33.0)
    # errors cannot be negative: the interval is on the log scale, and n < 5 keeps the values
    assert (klt.ci95_low, klt.ci95_high) == pytest.approx(_log_t([31, 32, 33], T975_DF2), rel=1e-12)
    assert klt.ci_method == "log-t" and klt.values == (31.0, 32.0, 33.0)
    # the start node is shown (n, min, max, the values) but has no mean, std or interval
    start = stats.error("case1", "klt", 0)
    assert not start.scored and start.summary.n == 3 and start.summary.values == (0.0, 0.0, 0.0)
    assert (start.summary.mean, start.summary.std, start.summary.ci95_low) == (None, None, None)
    assert "not scored" in start.summary.note
    kf = stats.error("case1", "kf", 4).summary  # 6 + 4 % 3 + 2 (t - 1): 7, 9, 11
    assert (kf.n, kf.mean, kf.std) == (3, 9.0, 2.0)
    assert kf.ci95_high == approx(_log_t([7, 9, 11], T975_DF2)[1])


def test_error_intervals_stay_positive_where_the_t_interval_would_not() -> None:
    values = [0.05, 0.4, 1.2]  # a skewed, small error: the t-interval of the mean goes below 0
    t_low = float(np.mean(values)) - T975_DF2 * float(np.std(values, ddof=1)) / math.sqrt(3)
    assert t_low < 0
    s = summarize(values, positive=True, unit="trial")
    assert s.ci95_low is not None and s.ci95_high is not None
    assert 0 < s.ci95_low < min(values) and s.ci95_high > max(values)
    zero = summarize([0.0, 0.4, 1.2], positive=True)  # no log scale at 0: clipped t-interval
    assert zero.ci95_low == 0.0 and zero.ci_method == "t, clipped at 0"
    assert summarize(np.arange(1.0, 7.0), positive=True).values == ()  # n >= 5: no values listed


def test_overall_error_is_over_trial_means(stats: AnalysisStats) -> None:
    # case1 KLT trial means over nodes 1..9 (the start is not scored) of 30 + n + (t - 1): 35, 36, 37
    s = stats.error("case1", "klt").summary
    assert (s.n, s.mean, s.std, s.min, s.max) == (3, 36.0, 1.0, 35.0, 37.0)


def test_unequal_node_counts_per_node_n(stats: AnalysisStats) -> None:
    node9 = stats.error("case2", "klt", 9).summary  # only trials 1, 2: 39.5, 41.5
    assert (node9.n, node9.mean) == (2, 40.5)
    assert node9.std == approx(math.sqrt(2.0))
    assert node9.ci95_low == approx(_log_t([39.5, 41.5], T975_DF1)[0])
    assert stats.error("case2", "klt", 8).summary.n == 3
    # overall: trial means over nodes 1..9: 37.5, 39.5 and (trial 3, nodes 1..8) 41.25
    s = stats.error("case2", "klt").summary
    means = [37.5, 39.5, 41.25]
    m = sum(means) / 3
    assert s.mean == approx(m)
    assert s.std == approx(math.sqrt(sum((x - m) ** 2 for x in means) / 2))
    overview = stats.scenario_overview("case2")
    assert any("different node counts" in n for n in overview.notes)


def test_one_trial_scenario_has_no_ci_and_says_so(stats: AnalysisStats) -> None:
    for node in (1, 7, None):
        s = stats.error("widegap", "kf", node).summary
        assert s.n == 1 and s.ci95_low is None and s.ci95_high is None and s.std is None
        assert "no standard deviation or confidence interval" in s.note
    assert stats.error("widegap", "klt").summary.mean == 37.0  # mean of 34..40 (nodes 1..7)
    assert any("1 trial" in n for n in stats.scenario_overview("widegap").notes)
    assert stats.plan_for("widegap").identical is None
    assert stats.trajectory_for("widegap").summary.n == 0


def test_paired_comparison_case1_by_hand(stats: AnalysisStats) -> None:
    """The trial is the unit: one difference per trial, d_t = mean_n (24 + n - n % 3 - (t - 1)),
    over nodes 1..9 (the start node is not scored)."""
    p = stats.paired_for("case1")
    d = np.array([np.mean([24 + n - n % 3 - (t - 1) for n in range(1, 10)]) for t in (1, 2, 3)])
    assert d == pytest.approx([28.0, 27.0, 26.0])
    assert p.n_trials == 3 and p.n_pairs == 27 and p.trials == (1, 2, 3)
    assert p.klt_mean_pct == approx(36.0) and p.kf_mean_pct == approx(9.0)
    assert p.improvement.mean == approx(27.0) and p.improvement.values == pytest.approx(tuple(d))
    assert p.relative_improvement_pct == approx(100 * 27.0 / 36.0)
    t_by_hand = d.mean() / (d.std(ddof=1) / math.sqrt(3))
    assert p.t_statistic == pytest.approx(t_by_hand, rel=1e-9)
    assert p.effect_dz == pytest.approx(d.mean() / d.std(ddof=1), rel=1e-9)
    assert p.effect_dz_ci95_low is not None and p.effect_dz_ci95_low < p.effect_dz < (p.effect_dz_ci95_high or 0)
    assert p.wilcoxon_statistic == 0.0  # every difference is positive: no negative ranks
    assert p.wilcoxon_pvalue == pytest.approx(0.25)  # exact, 3 trials: the smallest possible p
    assert p.reported_test == "t" and p.reported_pvalue == p.t_pvalue
    # within-trial label flips: 27 positive node differences, Monte Carlo floor 1 / (B + 1)
    assert p.permutation_pvalue is not None and p.permutation_pvalue < 1e-3


def test_paired_comparison_with_one_pair_reports_no_test(synthetic: Synthetic) -> None:
    ne = synthetic.tables.node_errors
    one = ne[(ne[NodeErrorsCol.SCENARIO] == "widegap") & (ne[NodeErrorsCol.NODE] == 1)]
    p = paired_comparison(one, "widegap")
    assert p.n_pairs == 1 and p.n_trials == 1 and p.t_pvalue is None and p.wilcoxon_pvalue is None
    assert "no paired test" in p.note


def test_plan_repeatability(stats: AnalysisStats) -> None:
    c1, c2 = stats.plan_for("case1"), stats.plan_for("case2")
    assert c1.identical is True and c1.differing_trials == () and c1.max_node_offset_m == 0.0
    assert c2.identical is False and c2.differing_trials == (3,) and c2.node_counts == (10, 10, 9)
    assert c2.max_node_offset_m is None


# --- trajectories, velocity: tiny hand-made tables ---------------------------------------------


def _runs(scenario: str, trials: list[int]) -> pd.DataFrame:
    return pd.DataFrame({"run_id": [f"{scenario}-{t}" for t in trials], "scenario": scenario,
                         "trial": trials, "map_u_m": 3.6, "map_v_m": 2.4})


def test_trajectory_cross_track_by_hand() -> None:
    x = np.linspace(0.0, 1.0, 11)
    parts = [make_table(TableName.PATHS, {"run_id": f"s-{t}", "scenario": "s", "trial": t, "kind": "executed_kf",
                                          "seq": np.arange(11), "x_m": x, "y_m": np.full(11, dy)})
             for t, dy in ((1, 0.0), (2, 0.01), (3, -0.03))]
    rows = trajectory_repeatability(pd.concat(parts), "s")
    pooled, t2, t3 = rows
    assert (pooled.trial, t2.trial, t3.trial) == (None, 2, 3)
    assert t2.summary.mean == approx(0.01) and t2.summary.std == approx(0.0)
    assert t3.summary.max == approx(0.03)
    assert pooled.summary.n == 22 and pooled.summary.mean == approx(0.02)
    assert pooled.summary.std == approx(0.01 * math.sqrt(22 / 21))  # 11 x 0.01, 11 x 0.03
    assert pooled.summary.ci95_low is None  # autocorrelated samples: no CI


def test_velocity_by_hand() -> None:
    rows = []
    for trial, v in ((1, [np.nan, 0.1, 0.2, 0.3]), (2, [np.nan, 0.2, 0.2])):
        for f, vf in enumerate(v):
            rows.append({"run_id": f"s-{trial}", "scenario": "s", "trial": trial, "frame": f, "t_s": f / 30,
                         "klt_x_m": 0.0, "klt_y_m": 0.0, "kf_x_m": 0.0, "kf_y_m": 0.0,
                         "truth_x_m": np.nan, "truth_y_m": np.nan,
                         "velocity_m_per_frame": vf, "velocity_m_s": vf * 30, "status": "ok"})
    out = velocity_stats(pd.DataFrame(rows), "s")
    per_frame = [v for v in out if v.unit == "m_per_frame"]
    scen, t1, t2 = per_frame
    assert t1.summary.n == 3 and t1.summary.mean == approx(0.2) and t1.summary.ci95_low is None
    assert t2.summary.mean == approx(0.2)
    assert scen.trial is None and scen.summary.n == 2 and scen.summary.mean == approx(0.2)
    assert scen.summary.ci95_low == approx(0.2)  # two equal trial means: zero-width CI
    m_s = next(v for v in out if v.unit == "m_s" and v.trial == 1)
    assert m_s.summary.mean == approx(6.0)


# --- serialisation and merging -----------------------------------------------------------------


def test_json_round_trip(stats: AnalysisStats) -> None:
    text = stats.to_json()
    assert "NaN" not in text and json.loads(text)["reported_test"] == "t"
    assert AnalysisStats.from_json(text) == stats
    assert Summary.from_dict(stats.errors[0].summary.to_dict()) == stats.errors[0].summary
    with pytest.raises(BadInputError, match="not valid"):
        AnalysisStats.from_json("{nope")


def _subset(tables: AnalysisTables, scenarios: set[str]) -> AnalysisTables:
    return AnalysisTables(**{t.value: df[df["scenario"].isin(scenarios)] for t, df in tables.as_dict().items()})


def test_merge_of_batches(synthetic: Synthetic, stats: AnalysisStats) -> None:
    a = _subset(synthetic.tables, {"case1"})
    b = _subset(synthetic.tables, {"case2", "widegap"})
    assert compute_stats(a).merge(compute_stats(b)) == stats
    assert compute_stats(AnalysisTables.concat(a, b)) == stats
    with pytest.raises(BadInputError, match="scenarios case1 are in two batches"):
        compute_stats(a).merge(compute_stats(a))


def test_to_frames(stats: AnalysisStats) -> None:
    frames = stats.to_frames()
    assert set(frames) == {"overview", "error_stats", "paired_tests", "plan_repeatability",
                           "trajectory_repeatability", "velocity_stats"}
    es = frames["error_stats"]
    row = es[(es.scenario == "case2") & (es.tracker == "klt") & (es.node == 9)].iloc[0]
    assert row["n"] == 2 and row["mean"] == 40.5
    overall = es[(es.scenario == "widegap") & (es.scope == "overall")]
    assert overall["ci95_low"].isna().all()


# --- tables: validation and headings -----------------------------------------------------------


def test_missing_columns_are_named(synthetic: Synthetic) -> None:
    bad = synthetic.tables.node_errors.drop(columns=["error_pct", "node"])
    with pytest.raises(BadInputError, match="node_errors table: missing columns node, error_pct"):
        validate_table(bad, TableName.NODE_ERRORS)


def test_bad_values_are_refused(synthetic: Synthetic) -> None:
    ne = synthetic.tables.node_errors.copy()
    ne.loc[0, "tracker"] = "orb"
    with pytest.raises(BadInputError, match="unknown values orb"):
        validate_table(ne, TableName.NODE_ERRORS)
    fr = synthetic.tables.frames.astype({"frame": float})
    fr.loc[3, "frame"] = 2.5
    with pytest.raises(BadInputError, match="frame must hold integers"):
        validate_table(fr, TableName.FRAMES)
    t = synthetic.tables
    with pytest.raises(BadInputError, match="no row in the runs table"):
        AnalysisTables(t.node_errors, t.frames, t.paths, t.headings, t.runs.iloc[1:])


def test_heading_labels_and_table_5_1() -> None:
    assert [heading_label(d) for d in (13.2, -45.0, 0.3, -0.2, 26.6)] == ["13 CCW", "45 CW", "0", "0", "27 CCW"]
    h = pd.concat([headings_table("case1", [0.0, 13.0, -27.0]), headings_table("case2", [0.0, 45.0])])
    wide = heading_table(h)
    assert list(wide.columns) == ["Node 0", "Node 1", "Node 2"]
    assert wide.loc["case1"].tolist() == ["0", "13 CCW", "27 CW"]
    assert wide.loc["case2"].tolist() == ["0", "45 CCW", ""]
