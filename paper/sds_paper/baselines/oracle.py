"""The oracle reward: the true goal-set membership labels the play data, the reference ceiling."""

from __future__ import annotations

from sds_paper.baselines.labelling import Labelling, LabellingSettings, label_with_goal_test
from torchrl_sds.suite import LoadedTask

__all__ = ["label_with_oracle"]


def label_with_oracle(loaded: LoadedTask, settings: LabellingSettings) -> Labelling:
    """Each sampled transition is rewarded where the task's oracle puts its next position in the goal set."""

    def is_goal(observation, context):
        return loaded.task.success(observation[:, :2], context)

    return label_with_goal_test(loaded, is_goal, settings, "RewardLabelTransform with the task's oracle")
