"""The published numbers checked exactly against scipy on fixed data.

The statistical tests in test_inference.py check coverage and error rates, which a too-narrow
interval (ddof 0, n degrees of freedom) passes by chance; here every interval, statistic and
p-value is compared with scipy's own function on fixed samples to 1e-12.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats as sps

from analysis.inference import (
    _dz_interval,
    geometric_mean,
    paired_trial_tests,
    positive_interval,
    t_interval,
    within_trial_permutation,
)
from analysis.stats import Summary, summarize

X = np.array([1.2, 3.4, 2.2, 5.0, 0.7, 2.9])
KLT = np.array([4.1, 3.8, 5.6, 4.9, 6.2, 3.3, 5.1])
KF = np.array([3.2, 3.9, 4.1, 4.0, 4.4, 3.1, 4.6])


def _scipy_t(x: np.ndarray, confidence: float) -> tuple[float, float]:
    lo, hi = sps.t.interval(confidence, df=x.size - 1, loc=float(np.mean(x)), scale=float(sps.sem(x)))
    return float(lo), float(hi)


@pytest.mark.parametrize("confidence", [0.95, 0.90, 0.99])
@pytest.mark.parametrize("n", [2, 3, 6])
def test_t_interval_is_scipys(n: int, confidence: float) -> None:
    x = X[:n]
    assert t_interval(x, confidence) == pytest.approx(_scipy_t(x, confidence), rel=1e-12, abs=1e-12)


def test_t_interval_drops_nan_and_inf_and_needs_two_values() -> None:
    assert t_interval([1.2, math.nan, 3.4, math.inf, 2.2]) == pytest.approx(_scipy_t(X[:3], 0.95), rel=1e-12)
    assert t_interval([1.0, math.nan]) is None
    assert t_interval([]) is None


def test_positive_interval_is_the_exponentiated_log_t_interval() -> None:
    lo, hi = _scipy_t(np.log(X), 0.95)
    assert positive_interval(X) == pytest.approx((math.exp(lo), math.exp(hi)), rel=1e-12)
    assert positive_interval(X, 0.9) == pytest.approx(tuple(math.exp(v) for v in _scipy_t(np.log(X), 0.9)),
                                                      rel=1e-12)
    assert geometric_mean(X) == pytest.approx(float(sps.gmean(X)), rel=1e-12)
    two = np.array([1.0, 4.0])  # the smallest sample with an interval
    assert positive_interval(two) == pytest.approx(tuple(math.exp(v) for v in _scipy_t(np.log(two), 0.95)),
                                                   rel=1e-12)
    assert positive_interval([1.0, 0.0, 2.0]) is None and positive_interval([1.0, -1.0]) is None
    assert positive_interval([2.0]) is None
    assert positive_interval([2.0, math.nan]) is None
    assert geometric_mean([1.0, 0.0]) is None and geometric_mean([]) is None


def test_paired_tests_are_scipys() -> None:
    r = paired_trial_tests(KLT, KF)
    d = KLT - KF
    n = d.size
    assert r.n == n and r.d == pytest.approx(tuple(d), rel=1e-15)
    assert r.mean_d == pytest.approx(float(np.mean(d)), rel=1e-12)
    assert r.ci_d == pytest.approx(_scipy_t(d, 0.95), rel=1e-12)
    t = sps.ttest_rel(KLT, KF)
    assert (r.t_statistic, r.t_pvalue) == pytest.approx((float(t.statistic), float(t.pvalue)), rel=1e-12)
    w = sps.wilcoxon(d, method="exact")
    assert (r.wilcoxon_statistic, r.wilcoxon_pvalue) == pytest.approx((float(w.statistic), float(w.pvalue)),
                                                                      rel=1e-12)
    # d_z = mean(d) / sd(d, ddof=1); the t statistic is d_z sqrt(n), not d_z
    dz = float(np.mean(d) / np.std(d, ddof=1))
    assert r.effect_dz == pytest.approx(dz, rel=1e-12)
    assert r.t_statistic == pytest.approx(dz * math.sqrt(n), rel=1e-12)


def test_the_dz_interval_inverts_the_noncentral_t() -> None:
    r = paired_trial_tests(KLT, KF)
    assert r.effect_dz_ci is not None and r.t_statistic is not None and r.effect_dz is not None
    lo, hi = r.effect_dz_ci
    n, t = r.n, r.t_statistic
    # P(T <= t_obs | ncp = lo sqrt n) = 0.975 and = 0.025 at hi, T ~ nct(n - 1, ncp)
    assert float(sps.nct.cdf(t, n - 1, lo * math.sqrt(n))) == pytest.approx(0.975, abs=1e-9)
    assert float(sps.nct.cdf(t, n - 1, hi * math.sqrt(n))) == pytest.approx(0.025, abs=1e-9)
    assert lo < r.effect_dz < hi
    # and at 90 %: narrower, on its own quantiles
    r90 = paired_trial_tests(KLT, KF, confidence=0.90)
    assert r90.effect_dz_ci is not None
    assert float(sps.nct.cdf(t, n - 1, r90.effect_dz_ci[0] * math.sqrt(n))) == pytest.approx(0.95, abs=1e-9)
    assert float(sps.nct.cdf(t, n - 1, r90.effect_dz_ci[1] * math.sqrt(n))) == pytest.approx(0.05, abs=1e-9)
    assert r90.ci_d == pytest.approx(_scipy_t(KLT - KF, 0.90), rel=1e-12)


def test_the_dz_interval_of_a_negative_effect_mirrors_the_positive_one() -> None:
    pos, neg = paired_trial_tests(KLT, KF), paired_trial_tests(KF, KLT)
    assert pos.effect_dz_ci is not None and neg.effect_dz_ci is not None
    assert neg.effect_dz_ci == pytest.approx((-pos.effect_dz_ci[1], -pos.effect_dz_ci[0]), rel=1e-8)


def test_nan_pairs_are_dropped_pairwise() -> None:
    a, b = KLT.copy(), KF.copy()
    a[1], b[4] = math.nan, math.nan
    keep = [0, 2, 3, 5, 6]
    got, want = paired_trial_tests(a, b), paired_trial_tests(KLT[keep], KF[keep])
    assert got.n == 5 and got.d == pytest.approx(tuple(KLT[keep] - KF[keep]), rel=1e-15)
    for field in ("mean_d", "ci_d", "t_statistic", "t_pvalue", "wilcoxon_statistic", "wilcoxon_pvalue",
                  "effect_dz", "effect_dz_ci"):
        assert getattr(got, field) == pytest.approx(getattr(want, field), rel=1e-12), field
    with pytest.raises(ValueError, match="7 KLT and 6 KF"):
        paired_trial_tests(KLT, KF[:6])


def test_zero_differences_leave_the_wilcoxon_test() -> None:
    a = np.array([3.0, 4.5, 2.0, 6.0, 5.5])
    b = np.array([3.0, 3.5, 2.5, 4.0, 5.0])  # first difference exactly 0
    r = paired_trial_tests(a, b)
    w = sps.wilcoxon((a - b)[1:], method="exact")
    assert (r.wilcoxon_statistic, r.wilcoxon_pvalue) == pytest.approx((float(w.statistic), float(w.pvalue)),
                                                                      rel=1e-12)
    assert "over 4 trial(s): smallest possible p = 0.125" in r.note


def test_degenerate_pairs_say_why() -> None:
    one = paired_trial_tests([1.0, math.nan], [0.5, 2.0])
    assert one.n == 1 and one.mean_d == 0.5 and one.t_pvalue is None and one.ci_d is None
    assert "1 trial(s) with both trackers" in one.note
    equal = paired_trial_tests([2.0, 3.0, 4.0], [1.0, 2.0, 3.0])
    assert equal.t_statistic is None and equal.effect_dz is None and equal.wilcoxon_pvalue is not None
    assert "all trial differences equal" in equal.note
    zero = paired_trial_tests([2.0, 3.0], [2.0, 3.0])
    assert zero.wilcoxon_pvalue is None and "no Wilcoxon" in zero.note


def test_within_trial_permutation_is_the_exact_enumeration() -> None:
    trials = [np.array([0.4, -0.1, 0.3]), np.array([0.2, math.nan, 0.5]), np.array([-0.2, 0.6])]
    parts = [t[np.isfinite(t)] for t in trials]
    obs = abs(np.mean([p.mean() for p in parts]))
    flat = np.concatenate(parts)
    sizes = [p.size for p in parts]
    hits = 0
    for signs in itertools.product((-1.0, 1.0), repeat=flat.size):
        s = np.array(signs) * flat
        chunks = np.split(s, np.cumsum(sizes)[:-1])
        hits += abs(np.mean([c.mean() for c in chunks])) >= obs - 1e-12
    assert within_trial_permutation(trials) == pytest.approx(hits / 2 ** flat.size, rel=1e-12)
    assert within_trial_permutation([np.array([math.nan])]) is None


def test_within_trial_permutation_monte_carlo_is_add_one_smoothed() -> None:
    trials = [np.linspace(0.5, 1.5, 10), np.linspace(0.4, 1.2, 10)]  # 20 nodes all one sign
    p = within_trial_permutation(trials, permutations=999, seed=3)
    assert p == pytest.approx(1 / 1000)  # no flip reaches the observed mean: (0 + 1) / (999 + 1)


def test_summaries_are_scipys() -> None:
    s = summarize(X)
    assert (s.n, s.mean, s.std, s.min, s.max) == pytest.approx(
        (6, float(np.mean(X)), float(np.std(X, ddof=1)), 0.7, 5.0), rel=1e-12)
    assert (s.ci95_low, s.ci95_high) == pytest.approx(_scipy_t(X, 0.95), rel=1e-12)
    assert s.ci_method == "t" and s.values == ()
    p = summarize(X, positive=True)
    lo, hi = _scipy_t(np.log(X), 0.95)
    assert (p.ci95_low, p.ci95_high) == pytest.approx((math.exp(lo), math.exp(hi)), rel=1e-12)
    assert p.ci_method == "log-t" and p.mean == s.mean
    z = summarize([0.0, 1.0, 2.0], positive=True)
    assert z.ci_method == "t, clipped at 0" and z.ci95_low == 0.0
    assert z.ci95_high == pytest.approx(_scipy_t(np.array([0.0, 1.0, 2.0]), 0.95)[1], rel=1e-12)
    assert z.values == (0.0, 1.0, 2.0)
    nan = summarize([1.0, math.nan, 3.0])
    assert nan.n == 2 and nan.mean == 2.0
    assert summarize([4.0]).std is None and summarize([]).n == 0


def test_merged_summaries_equal_the_summary_of_the_union() -> None:
    a, b = summarize(X[:4]), summarize(X[4:])
    m, whole = a.merge(b), summarize(X)
    for field in ("n", "mean", "std", "min", "max", "ci95_low", "ci95_high"):
        assert getattr(m, field) == pytest.approx(getattr(whole, field), rel=1e-12), field
    assert a.merge(Summary(n=0)) is a and Summary(n=0).merge(b) is b
    one = summarize([2.0]).merge(summarize([4.0]))
    assert one.std == pytest.approx(math.sqrt(2.0), rel=1e-12)


@pytest.mark.parametrize("n", [3, 5, 30])
@pytest.mark.parametrize("t_obs", [0.0, 0.5, 3.0, 10.0, 30.0, 60.0, -40.0])
def test_the_dz_interval_is_found_for_small_and_huge_effects(n: int, t_obs: float) -> None:
    # the root search's bracket must reach the noncentrality of a huge effect with few trials
    ci = _dz_interval(t_obs, n, 0.95)
    assert ci is not None
    lo, hi = ci
    assert float(sps.nct.cdf(t_obs, n - 1, lo * math.sqrt(n))) == pytest.approx(0.975, abs=1e-9)
    assert float(sps.nct.cdf(t_obs, n - 1, hi * math.sqrt(n))) == pytest.approx(0.025, abs=1e-9)
    assert lo < t_obs / math.sqrt(n) < hi


def test_two_trials_have_an_interval_of_the_mean_difference() -> None:
    r = paired_trial_tests([4.0, 5.5], [3.0, 3.5])
    assert r.n == 2 and r.ci_d == pytest.approx(_scipy_t(np.array([1.0, 2.0]), 0.95), rel=1e-12)


@pytest.mark.parametrize("n", [50, 51])
def test_wilcoxon_is_exact_up_to_50_trials_then_scipys_auto(n: int) -> None:
    rng = np.random.default_rng(n)
    kf = rng.uniform(2.0, 4.0, n)
    klt = kf + rng.normal(0.3, 1.0, n)
    r = paired_trial_tests(klt, kf)
    want = sps.wilcoxon(klt - kf, method="exact" if n <= 50 else "auto")
    assert r.wilcoxon_pvalue == pytest.approx(float(want.pvalue), rel=1e-12)
    if n > 50:  # scipy's auto is its normal approximation there, not the exact distribution
        assert abs(float(want.pvalue) - float(sps.wilcoxon(klt - kf, method="exact").pvalue)) > 1e-9


def test_summaries_keep_the_samples_below_five_and_take_any_iterable() -> None:
    assert summarize(X[:4]).values == tuple(X[:4]) and summarize(X[:5]).values == ()
    gen = summarize(v for v in X)
    assert (gen.n, gen.mean, gen.std, gen.ci95_low) == (6, summarize(X).mean, summarize(X).std, summarize(X).ci95_low)
    assert summarize(list(X)) == summarize(X)
