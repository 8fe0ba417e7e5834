"""Aggregates over seeds as rliable computes them (Agarwal et al. 2021, "Deep Reinforcement
Learning at the Edge of the Statistical Precipice"), in NumPy.

``scores`` is a ``[runs, tasks]`` array: one row per seed, one column per task (a single task is
one column). The estimators follow rliable's definitions:

- interquartile mean (IQM): the mean of the middle 50% of all runs × tasks scores, with
  ``int(0.25 n)`` cut from each end (``scipy.stats.trim_mean(x, 0.25)``);
- stratified bootstrap: each replicate resamples the runs of each task with replacement,
  independently per task, and the interval is the percentile one (rliable's default);
- performance profile: the fraction of runs × tasks scores above each threshold τ;
- probability of improvement P(X > Y): per task the Mann–Whitney statistic (ties count ½),
  averaged over tasks.

Every random draw comes from a generator seeded here, so that the report regenerates the same
figures from the same results.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

REPS = 2000  # bootstrap replicates (rliable's examples use 2000 to 50000)
SEED = 0


def _matrix(scores: np.ndarray) -> np.ndarray:
    x = np.asarray(scores, dtype=np.float64)
    x = x[:, None] if x.ndim == 1 else x
    if x.ndim != 2 or x.shape[0] == 0 or not np.isfinite(x).all():
        raise ValueError(f"scores must be a finite [runs, tasks] array, got shape {x.shape}")
    return x


def iqm(scores: np.ndarray) -> float:
    """The interquartile mean of every score."""
    flat = np.sort(_matrix(scores).ravel())
    cut = int(0.25 * len(flat))
    return float(flat[cut : len(flat) - cut].mean())


def median(scores: np.ndarray) -> float:
    """The median of the per-task means (rliable's ``aggregate_median``)."""
    return float(np.median(_matrix(scores).mean(axis=0)))


def mean(scores: np.ndarray) -> float:
    """The mean of the per-task means."""
    return float(_matrix(scores).mean())


def stratified_bootstrap_ci(
    scores: np.ndarray,
    statistic: Callable[[np.ndarray], float] = iqm,
    reps: int = REPS,
    size: float = 0.95,
    seed: int = SEED,
) -> tuple[float, float]:
    """The percentile interval of ``statistic`` over stratified bootstrap replicates."""
    x = _matrix(scores)
    runs, tasks = x.shape
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, runs, size=(reps, runs, tasks))
    replicates = np.array([statistic(np.take_along_axis(x, p, axis=0)) for p in picks])
    tail = (1 - size) / 2 * 100
    low, high = np.percentile(replicates, [tail, 100 - tail])
    return float(low), float(high)


def performance_profile(scores: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """The fraction of scores above each τ of ``thresholds``."""
    flat = _matrix(scores).ravel()
    return np.array([(flat > tau).mean() for tau in np.asarray(thresholds, dtype=np.float64)])


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y): of a run of X beating a run of Y on the same task, averaged over tasks."""
    a, b = _matrix(x), _matrix(y)
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"x and y must score the same tasks, got {a.shape[1]} and {b.shape[1]}")
    per_task = []
    for k in range(a.shape[1]):
        wins = (a[:, k, None] > b[None, :, k]).mean()
        ties = (a[:, k, None] == b[None, :, k]).mean()
        per_task.append(wins + 0.5 * ties)
    return float(np.mean(per_task))
