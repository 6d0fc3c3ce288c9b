"""The tracker defaults hold across frame rates: on runs NOT used to choose them (the validation
seeds) the KF is at least as close to the truth as KLT (RMSE) in >= 90 % of the trials of
CASE I and CASE II x {10, 15, 30} fps x 5 seeds. Slow (~30 simulated runs): see README."""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks.tracker_fps import (
    FPS,
    SCENARIOS,
    SELECTION_BASE,
    TRIALS,
    VALIDATION_BASE,
    recorded_rmse,
    simulate_grid,
    table,
)
from recorder.runs import trial_seed

SAMPLE_LOG_SEEDS = {trial_seed(0, t) for t in (1, 2, 3)}
"""scripts/make_sample_logs.py simulates with the default base seed 0."""


def test_seed_sets_are_disjoint() -> None:
    selection = {trial_seed(SELECTION_BASE, t) for t in range(1, TRIALS + 1)}
    validation = {trial_seed(VALIDATION_BASE, t) for t in range(1, TRIALS + 1)}
    assert not selection & validation and not (selection | validation) & SAMPLE_LOG_SEEDS


@pytest.mark.slow
def test_kf_at_least_as_close_as_klt_in_90_percent_of_validation_trials(tmp_path: Path) -> None:
    logs = simulate_grid(VALIDATION_BASE, tmp_path, jobs=2)
    rows = [recorded_rmse(p) for p in logs]
    print(table(rows))
    assert len(rows) == len(SCENARIOS) * len(FPS) * TRIALS
    assert {r.seed for r in rows}.isdisjoint(SAMPLE_LOG_SEEDS)
    assert {r.fps for r in rows} == set(FPS)
    ok = sum(r.kf_at_least_as_close for r in rows)
    assert ok >= 0.9 * len(rows), table(rows)
