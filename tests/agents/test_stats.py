"""agents.stats: IQM, stratified-bootstrap intervals and performance profiles, against
hand-computed values, scipy's own bootstrap, the interval's coverage, and the stratification."""

import numpy as np
import pytest
from scipy import stats as sps

from agents import stats


def test_iqm_is_the_mean_of_the_middle_half():
    assert stats.iqm(np.arange(1.0, 9.0)) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    x = np.array([0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1e9])  # an outlier run either side
    assert stats.iqm(x) == pytest.approx(1.0)
    rng = np.random.default_rng(3)
    y = rng.random((7, 3))
    assert stats.iqm(y) == pytest.approx(sps.trim_mean(y.ravel(), 0.25), abs=0)


def test_same_seed_same_interval_bit_for_bit():
    x = np.random.default_rng(0).random((5, 2))
    a, b = stats.interval(x, seed=7), stats.interval(x, seed=7)
    assert a == b
    assert stats.interval(x, seed=8) != a
    assert a.low <= a.value <= a.high


def test_interval_matches_scipys_percentile_bootstrap():
    """One task: the same percentile interval as scipy.stats.bootstrap, to within the two
    bootstraps' Monte-Carlo error (a few % of the width at 10,000 resamples)."""
    x = np.random.default_rng(11).normal(2.0, 1.0, size=40)
    ours = stats.interval(x, "mean", reps=20_000, seed=1)
    ref = sps.bootstrap((x,), np.mean, n_resamples=20_000, method="percentile",
                        confidence_level=0.95, random_state=np.random.default_rng(2))
    width = ref.confidence_interval.high - ref.confidence_interval.low
    assert ours.value == pytest.approx(x.mean())
    assert abs(ours.low - ref.confidence_interval.low) < 0.05 * width
    assert abs(ours.high - ref.confidence_interval.high) < 0.05 * width


def test_95_percent_interval_covers_the_true_mean_about_95_percent_of_the_time():
    rng = np.random.default_rng(5)
    trials, covered = 300, 0
    for k in range(trials):
        x = rng.normal(1.0, 2.0, size=30)
        e = stats.interval(x, "mean", reps=1000, seed=k)
        covered += e.low <= 1.0 <= e.high
    # the percentile bootstrap at n = 30 under-covers slightly (about 93-94 %)
    assert 0.88 <= covered / trials <= 0.99, covered / trials


def test_the_bootstrap_resamples_runs_within_each_task():
    """Stratified: task 1's scores (100+) never move into task 0's column, and each task's
    resample holds only its own runs."""
    a = np.column_stack([np.linspace(0.0, 1.0, 6), 100.0 + np.linspace(0.0, 1.0, 6)])
    lows = stats.bootstrap(a, lambda s: s[:, 1].min() - s[:, 0].max(), reps=2000, seed=0)
    assert lows.min() >= 99.0
    draws = stats.bootstrap(a, "mean", reps=2000, seed=0)
    # every resample mean lies between the smallest and largest possible per-task means
    assert draws.min() >= (0.0 + 100.0) / 2 and draws.max() <= (1.0 + 101.0) / 2
    assert draws.std() > 0.0


def test_one_run_has_no_interval():
    e = stats.interval([0.8])
    assert e.value == 0.8 and np.isnan(e.low) and np.isnan(e.high)
    assert e.format() == "0.8"
    assert stats.interval([0.8, 0.9, 1.0]).format().startswith("0.9 [")


def test_per_run_intervals_are_over_each_runs_episodes():
    runs = [np.ones(20), np.r_[np.zeros(10), np.ones(10)]]
    a, b = stats.per_run(runs)
    assert a == stats.Estimate(1.0, 1.0, 1.0)
    assert b.value == 0.5 and b.low < 0.5 < b.high


@pytest.mark.parametrize("bad, match", [
    ([1.0, np.nan], "finite"), (np.zeros((2, 2, 2)), "shape"), ([], "shape"),
])
def test_bad_scores_are_named(bad, match):
    with pytest.raises(ValueError, match=match):
        stats.interval(bad)


def test_bad_options_are_named():
    with pytest.raises(ValueError, match="confidence must be in"):
        stats.interval([1.0, 2.0], confidence=95)
    with pytest.raises(ValueError, match="reps must be"):
        stats.interval([1.0, 2.0], reps=10)
    with pytest.raises(ValueError, match="statistic must be one of"):
        stats.interval([1.0, 2.0], "mode")


def test_performance_profile_is_a_falling_step_function_inside_its_band(tmp_path):
    scores = np.random.default_rng(2).random((5, 3))
    taus = np.linspace(0.0, 1.0, 41)
    frac, low, high = stats.performance_profile(scores, taus, reps=2000)
    expected = [(scores.ravel() > t).mean() for t in taus]
    np.testing.assert_allclose(frac, expected, atol=0)
    assert np.all(np.diff(frac) <= 0)
    assert np.all(low <= frac) and np.all(frac <= high)
    path = stats.plot_profiles({"a": (frac, low, high)}, taus, tmp_path / "p.png")
    assert path.stat().st_size > 1000
