"""Goal prediction (GP): a goal generator fitted to the examples, and goal-conditioned RL with hindsight.

The generator predicts a goal from the context; the policy is learned on the play data alone,
relabelled with goals from the data (TorchRL's ``HERReplayBuffer``), and at test time it is
conditioned on the generator's goal. Two readings of the paper's GP:

- ``goal_prediction``: goals are positions, reached within half a maze cell, drawn from the
  same episode's future uniformly (TorchRL's ``"future"`` strategy). Which coordinates matter
  and how near counts are task knowledge that SDS does not get.
- ``goal_prediction_state``: goals are whole states, reached only at that state, drawn as
  offline goal-conditioned RL draws them (:class:`GeometricHERReplayBuffer`): no task knowledge.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict.nn import TensorDictModule
from torchrl.data import HERReplayBuffer, LazyTensorStorage, Unbounded

from sds_paper.baselines.goal_generator import GoalGenerator, fit_goal_generator
from sds_paper.baselines.hindsight import GeometricHERReplayBuffer, GoalReachedReward, hindsight_transitions
from sds_paper.baselines.labelling import Labelling, LabellingSettings
from torchrl_sds.context import ContextEncoder
from torchrl_sds.suite import LoadedTask

__all__ = ["label_with_goal_prediction", "label_with_goal_prediction_state"]


def _position(observation):
    return observation[..., :2]


def _state(observation):
    return observation


def label_with_goal_prediction(loaded: LoadedTask, settings: LabellingSettings) -> Labelling:
    """Goals are positions; a goal is reached within half a maze cell of it."""
    reward = GoalReachedReward(0.5 * loaded.task.maze.scaling, reward_scheme=settings.reward_scheme)
    buffer = HERReplayBuffer(
        reward,
        her_ratio=1.0,
        strategy="future",
        storage=LazyTensorStorage(loaded.play.numel()),
        batch_size=settings.batch_size,
    )
    return _goal_conditioned(loaded, settings, _position, buffer)


def label_with_goal_prediction_state(loaded: LoadedTask, settings: LabellingSettings) -> Labelling:
    """Goals are whole states, reached only there; reaching one ends the episode."""
    buffer = GeometricHERReplayBuffer(
        GoalReachedReward(0.0, reward_scheme=settings.reward_scheme),
        storage=LazyTensorStorage(loaded.play.numel()),
        batch_size=settings.batch_size,
    )
    return _goal_conditioned(loaded, settings, _state, buffer)


def _goal_conditioned(
    loaded: LoadedTask,
    settings: LabellingSettings,
    goal_of: Callable[[torch.Tensor], torch.Tensor],
    buffer: HERReplayBuffer,
) -> Labelling:
    """The generator fitted to ``goal_of`` the goal examples, and ``buffer`` filled with the play data."""
    goal_data = loaded.goal_data
    goals = goal_of(goal_data.goals["observation"])
    generator = GoalGenerator(ContextEncoder(loaded.context_spec), goal_dim=goals.shape[-1], hidden=settings.hidden)
    fit_goal_generator(generator, goal_data.contexts, goals, steps=settings.fit_steps, seed=settings.seed)
    buffer.extend(hindsight_transitions(loaded.play, goal_of).exclude("episode", "step"))
    goal_features = ContextEncoder(Unbounded(shape=goals.shape[-1:]))  # the goal as it is
    return Labelling(
        buffer=buffer,
        action_space=None,
        conditioning=TensorDictModule(goal_features, in_keys=["desired_goal"], out_keys=["context_features"]),
        goal_module=TensorDictModule(generator, in_keys=["context"], out_keys=["desired_goal"]),
        description=f"{type(buffer).__name__}, {goal_of.__name__.strip('_')} goals, {type(generator).__name__}",
    )
