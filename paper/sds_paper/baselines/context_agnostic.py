"""The paper's context-agnostic baseline: IQL on the original task's reward, the context ignored."""

from __future__ import annotations

import dataclasses

from sds_paper.baselines.labelling import Labelling, LabellingSettings, context_conditioning, label_with_goal_test
from torchrl_sds.suite import LoadedTask
from torchrl_sds.tasks.maze_tasks import OriginalTask

__all__ = ["label_context_agnostic"]


def label_context_agnostic(loaded: LoadedTask, settings: LabellingSettings) -> Labelling:
    """The play data rewarded for reaching the ``original`` task's goal, networks blind to the context.

    The reward is the one D4RL's datasets carry: reaching the goal ball of the maze's
    :class:`~torchrl_sds.tasks.OriginalTask` (its :attr:`~torchrl_sds.tasks.OriginalTask.target`,
    whatever the transition's context), which also ends the episode. Every network gets zero
    context features (:class:`~torchrl_sds.ContextEncoder` with ``blind=True``), so the policy
    goes for D4RL's goal whatever the context asks; on the CGO tasks it succeeds where that
    goal happens to lie in the context's goal set.
    """
    original = OriginalTask(loaded.task.maze, loaded.task.robot)

    def reaches_original_goal(observation, context):
        return original.success(observation[:, :2], original.target.to(observation.device))

    labelling = label_with_goal_test(
        loaded,
        reaches_original_goal,
        settings,
        f"RewardLabelTransform with the original task's goal {original.target.tolist()}",
    )
    return dataclasses.replace(
        labelling,
        conditioning=context_conditioning(loaded.context_spec, blind=True),
        description=f"{labelling.description}, blind to the context",
    )
