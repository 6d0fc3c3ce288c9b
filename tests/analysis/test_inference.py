"""Trial-level inference: false-positive rate and coverage in synthetic studies with a known effect
and a known trial-to-trial variance, against the node-level test the analysis used before."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as sps

from analysis.inference import (
    paired_trial_tests,
    positive_interval,
    t_interval,
    within_trial_permutation,
)

TRIALS, NODES = 5, 12
SIGMA_TRIAL = 1.0
"""Trial-to-trial SD of the KLT - KF difference (pp): a trial's run shifts all its nodes alike."""
SIGMA_NODE = 0.5
"""Node-to-node SD of the difference within a trial (pp)."""


def _study(rng: np.random.Generator, effect_pp: float, *, trials: int = TRIALS,
           sigma_trial: float = SIGMA_TRIAL) -> tuple[np.ndarray, np.ndarray]:
    """(trials, nodes) KLT and KF errors, %, with KLT - KF = effect + u_trial + e_node."""
    level = 30.0 + 3.0 * rng.standard_normal((trials, 1)) + rng.standard_normal((trials, NODES))
    u = sigma_trial * rng.standard_normal((trials, 1))
    e = SIGMA_NODE * rng.standard_normal((trials, NODES))
    klt = level
    kf = level - (effect_pp + u + e)
    return klt, kf


def _node_level_p(klt: np.ndarray, kf: np.ndarray) -> float:
    """What the analysis did before: Wilcoxon over all (trial, node) pairs as independent samples."""
    return float(sps.wilcoxon(klt.ravel(), kf.ravel()).pvalue)


def test_trial_level_test_keeps_its_false_positive_rate_and_node_level_does_not() -> None:
    rng = np.random.default_rng(20261215)
    studies = 2000
    trial_rej = node_rej = 0
    for _ in range(studies):
        klt, kf = _study(rng, 0.0)
        res = paired_trial_tests(klt.mean(axis=1), kf.mean(axis=1))
        assert res.t_pvalue is not None
        trial_rej += res.t_pvalue < 0.05
        node_rej += _node_level_p(klt, kf) < 0.05
    trial_rate, node_rate = trial_rej / studies, node_rej / studies
    # binomial SD of a 5 % rate over 2000 studies: 0.49 %; +-2 pp is > 4 SD
    assert 0.03 <= trial_rate <= 0.07, trial_rate
    assert node_rate > 0.4, node_rate  # nodes of one trial counted as independent: anti-conservative


def test_known_effect_is_covered_and_detected() -> None:
    rng = np.random.default_rng(7)
    effect, studies = 1.5, 1000
    covered = detected = dz_covered = 0
    true_dz = effect / math.sqrt(SIGMA_TRIAL**2 + SIGMA_NODE**2 / NODES)
    for _ in range(studies):
        klt, kf = _study(rng, effect, trials=8)
        res = paired_trial_tests(klt.mean(axis=1), kf.mean(axis=1))
        assert res.ci_d is not None and res.effect_dz_ci is not None and res.t_pvalue is not None
        covered += res.ci_d[0] <= effect <= res.ci_d[1]
        dz_covered += res.effect_dz_ci[0] <= true_dz <= res.effect_dz_ci[1]
        detected += res.t_pvalue < 0.05
    assert 0.93 <= covered / studies <= 0.97
    assert 0.93 <= dz_covered / studies <= 0.97  # the noncentral-t interval of d_z is exact
    assert detected / studies > 0.8


def test_exact_wilcoxon_over_trials() -> None:
    res = paired_trial_tests([10.0, 11.0, 12.0], [5.0, 5.5, 5.2])
    assert res.n == 3 and res.wilcoxon_statistic == 0.0
    assert res.wilcoxon_pvalue == pytest.approx(0.25)  # 2 of 2^3 sign patterns are as extreme
    assert "smallest possible p = 0.25" in res.note
    mixed = paired_trial_tests([10.0, 11.0, 12.0, 9.0, 8.0], [5.0, 12.0, 5.2, 5.0, 5.0])
    # d = 5, -1, 6.8, 4, 3: ranks of |d|: 4, 1, 5, 3, 2; W- = 1; exact two-sided p = 2 * 2 / 32
    assert mixed.wilcoxon_statistic == 1.0 and mixed.wilcoxon_pvalue == pytest.approx(4 / 32)


def test_no_test_with_fewer_than_two_trials() -> None:
    res = paired_trial_tests([3.0, np.nan], [1.0, 2.0])
    assert res.n == 1 and res.t_pvalue is None and res.wilcoxon_pvalue is None and res.ci_d is None
    assert "no paired test" in res.note
    with pytest.raises(ValueError, match="2 KLT and 3 KF"):
        paired_trial_tests([1.0, 2.0], [1.0, 2.0, 3.0])


def test_within_trial_permutation_is_exact_for_few_nodes() -> None:
    # one trial, d = 1, 2, 3: of 8 sign flips, |mean| = 2 only for all + and all -: p = 2 / 8
    assert within_trial_permutation([np.array([1.0, 2.0, 3.0])]) == pytest.approx(0.25)
    assert within_trial_permutation([np.array([])]) is None


def test_within_trial_permutation_keeps_its_level_under_the_sharp_null() -> None:
    """No trial effect in the difference (KF and KLT exchangeable at every node): ~5 % false positives."""
    rng = np.random.default_rng(3)
    studies = 400
    rej = 0
    for _ in range(studies):
        klt, kf = _study(rng, 0.0, trials=3, sigma_trial=0.0)
        p = within_trial_permutation(list(klt - kf), permutations=499, seed=int(rng.integers(1 << 30)))
        assert p is not None
        rej += p < 0.05
    assert 0.02 <= rej / studies <= 0.085


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(1e-3, 1e3), min_size=2, max_size=12))
def test_positive_interval_is_positive_and_brackets_the_geometric_mean(values: list[float]) -> None:
    ci = positive_interval(values)
    assert ci is not None
    gm = math.exp(float(np.mean(np.log(values))))
    assert 0 < ci[0] <= gm * (1 + 1e-9) and ci[1] >= gm * (1 - 1e-9)


def test_intervals_need_two_samples() -> None:
    assert t_interval([1.0]) is None and positive_interval([1.0]) is None
    assert positive_interval([0.0, 1.0]) is None


def test_an_effect_too_large_for_the_nct_cdf_gets_no_dz_interval_not_an_error() -> None:
    # two trials, d = 28 and 27: t = 55 on 1 df, where scipy's noncentral t cdf turns NaN
    tests = paired_trial_tests(np.array([35.0, 36.0]), np.array([7.0, 9.0]))
    assert tests.n == 2 and tests.effect_dz is not None and tests.effect_dz > 30
    assert tests.effect_dz_ci is None or all(math.isfinite(v) for v in tests.effect_dz_ci)
