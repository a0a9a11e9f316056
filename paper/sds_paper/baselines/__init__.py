"""SDS and the paper's baselines, on the same footing: labellings of the same replay buffer.

Every labelling takes a shipped task's unlabeled play data and positive context-goal examples
(:class:`~torchrl_sds.suite.LoadedTask`) and returns a :class:`Labelling`: the replay buffer,
the action space, and the modules the networks read. The networks, the loss and the
evaluation stay the same; only the labelling differs.

- ``sds`` (the default): :class:`~torchrl_sds.SDSTransform`, the goal examples as fictitious
  ``a+`` steps (:func:`~sds_paper.baselines.labelling.label_with_sds`);
- ``context_agnostic``: the paper's context-agnostic IQL: the play data rewarded for reaching
  the ``original`` task's goal, networks blind to the context
  (:func:`~sds_paper.baselines.context_agnostic.label_context_agnostic`);
- ``sds_blind``: SDS with networks that never see the context;
- ``oracle``: the true goal-set membership rewards the play data (:class:`RewardLabelTransform`
  with the task's oracle), the reference ceiling;
- ``rp``, ``uds_rp``, ``pds``: a learned goal test (:class:`RewardModel`,
  :class:`PredictedGoalSet`) rewards them: fitted to the positives only, with dynamics
  negatives, or as a pessimistic ensemble;
- ``goal_prediction``: a goal generator (:class:`GoalGenerator`) and a goal-conditioned policy
  learned with hindsight relabelling (:func:`hindsight_transitions`, :class:`GoalReachedReward`),
  goals being positions reached within half a cell;
- ``goal_prediction_state``: the same with whole states as goals, reached only there, drawn as
  offline goal-conditioned RL draws them (:class:`GeometricHERReplayBuffer`): no task knowledge.

A new baseline is one module of this package holding its ``label_with_...(loaded, settings)``
function, and one line of :data:`LABELLINGS`.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from torchrl_sds.suite import LoadedTask
    >>> from torchrl_sds.tasks import make_task
    >>> task = make_task("four_rooms", "UMaze")
    >>> xy = task.maze.sample_free_xy(400, torch.Generator().manual_seed(0))
    >>> play = TensorDict(
    ...     observation=torch.cat([xy, torch.zeros(400, 2)], -1),
    ...     action=torch.zeros(400, 2),
    ...     episode=torch.arange(400) // 100,
    ...     step=torch.arange(400) % 100,
    ...     next=TensorDict(
    ...         observation=torch.cat([xy, torch.zeros(400, 2)], -1),
    ...         batch_size=[400],
    ...     ),
    ...     batch_size=[400],
    ... )
    >>> loaded = LoadedTask(
    ...     task, "UMaze", play, task.goal_examples(play["observation"])
    ... )
    >>> labelling = make_labelling("sds", loaded, batch_size=8)
    >>> batch = labelling.conditioning(labelling.buffer.sample())
    >>> # the actor's 8 rows after the critic's 8
    >>> batch["action"].shape, batch["context_features"].shape
    (torch.Size([16, 3]), torch.Size([16, 4]))
    >>> oracle = make_labelling("oracle", loaded, batch_size=8)
    >>> oracle.buffer.sample()["action"].shape  # real actions
    torch.Size([8, 2])
"""

from __future__ import annotations

from collections.abc import Callable

from sds_paper.baselines.context_agnostic import label_context_agnostic
from sds_paper.baselines.goal_generator import GoalGenerator, fit_goal_generator
from sds_paper.baselines.goal_prediction import label_with_goal_prediction, label_with_goal_prediction_state
from sds_paper.baselines.hindsight import GeometricHERReplayBuffer, GoalReachedReward, hindsight_transitions
from sds_paper.baselines.labelling import Labelling, LabellingSettings, label_with_sds
from sds_paper.baselines.oracle import label_with_oracle
from sds_paper.baselines.pds import label_with_pds
from sds_paper.baselines.reward_labels import RewardLabelTransform
from sds_paper.baselines.reward_models import PredictedGoalSet, RewardModel, fit_reward_model
from sds_paper.baselines.rp import label_with_rp
from sds_paper.baselines.sds_blind import label_with_blind_sds
from sds_paper.baselines.uds_rp import label_with_uds_rp
from torchrl_sds.suite import LoadedTask

__all__ = [
    "LABELLINGS",
    "GeometricHERReplayBuffer",
    "GoalGenerator",
    "GoalReachedReward",
    "Labelling",
    "LabellingSettings",
    "PredictedGoalSet",
    "RewardLabelTransform",
    "RewardModel",
    "fit_goal_generator",
    "fit_reward_model",
    "hindsight_transitions",
    "make_labelling",
]

#: Every labelling by name, SDS first: ``(loaded, settings) -> Labelling``.
LABELLINGS: dict[str, Callable[[LoadedTask, LabellingSettings], Labelling]] = {
    "sds": label_with_sds,
    "oracle": label_with_oracle,
    "context_agnostic": label_context_agnostic,
    "rp": label_with_rp,
    "uds_rp": label_with_uds_rp,
    "pds": label_with_pds,
    "goal_prediction": label_with_goal_prediction,
    "goal_prediction_state": label_with_goal_prediction_state,
    "sds_blind": label_with_blind_sds,
}


def make_labelling(name: str, loaded: LoadedTask, **settings) -> Labelling:
    """The labelling ``name`` of :data:`LABELLINGS` on ``loaded``'s data.

    Args:
        name (str): a key of :data:`LABELLINGS`.
        loaded (LoadedTask): the task, its play data (with their ``"episode"`` and ``"step"``
            ids) and its goal examples.

    Keyword Args:
        **settings: fields of :class:`LabellingSettings`; the others keep their defaults.
    """
    if name not in LABELLINGS:
        raise ValueError(f"Unknown labelling {name!r}; expected one of {list(LABELLINGS)}.")
    return LABELLINGS[name](loaded, LabellingSettings(**settings))
