"""A 2D point-navigation CGO task: small enough to train SDS on a laptop CPU in a minute.

A point moves in the square ``[-1, 1]^2`` by at most :data:`STEP_SIZE` per step. The context
is a 2D target; its goal set is the disc of radius :attr:`PointNavTask.radius` around it.
Play data are random walks with persistent actions: they carry no reward, no context and no
terminal flag. Goal examples are play-data states inside the goal discs.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_sds.goals import ContextGoalDataset

__all__ = ["PointNavEnv", "PointNavTask", "STEP_SIZE"]

#: Displacement per step for a unit action.
STEP_SIZE = 0.1


class PointNavEnv(EnvBase):
    """A batched point mass in ``[-1, 1]^2``: ``s' = clip(s + STEP_SIZE * a)``, ``a`` in ``[-1, 1]^2``.

    It never terminates and its reward is always 0: success in a CGO task is judged by the
    task's goal-set oracle. Episodes start uniformly in ``[-start_radius, start_radius]^2``.

    Keyword Args:
        batch_size (torch.Size, optional): number of parallel points. Defaults to ``()``.
        start_radius (float, optional): half-width of the start square. Defaults to ``0.2``.
        device (torch.device, optional): defaults to the CPU.

    Examples:
        >>> env = PointNavEnv(batch_size=[4])
        >>> env.rollout(3)["next", "observation"].shape
        torch.Size([4, 3, 2])
    """

    def __init__(self, *, batch_size=(), start_radius: float = 0.2, device=None):
        super().__init__(batch_size=torch.Size(batch_size), device=device)
        self.start_radius = start_radius
        shape = (*self.batch_size, 2)
        self.observation_spec = Composite(
            observation=Bounded(-1.0, 1.0, shape=shape, device=self.device), shape=self.batch_size
        )
        self.action_spec = Bounded(-1.0, 1.0, shape=shape, device=self.device)
        self.reward_spec = Unbounded(shape=(*self.batch_size, 1), device=self.device)
        self._generator = torch.Generator(device=self.device or "cpu")

    def _reset(self, tensordict: TensorDictBase | None) -> TensorDictBase:
        shape = (*self.batch_size, 2)
        start = torch.rand(shape, generator=self._generator, device=self.device)
        observation = (2 * start - 1) * self.start_radius
        done = torch.zeros((*self.batch_size, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            observation=observation, done=done, terminated=done.clone(), batch_size=self.batch_size,
            device=self.device,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict["action"].clamp(-1.0, 1.0)
        observation = (tensordict["observation"] + STEP_SIZE * action).clamp(-1.0, 1.0)
        done = torch.zeros((*self.batch_size, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            observation=observation,
            reward=torch.zeros((*self.batch_size, 1), device=self.device),
            done=done,
            terminated=done.clone(),
            batch_size=self.batch_size,
            device=self.device,
        )

    def _set_seed(self, seed: int | None) -> None:
        self._generator.manual_seed(int(seed) if seed is not None else torch.seed())


@dataclass
class PointNavTask:
    """The CGO task: reach the disc of radius ``radius`` around the context's 2D target.

    Args:
        targets: the training (and test) contexts, ``[K, 2]``. Defaults to the four points
            ``(+-0.6, +-0.6)``.
        radius: radius of each goal disc.

    Examples:
        >>> task = PointNavTask()
        >>> play = task.play_data(num_trajectories=20, length=50, seed=0)
        >>> play.batch_size
        torch.Size([1000])
        >>> goal_data = task.goal_examples(play)
        >>> bool(task.success(goal_data.goals["observation"], goal_data.contexts).all())
        True
    """

    targets: torch.Tensor = field(
        default_factory=lambda: torch.tensor([[0.6, 0.6], [-0.6, 0.6], [-0.6, -0.6], [0.6, -0.6]])
    )
    radius: float = 0.15

    def success(self, observation: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """The goal-set oracle (evaluation and goal-example building only)."""
        return (observation - context).norm(dim=-1) <= self.radius

    def play_data(
        self, num_trajectories: int, length: int, seed: int = 0, persistence: float = 0.9
    ) -> TensorDict:
        """Random-walk transitions ``(s, a, s')``: no reward, no context, no terminal flag.

        Actions follow ``a_t = clip(persistence * a_{t-1} + noise)`` so walks travel across
        the square instead of jittering in place.
        """
        generator = torch.Generator().manual_seed(seed)
        position = torch.rand(num_trajectories, 2, generator=generator) * 2 - 1
        action = torch.zeros(num_trajectories, 2)
        observations, actions, next_observations = [], [], []
        for _ in range(length):
            noise = torch.randn(num_trajectories, 2, generator=generator)
            action = (persistence * action + 0.5 * noise).clamp(-1.0, 1.0)
            next_position = (position + STEP_SIZE * action).clamp(-1.0, 1.0)
            observations.append(position)
            actions.append(action)
            next_observations.append(next_position)
            position = next_position
        n = num_trajectories * length
        # trajectory-major order, as a replay buffer of whole trajectories stores them
        stack = lambda xs: torch.stack(xs, 1).reshape(n, 2)  # noqa: E731
        return TensorDict(
            observation=stack(observations),
            action=stack(actions),
            next=TensorDict(observation=stack(next_observations), batch_size=[n]),
            batch_size=[n],
        )

    def goal_examples(self, play_data: TensorDictBase, max_per_context: int = 500) -> ContextGoalDataset:
        """Play-data states inside each target's goal disc, at most ``max_per_context`` each."""
        observation = play_data["observation"]
        contexts, goals = [], []
        for target in self.targets:
            inside = observation[self.success(observation, target)][:max_per_context]
            if len(inside) == 0:
                raise ValueError(f"The play data never visit the goal disc around {target.tolist()}.")
            goals.append(inside)
            contexts.append(target.expand(len(inside), 2))
        return ContextGoalDataset(torch.cat(contexts), torch.cat(goals))

    def sample_contexts(self, batch_shape: torch.Size) -> torch.Tensor:
        """Uniform over the targets; a sampler for :class:`~torchrl_sds.ContextTransform`."""
        index = torch.randint(len(self.targets), tuple(batch_shape))
        return self.targets[index]
