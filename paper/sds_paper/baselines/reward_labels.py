"""Labels sampled transitions with a training context and the reward of any goal test.

The labelling that the oracle and the reward-model baselines share: they differ only in the
goal test they hand to :class:`RewardLabelTransform`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import torch
from tensordict import NestedKey, TensorDictBase

from torchrl_sds.goals import ContextGoalDataset
from torchrl_sds.transform import ReplayBufferTransform, _under_next

__all__ = ["RewardLabelTransform"]


class RewardLabelTransform(ReplayBufferTransform):
    """Labels sampled transitions with a training context and the reward of a goal test.

    Each sampled transition keeps its observation, action and next observation. It gets a
    training context ``c`` (uniform over the rows of ``goal_data``, or from
    ``context_sampler``), at ``context_key`` and ``("next", context_key)``. Its next reward
    is the goal reward of ``reward_scheme`` when ``is_goal(next_observation, c)`` and the step
    reward otherwise, and next done and terminated are ``is_goal(...)`` (the episode ends in
    the goal set), next truncated ``False``; the reward and flags take their shapes from the
    sample (:class:`~torchrl_sds.transform.ReplayBufferTransform`). Nothing is written in
    place: the sample may be a view of the storage.

    Args:
        goal_data (ContextGoalDataset): its contexts are the training contexts.
        is_goal (callable): ``is_goal(next_observation, context) -> BoolTensor[N]`` on flat
            batches: the task's oracle, or a :class:`PredictedGoalSet`.

    Keyword Args:
        reward_scheme (str, optional): as in :class:`~torchrl_sds.SDSTransform`. Defaults to
            ``"zero_one"``.
        context_sampler (callable, optional): as in :class:`~torchrl_sds.SDSTransform`.

    Its entries are TorchRL's usual keys, changed with ``set_keys`` by their names in
    :class:`RewardLabelTransform._AcceptedKeys`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl_sds import ContextGoalDataset
        >>> _ = torch.manual_seed(0)
        >>> dynamics = TensorDict(
        ...     observation=torch.randn(100, 2),
        ...     action=torch.zeros(100, 2),
        ...     next=TensorDict(observation=torch.randn(100, 2), batch_size=[100]),
        ...     batch_size=[100],
        ... )
        >>> goal_data = ContextGoalDataset(torch.tensor([0, 1]), torch.randn(2, 2))
        >>> right_half = lambda obs, context: (obs[:, 0] > 0) == context.bool()
        >>> labels = RewardLabelTransform(goal_data, right_half)
        >>> rb = TensorDictReplayBuffer(
        ...     storage=LazyTensorStorage(100), transform=labels, batch_size=6
        ... )
        >>> _ = rb.extend(dynamics)
        >>> batch = rb.sample()
        >>> x = batch["next", "observation"][:, 0]
        >>> reached = (x > 0) == batch["context"].bool()
        >>> bool((batch["next", "reward"].squeeze(-1) == reached.float()).all())
        True
        >>> bool((batch["next", "terminated"].squeeze(-1) == reached).all())
        True
    """

    @dataclasses.dataclass(frozen=True)
    class _AcceptedKeys(ReplayBufferTransform._AcceptedKeys):
        """The entries RewardLabelTransform reads and writes.

        Attributes:
            observation (NestedKey): the observation, read under ``"next"`` by the goal test.
                Defaults to ``"observation"``.

        It has the fields of :class:`~torchrl_sds.transform.ReplayBufferTransform._AcceptedKeys`
        too: the context, the reward and the three done flags.
        """

        observation: NestedKey = "observation"

    def __init__(
        self,
        goal_data: ContextGoalDataset,
        is_goal: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        *,
        reward_scheme: str = "zero_one",
        context_sampler: Callable[[int], torch.Tensor] | None = None,
    ):
        if not callable(is_goal):
            raise TypeError("is_goal must be callable: is_goal(next_observation, context) -> BoolTensor.")
        super().__init__(goal_data, reward_scheme=reward_scheme, context_sampler=context_sampler)
        self.is_goal = is_goal

    def _read_keys(self) -> list:
        return [_under_next(self.tensor_keys.observation)]

    def _label(self, flat: TensorDictBase) -> TensorDictBase:
        next_observation = self._get(flat, _under_next(self.tensor_keys.observation))
        device = next_observation.device
        num = flat.batch_size[0]
        context = self.draw_training_contexts(num, device)
        reached = torch.as_tensor(self.is_goal(next_observation, context), device=device)
        if reached.shape != (num,) or reached.dtype != torch.bool:
            raise ValueError(
                f"is_goal must return a bool tensor of shape ({num},), got {reached.dtype} of "
                f"shape {tuple(reached.shape)}."
            )
        out = flat.clone(recurse=False)  # new TensorDicts, nested ones too; the tensors shared
        out.set(self.tensor_keys.context, context)
        out.set(_under_next(self.tensor_keys.context), context)
        for key, label in self.reward_and_flags(flat, reached).items():
            out.set(key, label)
        return out

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(is_goal={self.is_goal!r}, reward_scheme={self.reward_scheme!r}, "
            f"context={self.tensor_keys.context!r})"
        )
