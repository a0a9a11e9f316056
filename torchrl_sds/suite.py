"""One call per shipped maze CGO task: what a training script needs of it."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Bounded, TensorSpec
from torchrl.envs import TransformedEnv
from torchrl.envs.transforms import Transform

from torchrl_sds.actions import AugmentedActionSpace
from torchrl_sds.data.maze_data import build_goal_examples, load_or_record
from torchrl_sds.goals import ContextGoalDataset
from torchrl_sds.tasks.ant import ANT_ACTION_SPEC
from torchrl_sds.tasks.evaluation import evaluate, make_eval_env
from torchrl_sds.tasks.maze_tasks import MazeTask
from torchrl_sds.tasks.registry import make_task
from torchrl_sds.validation import check_transitions

__all__ = ["ACTION_SPECS", "LoadedTask", "load_task"]

#: The real action spec of each robot: the point's force, the ant's joint torques.
ACTION_SPECS = {"point": Bounded(-1.0, 1.0, shape=(2,)), "ant": ANT_ACTION_SPEC}


@dataclass
class LoadedTask:
    """A shipped CGO task with its data: the play transitions, the goal examples and its envs.

    Attributes:
        task (MazeTask): the task's contexts, oracle and test sets (for evaluation only).
        maze (str): the gymnasium-robotics maze, e.g. ``"Medium"``.
        play (TensorDict): the unlabeled play transitions: ``"observation"``, ``"action"``,
            ``("next", "observation")``, and ``"episode"`` and ``"step"`` ids; no reward.
        goal_data (ContextGoalDataset): the positive context-goal examples.
    """

    task: MazeTask
    maze: str
    play: TensorDict
    goal_data: ContextGoalDataset

    @property
    def context_spec(self) -> TensorSpec:
        """The spec of one context (for :class:`~torchrl_sds.CatContext` and networks)."""
        return self.task.context_spec

    @property
    def action_spec(self) -> TensorSpec:
        """The spec of one real action of the play data (the robot's)."""
        return ACTION_SPECS[self.task.robot]

    @property
    def transitions(self) -> TensorDict:
        """The play transitions without their episode and step ids, ready for a replay buffer."""
        return self.play.exclude("episode", "step")

    def make_env(
        self, num_envs: int = 1, *, test_set: str | None = None, transforms: Sequence[Transform] = ()
    ) -> TransformedEnv:
        """A batch of ``num_envs`` mazes of the task, each episode with a context of ``test_set``.

        The env starts at the task's start cell, puts the episode's context at ``"context"``
        (:class:`~torchrl_sds.ContextTransform`), takes the augmented actions of SDS
        (:class:`~torchrl_sds.AugmentedActionTransform`), and ends an episode with
        ``("next", "success")`` when the goal set is reached or the context's time limit is
        up; its reward is the CGO reward, ``1`` on success and ``0`` otherwise. ``transforms``
        are appended (e.g. a :class:`~torchrl_sds.CatContext` that the policy reads).
        """
        sampler = self.task.test_sets[test_set or next(iter(self.task.test_sets))]
        return make_eval_env(
            self.task, self.maze, num_envs=num_envs, context_sampler=lambda n: sampler(n), transforms=transforms
        )

    def evaluate(
        self,
        policy: TensorDictModuleBase,
        *,
        test_set: str | None = None,
        num_episodes: int = 100,
        seed: int = 0,
        transforms: Sequence[Transform] = (),
    ) -> dict:
        """Success of ``policy`` on ``test_set``: :func:`~torchrl_sds.tasks.evaluation.evaluate`'s result."""
        return evaluate(
            self.task,
            self.maze,
            policy,
            test_set=test_set,
            num_episodes=num_episodes,
            num_envs=min(50, num_episodes),
            seed=seed,
            transforms=transforms,
        )


def load_task(
    name: str = "four_rooms",
    maze: str = "Medium",
    robot: str = "point",
    *,
    data_kind: str = "diverse",
    data_size: str = "quick",
    goal_source: str = "dataset",
    data_root: str = "data/minari",
    seed: int = 0,
    progress: bool = True,
) -> LoadedTask:
    """A shipped task and its data, recorded locally first if it is not on disk.

    The play data are checked as they load (finite states, actions inside the robot's action
    spec), so no labelling, SDS's or a baseline's, trains on bad data.

    Args:
        name (str): a task of :func:`~torchrl_sds.tasks.make_task`: ``"original"``,
            ``"four_rooms"``, ``"random_cells"`` or their ``"_language"`` versions.
        maze (str): ``"UMaze"``, ``"Medium"`` or ``"Large"``.
        robot (str): ``"point"`` (PointMaze) or ``"ant"`` (AntMaze).

    Keyword Args:
        data_kind (str, optional): how the play data move, ``"diverse"`` or ``"play"``
            (:func:`~torchrl_sds.data.load_or_record`). Defaults to ``"diverse"``.
        data_size (str, optional): ``"tiny"``, ``"quick"`` or ``"full"``. Defaults to ``"quick"``.
        data_root (str, optional): where the local Minari datasets are kept (recorded there when
            missing). Defaults to ``"data/minari"``.
        goal_source (str): ``"dataset"`` (goal examples are perturbed dataset states, as in the
            paper) or ``"oracle"`` (states outside the data).
        seed (int): seeds the recording and the goal examples.
        progress (bool): a progress bar while recording.

    Examples:
        >>> from torchrl_sds.suite import load_task
        >>> loaded = load_task(
        ...     "four_rooms",
        ...     data_size="tiny",
        ...     data_root=getfixture("tmp_path"),
        ...     progress=False,
        ... )
        >>> loaded.play.numel(), loaded.context_spec.space.n, loaded.action_spec.shape
        (2000, 4, torch.Size([2]))
        >>> env = loaded.make_env(2)
        >>> env.action_spec.shape, env.reset()["context"].shape
        (torch.Size([2, 3]), torch.Size([2]))
    """
    task = make_task(name, maze, robot)
    play = load_or_record(
        maze, robot=robot, kind=data_kind, size=data_size, root=data_root, seed=seed, progress=progress
    )
    # checked once as the data enter, for every labelling (the baselines' buffers do not check)
    check_transitions(play, AugmentedActionSpace(ACTION_SPECS[robot]))
    goal_data = build_goal_examples(task, play["observation"], source=goal_source, seed=seed)
    return LoadedTask(task=task, maze=maze, play=play, goal_data=goal_data)
