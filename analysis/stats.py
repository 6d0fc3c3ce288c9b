"""Repeatability statistics over the trials of each scenario (pure: tables in, dataclasses out).

What is computed, per scenario (``compute_stats``):

- **Tracking error** (eq. 5.14, percent of sqrt(U V)) for KLT and KF, over the nodes each run
  REACHED (nodes a stopped run never got to are "not reached": counted, never scored). The
  start node (``analysis.tables.START_NODE``) is 0 by construction -- the plan begins at the
  robot -- so it is shown (its per-node row keeps n, min, max and the values) but left out of
  every mean, test and interval; a trial that reached no node past the start has no mean:
  *per node* -- over the trials that reached that node (``n`` says how many); *overall* -- each
  trial's mean error over its reached nodes is one sample, summarised over the trials (the trial
  is the independent unit). Errors cannot be negative, so their 95 % interval is the Student-t
  interval on the log scale (the CI of the geometric mean, always > 0; ``ci_method``). With
  fewer than 5 samples the samples themselves are kept (``values``) and shown beside the CI.
- **KF over KLT** with the TRIAL as the unit (:mod:`analysis.inference`): d_j = KLT mean - KF
  mean of trial j (positive = KF better); paired t-test over the trials (**reported**: with 3-5
  trials the exact Wilcoxon signed-rank test, listed alongside, cannot go below 2 / 2^n), the mean
  difference with its t-CI, the effect size d_z with its exact noncentral-t CI, and a
  within-trial permutation test (node labels flipped within trials) for the sharper question
  "do KF and KLT differ on these runs".
- **Plan repeatability**: the shape-aware plans (cell-centroid nodes) of all trials compared
  exactly with the first trial's (same node count and bit-identical coordinates).
- **Trajectory repeatability**: for each later trial, the cross-track deviation of every sample
  of its executed (KF) trajectory = distance to the first trial's executed polyline, m;
  summarised per trial and pooled per scenario (mean/std/min/max; no CI: samples along a path
  are autocorrelated).
- **Velocity vs frames**: per trial over its frames, and per scenario over the trial means, in
  m/frame and m/s.

Results are frozen dataclasses with ``to_dict`` / ``from_dict`` (JSON round trip); numbers that
cannot be computed are ``None`` (never NaN, so the JSON stays standard).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields, replace
from enum import StrEnum
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as sps

from analysis.inference import (
    CONFIDENCE,
    SHOW_VALUES_BELOW,
    paired_trial_tests,
    positive_interval,
    within_trial_permutation,
)
from analysis.tables import (
    START_NODE,
    AnalysisTables,
    FramesCol,
    HeadingsCol,
    NodeErrorsCol,
    PathKind,
    PathsCol,
    RunsCol,
    TableName,
    Tracker,
    scored_mask,
    validate_table,
)
from sanav_replay.errors import BadInputError
from sanav_replay.metrics import distance_to_polyline_m

REPORTED_TEST = "t"
"""The paired test whose p-value is reported: paired t over trials (exact Wilcoxon alongside)."""


class Statistic(StrEnum):
    """Names of the summary statistics (also the column names of the statistics tables)."""

    N = "n"
    MEAN = "mean"
    STD = "std"
    MIN = "min"
    MAX = "max"
    CI95_LOW = "ci95_low"
    CI95_HIGH = "ci95_high"


def _num(x: Any) -> float | None:
    """A finite float, or None for NaN / inf / None."""
    if x is None:
        return None
    v = float(x)
    return v if math.isfinite(v) else None


@dataclass(frozen=True)
class Summary:
    """n, mean, sample std (ddof = 1), min, max and 95 % t-CI of the mean of a set of samples.

    Unavailable values are None: everything but n when n = 0; std and CI when n = 1;
    the CI when the summary was made with ``ci=False``. ``note`` says why.
    """

    n: int
    mean: float | None = None
    std: float | None = None
    min: float | None = None
    max: float | None = None
    ci95_low: float | None = None
    ci95_high: float | None = None
    note: str = ""
    ci_method: str = ""
    """How the CI was made: 't' (mean +- t s / sqrt n) or 'log-t' (geometric mean, positive data)."""
    values: tuple[float, ...] = ()
    """The samples themselves when n < 5 (reports show them beside the interval)."""

    def get(self, stat: Statistic | str) -> float | int | None:
        value: float | int | None = getattr(self, Statistic(stat).value)
        return value

    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["values"] = list(self.values)
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Summary:
        return cls(
            n=int(data["n"]),
            **{s.value: _num(data.get(s.value)) for s in Statistic if s is not Statistic.N},
            note=str(data.get("note", "")), ci_method=str(data.get("ci_method", "")),
            values=tuple(float(v) for v in data.get("values", ())),
        )

    def merge(self, other: Summary, *, ci: bool = True) -> Summary:
        """The summary of the union of both sample sets (exact for n, mean, std, min, max).

        Chan et al.'s parallel update of the sum of squared deviations M2 = (n - 1) std^2:
        M2 = M2_a + M2_b + delta^2 n_a n_b / n, delta = mean_b - mean_a.
        """
        if other.n == 0:
            return self
        if self.n == 0:
            return other
        assert self.mean is not None and other.mean is not None
        assert self.min is not None and other.min is not None
        assert self.max is not None and other.max is not None
        n = self.n + other.n
        delta = other.mean - self.mean
        mean = self.mean + delta * other.n / n
        m2 = ((self.n - 1) * (self.std or 0.0) ** 2 + (other.n - 1) * (other.std or 0.0) ** 2
              + delta**2 * self.n * other.n / n)
        std = math.sqrt(m2 / (n - 1))
        return _from_moments(n, mean, std, min(self.min, other.min), max(self.max, other.max), ci=ci)


def _from_moments(n: int, mean: float, std: float | None, lo: float, hi: float, *, ci: bool,
                  unit: str = "sample") -> Summary:
    if n == 1:
        return Summary(n=1, mean=mean, min=lo, max=hi,
                       note=f"one {unit}: no standard deviation or confidence interval")
    assert std is not None
    if not ci:
        return Summary(n=n, mean=mean, std=std, min=lo, max=hi)
    # two-sided Student-t interval of the mean: mean +- t_{(1+c)/2, n-1} * s / sqrt(n)
    half = float(sps.t.ppf(0.5 + CONFIDENCE / 2.0, n - 1)) * std / math.sqrt(n)
    return Summary(n=n, mean=mean, std=std, min=lo, max=hi, ci95_low=mean - half, ci95_high=mean + half)


def summarize(values: Iterable[float] | np.ndarray, *, ci: bool = True, unit: str = "sample",
              positive: bool = False) -> Summary:
    """Summarise samples; NaN samples are dropped (and not counted in n).

    ``unit`` names the sample in notes ('trial', 'frame', ...). ``ci=False`` leaves the CI None
    (for autocorrelated samples where a CI of the mean would mislead). ``positive``: the quantity
    cannot be negative (an error): the CI is the log-scale t-interval of the geometric mean
    (``analysis.inference.positive_interval``), falling back to the t-interval clipped at 0 when a
    sample is 0. Fewer than ``SHOW_VALUES_BELOW`` samples are kept in ``values``.
    """
    x = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=float).reshape(-1)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return Summary(n=0, note=f"no {unit}s with a value")
    std = float(np.std(x, ddof=1)) if x.size > 1 else None
    out = _from_moments(int(x.size), float(np.mean(x)), std, float(x.min()), float(x.max()), ci=ci, unit=unit)
    kept = tuple(float(v) for v in x) if x.size < SHOW_VALUES_BELOW else ()
    if positive and out.ci95_low is not None and out.ci95_high is not None:
        log_ci = positive_interval(x, CONFIDENCE)
        if log_ci is not None:
            return replace(out, ci95_low=log_ci[0], ci95_high=log_ci[1], ci_method="log-t", values=kept)
        return replace(out, ci95_low=max(0.0, out.ci95_low), ci_method="t, clipped at 0", values=kept)
    return replace(out, ci_method="t" if out.ci95_low is not None else "", values=kept)


# ---------------------------------------------------------------------------------------------
# result records


@dataclass(frozen=True)
class ErrorStat:
    """Error % (eq. 5.14) of one tracker in one scenario, at one node or overall (node None)."""

    scenario: str
    tracker: str
    node: int | None
    """0-based node index; None for the overall row (samples = per-trial mean over reached nodes)."""
    summary: Summary
    not_reached: int = 0
    """Trials whose plan has the node but that stopped before it (overall: such (trial, node) pairs)."""
    scored: bool = True
    """False for the start node: its error is 0 by construction, so its summary has n, min, max
    and the values but no mean, std or interval, and no overall mean or test counts it."""

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "tracker": self.tracker, "node": self.node,
                "summary": self.summary.to_dict(), "not_reached": self.not_reached, "scored": self.scored}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ErrorStat:
        return cls(str(d["scenario"]), str(d["tracker"]), None if d["node"] is None else int(d["node"]),
                   Summary.from_dict(d["summary"]), int(d.get("not_reached", 0)), bool(d.get("scored", True)))


@dataclass(frozen=True)
class PairedComparison:
    """KF against KLT with the trial as the unit; d_j = KLT mean - KF mean of trial j, percent points.

    Trial means are over the nodes the trial reached past the start. ``improvement`` summarises d over the
    trials (positive mean = KF better) with its 95 % t-CI and, for n < 5, the trials' values.
    ``relative_improvement_pct`` = 100 * mean(d) / mean(KLT trial means). Tests are two-sided:
    ``t_*`` paired t over trials, ``wilcoxon_*`` exact signed-rank over trials, ``effect_dz*``
    the standardised mean difference with its exact CI, ``permutation_pvalue`` the within-trial
    (node-label) permutation test. ``n_pairs`` counts the (trial, node) pairs behind the means.
    """

    scenario: str
    n_trials: int
    n_pairs: int
    klt_mean_pct: float | None
    kf_mean_pct: float | None
    improvement: Summary
    relative_improvement_pct: float | None
    t_statistic: float | None
    t_pvalue: float | None
    wilcoxon_statistic: float | None
    wilcoxon_pvalue: float | None
    effect_dz: float | None = None
    effect_dz_ci95_low: float | None = None
    effect_dz_ci95_high: float | None = None
    permutation_pvalue: float | None = None
    trials: tuple[int, ...] = ()
    """Trials in the comparison, ascending."""
    klt_trial_means: tuple[float, ...] = ()
    """Per trial (order of ``trials``): KLT mean error over the nodes reached, percent."""
    kf_trial_means: tuple[float, ...] = ()
    reported_test: str = REPORTED_TEST
    note: str = ""

    @property
    def reported_pvalue(self) -> float | None:
        return self.wilcoxon_pvalue if self.reported_test == "wilcoxon" else self.t_pvalue

    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["improvement"] = self.improvement.to_dict()
        for k in ("trials", "klt_trial_means", "kf_trial_means"):
            d[k] = list(d[k])
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PairedComparison:
        return cls(
            scenario=str(d["scenario"]), n_trials=int(d.get("n_trials", 0)), n_pairs=int(d["n_pairs"]),
            klt_mean_pct=_num(d["klt_mean_pct"]), kf_mean_pct=_num(d["kf_mean_pct"]),
            improvement=Summary.from_dict(d["improvement"]),
            relative_improvement_pct=_num(d["relative_improvement_pct"]),
            t_statistic=_num(d["t_statistic"]), t_pvalue=_num(d["t_pvalue"]),
            wilcoxon_statistic=_num(d["wilcoxon_statistic"]), wilcoxon_pvalue=_num(d["wilcoxon_pvalue"]),
            effect_dz=_num(d.get("effect_dz")), effect_dz_ci95_low=_num(d.get("effect_dz_ci95_low")),
            effect_dz_ci95_high=_num(d.get("effect_dz_ci95_high")),
            permutation_pvalue=_num(d.get("permutation_pvalue")),
            trials=tuple(int(t) for t in d.get("trials", ())),
            klt_trial_means=tuple(float(v) for v in d.get("klt_trial_means", ())),
            kf_trial_means=tuple(float(v) for v in d.get("kf_trial_means", ())),
            reported_test=str(d.get("reported_test", REPORTED_TEST)), note=str(d.get("note", "")),
        )


@dataclass(frozen=True)
class PlanRepeatability:
    """Whether the trials of a scenario planned bit-identical shape-aware paths.

    ``identical`` is None when fewer than two trials have a shape-aware plan.
    ``max_node_offset_m`` is the largest distance between same-index nodes of plans with equal
    node counts (0 when identical; None when node counts differ or nothing to compare).
    """

    scenario: str
    n_trials: int
    reference_trial: int | None
    identical: bool | None
    differing_trials: tuple[int, ...] = ()
    node_counts: tuple[int, ...] = ()
    """Node count of each trial's plan, in trial order."""
    max_node_offset_m: float | None = None
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["differing_trials"] = list(self.differing_trials)
        d["node_counts"] = list(self.node_counts)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PlanRepeatability:
        return cls(
            scenario=str(d["scenario"]), n_trials=int(d["n_trials"]),
            reference_trial=None if d["reference_trial"] is None else int(d["reference_trial"]),
            identical=None if d["identical"] is None else bool(d["identical"]),
            differing_trials=tuple(int(t) for t in d.get("differing_trials", ())),
            node_counts=tuple(int(t) for t in d.get("node_counts", ())),
            max_node_offset_m=_num(d.get("max_node_offset_m")), note=str(d.get("note", "")),
        )


@dataclass(frozen=True)
class TrajectoryDeviation:
    """Cross-track deviation (m) of executed trajectories from the reference trial's.

    ``trial`` None is the scenario row pooling all samples of all non-reference trials.
    """

    scenario: str
    trial: int | None
    reference_trial: int | None
    summary: Summary

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "trial": self.trial, "reference_trial": self.reference_trial,
                "summary": self.summary.to_dict()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TrajectoryDeviation:
        return cls(str(d["scenario"]), None if d["trial"] is None else int(d["trial"]),
                   None if d["reference_trial"] is None else int(d["reference_trial"]),
                   Summary.from_dict(d["summary"]))


class VelocityUnit(StrEnum):
    M_PER_FRAME = "m_per_frame"
    M_S = "m_s"


@dataclass(frozen=True)
class VelocityStat:
    """Robot speed of one trial over its frames (no CI), or of a scenario over trial means (trial None)."""

    scenario: str
    trial: int | None
    unit: str
    summary: Summary

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "trial": self.trial, "unit": self.unit,
                "summary": self.summary.to_dict()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> VelocityStat:
        return cls(str(d["scenario"]), None if d["trial"] is None else int(d["trial"]), str(d["unit"]),
                   Summary.from_dict(d["summary"]))


@dataclass(frozen=True)
class TrialCompletion:
    """How far one trial got: shape-aware path nodes reached of its total, and whether it ended at the goal."""

    trial: int
    nodes_reached: int
    nodes_total: int
    reached_goal: bool

    @property
    def text(self) -> str:
        """e.g. 'goal, 12/12 nodes' or 'stopped, 7/12 nodes'."""
        return f"{'goal' if self.reached_goal else 'stopped'}, {self.nodes_reached}/{self.nodes_total} nodes"

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TrialCompletion:
        return cls(int(d["trial"]), int(d["nodes_reached"]), int(d["nodes_total"]), bool(d["reached_goal"]))


@dataclass(frozen=True)
class TrialClearance:
    """A trial's executed clearance (docs/clearance-report.md): the least distance of its swept
    body to any obstacle or the boundary, m, and where and when."""

    trial: int
    clearance_m: float | None
    closest_to: str
    t_s: float | None
    """Time of the closest approach since the trial's first frame, s."""
    source: str
    """ground_truth or kf_track."""
    required_m: float
    """planner.margin_m / 2."""

    @property
    def ok(self) -> bool:
        return self.clearance_m is None or self.clearance_m >= self.required_m

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)} | {"ok": self.ok}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TrialClearance:
        return cls(int(d["trial"]), _num(d.get("clearance_m")), str(d.get("closest_to", "")), _num(d.get("t_s")),
                   str(d.get("source", "")), float(d["required_m"]))


@dataclass(frozen=True)
class ScenarioOverview:
    """Trials of a scenario and how many reached the goal (None when the runs table lacks it)."""

    scenario: str
    trials: tuple[int, ...]
    map_size_m: tuple[float, float]
    n_reached_goal: int | None = None
    notes: tuple[str, ...] = ()
    completion: tuple[TrialCompletion, ...] = ()
    """How far each trial got, in trial order (empty when the runs table lacks the columns)."""
    clearance: tuple[TrialClearance, ...] = ()
    """Each trial's executed clearance, in trial order (trials whose clearance is unknown left out)."""
    clearance_summary: Summary = Summary(0)
    """The trials' closest clearances, m (n, mean, std, min, max, CI across trials)."""

    @property
    def trials_too_close(self) -> tuple[int, ...]:
        """Trials whose executed clearance fell below margin / 2."""
        return tuple(c.trial for c in self.clearance if not c.ok)

    @property
    def n_trials(self) -> int:
        return len(self.trials)

    def completion_of(self, trial: int) -> TrialCompletion | None:
        return next((c for c in self.completion if c.trial == trial), None)

    @property
    def nodes_not_reached(self) -> int:
        return sum(c.nodes_total - c.nodes_reached for c in self.completion)

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "trials": list(self.trials), "map_size_m": list(self.map_size_m),
                "n_reached_goal": self.n_reached_goal, "notes": list(self.notes),
                "completion": [c.to_dict() for c in self.completion],
                "clearance": [c.to_dict() for c in self.clearance],
                "clearance_summary": self.clearance_summary.to_dict()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ScenarioOverview:
        u, v = d["map_size_m"]
        return cls(str(d["scenario"]), tuple(int(t) for t in d["trials"]), (float(u), float(v)),
                   None if d.get("n_reached_goal") is None else int(d["n_reached_goal"]),
                   tuple(str(n) for n in d.get("notes", ())),
                   tuple(TrialCompletion.from_dict(c) for c in d.get("completion", ())),
                   tuple(TrialClearance.from_dict(c) for c in d.get("clearance", ())),
                   Summary.from_dict(d.get("clearance_summary", {"n": 0})))


@dataclass(frozen=True)
class AnalysisStats:
    """Every statistic of an analysis. JSON round trip: ``from_json(s.to_json()) == s``."""

    overview: tuple[ScenarioOverview, ...] = ()
    errors: tuple[ErrorStat, ...] = ()
    paired: tuple[PairedComparison, ...] = ()
    plans: tuple[PlanRepeatability, ...] = ()
    trajectories: tuple[TrajectoryDeviation, ...] = ()
    velocities: tuple[VelocityStat, ...] = ()
    confidence: float = CONFIDENCE
    reported_test: str = REPORTED_TEST

    @property
    def scenarios(self) -> tuple[str, ...]:
        return tuple(o.scenario for o in self.overview)

    def scenario_overview(self, scenario: str) -> ScenarioOverview:
        for o in self.overview:
            if o.scenario == scenario:
                return o
        raise BadInputError(f"no statistics for scenario {scenario!r}",
                            hint=f"known scenarios: {', '.join(self.scenarios)}")

    def error(self, scenario: str, tracker: Tracker | str, node: int | None = None) -> ErrorStat:
        """The error row of a scenario and tracker at ``node`` (None = overall)."""
        for e in self.errors:
            if e.scenario == scenario and e.tracker == Tracker(tracker) and e.node == node:
                return e
        raise BadInputError(f"no {tracker} error statistics for scenario {scenario!r} node {node}")

    def paired_for(self, scenario: str) -> PairedComparison:
        return next(p for p in self.paired if p.scenario == scenario)

    def plan_for(self, scenario: str) -> PlanRepeatability:
        return next(p for p in self.plans if p.scenario == scenario)

    def trajectory_for(self, scenario: str, trial: int | None = None) -> TrajectoryDeviation:
        return next(t for t in self.trajectories if t.scenario == scenario and t.trial == trial)

    def velocity_for(self, scenario: str, unit: VelocityUnit | str, trial: int | None = None) -> VelocityStat:
        return next(v for v in self.velocities
                    if v.scenario == scenario and v.unit == VelocityUnit(unit) and v.trial == trial)

    def to_dict(self) -> dict[str, Any]:
        return {
            "confidence": self.confidence,
            "reported_test": self.reported_test,
            "overview": [o.to_dict() for o in self.overview],
            "errors": [e.to_dict() for e in self.errors],
            "paired": [p.to_dict() for p in self.paired],
            "plans": [p.to_dict() for p in self.plans],
            "trajectories": [t.to_dict() for t in self.trajectories],
            "velocities": [v.to_dict() for v in self.velocities],
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> AnalysisStats:
        try:
            return cls(
                overview=tuple(ScenarioOverview.from_dict(x) for x in d.get("overview", ())),
                errors=tuple(ErrorStat.from_dict(x) for x in d.get("errors", ())),
                paired=tuple(PairedComparison.from_dict(x) for x in d.get("paired", ())),
                plans=tuple(PlanRepeatability.from_dict(x) for x in d.get("plans", ())),
                trajectories=tuple(TrajectoryDeviation.from_dict(x) for x in d.get("trajectories", ())),
                velocities=tuple(VelocityStat.from_dict(x) for x in d.get("velocities", ())),
                confidence=float(d.get("confidence", CONFIDENCE)),
                reported_test=str(d.get("reported_test", REPORTED_TEST)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise BadInputError(f"statistics record is invalid ({type(exc).__name__}: {exc})",
                                hint="write it with AnalysisStats.to_json") from None

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> AnalysisStats:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise BadInputError(f"statistics JSON is not valid ({exc})") from None
        return cls.from_dict(data)

    def merge(self, *others: AnalysisStats) -> AnalysisStats:
        """Combine the statistics of batches that cover DIFFERENT scenarios (e.g. one batch per case).

        Paired tests and path comparisons cannot be combined from summaries, so batches sharing a
        scenario are refused: concatenate their tables (``AnalysisTables.concat``) and recompute.
        """
        seen = set(self.scenarios)
        for other in others:
            overlap = seen & set(other.scenarios)
            if overlap:
                raise BadInputError(
                    f"cannot merge statistics: scenarios {', '.join(sorted(overlap))} are in two batches",
                    hint="concatenate the batches' tables with AnalysisTables.concat and call compute_stats",
                )
            seen |= set(other.scenarios)
        out = self
        for other in others:
            out = AnalysisStats(
                overview=out.overview + other.overview, errors=out.errors + other.errors,
                paired=out.paired + other.paired, plans=out.plans + other.plans,
                trajectories=out.trajectories + other.trajectories,
                velocities=out.velocities + other.velocities,
                confidence=out.confidence, reported_test=out.reported_test,
            )
        return out

    def notes(self) -> tuple[str, ...]:
        """Every note, prefixed with where it applies (for reports)."""
        out: list[str] = []
        for o in self.overview:
            out += [f"{o.scenario}: {n}" for n in o.notes]
        for p in self.paired:
            if p.note:
                out.append(f"{p.scenario} KF vs KLT: {p.note}")
        for q in self.plans:
            if q.note:
                out.append(f"{q.scenario} plans: {q.note}")
        for t in self.trajectories:
            if t.trial is None and t.summary.note:
                out.append(f"{t.scenario} trajectories: {t.summary.note}")
        return tuple(out)

    def to_frames(self) -> dict[str, pd.DataFrame]:
        """The statistics as flat tables (one per result kind) for CSV / Parquet / printing."""
        def summ(s: Summary) -> dict[str, Any]:
            return ({st.value: s.get(st) for st in Statistic}
                    | {"ci_method": s.ci_method, "values": ",".join(f"{v:.6g}" for v in s.values), "note": s.note})

        def frame(rows: list[dict[str, Any]], int_cols: Sequence[str] = ()) -> pd.DataFrame:
            df = pd.DataFrame(rows)
            for c in int_cols:
                if c in df.columns:
                    df[c] = df[c].astype("Int64")
            for c in df.columns:
                if df[c].dtype == object and all(v is None or isinstance(v, float | int) and not isinstance(v, bool)
                                                 for v in df[c]):
                    df[c] = df[c].astype(float)
            return df

        return {
            "overview": frame([{"scenario": o.scenario, "n_trials": o.n_trials,
                                "trials": ",".join(map(str, o.trials)),
                                "map_u_m": o.map_size_m[0], "map_v_m": o.map_size_m[1],
                                "n_reached_goal": o.n_reached_goal,
                                "completion": "; ".join(f"trial {c.trial}: {c.text}" for c in o.completion),
                                "nodes_not_reached": o.nodes_not_reached,
                                "closest_clearance_m": o.clearance_summary.min,
                                "mean_closest_clearance_m": o.clearance_summary.mean,
                                "trial_clearances_m": ",".join(f"trial {c.trial}: {c.clearance_m:.4f}"
                                                               for c in o.clearance if c.clearance_m is not None),
                                "trials_below_margin_half": ",".join(map(str, o.trials_too_close)),
                                "notes": "; ".join(o.notes)}
                               for o in self.overview], ["n_reached_goal"]),
            "error_stats": frame([{"scenario": e.scenario, "tracker": e.tracker,
                                   "scope": "overall" if e.node is None else "node", "node": e.node,
                                   "not_reached": e.not_reached}
                                  | summ(e.summary) for e in self.errors], ["node", "n"]),
            "paired_tests": frame([{"scenario": p.scenario, "n_pairs": p.n_pairs,
                                    "klt_mean_pct": p.klt_mean_pct, "kf_mean_pct": p.kf_mean_pct,
                                    "improvement_mean_pct": p.improvement.mean,
                                    "improvement_std_pct": p.improvement.std,
                                    "improvement_ci95_low_pct": p.improvement.ci95_low,
                                    "improvement_ci95_high_pct": p.improvement.ci95_high,
                                    "trial_differences_pct": ",".join(f"{v:.4g}" for v in p.improvement.values),
                                    "n_trials": p.n_trials,
                                    "relative_improvement_pct": p.relative_improvement_pct,
                                    "t_statistic": p.t_statistic, "t_pvalue": p.t_pvalue,
                                    "wilcoxon_statistic": p.wilcoxon_statistic,
                                    "wilcoxon_pvalue": p.wilcoxon_pvalue,
                                    "effect_dz": p.effect_dz, "effect_dz_ci95_low": p.effect_dz_ci95_low,
                                    "effect_dz_ci95_high": p.effect_dz_ci95_high,
                                    "permutation_pvalue": p.permutation_pvalue,
                                    "reported_test": p.reported_test, "reported_pvalue": p.reported_pvalue,
                                    "note": p.note} for p in self.paired]),
            "plan_repeatability": frame([{"scenario": q.scenario, "n_trials": q.n_trials,
                                          "reference_trial": q.reference_trial,
                                          "identical": q.identical,
                                          "differing_trials": ",".join(map(str, q.differing_trials)),
                                          "node_counts": ",".join(map(str, q.node_counts)),
                                          "max_node_offset_m": q.max_node_offset_m, "note": q.note}
                                         for q in self.plans], ["reference_trial"]),
            "trajectory_repeatability": frame([{"scenario": t.scenario, "trial": t.trial,
                                                "reference_trial": t.reference_trial}
                                               | summ(t.summary) for t in self.trajectories],
                                              ["trial", "reference_trial", "n"]),
            "velocity_stats": frame([{"scenario": v.scenario, "trial": v.trial, "unit": v.unit}
                                     | summ(v.summary) for v in self.velocities], ["trial", "n"]),
        }


# ---------------------------------------------------------------------------------------------
# computations


def _scored_rows(node_errors: pd.DataFrame, scenario: str) -> pd.DataFrame:
    """The scenario's node errors that count: reached nodes past the start (``scored_mask``)."""
    ne = validate_table(node_errors, TableName.NODE_ERRORS)
    ne = ne[ne[NodeErrorsCol.SCENARIO] == scenario]
    return ne[scored_mask(ne)]


START_NOTE = "start node: 0 by construction (the plan begins at the robot); shown, not scored"


def _start_summary(errors: pd.Series) -> Summary:
    """The start node's row: n, min, max and the values, no mean / std / interval (not scored)."""
    x = errors.to_numpy(dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return Summary(n=0, note=START_NOTE)
    return Summary(n=int(x.size), min=float(x.min()), max=float(x.max()), note=START_NOTE,
                   values=tuple(float(v) for v in x) if x.size < SHOW_VALUES_BELOW else ())


def error_stats(node_errors: pd.DataFrame, scenario: str) -> tuple[ErrorStat, ...]:
    """Per-node and overall error summaries of one scenario, KLT then KF (nodes ascending).

    Only reached nodes count; the per-node n is the number of trials that reached the node.
    The start node is listed (``scored`` False, no mean or interval) and counts in no overall row.
    """
    every = validate_table(node_errors, TableName.NODE_ERRORS)
    every = every[every[NodeErrorsCol.SCENARIO] == scenario]
    reached = (every[NodeErrorsCol.REACHED].astype(bool) if NodeErrorsCol.REACHED.value in every.columns
               else pd.Series(True, index=every.index))
    missed = every[~reached]
    ne = _scored_rows(node_errors, scenario)
    start = every[reached & (every[NodeErrorsCol.NODE] == START_NODE)]
    out: list[ErrorStat] = []
    for tracker in Tracker:
        rows = ne[ne[NodeErrorsCol.TRACKER] == tracker.value]
        start_rows = start[start[NodeErrorsCol.TRACKER] == tracker.value]
        miss = missed[missed[NodeErrorsCol.TRACKER] == tracker.value]
        miss_by_node = miss.groupby(NodeErrorsCol.NODE.value).size()
        for node in sorted(set(rows[NodeErrorsCol.NODE]) | set(miss[NodeErrorsCol.NODE])
                           | set(start_rows[NodeErrorsCol.NODE])):
            if node == START_NODE:
                out.append(ErrorStat(scenario, tracker.value, int(node),
                                     _start_summary(start_rows[NodeErrorsCol.ERROR_PCT]),
                                     int(miss_by_node.get(node, 0)), scored=False))
                continue
            grp = rows[rows[NodeErrorsCol.NODE] == node]
            out.append(ErrorStat(scenario, tracker.value, int(node),
                                 summarize(grp[NodeErrorsCol.ERROR_PCT], unit="trial", positive=True),
                                 int(miss_by_node.get(node, 0))))
        # overall: one sample per trial = that trial's mean over its scored nodes (start excluded)
        trial_means = rows.groupby(NodeErrorsCol.TRIAL.value, sort=True)[NodeErrorsCol.ERROR_PCT.value].mean()
        out.append(ErrorStat(scenario, tracker.value, None,
                             summarize(trial_means.to_numpy(), unit="trial", positive=True),
                             int((miss[NodeErrorsCol.NODE] != START_NODE).sum())))
    return tuple(out)


def trial_pairs(node_errors: pd.DataFrame, scenario: str) -> pd.DataFrame:
    """(trial, node) rows with both trackers' errors at scored nodes (reached, not the start):
    columns run_id, trial, node, error_pct_klt, error_pct_kf."""
    ne = _scored_rows(node_errors, scenario)
    keys = [NodeErrorsCol.RUN_ID.value, NodeErrorsCol.TRIAL.value, NodeErrorsCol.NODE.value]
    klt = ne[ne[NodeErrorsCol.TRACKER] == Tracker.KLT.value][[*keys, NodeErrorsCol.ERROR_PCT.value]]
    kf = ne[ne[NodeErrorsCol.TRACKER] == Tracker.KF.value][[*keys, NodeErrorsCol.ERROR_PCT.value]]
    return klt.merge(kf, on=keys, suffixes=("_klt", "_kf")).dropna()


def paired_comparison(node_errors: pd.DataFrame, scenario: str) -> PairedComparison:
    """KF against KLT with one paired sample per trial (see the module doc and the class doc)."""
    pairs = trial_pairs(node_errors, scenario)
    by_trial = pairs.groupby(NodeErrorsCol.TRIAL.value, sort=True)
    means = by_trial[["error_pct_klt", "error_pct_kf"]].mean()
    trials = tuple(int(t) for t in means.index)
    tests = paired_trial_tests(means["error_pct_klt"].to_numpy(), means["error_pct_kf"].to_numpy())
    d_nodes = [(g["error_pct_klt"] - g["error_pct_kf"]).to_numpy(dtype=float) for _, g in by_trial]
    perm = within_trial_permutation(d_nodes) if len(pairs) else None
    improvement = summarize(np.asarray(tests.d), unit="trial")
    klt_mean = _num(means["error_pct_klt"].mean()) if len(means) else None
    rel = (None if klt_mean is None or klt_mean == 0.0 or improvement.mean is None
           else 100.0 * improvement.mean / klt_mean)
    lo, hi = tests.effect_dz_ci if tests.effect_dz_ci is not None else (None, None)
    return PairedComparison(
        scenario=scenario, n_trials=tests.n, n_pairs=len(pairs), klt_mean_pct=klt_mean,
        kf_mean_pct=_num(means["error_pct_kf"].mean()) if len(means) else None,
        improvement=replace(improvement, values=tests.d if tests.n < SHOW_VALUES_BELOW else ()),
        relative_improvement_pct=rel,
        t_statistic=_num(tests.t_statistic), t_pvalue=_num(tests.t_pvalue),
        wilcoxon_statistic=_num(tests.wilcoxon_statistic), wilcoxon_pvalue=_num(tests.wilcoxon_pvalue),
        effect_dz=_num(tests.effect_dz), effect_dz_ci95_low=_num(lo), effect_dz_ci95_high=_num(hi),
        permutation_pvalue=_num(perm), trials=trials,
        klt_trial_means=tuple(float(v) for v in means["error_pct_klt"]),
        kf_trial_means=tuple(float(v) for v in means["error_pct_kf"]), note=tests.note,
    )


def _path_xy(paths: pd.DataFrame, scenario: str, kind: PathKind) -> dict[int, np.ndarray]:
    """trial -> (N, 2) path of ``kind`` in sample order, floor metres."""
    p = paths[(paths[PathsCol.SCENARIO] == scenario) & (paths[PathsCol.KIND] == kind.value)]
    out: dict[int, np.ndarray] = {}
    for trial, grp in p.groupby(PathsCol.TRIAL.value, sort=True):
        grp = grp.sort_values(PathsCol.SEQ.value)
        out[int(trial)] = grp[[PathsCol.X_M.value, PathsCol.Y_M.value]].to_numpy(dtype=float)  # type: ignore[call-overload]
    return out


def plan_repeatability(paths: pd.DataFrame, scenario: str, trials: Sequence[int]) -> PlanRepeatability:
    """Compare every trial's shape-aware plan exactly with the first trial's (see module doc)."""
    plans = _path_xy(validate_table(paths, TableName.PATHS), scenario, PathKind.SHAPE_AWARE)
    missing = [t for t in trials if t not in plans]
    notes = [f"trials {', '.join(map(str, missing))} have no shape-aware plan"] if missing else []
    have = [t for t in trials if t in plans]
    counts = tuple(len(plans[t]) for t in have)
    if len(have) < 2:
        notes.append(f"{len(have)} trial(s) with a plan: nothing to compare")
        return PlanRepeatability(scenario, len(trials), have[0] if have else None, None, (), counts,
                                 None, "; ".join(notes))
    ref = plans[have[0]]
    differing = tuple(t for t in have[1:] if not np.array_equal(plans[t], ref))
    same_len = all(len(plans[t]) == len(ref) for t in have)
    offset = (max(float(np.max(np.linalg.norm(plans[t] - ref, axis=1), initial=0.0)) for t in have)
              if same_len else None)
    return PlanRepeatability(scenario, len(trials), have[0], not differing, differing, counts,
                             offset, "; ".join(notes))


def trajectory_repeatability(paths: pd.DataFrame, scenario: str,
                             kind: PathKind = PathKind.EXECUTED_KF) -> tuple[TrajectoryDeviation, ...]:
    """Cross-track deviation of each later trial's executed path from the first trial's (m)."""
    tracks = _path_xy(validate_table(paths, TableName.PATHS), scenario, kind)
    tracks = {t: xy for t, xy in tracks.items() if len(xy)}
    if len(tracks) < 2:
        ref_trial = next(iter(tracks), None)
        note = f"{len(tracks)} trial(s) with an executed path: no deviation to measure"
        return (TrajectoryDeviation(scenario, None, ref_trial, Summary(n=0, note=note)),)
    ref_trial, *later = sorted(tracks)
    per_trial: list[TrajectoryDeviation] = []
    pooled: list[np.ndarray] = []
    for t in later:
        dev = distance_to_polyline_m(tracks[t], tracks[ref_trial])
        pooled.append(dev)
        per_trial.append(TrajectoryDeviation(scenario, t, ref_trial, summarize(dev, ci=False, unit="sample")))
    scenario_row = TrajectoryDeviation(scenario, None, ref_trial,
                                       summarize(np.concatenate(pooled), ci=False, unit="sample"))
    return (scenario_row, *per_trial)


def velocity_stats(frames: pd.DataFrame, scenario: str) -> tuple[VelocityStat, ...]:
    """Speed per trial over its frames, and per scenario over trial means, in m/frame and m/s."""
    fr = validate_table(frames, TableName.FRAMES)
    fr = fr[fr[FramesCol.SCENARIO] == scenario]
    out: list[VelocityStat] = []
    for unit, col in ((VelocityUnit.M_PER_FRAME, FramesCol.VELOCITY_M_PER_FRAME),
                      (VelocityUnit.M_S, FramesCol.VELOCITY_M_S)):
        means: list[float] = []
        per_trial: list[VelocityStat] = []
        for trial, grp in fr.groupby(FramesCol.TRIAL.value, sort=True):
            s = summarize(grp[col.value], ci=False, unit="frame")
            per_trial.append(VelocityStat(scenario, int(trial), unit.value, s))  # type: ignore[call-overload]
            if s.mean is not None:
                means.append(s.mean)
        out.append(VelocityStat(scenario, None, unit.value, summarize(means, unit="trial")))
        out.extend(per_trial)
    return tuple(out)


def _overview(tables: AnalysisTables, scenario: str) -> ScenarioOverview:
    trials = tables.trials(scenario)
    runs = tables.runs[tables.runs[RunsCol.SCENARIO] == scenario]
    reached = (int(runs[RunsCol.REACHED_GOAL].sum()) if RunsCol.REACHED_GOAL.value in runs.columns else None)
    notes: list[str] = []
    if len(trials) == 1:
        notes.append("1 trial: no standard deviation or confidence interval across trials")
    ne = tables.node_errors[tables.node_errors[NodeErrorsCol.SCENARIO] == scenario]
    counts = ne[ne[NodeErrorsCol.TRACKER] == Tracker.KF.value].groupby(NodeErrorsCol.TRIAL.value).size()
    if counts.nunique() > 1:
        per = ", ".join(f"trial {t}: {c}" for t, c in counts.items())
        notes.append(f"trials have different node counts ({per}); per-node n says how many contributed")
    no_errors = [t for t in trials if t not in set(ne[NodeErrorsCol.TRIAL])]
    if no_errors:
        notes.append(f"trials {', '.join(map(str, no_errors))} have no node errors")
    completion: list[TrialCompletion] = []
    if {RunsCol.NODES_REACHED.value, RunsCol.NODES_TOTAL.value} <= set(runs.columns):
        for row in runs.sort_values(RunsCol.TRIAL.value).itertuples(index=False):
            r = row._asdict()
            completion.append(TrialCompletion(int(r[RunsCol.TRIAL.value]), int(r[RunsCol.NODES_REACHED.value]),
                                              int(r[RunsCol.NODES_TOTAL.value]),
                                              bool(r.get(RunsCol.REACHED_GOAL.value, False))))
        partial = [c for c in completion if c.nodes_reached < c.nodes_total]
        if partial:
            notes.append("nodes not reached (not scored): " + ", ".join(
                f"trial {c.trial}: {c.nodes_total - c.nodes_reached} of {c.nodes_total}" for c in partial))
    clearance = _trial_clearances(runs)
    too_close = [c for c in clearance if not c.ok]
    if too_close:
        notes.append("executed clearance below margin/2: " + ", ".join(
            f"trial {c.trial}: {c.clearance_m:.3f} < {c.required_m:.3f} m ({c.closest_to})" for c in too_close))
    return ScenarioOverview(scenario, trials, tables.map_size_m(scenario), reached, tuple(notes),
                            tuple(completion), clearance,
                            summarize([c.clearance_m for c in clearance if c.clearance_m is not None], unit="trial"))


def _trial_clearances(runs: pd.DataFrame) -> tuple[TrialClearance, ...]:
    """Each trial's executed clearance from the runs table (none when it lacks the columns)."""
    if RunsCol.CLEARANCE_M.value not in runs.columns:
        return ()
    out = []
    for row in runs.sort_values(RunsCol.TRIAL.value).itertuples(index=False):
        r = row._asdict()
        value = _num(r[RunsCol.CLEARANCE_M.value])
        if value is None:
            continue
        out.append(TrialClearance(int(r[RunsCol.TRIAL.value]), value, str(r.get(RunsCol.CLEARANCE_TO.value, "")),
                                  _num(r.get(RunsCol.CLEARANCE_T_S.value)),
                                  str(r.get(RunsCol.CLEARANCE_SOURCE.value, "")),
                                  float(r.get(RunsCol.CLEARANCE_REQUIRED_M.value, math.nan))))
    return tuple(out)


def compute_stats(tables: AnalysisTables) -> AnalysisStats:
    """All statistics of every scenario in ``tables`` (scenarios in the runs table's order)."""
    overview: list[ScenarioOverview] = []
    errors: list[ErrorStat] = []
    paired: list[PairedComparison] = []
    plans: list[PlanRepeatability] = []
    trajs: list[TrajectoryDeviation] = []
    vels: list[VelocityStat] = []
    for scenario in tables.scenarios():
        overview.append(_overview(tables, scenario))
        errors.extend(error_stats(tables.node_errors, scenario))
        paired.append(paired_comparison(tables.node_errors, scenario))
        plans.append(plan_repeatability(tables.paths, scenario, tables.trials(scenario)))
        trajs.extend(trajectory_repeatability(tables.paths, scenario))
        vels.extend(velocity_stats(tables.frames, scenario))
    return AnalysisStats(tuple(overview), tuple(errors), tuple(paired), tuple(plans), tuple(trajs), tuple(vels))


def heading_table(headings: pd.DataFrame) -> pd.DataFrame:
    """Table 5.1 layout: one row per scenario, one column per node ('Node k', 0-based), labels as cells.

    Nodes a scenario lacks are empty strings.
    """
    h = validate_table(headings, TableName.HEADINGS)
    if h.empty:
        return pd.DataFrame(index=pd.Index([], name="scenario"))
    wide = h.pivot_table(index=HeadingsCol.SCENARIO.value, columns=HeadingsCol.NODE.value,
                         values=HeadingsCol.LABEL.value, aggfunc="first", sort=False)
    wide = wide.reindex(columns=sorted(wide.columns)).fillna("")
    wide.columns = [f"Node {int(c)}" for c in wide.columns]
    wide.index.name = "scenario"
    order = list(dict.fromkeys(h[HeadingsCol.SCENARIO]))
    return wide.loc[order]
