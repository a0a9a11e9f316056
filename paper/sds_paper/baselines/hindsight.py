"""Goal-conditioned data for TorchRL's ``HERReplayBuffer``: dynamics transitions, their reward, the goals' mixture."""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase, unravel_key
from torchrl.data import HERReplayBuffer

from torchrl_sds.transform import REWARD_SCHEMES, _under_next

__all__ = ["GeometricHERReplayBuffer", "GoalReachedReward", "hindsight_transitions"]


def hindsight_transitions(
    dynamics: TensorDictBase,
    achieved_goal: Callable[[torch.Tensor], torch.Tensor],
    *,
    episode_key: NestedKey = "episode",
    observation_key: NestedKey = "observation",
    goal_key: NestedKey = "desired_goal",
    achieved_goal_key: NestedKey = "achieved_goal",
) -> TensorDict:
    """Dynamics transitions laid out for TorchRL's ``HERReplayBuffer``.

    ``dynamics`` is a flat batch of transitions in trajectory order with an episode id at
    ``episode_key``. The result adds the achieved goal ``achieved_goal(observation)`` at
    ``achieved_goal_key`` (and under ``"next"``), a zero placeholder desired goal at
    ``goal_key`` and a zero ``("next", "reward")`` for the buffer to relabel, and the episode
    ends at ``("next", "done")`` (and ``"truncated"``), which bound the buffer's goal sampling.
    ``("next", "terminated")`` is ``False``: an episode end is a cut in the data, not a
    terminal state.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> play = TensorDict(
        ...     observation=torch.arange(5.0).unsqueeze(-1),
        ...     episode=torch.tensor([0, 0, 0, 1, 1]),
        ...     next=TensorDict(
        ...         observation=torch.arange(1.0, 6.0).unsqueeze(-1), batch_size=[5]
        ...     ),
        ...     batch_size=[5],
        ... )
        >>> her = hindsight_transitions(play, lambda observation: 2 * observation)
        >>> her["next", "done"].squeeze(-1)
        tensor([False, False,  True, False,  True])
        >>> her["next", "achieved_goal"].squeeze(-1)
        tensor([ 2.,  4.,  6.,  8., 10.])
    """
    if dynamics.batch_dims != 1:
        raise ValueError(f"dynamics must be a flat batch of transitions, got batch size {dynamics.batch_size}.")
    episode = dynamics.get(episode_key)
    ends = torch.ones_like(episode, dtype=torch.bool)
    ends[:-1] = episode[1:] != episode[:-1]
    ends = ends.reshape(-1, 1)
    out = dynamics.clone(recurse=False)
    next_td = dynamics.get("next").clone(recurse=False)
    achieved = achieved_goal(dynamics.get(observation_key))
    out.set(achieved_goal_key, achieved)
    out.set(goal_key, torch.zeros_like(achieved))
    next_td.set(achieved_goal_key, achieved_goal(next_td.get(observation_key)))
    next_td.set(goal_key, torch.zeros_like(achieved))
    next_td.set("reward", torch.zeros(ends.shape, dtype=achieved.dtype, device=achieved.device))
    next_td.set("done", ends)
    next_td.set("truncated", ends.clone())
    next_td.set("terminated", torch.zeros_like(ends))
    out.set("next", next_td)
    return out


class GoalReachedReward:
    """The ``reward_fn`` of ``HERReplayBuffer``: has the next achieved goal come within ``radius`` of the goal.

    Returns the goal reward of ``reward_scheme`` where it has and the step reward elsewhere,
    of shape ``(*batch, 1)``. Reaching a goal does not end the episode: staying there keeps
    earning the goal reward, so values still rank paths by their length.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> reward = GoalReachedReward(0.5, reward_scheme="minus_one_zero")
        >>> batch = TensorDict(
        ...     desired_goal=torch.zeros(3, 2),
        ...     next=TensorDict(
        ...         achieved_goal=torch.tensor([[0.3, 0.4], [0.0, 0.6], [0.1, 0.0]]),
        ...         batch_size=[3],
        ...     ),
        ...     batch_size=[3],
        ... )
        >>> reward(batch).squeeze(-1)  # distances 0.5, 0.6 and 0.1 to the goal
        tensor([ 0., -1.,  0.])
    """

    def __init__(
        self,
        radius: float,
        *,
        reward_scheme: str = "zero_one",
        goal_key: NestedKey = "desired_goal",
        achieved_goal_key: NestedKey = "achieved_goal",
    ):
        if reward_scheme not in REWARD_SCHEMES:
            raise ValueError(f"reward_scheme must be one of {sorted(REWARD_SCHEMES)}, got {reward_scheme!r}.")
        self.radius = radius
        self.reward_scheme = reward_scheme
        self.goal_key, self.achieved_goal_key = unravel_key(goal_key), unravel_key(achieved_goal_key)

    def reached(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Whether the next achieved goal is within ``radius`` of the goal, of shape ``(*batch, 1)``."""
        achieved = tensordict.get(_under_next(self.achieved_goal_key))
        return (achieved - tensordict.get(self.goal_key)).norm(dim=-1, keepdim=True) <= self.radius

    def __call__(self, tensordict: TensorDictBase) -> torch.Tensor:
        goal_reward, step_reward = REWARD_SCHEMES[self.reward_scheme]
        dtype = tensordict.get(self.goal_key).dtype
        return torch.where(self.reached(tensordict), goal_reward, step_reward).to(dtype)


class GeometricHERReplayBuffer(HERReplayBuffer):
    """TorchRL's ``HERReplayBuffer`` with the goals of offline goal-conditioned RL: states of the data.

    Every sampled transition ``(s_t, a_t, s_{t+1})`` of an episode ending at ``s_T`` is given
    as its goal the next achieved goal (under ``"next"``) of a row of the storage:

    - with probability ``p_next``, its own: the goal is ``s_{t+1}``, reached by this step;
    - with probability ``p_future``, that ``k`` steps on in the same episode: the goal is
      ``s_{t+1+k}``, ``k >= 0`` geometric with ``P(k) = (1 - discount) discount^k`` (a mean of
      ``discount / (1 - discount)`` steps), cut at ``s_T``;
    - otherwise that of a row drawn uniformly from the whole storage.

    ``goal_reached`` (a :class:`GoalReachedReward`, typically with ``radius=0``: the goal is
    reached only at that very state) gives the reward, and a reached goal ends the episode:
    ``("next", "terminated")`` is where it is reached and ``("next", "done")`` where it is or the
    data's episode is cut (``("next", "truncated")``). TorchRL's ``"future"`` strategy instead
    draws ``k`` uniformly over the rest of the episode, so in long episodes a state-valued goal
    would almost never be reached.

    The data are laid out as :func:`hindsight_transitions` lays them out. Episode ends are read
    at ``("next", "done")`` as by ``HERReplayBuffer``, before the batch's own are set.

    Args:
        goal_reached (GoalReachedReward): the reward, and the test of a reached goal.

    Keyword Args:
        discount (float): sets the geometric distribution of the future goals, in ``(0, 1)``;
            take the learner's discount. Default: ``0.99``.
        p_next (float): the probability of the next state as the goal. Default: ``0.2``.
        p_future (float): of a geometric future state. Default: ``0.5``. The rest, ``1 - p_next
            - p_future``, is that of a random state.
        **kwargs: forwarded to ``HERReplayBuffer`` (``storage``, ``batch_size``, ...).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage
        >>> # two episodes of 20 steps; a state is its row number
        >>> steps = torch.arange(40.0).unsqueeze(-1)
        >>> play = TensorDict(
        ...     observation=steps,
        ...     episode=torch.arange(40) // 20,
        ...     action=torch.zeros(40, 1),
        ...     next=TensorDict(observation=steps + 1, batch_size=[40]),
        ...     batch_size=[40],
        ... )
        >>> buffer = GeometricHERReplayBuffer(
        ...     GoalReachedReward(0.0),
        ...     discount=0.9,
        ...     storage=LazyTensorStorage(40),
        ...     batch_size=8,
        ... )
        >>> _ = buffer.extend(
        ...     hindsight_transitions(play, lambda observation: observation)
        ... )
        >>> _ = torch.manual_seed(0)
        >>> batch = buffer.sample()
        >>> # reached: rewarded and ended
        >>> torch.equal(batch["next", "terminated"], batch["next", "reward"] == 1)
        True
        >>> # every goal is a next state of the data
        >>> bool(torch.isin(batch["desired_goal"], steps + 1).all())
        True
    """

    def __init__(
        self,
        goal_reached: GoalReachedReward,
        *,
        discount: float = 0.99,
        p_next: float = 0.2,
        p_future: float = 0.5,
        **kwargs,
    ):
        if not 0.0 < discount < 1.0:
            raise ValueError(f"discount must be in (0, 1), got {discount}.")
        if p_next < 0 or p_future < 0 or p_next + p_future > 1:
            raise ValueError(f"p_next and p_future must be probabilities summing to at most 1: {p_next}, {p_future}.")
        # the goal rows' next achieved goal: row t + k holds s_{t+1+k}, and the episode's last row s_T
        achieved = _under_next(goal_reached.achieved_goal_key)
        super().__init__(
            goal_reached,
            her_ratio=1.0,
            strategy="future",  # a valid name for the parent; the draw is _sample_goal_indices' below
            goal_key=goal_reached.goal_key,
            achieved_goal_key=achieved,
            **kwargs,
        )
        self.goal_reached, self.discount, self.p_next, self.p_future = goal_reached, discount, p_next, p_future

    def _sample_goal_indices(self, her_idx, ep_starts, ep_ends, storage_len):
        n = len(her_idx)
        choice = torch.rand(n)
        # inverse CDF of the geometric distribution on {0, 1, ...}; 1 - U lies in (0, 1]
        ahead = (torch.log1p(-torch.rand(n)) / math.log(self.discount)).floor().long()
        ahead = torch.where(choice < self.p_next, 0, torch.minimum(ahead, ep_ends - her_idx))
        anywhere = torch.randint(storage_len, (n,))
        return torch.where(choice < self.p_next + self.p_future, her_idx + ahead, anywhere)

    def _sample(self, batch_size):
        data, info = super()._sample(batch_size)
        reached = self.goal_reached.reached(data)
        with data.unlock_():
            data.set_(("next", "terminated"), reached)
            data.set_(("next", "done"), reached | data.get(("next", "truncated")))
        return data, info
