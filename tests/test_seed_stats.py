"""paper/seed_stats.py: the statistics over seeds that the benchmark pages report."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load_script
from rliable import metrics


@pytest.fixture(scope="module")
def seed_stats():
    return load_script("paper/seed_stats.py")


@pytest.mark.parametrize("runs_x, runs_y, tasks", [(1, 1, 1), (2, 5, 1), (5, 5, 4), (10, 3, 2)])
@pytest.mark.parametrize("levels", [3, 101])  # few levels: many ties, as success rates over a few episodes have
def test_probability_of_improvement_is_rliables(seed_stats, runs_x, runs_y, tasks, levels):
    generator = np.random.default_rng(runs_x * 100 + runs_y * 10 + tasks + levels)
    x = generator.integers(levels, size=(runs_x, tasks)) / (levels - 1)
    y = generator.integers(levels, size=(runs_y, tasks)) / (levels - 1)
    assert seed_stats.probability_of_improvement(x, y) == pytest.approx(metrics.probability_of_improvement(x, y))
    assert seed_stats.probability_of_improvement(x, x) == 0.5


def test_probability_of_improvement_counts_ties_half_and_averages_tasks(seed_stats):
    x = np.array([[1.0, 0.2], [0.5, 0.2]])
    y = np.array([[0.5, 0.9], [0.0, 0.9]])
    # task 0: of the four pairs, 1 > 0.5, 1 > 0, 0.5 > 0 and a tie: 3.5 / 4; task 1: no win
    assert seed_stats.probability_of_improvement(x, y) == pytest.approx((3.5 / 4 + 0.0) / 2)


def test_improvement_has_an_interval_only_with_two_seeds_a_side(seed_stats):
    better = seed_stats.improvement(
        {
            "spread": (np.array([[0.9], [0.8]]), np.array([[0.1], [0.2]])),
            "single": (np.array([[0.9]]), np.array([[0.1], [0.2]])),
        },
        reps=200,
    )
    assert better["spread"] == (1.0, [1.0, 1.0])
    assert better["single"] == (1.0, None)
