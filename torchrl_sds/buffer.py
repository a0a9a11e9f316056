"""SDSReplayBuffer: SDS batches that draw only the relabelled rows from storage."""
from __future__ import annotations

from tensordict import TensorDictBase
from torchrl.data import PrioritizedSampler, TensorDictReplayBuffer

from torchrl_sds.transform import SDSTransform

__all__ = ["SDSReplayBuffer"]


class SDSReplayBuffer(TensorDictReplayBuffer):
    """A :class:`~torchrl.data.TensorDictReplayBuffer` whose samples are SDS batches.

    Batches with the semantics and exact split of a buffer with ``transform=sds`` (not the
    same random draws), but only the ``B - round(fictitious_ratio * B)`` relabelled rows are
    read from storage: the fictitious rows come from the goal examples, so sampling them from
    the dynamics data first, as a transform must, would be wasted work. Entries SDS does not
    write are zero in fictitious rows (the ``"index"`` too): mask anything fed back to the
    buffer with ``~batch["is_fictitious"]``. Prioritized samplers are refused, since their
    weights would be zero on the goal rows.

    Args:
        sds (SDSTransform): the labelling. Any ``transform`` given too is applied to the
            sampled dynamics rows before labelling.

    Keyword Args:
        all other arguments of :class:`~torchrl.data.TensorDictReplayBuffer`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded, LazyTensorStorage
        >>> from torchrl_sds import ContextGoalDataset, SDSReplayBuffer, SDSTransform
        >>> sds = SDSTransform(ContextGoalDataset(torch.arange(3), torch.randn(3, 4)),
        ...                    action_spec=Bounded(-1.0, 1.0, shape=(2,)))
        >>> rb = SDSReplayBuffer(sds, storage=LazyTensorStorage(100), batch_size=10)
        >>> _ = rb.extend(TensorDict(observation=torch.randn(100, 4), action=torch.rand(100, 2),
        ...                          next=TensorDict(observation=torch.randn(100, 4), batch_size=[100]),
        ...                          batch_size=[100]))
        >>> batch = rb.sample()
        >>> batch.shape, int(batch["is_fictitious"].sum()), batch["action"].shape
        (torch.Size([10]), 5, torch.Size([10, 3]))
    """

    def __init__(self, sds: SDSTransform, **kwargs):
        if not isinstance(sds, SDSTransform):
            raise TypeError(f"sds must be an SDSTransform, got {type(sds).__name__}.")
        sampler = kwargs.get("sampler")
        if isinstance(sampler, PrioritizedSampler):
            raise ValueError(
                "SDSReplayBuffer does not support prioritized samplers: the fictitious rows have "
                "no storage index and would get zero importance weights."
            )
        super().__init__(**kwargs)
        self.sds = sds
        # Sampling fewer rows than batch_size is the point here, not a conflict to warn about.
        self._warned_batch_size_conflict = True

    def sample(self, batch_size: int | None = None, **kwargs) -> TensorDictBase:
        if kwargs.get("return_info"):
            raise NotImplementedError("SDSReplayBuffer.sample does not return sampling info.")
        batch_size = self._batch_size if batch_size is None else batch_size
        if batch_size is None:
            raise RuntimeError("Pass a batch_size to sample() or to the constructor.")
        num_fictitious = self.sds.num_fictitious(batch_size)
        num_relabelled = batch_size - num_fictitious
        # With no relabelled row, one row is still drawn for the batch's structure.
        rows = super().sample(max(num_relabelled, 1), **kwargs)
        return self.sds.assemble(rows.reshape(-1)[:num_relabelled], num_fictitious)
