"""Statistics over seeds, with rliable (Agarwal et al., 2021): the mean and the interquartile
mean (IQM) with 95% stratified-bootstrap intervals, and the probability of improvement.

Seeds are the unit: a score array is ``[seeds, tasks]``, one value per seed and task (a
success rate over that run's evaluation episodes); episodes are never pooled across seeds.
Shared by ``paper/results.py`` and ``paper/drop_in.py``.
"""

from __future__ import annotations

import numpy as np

REPS = 5_000  # bootstrap resamples


def mean_and_iqm(scores: dict[str, np.ndarray], reps: int = REPS, seed: int = 0) -> dict[str, dict]:
    """``{name: {"mean", "mean_ci", "iqm", "iqm_ci"}}`` of each ``[seeds, tasks]`` array.

    An array of one seed has its point values and no interval (``None``).
    """
    from rliable import library, metrics

    np.random.seed(seed)  # rliable's bootstrap draws from NumPy's global generator
    spread = {name: x for name, x in scores.items() if len(x) > 1}
    intervals = (
        library.get_interval_estimates(
            spread, lambda x: np.array([metrics.aggregate_mean(x), metrics.aggregate_iqm(x)]), reps=reps
        )[1]
        if spread
        else {}
    )
    out = {}
    for name, x in scores.items():
        (mean_low, iqm_low), (mean_high, iqm_high) = (
            np.asarray(intervals[name]).reshape(2, 2) if name in intervals else ((None, None), (None, None))
        )
        pair = lambda low, high: None if low is None else [float(low), float(high)]  # noqa: E731
        out[name] = dict(
            mean=float(metrics.aggregate_mean(x)),
            mean_ci=pair(mean_low, mean_high),
            iqm=float(metrics.aggregate_iqm(x)),
            iqm_ci=pair(iqm_low, iqm_high),
        )
    return out


def probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> float:
    """rliable's ``metrics.probability_of_improvement``: per task, the share of (run of X, run of Y)
    pairs where X scores higher, ties counting half (the Mann-Whitney U over ``m * n``), averaged over
    tasks. Computed on all pairs at once, since the bootstrap calls it ``reps`` times per pair and a
    Mann-Whitney test per task and call dominated the pages' build."""
    x, y = scores_x[:, None, :], scores_y[None, :, :]
    return float(np.mean((x > y).mean(axis=(0, 1)) + 0.5 * (x == y).mean(axis=(0, 1))))


def improvement(pairs: dict[str, tuple[np.ndarray, np.ndarray]], reps: int = REPS, seed: int | None = 0) -> dict:
    """``{name: (P(X > Y), [low, high])}`` for ``pairs = {name: (X, Y)}`` of ``[seeds, tasks]`` arrays
    (``seed=None`` goes on with NumPy's generator as it is).

    A pair with one seed on a side has its point value and no interval (``None``), as in
    :func:`mean_and_iqm`: resampling a single seed can only return it.
    """
    from rliable import library

    if not pairs:
        return {}
    if seed is not None:
        np.random.seed(seed)
    points, intervals = library.get_interval_estimates(pairs, probability_of_improvement, reps=reps)
    return {
        name: (
            float(np.ravel(points[name])[0]),
            [float(v) for v in np.ravel(intervals[name])] if min(len(x), len(y)) > 1 else None,
        )
        for name, (x, y) in pairs.items()
    }


def interval(value: float, ci: list | None) -> str:
    """``0.52 [0.40, 0.61]``, or ``0.52`` without an interval."""
    return f"{value:.2f}" + ("" if ci is None else f" [{ci[0]:.2f}, {ci[1]:.2f}]")
