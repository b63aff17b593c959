"""Aggregate statistics of evaluations, as the field reports them (Agarwal et al. 2021, "Deep
RL at the edge of the statistical precipice"): the interquartile mean (IQM), percentile
intervals from a stratified bootstrap, and performance profiles.

Scores are arrays of shape ``(runs, tasks)`` (a 1-D array is one task): a run is a training
seed (its score one number per task, e.g. its success rate over the held-out episodes), or,
for the interval of one seed, an episode. The stratified bootstrap resamples the runs of each
task with replacement, independently per task (the tasks are fixed, their runs a sample), and
takes the statistic of every resample; the interval is the resamples' percentile interval.
This is the definition of ``rliable.library.StratifiedBootstrap`` and
``get_interval_estimates`` (percentile method), written with numpy here: rliable itself pulls
arch, pandas, seaborn and absl for these few lines. Everything is seeded: the same scores and
seed give the same interval, bit for bit.

With few runs an interval is wide, and it says so: 3 seeds of a 0/1 outcome give intervals
that span most of [0, 1] -- report them, not the best run.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import numpy as np
from scipy import stats

#: Resamples of a bootstrap (rliable's examples use 2,000 to 50,000; 10,000 keeps the
#: Monte-Carlo error of a 95 % bound below ~1 % of the interval's width).
RESAMPLES = 10_000


class Estimate(NamedTuple):
    """A point estimate and its interval ``[low, high]`` (NaN bounds: fewer than 2 runs)."""

    value: float
    low: float
    high: float

    def format(self, spec: str = ".3g") -> str:
        """``"0.95 [0.9, 1]"``; ``"0.95"`` without an interval."""
        if not np.isfinite(self.low):
            return format(self.value, spec)
        return f"{self.value:{spec}} [{self.low:{spec}}, {self.high:{spec}}]"


def _scores(scores) -> np.ndarray:
    """``scores`` as a finite float (runs, tasks) array, else ValueError naming the problem."""
    a = np.asarray(scores, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"scores must be (runs,) or (runs, tasks) with at least one run and "
                         f"task, got shape {np.shape(scores)}")
    if not np.all(np.isfinite(a)):
        raise ValueError("scores must be finite (a NaN or inf score: drop that run or score it)")
    return a


def iqm(scores) -> float:
    """The interquartile mean of all the scores (runs x tasks together): the mean of the middle
    50 % (``scipy.stats.trim_mean(., 0.25)``): robust to an outlier run, less noisy than the
    median."""
    return float(stats.trim_mean(_scores(scores).ravel(), 0.25))


def mean(scores) -> float:
    """The mean of all the scores."""
    return float(np.mean(_scores(scores)))


def median(scores) -> float:
    """The median of all the scores."""
    return float(np.median(_scores(scores)))


#: Statistics by name (``interval(scores, "iqm")``).
STATISTICS: dict[str, Callable[[np.ndarray], float]] = {"iqm": iqm, "mean": mean,
                                                         "median": median}


def _resample_indices(rng: np.random.Generator, runs: int, tasks: int, reps: int) -> np.ndarray:
    """(reps, runs, tasks) run indices: the runs of each task drawn with replacement."""
    return rng.integers(0, runs, size=(reps, runs, tasks))


#: The named statistics over the scores of many resamples at once ((reps, scores) -> (reps,)).
_ROWWISE: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "iqm": lambda x: stats.trim_mean(x, 0.25, axis=1),
    "mean": lambda x: x.mean(axis=1),
    "median": lambda x: np.median(x, axis=1),
}


def bootstrap(scores, statistic: str | Callable = "iqm", reps: int = RESAMPLES,
              seed: int = 0) -> np.ndarray:
    """The statistic of ``reps`` stratified resamples of ``scores`` (reps,)."""
    a = _scores(scores)
    fn = _statistic(statistic)
    rowwise = _ROWWISE.get(statistic) if isinstance(statistic, str) else None
    runs, tasks = a.shape
    rng = np.random.default_rng(seed)
    out = np.empty(reps)
    cols = np.arange(tasks)
    chunk = max(1, 2_000_000 // (runs * tasks))  # resamples per batch of indices (~16 MB)
    for lo in range(0, reps, chunk):
        idx = _resample_indices(rng, runs, tasks, min(chunk, reps - lo))
        sample = a[idx, cols]  # (chunk, runs, tasks)
        if rowwise is not None:
            out[lo:lo + len(idx)] = rowwise(sample.reshape(len(idx), -1))
        else:
            out[lo:lo + len(idx)] = [fn(s) for s in sample]
    return out


def _statistic(statistic: str | Callable) -> Callable:
    if callable(statistic):
        return statistic
    if statistic not in STATISTICS:
        raise ValueError(f"statistic must be one of {sorted(STATISTICS)} or a function, "
                         f"got {statistic!r}")
    return STATISTICS[statistic]


def interval(scores, statistic: str | Callable = "iqm", confidence: float = 0.95,
             reps: int = RESAMPLES, seed: int = 0) -> Estimate:
    """The statistic of ``scores`` and its stratified-bootstrap percentile interval at
    ``confidence`` (in (0, 1)). With one run per task there is nothing to resample: the
    bounds are NaN."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if not (isinstance(reps, int | np.integer) and reps >= 100):
        raise ValueError(f"reps must be an integer >= 100, got {reps!r}")
    a = _scores(scores)
    fn = _statistic(statistic)
    value = float(fn(a))
    if a.shape[0] < 2:
        return Estimate(value, float("nan"), float("nan"))
    draws = bootstrap(a, statistic, reps, seed)
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(draws, [tail, 100.0 - tail])
    return Estimate(value, float(low), float(high))


def per_run(values_by_run: Sequence[Sequence[float]], statistic: str | Callable = "mean",
            confidence: float = 0.95, reps: int = RESAMPLES, seed: int = 0) -> list[Estimate]:
    """For each run (seed), the statistic over its episodes and its bootstrap interval over
    those episodes (one task: the episodes are the run's sample)."""
    return [interval(np.asarray(v, dtype=float), statistic, confidence, reps, seed + i)
            for i, v in enumerate(values_by_run)]


def performance_profile(scores, thresholds, reps: int = RESAMPLES, confidence: float = 0.95,
                        seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The run-score distribution: for each threshold tau, the fraction of (run, task) scores
    above tau, with its stratified-bootstrap interval. Returns ``(fraction, low, high)``, each
    shaped like ``thresholds`` (NaN bounds with fewer than 2 runs)."""
    a = _scores(scores)
    taus = np.asarray(thresholds, dtype=float)
    frac = (a.ravel()[:, None] > taus.ravel()[None, :]).mean(axis=0)
    if a.shape[0] < 2:
        nan = np.full(taus.size, np.nan)
        return frac.reshape(taus.shape), nan.reshape(taus.shape), nan.reshape(taus.shape)
    rng = np.random.default_rng(seed)
    runs, tasks = a.shape
    cols = np.arange(tasks)
    t = taus.ravel()
    draws = np.empty((reps, t.size))
    chunk = max(1, 4_000_000 // (runs * tasks * t.size))  # resamples per batch (~4 MB of bools)
    for lo in range(0, reps, chunk):
        sample = a[_resample_indices(rng, runs, tasks, min(chunk, reps - lo)), cols]
        flat = sample.reshape(sample.shape[0], -1)
        draws[lo:lo + len(flat)] = (flat[:, :, None] > t[None, None, :]).mean(axis=1)
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(draws, [tail, 100.0 - tail], axis=0)
    return (frac.reshape(taus.shape), low.reshape(taus.shape), high.reshape(taus.shape))


def plot_profiles(profiles: Mapping[str, tuple], thresholds, path, xlabel: str = "score",
                  title: str | None = None):
    """A figure of performance profiles (``{name: performance_profile(...)}``) with their
    interval bands, written to ``path`` (PNG or any format matplotlib infers)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    taus = np.asarray(thresholds, dtype=float)
    for name, (frac, low, high) in profiles.items():
        (line,) = ax.plot(taus, frac, label=name)
        if np.all(np.isfinite(low)):
            ax.fill_between(taus, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(r"fraction of runs with score > $\tau$")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
