"""Synthetic AntMaze-sized data shared by the performance benchmarks (not a benchmark itself).

The sizes of D4RL's antmaze transitions: a 29-float observation and an 8-float action in
[-1, 1]. The values are random; only shapes and dtypes matter for speed and memory.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_sds import ContextGoalDataset

OBS_DIM, ACTION_DIM, NUM_GOALS = 29, 8, 20_000
ACTION_SPEC = Bounded(-1.0, 1.0, shape=(ACTION_DIM,))


def random_transitions(size: int, generator: torch.Generator | None = None) -> TensorDict:
    """``size`` unlabeled transitions: observation, action, next observation."""
    return TensorDict(
        observation=torch.randn(size, OBS_DIM, generator=generator),
        action=torch.rand(size, ACTION_DIM, generator=generator) * 2 - 1,
        next=TensorDict(observation=torch.randn(size, OBS_DIM, generator=generator), batch_size=[size]),
        batch_size=[size],
    )


def random_goal_data(
    contexts: torch.Tensor | None = None, generator: torch.Generator | None = None
) -> ContextGoalDataset:
    """Goal examples for ``contexts`` (default: ``NUM_GOALS`` integer contexts in 0..3)."""
    if contexts is None:
        contexts = torch.randint(4, (NUM_GOALS,), generator=generator)
    return ContextGoalDataset(contexts, torch.randn(len(contexts), OBS_DIM, generator=generator))
