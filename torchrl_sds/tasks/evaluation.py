"""Evaluating context-conditioned policies on the maze CGO tasks, in TorchRL envs.

The evaluation env is a batch of gymnasium-robotics mazes (through TorchRL's ``GymWrapper``)
starting at the task's start cell, with the episode's context in the observation
(:class:`~torchrl_sds.ContextTransform`), the augmented action space of SDS
(:class:`~torchrl_sds.AugmentedActionTransform`), and :class:`GoalSetTermination`, which ends
an episode when the oracle says the goal set is reached or the context's time limit is up.
"""

from __future__ import annotations

import copy
import functools
import itertools
import math

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Binary, Composite
from torchrl.envs import CatTensors, Compose, DoubleToFloat, GymWrapper, StepCounter, TransformedEnv
from torchrl.envs.transforms import Transform
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from torchrl_sds._extras import missing_extra
from torchrl_sds.actions import AugmentedActionSpace
from torchrl_sds.env import AugmentedActionTransform, ContextTransform
from torchrl_sds.tasks.controllers import waypoint_controller
from torchrl_sds.tasks.gym_mazes import make_maze_gym_env
from torchrl_sds.tasks.maze_tasks import MazeTask

try:
    import gymnasium as gym
except ImportError as error:
    raise missing_extra(__name__, "mazes", error) from error

__all__ = [
    "Evaluator",
    "GoalSetTermination",
    "OraclePolicy",
    "WanderingPolicy",
    "draw_episodes",
    "evaluate",
    "evaluate_test_sets",
    "make_eval_env",
    "on_cpu",
]


class GoalSetTermination(Transform):
    """Ends episodes on success (``terminated``) or at the context's time limit (``truncated``).

    Writes ``("next", "success")``, and the CGO reward at ``("next", "reward")``: ``1`` on
    success, ``0`` otherwise (the base env's own reward is for its own goal, not the
    context's). Reads the position from the first two entries of the observation, the context
    from ``context_key`` and the step count from a :class:`~torchrl.envs.StepCounter` placed
    before it.

    Args:
        task (MazeTask): its :meth:`~MazeTask.success` oracle and :meth:`~MazeTask.time_limit`.
    """

    def __init__(self, task: MazeTask, *, context_key="context", observation_key="observation"):
        super().__init__(in_keys=[observation_key, context_key, "step_count"], out_keys=["success"])
        self.task = task
        self.context_key = context_key
        self.observation_key = observation_key

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        context = next_tensordict.get(self.context_key)
        success = self.task.success(next_tensordict.get(self.observation_key)[..., :2], context)
        limit = self.task.time_limit(context.cpu()).to(success.device)
        out_of_time = next_tensordict.get("step_count").squeeze(-1) >= limit
        success, out_of_time = success.unsqueeze(-1), out_of_time.unsqueeze(-1)
        terminated = next_tensordict.get("terminated") | success
        truncated = next_tensordict.get("truncated", torch.zeros_like(terminated)) | (out_of_time & ~success)
        next_tensordict.set("success", success)
        reward = next_tensordict.get("reward")
        next_tensordict.set("reward", success.to(reward.dtype).reshape(reward.shape))
        next_tensordict.set("terminated", terminated)
        next_tensordict.set("truncated", truncated)
        next_tensordict.set("done", terminated | truncated)
        return next_tensordict

    def _reset(self, tensordict, tensordict_reset):
        shape = (*tensordict_reset.batch_size, 1)
        tensordict_reset.set("success", torch.zeros(shape, dtype=torch.bool, device=tensordict_reset.device))
        return tensordict_reset

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec["success"] = Binary(
            n=1, shape=(*observation_spec.shape, 1), dtype=torch.bool, device=observation_spec.device
        )
        return observation_spec

    def transform_done_spec(self, done_spec: Composite) -> Composite:
        if "truncated" not in done_spec.keys():
            done_spec["truncated"] = done_spec["done"].clone()
        return done_spec


class _VectorGymWrapper(GymWrapper):
    """TorchRL's ``GymWrapper`` of a gymnasium vector env without autoreset, whose reset without a
    ``"_reset"`` mask resets every env: TorchRL 0.14.1's raises there (docs/upstream.md)."""

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        if tensordict is not None and "_reset" not in tensordict.keys():
            tensordict = None
        return super()._reset(tensordict, **kwargs)


def _gym_mazes(maze_name: str, task: MazeTask, num_envs: int) -> GymWrapper:
    """``num_envs`` mazes starting at the task's start, stepped as one gymnasium vector env (a
    ``SerialEnv`` of wrapped envs costs more in Python per env step than the simulator does)."""
    layout = copy.deepcopy(task.maze.layout)
    row, col = task.start_cell.tolist()
    layout[row][col] = "r"  # gymnasium-robotics resets the robot in the cell marked "r"
    maze = functools.partial(make_maze_gym_env, maze_name, task.robot, 10**6, maze_map=layout)
    vector = gym.vector.SyncVectorEnv([maze] * num_envs, autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    return _VectorGymWrapper(vector)


def make_eval_env(
    task: MazeTask,
    maze_name: str | None,
    *,
    num_envs: int = 25,
    context_sampler=None,
    augmented_actions: bool = True,
    base_env=None,
    transforms=(),
) -> TransformedEnv:
    """A batch of ``num_envs`` mazes for ``task``, contexts drawn per episode by ``context_sampler``.

    ``context_sampler(n) -> Tensor[n, *context_shape]`` defaults to the task's training
    distribution. With ``augmented_actions`` the env takes SDS's augmented actions.
    ``base_env(num_envs)`` builds another batch of base envs starting at the task's start
    (e.g. a :class:`~torchrl_sds.tasks.gridworld.GridWorldEnv`); ``maze_name`` is then unused.
    ``transforms`` are appended last (e.g. a :class:`~torchrl_sds.CatContext` the policy reads).
    """
    sampler = context_sampler or task.sample_train_contexts
    if base_env is None:
        base = _gym_mazes(maze_name, task, num_envs)
    else:
        base = base_env(num_envs)
    task_transforms = [DoubleToFloat()]  # MuJoCo observes in float64; the learner's data are float32
    if task.robot == "ant":  # D4RL's 29-dim layout: (x, y) first, then the ant's own state
        task_transforms.append(CatTensors(["achieved_goal", "observation"], out_key="observation", del_keys=False))
    task_transforms += [
        ContextTransform(
            sampler=lambda shape: sampler(shape.numel()).reshape(*shape, *task.context_spec.shape),
            context_spec=task.context_spec,
        ),
        StepCounter(),
        GoalSetTermination(task),
    ]
    if augmented_actions:
        task_transforms.append(AugmentedActionTransform())
    return TransformedEnv(base, Compose(*task_transforms, *(t.clone() for t in transforms)))


def on_cpu(module: torch.nn.Module) -> torch.nn.Module:
    """``module`` for the CPU simulators: itself if all its tensors are on the CPU, else a CPU copy.

    Examples:
        >>> layer = torch.nn.Linear(2, 2)
        >>> on_cpu(layer) is layer
        True
    """
    on_the_cpu = all(t.device.type == "cpu" for t in itertools.chain(module.parameters(), module.buffers()))
    return module if on_the_cpu else copy.deepcopy(module).cpu()


class OraclePolicy(TensorDictModuleBase):
    """The scripted oracle: the planner's waypoints toward a point of the context's goal set.

    It reads the task's oracle target (the learner never has it), so it is a reference, not a
    baseline. The observation is ``(x, y)`` then the rest of the robot's state.

    Args:
        task (MazeTask): the task whose oracle targets it follows.
        action_space (AugmentedActionSpace, optional): if given, actions are embedded in it.
        controller (optional): what follows the waypoints; defaults to
            :func:`~torchrl_sds.tasks.controllers.waypoint_controller` for the task's robot.
    """

    def __init__(self, task: MazeTask, action_space: AugmentedActionSpace | None = None, controller=None):
        super().__init__()
        self.in_keys, self.out_keys = ["observation", "context"], ["action"]
        self.task = task
        self.controller = waypoint_controller(task.maze, task.robot) if controller is None else controller
        self.action_space = action_space

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        observation = tensordict.get("observation")
        target = self.task.oracle_target(tensordict.get("context"))
        action = self.controller(observation[..., :2], observation[..., 2:], target)
        if self.action_space is not None:
            action = self.action_space.embed(action)
        return tensordict.set("action", action)


class WanderingPolicy(TensorDictModuleBase):
    """The context-blind play behaviour: waypoints toward random cells, a new one on arrival.

    This is how the ``diverse`` play data were made; it ignores the context, so its success
    is what a policy that learned nothing about contexts would score. ``controller``: as in
    :class:`OraclePolicy`; the default one adds action noise ``noise`` (a given one keeps its own).
    """

    def __init__(
        self,
        task: MazeTask,
        action_space: AugmentedActionSpace | None = None,
        noise: float = 0.3,
        seed: int = 0,
        controller=None,
    ):
        super().__init__()
        self.in_keys, self.out_keys = ["observation", "step_count"], ["action"]
        self.task = task
        self.controller = waypoint_controller(task.maze, task.robot, noise) if controller is None else controller
        self.action_space = action_space
        self.generator = torch.Generator().manual_seed(seed)
        self.targets = None

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        observation = tensordict.get("observation")
        xy = observation[..., :2]
        fresh = tensordict.get("step_count").squeeze(-1) == 0
        if self.targets is None or self.targets.shape != xy.shape:
            self.targets = self.task.maze.sample_free_xy(xy.shape[:-1].numel(), self.generator).reshape(xy.shape)
        arrived = (xy - self.targets).norm(dim=-1) < 0.5 * self.task.maze.scaling
        renew = fresh | arrived
        if renew.any():
            new = self.task.maze.sample_free_xy(int(renew.sum()), self.generator)
            self.targets[renew] = new
        action = self.controller(xy, observation[..., 2:], self.targets, self.generator)
        if self.action_space is not None:
            action = self.action_space.embed(action)
        return tensordict.set("action", action)


def draw_episodes(task: MazeTask, test_set: str, num_episodes: int, *, num_envs: int, seed: int = 0) -> dict:
    """The evaluation's whole sequence of episodes, drawn up front from ``seed`` alone.

    Episode ``k`` gets ``contexts[k]`` (from ``task.test_sets[test_set]``) and starts at the
    task's start cell plus the reset noise of env ``k % num_envs`` seeded with
    ``env_seeds[k // num_envs]``: the same sequence of (start, context) pairs for every
    policy, whatever it does and whenever its episodes end.

    Returns:
        ``{"contexts": Tensor[rounds * num_envs, ...], "env_seeds": list[int]}``, ``rounds``
        the batches of ``num_envs`` episodes that cover ``num_episodes`` (the last batch's
        surplus episodes are run and dropped).

    Examples:
        >>> from torchrl_sds.tasks.registry import make_task
        >>> task = make_task("four_rooms", "Medium")
        >>> episodes = draw_episodes(task, "other_rooms", 5, num_envs=2, seed=0)
        >>> episodes["contexts"].tolist(), len(episodes["env_seeds"])
        ([3, 1, 3, 1, 2, 1], 3)
        >>> again = draw_episodes(task, "other_rooms", 5, num_envs=2, seed=0)
        >>> torch.equal(again["contexts"], episodes["contexts"])
        True
    """
    rounds = math.ceil(num_episodes / num_envs)
    generator = torch.Generator().manual_seed(seed)
    contexts = task.test_sets[test_set](rounds * num_envs, generator)
    env_seeds = torch.randint(2**31 - 1, (rounds,), generator=generator).tolist()
    return {"contexts": contexts, "env_seeds": env_seeds}


def _first_episodes(env, policy, contexts: torch.Tensor, horizon: int) -> dict:
    """Runs each env's episode with its context to its end; a finished env steps on, unrecorded."""
    tensordict = env.reset(TensorDict({"context": contexts}, batch_size=env.batch_size))
    start_xy = tensordict["observation"][..., :2].clone()
    num_envs = env.batch_size.numel()
    finished = torch.zeros(num_envs, dtype=torch.bool)
    success = torch.zeros(num_envs, dtype=torch.bool)
    length = torch.full((num_envs,), horizon)
    path = []
    for t in range(horizon):
        tensordict = env.step(policy(tensordict))
        path.append(tensordict["next", "observation"][..., :2])
        done = tensordict["next", "done"].reshape(num_envs).cpu()
        ends = done & ~finished
        success[ends] = tensordict["next", "success"].reshape(num_envs).cpu()[ends]
        length[ends] = t + 1
        finished |= done
        if finished.all():
            break
        tensordict = step_mdp(tensordict)
    path = torch.stack(path, 1)
    return {
        "success": success,
        "length": length,
        "start_xy": start_xy,
        "xy": [path[i, : int(length[i])] for i in range(num_envs)],
    }


@torch.no_grad()
def evaluate(
    task: MazeTask,
    maze_name: str | None,
    policy,
    *,
    test_set: str | None = None,
    num_episodes: int = 100,
    num_envs: int = 25,
    seed: int = 0,
    augmented_actions: bool = True,
    base_env=None,
    transforms=(),
) -> dict:
    """Success rate of ``policy`` over ``num_episodes`` episodes of ``task``.

    The episodes are :func:`draw_episodes`' (``test_set`` defaults to the first of
    ``task.test_sets``): batches of ``num_envs`` run side by side, each env one episode per
    batch, which ends on success or at the task's time limit. For a given ``seed`` and
    ``num_envs``, every policy meets the same sequence of starts and contexts. Returns the
    overall success rate with a 95% Wilson interval, the success per context (by
    ``task.context_label(context)`` where the task has one, else by the context itself where
    it is discrete), and per-episode tensors (success, context, start position, length, and
    the ``(x, y)`` path). ``base_env`` and ``transforms`` are as in :func:`make_eval_env`.

    Examples:
        >>> from torchrl_sds.tasks.registry import make_task
        >>> task = make_task("four_rooms", "UMaze")
        >>> oracle = evaluate(
        ...     task,
        ...     "UMaze",
        ...     OraclePolicy(task),
        ...     num_episodes=4,
        ...     num_envs=4,
        ...     augmented_actions=False,
        ... )
        >>> oracle["success"], oracle["success_per_context"]
        (1.0, {1: 1.0, 3: 1.0})
        >>> blind = evaluate(
        ...     task,
        ...     "UMaze",
        ...     WanderingPolicy(task),
        ...     num_episodes=4,
        ...     num_envs=4,
        ...     augmented_actions=False,
        ... )
        >>> # the same episodes for every policy
        >>> torch.equal(blind["episode_context"], oracle["episode_context"])
        True
    """
    test_set = test_set or next(iter(task.test_sets))
    surplus = torch.Generator()
    env = make_eval_env(
        task,
        maze_name,
        num_envs=num_envs,
        augmented_actions=augmented_actions,
        context_sampler=lambda n: task.test_sets[test_set](n, surplus),
        base_env=base_env,
        transforms=transforms,
    )
    try:
        return _run_test_set(task, env, policy, test_set, num_episodes, seed, surplus)
    finally:
        env.close()


def _run_test_set(task: MazeTask, env, policy, test_set: str, num_episodes: int, seed: int, surplus) -> dict:
    """:func:`evaluate`'s result, from ``env``, whose context sampler draws ``test_set``'s
    contexts from ``surplus`` (re-seeded here, so that a reused env meets what a new one would)."""
    num_envs = env.batch_size.numel()
    episodes = draw_episodes(task, test_set, num_episodes, num_envs=num_envs, seed=seed)
    surplus.manual_seed(seed)  # contexts of unrecorded resets, if any
    horizon = task.max_time_limit()
    batches = []
    for contexts, env_seed in zip(episodes["contexts"].split(num_envs), episodes["env_seeds"]):
        env.set_seed(env_seed)
        batches.append(_first_episodes(env, policy, contexts, horizon))
    success = torch.cat([b["success"] for b in batches])[:num_episodes]
    context = episodes["contexts"][:num_episodes]
    result = {
        "test_set": test_set,
        "num_episodes": len(success),
        "success": success.float().mean().item(),
        "ci95": wilson_interval(int(success.sum()), len(success)),
        "episode_success": success,
        "episode_context": context,
        "episode_start_xy": torch.cat([b["start_xy"] for b in batches])[:num_episodes],
        "episode_length": torch.cat([b["length"] for b in batches])[:num_episodes],
        "episode_xy": [xy for b in batches for xy in b["xy"]][:num_episodes],
    }
    # per-context success: by the task's own labels (e.g. the room an instruction names), else
    # by the context itself where it is discrete
    labeller = getattr(task, "context_label", None)
    label = labeller(context) if labeller is not None else None if context.is_floating_point() else context
    if label is not None:
        result["success_per_context"] = {int(c): success[label == c].float().mean().item() for c in label.unique()}
    return result


class Evaluator:
    """Evaluates policies on each of a task's test sets, in one batch of mazes built once.

    A call returns what :func:`evaluate_test_sets` does with the same arguments (the same
    episodes, the same results), without building the mazes again: a training run that
    evaluates every few thousand steps builds them once. Building 50 MuJoCo mazes takes
    seconds, and the C allocator keeps much of their memory when they close, so a process that
    built them at every evaluation grew by gigabytes over a run (docs/performance.md).
    ``close()`` (or a ``with`` block) closes the mazes.

    Args:
        task (MazeTask): the task whose test sets are evaluated.
        maze_name (str): the gymnasium-robotics maze, e.g. ``"Medium"``.

    Keyword Args:
        num_episodes (int): episodes per test set; up to 50 mazes run side by side.
        seed (int): draws every call's episodes (:func:`draw_episodes`).
        augmented_actions (bool): whether the policy acts in SDS's augmented action space.

    Examples:
        >>> from torchrl_sds.tasks.registry import make_task
        >>> task = make_task("four_rooms", "UMaze")
        >>> with Evaluator(
        ...     task, "UMaze", num_episodes=4, augmented_actions=False
        ... ) as evaluator:
        ...     first = evaluator(OraclePolicy(task))["other_rooms"]
        ...     again = evaluator(OraclePolicy(task))["other_rooms"]
        >>> first["success"]
        1.0
        >>> torch.equal(first["episode_start_xy"], again["episode_start_xy"])
        True
    """

    def __init__(
        self, task: MazeTask, maze_name: str, *, num_episodes: int = 100, seed: int = 0, augmented_actions: bool = True
    ):
        self.task, self.num_episodes, self.seed = task, num_episodes, seed
        self._test_set = next(iter(task.test_sets))  # the test set a call is running
        self._surplus = torch.Generator()
        self._env = make_eval_env(
            task,
            maze_name,
            num_envs=min(50, num_episodes),
            augmented_actions=augmented_actions,
            context_sampler=lambda n: task.test_sets[self._test_set](n, self._surplus),
        )

    @torch.no_grad()
    def __call__(self, policy) -> dict[str, dict]:
        """``{test set: result}``: :func:`evaluate`'s result on each test set, the policy deterministic."""
        results = {}
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            for test_set in self.task.test_sets:
                self._test_set = test_set  # what the mazes' context sampler draws from
                results[test_set] = _run_test_set(
                    self.task, self._env, policy, test_set, self.num_episodes, self.seed, self._surplus
                )
        return results

    def close(self) -> None:
        self._env.close()

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def evaluate_test_sets(
    task: MazeTask,
    maze_name: str,
    policy,
    *,
    num_episodes: int = 100,
    seed: int = 0,
    augmented_actions: bool = True,
) -> dict[str, dict]:
    """``{test set: result}``: :func:`evaluate` on each of ``task``'s test sets, the policy deterministic.

    Up to 50 envs run side by side; every test set's episodes are drawn from the same ``seed``
    (:func:`draw_episodes`), so every policy evaluated with it meets the same episodes. To
    evaluate again and again (during training), build a :class:`Evaluator` once.
    """
    with Evaluator(task, maze_name, num_episodes=num_episodes, seed=seed, augmented_actions=augmented_actions) as e:
        return e(policy)


def wilson_interval(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a success rate."""
    if trials == 0:
        return (0.0, 1.0)
    p = successes / trials
    denominator = 1 + z**2 / trials
    centre = (p + z**2 / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z**2 / (4 * trials**2)) / denominator
    return (max(0.0, centre - half), min(1.0, centre + half))
