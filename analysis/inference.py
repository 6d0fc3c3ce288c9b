"""Inference with the trial as the experimental unit (pure functions on arrays).

The nodes of one trial share that trial's run (its lighting, detections, re-detections), so
their errors are not independent samples: a test over (trial, node) pairs counts one trial
as many and its false-positive rate grows with the trial-to-trial variance (see
``tests/analysis/test_inference.py``). Here every test takes ONE number per trial:

- ``paired_trial_tests``: d_j = KLT mean - KF mean of trial j; paired t-test and exact
  Wilcoxon signed-rank test over the n trials, the mean difference with its Student-t CI,
  and the standardised effect size d_z = mean(d) / sd(d) with an exact CI from the
  noncentral t distribution (Cumming & Finch 2001): t = d_z sqrt(n) ~ nct(n - 1, delta sqrt(n)).
- ``within_trial_permutation``: for more power on THESE trials: flip the KF/KLT labels of
  every node independently within its trial (2^N relabelings, Monte Carlo when many) and
  compare the mean of the trial means of d. It tests the sharp null "KF and KLT are
  exchangeable at every node of these trials": a statement about the runs observed, not
  about the population of runs (which is the trial-level tests' job).
- ``positive_interval``: CI for a quantity that cannot be negative (an error %): a t-interval
  on the log scale, i.e. the CI of the geometric mean, always > 0.

scipy.stats is imported inside the functions (the module is imported by the report code).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

CONFIDENCE = 0.95
"""Two-sided confidence level of every interval here."""

PERMUTATIONS = 20000
"""Monte Carlo relabelings of the within-trial permutation test when 2^N is larger."""

SHOW_VALUES_BELOW = 5
"""With fewer samples than this, reports list the samples themselves beside any interval."""


def _finite(values: ArrayLike) -> np.ndarray:
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    return x[np.isfinite(x)]


def t_interval(values: ArrayLike, confidence: float = CONFIDENCE) -> tuple[float, float] | None:
    """Student-t interval of the mean (None for n < 2)."""
    from scipy import stats as sps

    x = _finite(values)
    if x.size < 2:
        return None
    half = float(sps.t.ppf(0.5 + confidence / 2.0, x.size - 1)) * float(np.std(x, ddof=1)) / math.sqrt(x.size)
    m = float(np.mean(x))
    return m - half, m + half


def positive_interval(values: ArrayLike, confidence: float = CONFIDENCE) -> tuple[float, float] | None:
    """CI of the geometric mean of positive samples: exp(t-interval of log x); None for n < 2 or
    when a sample is <= 0 (the log scale does not exist there)."""
    x = _finite(values)
    if x.size < 2 or np.any(x <= 0.0):
        return None
    ci = t_interval(np.log(x), confidence)
    assert ci is not None
    return math.exp(ci[0]), math.exp(ci[1])


def geometric_mean(values: ArrayLike) -> float | None:
    x = _finite(values)
    if x.size == 0 or np.any(x <= 0.0):
        return None
    return float(np.exp(np.mean(np.log(x))))


@dataclass(frozen=True)
class PairedTrialTests:
    """KLT against KF with one paired sample per trial; d = KLT - KF (positive = KF better)."""

    n: int
    """Trials with both means."""
    d: tuple[float, ...]
    """Per-trial differences, percentage points, in trial order."""
    mean_d: float | None
    ci_d: tuple[float, float] | None
    """Student-t CI of the mean difference."""
    t_statistic: float | None
    t_pvalue: float | None
    wilcoxon_statistic: float | None
    wilcoxon_pvalue: float | None
    """Exact two-sided signed-rank p (the smallest possible is 2 / 2^n: 0.25 for 3 trials)."""
    effect_dz: float | None
    """mean(d) / sd(d)."""
    effect_dz_ci: tuple[float, float] | None
    note: str = ""


def _dz_interval(t_obs: float, n: int, confidence: float) -> tuple[float, float] | None:
    """Exact CI of d_z by inverting the noncentral t cdf in its noncentrality."""
    from scipy import optimize
    from scipy import stats as sps

    df = n - 1
    lo_q, hi_q = 0.5 + confidence / 2.0, 0.5 - confidence / 2.0

    def f(ncp: float, q: float) -> float:
        return float(sps.nct.cdf(t_obs, df, ncp)) - q

    def root(q: float) -> float | None:
        # cdf falls as ncp grows: expand a bracket around t_obs until the sign changes
        scale = math.sqrt(1.0 + t_obs * t_obs / (2.0 * df))
        for width in (2.0, 4.0, 8.0, 16.0):
            a, b = t_obs - width * scale, t_obs + width * scale
            fa, fb = f(a, q), f(b, q)
            if math.isfinite(fa) and math.isfinite(fb) and fa * fb <= 0:
                try:
                    return float(optimize.brentq(f, a, b, args=(q,), xtol=1e-10))
                except ValueError:  # the nct cdf is NaN inside the bracket (huge t, df 1): no CI
                    return None
        return None

    lo, hi = root(lo_q), root(hi_q)
    if lo is None or hi is None:
        return None
    return lo / math.sqrt(n), hi / math.sqrt(n)


def paired_trial_tests(klt_trial_means: ArrayLike, kf_trial_means: ArrayLike,
                       confidence: float = CONFIDENCE) -> PairedTrialTests:
    """The trial-level paired tests (see the module doc); NaN trials are dropped pairwise."""
    from scipy import stats as sps

    a = np.asarray(klt_trial_means, dtype=np.float64).reshape(-1)
    b = np.asarray(kf_trial_means, dtype=np.float64).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"{a.size} KLT and {b.size} KF trial means")
    ok = np.isfinite(a) & np.isfinite(b)
    d = a[ok] - b[ok]
    n = int(d.size)
    notes: list[str] = []
    mean_d = float(d.mean()) if n else None
    t_stat = t_p = w_stat = w_p = dz = None
    dz_ci = None
    if n < 2:
        notes.append(f"{n} trial(s) with both trackers: no paired test")
    else:
        sd = float(np.std(d, ddof=1))
        if sd == 0.0:
            notes.append("all trial differences equal: t and effect size undefined")
        else:
            t = sps.ttest_rel(a[ok], b[ok])
            t_stat, t_p = float(t.statistic), float(t.pvalue)
            dz = mean_d / sd if mean_d is not None else None
            dz_ci = _dz_interval(t_stat, n, confidence)
        if np.all(d == 0.0):
            notes.append("all trial differences zero: no Wilcoxon test")
        else:
            nz = d[d != 0.0]
            w = sps.wilcoxon(nz, method="exact" if nz.size <= 50 else "auto", alternative="two-sided")
            w_stat, w_p = float(w.statistic), float(w.pvalue)
            notes.append(f"exact Wilcoxon over {nz.size} trial(s): smallest possible p = {2.0 / 2 ** nz.size:.3g}")
    return PairedTrialTests(n, tuple(float(v) for v in d), mean_d, t_interval(d, confidence) if n >= 2 else None,
                            t_stat, t_p, w_stat, w_p, dz, dz_ci, "; ".join(notes))


def within_trial_permutation(d_by_trial: list[np.ndarray], *, permutations: int = PERMUTATIONS,
                             seed: int = 0) -> float | None:
    """Two-sided p of the mean of trial means of d under per-node sign flips within trials.

    ``d_by_trial``: per trial, the node differences KLT - KF. Exact over all 2^N flips when
    N <= 16 nodes in total, else Monte Carlo with ``permutations`` draws (p = (k + 1) / (B + 1)).
    None when no trial has a difference.
    """
    parts = [np.asarray(x, dtype=np.float64)[np.isfinite(x)] for x in d_by_trial]
    parts = [x for x in parts if x.size]
    if not parts:
        return None
    sizes = np.array([x.size for x in parts])
    flat = np.concatenate(parts)
    weight = np.repeat(1.0 / (sizes * len(parts)), sizes)  # mean of trial means = sum w_i d_i
    obs = abs(float(np.sum(weight * flat)))
    n = flat.size
    tol = 1e-12 * max(1.0, obs)
    if n <= 16:
        signs = 1.0 - 2.0 * ((np.arange(2 ** n)[:, None] >> np.arange(n)[None, :]) & 1)
        stats = np.abs(signs @ (weight * flat))
        return float(np.mean(stats >= obs - tol))
    rng = np.random.default_rng(seed)
    k = 0
    for s in range(0, permutations, 2000):
        m = min(2000, permutations - s)
        signs = rng.choice(np.array([-1.0, 1.0]), size=(m, n))
        k += int(np.sum(np.abs(signs @ (weight * flat)) >= obs - tol))
    return (k + 1) / (permutations + 1)
