"""Statistics over seeds, with rliable (Agarwal et al., 2021): the mean and the interquartile
mean (IQM) with 95% stratified-bootstrap intervals, and the probability of improvement.

Seeds are the unit: a score array is ``[seeds, tasks]``, one value per seed and task (a
success rate over that run's evaluation episodes); episodes are never pooled across seeds.
Records become per-seed scores here too (``table_rows``: ``{cell: {column: {seed: success}}}``),
with the pages' aggregates over cells, pairwise probabilities of improvement and the late-average
and drift of each learning curve. Shared by ``paper/results.py`` and ``paper/drop_in.py``.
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


def row_of(job: tuple, record: dict, column: str) -> str:
    """A run's row: the values of the swept settings other than the seed and the column, else its task."""
    return " ".join(v for k, v in job if k not in ("seed", column)) or record["config"]["task"]


def table_rows(records: dict, column: str, score=lambda record: record["success"]) -> dict:
    """``{(row, test_set): {column value: {seed: success}}}``, success per test set as ``score`` reads it
    from a record (by default its final evaluation)."""
    cells = {}
    for job, record in records.items():
        for test_set, success in score(record).items():
            by_seed = cells.setdefault((row_of(job, record, column), test_set), {}).setdefault(dict(job)[column], {})
            by_seed[int(record["config"]["seed"])] = success
    return cells


def histories_of(records: dict, column: str, value: str, row: str) -> list:
    return [r["history"] for job, r in records.items() if dict(job)[column] == value and row_of(job, r, column) == row]


def seed_scores(by_seed: dict) -> np.ndarray:
    """A cell's ``{seed: success}`` as rliable's ``[seeds, 1]`` score array, in seed order."""
    return np.array([[v] for _, v in sorted(by_seed.items())])


def cell_statistics(cells: dict, columns: list[str], reps: int) -> dict:
    """``{(row, test_set): {column: mean and IQM with intervals}}`` over each cell's seeds."""
    return {
        key: mean_and_iqm({c: seed_scores(by_column[c]) for c in columns if c in by_column}, reps=reps)
        for key, by_column in cells.items()
    }


def statistics(cells: dict, columns: list[str], reps: int, rows: set | None = None) -> dict:
    """Mean and IQM with intervals per cell, and over the cells that every column has (per column, the
    seeds that all those cells have): while a grid fills, each aggregate covers the same cells. Over
    two cells or more, also the probability that the first column beats each (``overall_better``).
    ``rows``, if given, are the only rows the aggregate covers (a page's own tasks, not those it adds)."""
    present = [c for c in columns if any(c in by_column for by_column in cells.values())]
    shared = [
        key
        for key, by_column in cells.items()
        if all(c in by_column for c in present) and (rows is None or key[0] in rows)
    ]
    overall = {}
    for c in present:
        per_cell = [cells[key][c] for key in shared]
        seeds = sorted(set.intersection(*(set(s) for s in per_cell))) if per_cell else []
        if seeds:
            overall[c] = np.array([[by_seed[s] for by_seed in per_cell] for s in seeds])
    return {
        "cells": cell_statistics(cells, columns, reps),
        "overall": mean_and_iqm(overall, reps=reps),
        "overall_scores": overall,
        "overall_cells": shared,
        "overall_better": overall_improvement(overall, reps) if len(shared) > 1 and overall else {},
    }


def overall_improvement(scores: dict[str, np.ndarray], reps: int) -> dict:
    """``{column: (P(first column > it), [low, high])}`` over the cells every method has, from each
    column's ``[seeds, cells]`` scores (rliable's average over cells of the per-cell probability, which
    compares any two seed counts, so a column a seed ahead of another is still compared with it)."""
    first, *others = scores
    return improvement({c: (scores[first], scores[c]) for c in others}, reps=reps)


def pairwise(cells: dict, columns: list[str], reps: int, reference: str = "sds") -> dict:
    """``{(row, test_set): {column: (P(reference > it), [low, high])}}`` over seeds, where both have two or more."""
    out = {}
    for key, by_column in cells.items():
        if len(by_column.get(reference, {})) < 2:
            continue
        first = seed_scores(by_column[reference])
        pairs = {
            c: (first, seed_scores(by_column[c])) for c in columns if c != reference and len(by_column.get(c, {})) >= 2
        }
        out[key] = improvement(pairs, reps=reps)
    return out


def seed_curves(histories: list, test_set: str) -> tuple[list, np.ndarray]:
    """The evaluation steps every seed's history has, and each seed's success there, ``[seeds, steps]``.

    A run resumed with another ``eval_every`` has evaluations at steps the others lack.
    """
    by_step = [dict(history) for history in histories]
    steps = sorted(set.intersection(*(set(h) for h in by_step)))
    return steps, np.array([[h[step][test_set] for step in steps] for h in by_step])


#: A mean curve has reached its plateau where it moves by less than this over the last third of training.
PLATEAU = 0.05


def last_third(steps: list) -> np.ndarray:
    """Which of the evaluation ``steps`` lie in the last third of training."""
    steps = np.asarray(steps)
    return steps >= steps[-1] * 2 / 3


def late_success(record: dict) -> dict:
    """``{test_set: success}`` averaged over the run's evaluations in the last third of its steps."""
    history = record["history"]
    late = [by_test_set for (_, by_test_set), kept in zip(history, last_third([step for step, _ in history])) if kept]
    return {test_set: float(np.mean([e[test_set] for e in late])) for test_set in late[-1]}


def drifts(steps: list, values: np.ndarray) -> np.ndarray:
    """Per seed (a row of ``values``), the change over the last third of training of the least-squares
    line through its evaluations there: where a curve is still heading, which its swing hides."""
    late = last_third(steps)
    return np.polyfit(np.asarray(steps)[late], values[:, late].T, 1)[0] * steps[-1] / 3
