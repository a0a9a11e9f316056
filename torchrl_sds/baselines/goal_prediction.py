"""Goal prediction (GP): a goal generator fitted to the examples, and goal-conditioned RL with hindsight.

The generator predicts a goal position from the context; the policy is learned on the play
data alone, relabelled with goals from the same episode's future (TorchRL's
``HERReplayBuffer``), and at test time it is conditioned on the generator's goal.
"""

from __future__ import annotations

from tensordict.nn import TensorDictModule
from torchrl.data import HERReplayBuffer, LazyTensorStorage, Unbounded

from torchrl_sds.baselines.goal_generator import GoalGenerator, fit_goal_generator
from torchrl_sds.baselines.hindsight import GoalReachedReward, hindsight_transitions
from torchrl_sds.baselines.labelling import Labelling, LabellingSettings
from torchrl_sds.context import ContextEncoder
from torchrl_sds.suite import LoadedTask

__all__ = ["label_with_goal_prediction"]


def _position(observation):
    return observation[..., :2]


def label_with_goal_prediction(loaded: LoadedTask, settings: LabellingSettings) -> Labelling:
    """Goals are positions; a goal is reached within half a maze cell of it."""
    generator = GoalGenerator(ContextEncoder(loaded.context_spec), goal_dim=2, hidden=settings.hidden)
    goal_data = loaded.goal_data
    fit_goal_generator(
        generator,
        goal_data.contexts,
        _position(goal_data.goals["observation"]),
        steps=settings.fit_steps,
        seed=settings.seed,
    )
    reward = GoalReachedReward(0.5 * loaded.task.maze.scaling, reward_scheme=settings.reward_scheme)
    buffer = HERReplayBuffer(
        reward,
        her_ratio=1.0,
        strategy="future",
        storage=LazyTensorStorage(loaded.play.numel()),
        batch_size=settings.batch_size,
    )
    buffer.extend(hindsight_transitions(loaded.play, _position).exclude("episode", "step"))
    goal_features = ContextEncoder(Unbounded(shape=(2,)))  # the goal as it is
    return Labelling(
        buffer=buffer,
        action_space=None,
        conditioning=TensorDictModule(goal_features, in_keys=["desired_goal"], out_keys=["context_features"]),
        goal_module=TensorDictModule(generator, in_keys=["context"], out_keys=["desired_goal"]),
        description=f"HERReplayBuffer(strategy='future') with {type(generator).__name__} goals",
    )
