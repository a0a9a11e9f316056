"""The oracle reward: the true goal-set membership labels the play data, the reference ceiling."""

from __future__ import annotations

from torchrl_sds.baselines.labelling import Labelling, LabellingSettings, context_conditioning, labelled_buffer
from torchrl_sds.baselines.reward_labels import RewardLabelTransform
from torchrl_sds.suite import LoadedTask

__all__ = ["label_with_oracle"]


def label_with_oracle(loaded: LoadedTask, settings: LabellingSettings) -> Labelling:
    """Each sampled transition is rewarded where the task's oracle puts its next position in the goal set."""

    def is_goal(observation, context):
        return loaded.task.success(observation[:, :2], context)

    labels = RewardLabelTransform(loaded.goal_data, is_goal, reward_scheme=settings.reward_scheme)
    return Labelling(
        buffer=labelled_buffer(loaded.transitions, labels, settings.batch_size),
        action_space=None,
        conditioning=context_conditioning(loaded.context_spec),
        goal_module=None,
        description=f"{type(labels).__name__} with the task's oracle",
    )
