"""Goal-conditioned data for TorchRL's ``HERReplayBuffer``: dynamics transitions and their reward."""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase, unravel_key

from torchrl_sds.transform import REWARD_SCHEMES, _under_next

__all__ = ["GoalReachedReward", "hindsight_transitions"]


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
        >>> play = TensorDict(observation=torch.arange(5.0).unsqueeze(-1), episode=torch.tensor([0, 0, 0, 1, 1]),
        ...                   next=TensorDict(observation=torch.arange(1.0, 6.0).unsqueeze(-1), batch_size=[5]),
        ...                   batch_size=[5])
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

    def __call__(self, tensordict: TensorDictBase) -> torch.Tensor:
        achieved = tensordict.get(_under_next(self.achieved_goal_key))
        reached = (achieved - tensordict.get(self.goal_key)).norm(dim=-1, keepdim=True) <= self.radius
        goal_reward, step_reward = REWARD_SCHEMES[self.reward_scheme]
        return torch.where(reached, goal_reward, step_reward).to(achieved.dtype)
