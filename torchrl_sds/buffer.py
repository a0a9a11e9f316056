"""SDSReplayBuffer: SDS batches that draw only the relabelled rows from storage."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import PrioritizedSampler, TensorDictReplayBuffer
from torchrl.data.replay_buffers.storages import TensorStorage

from torchrl_sds.transform import SDSTransform

__all__ = ["SDSReplayBuffer"]


class SDSReplayBuffer(TensorDictReplayBuffer):
    """A :class:`~torchrl.data.TensorDictReplayBuffer` whose samples are SDS batches.

    Batches with the semantics and exact split of a buffer with ``transform=sds`` (not the
    same random draws), but only the ``B - round(fictitious_ratio * B)`` relabelled rows are
    drawn from storage: the fictitious rows come from the goal examples, so sampling them from
    the dynamics data first, as a transform must, would be wasted work. On a one-dimensional
    :class:`~torchrl.data.LazyTensorStorage` or :class:`~torchrl.data.LazyMemmapStorage` with
    no other transform, the drawn rows are gathered straight into the batch: the fast path
    (``docs/performance.md`` times it against sampling without SDS). Other storages, and other
    transforms (applied to the drawn dynamics rows before labelling), go through the storage's
    ``get``.

    Entries SDS does not write are zero in fictitious rows, ``"index"`` (the storage index of
    each row, also in the info of ``sample(return_info=True)``) too: mask anything fed back to
    the buffer with ``~batch["is_fictitious"]``. Prioritized samplers are refused, since their
    weights would be zero on the goal rows. Per-row information that a sampler returns
    besides the index (e.g. :class:`~torchrl.data.SliceSampler`'s trajectory ends) is dropped:
    SDS sets the done flags. A slice sampler is asked for the relabelled rows rounded up to a
    multiple of its slice length (or slice count), and the surplus rows are dropped, so any
    batch size keeps the exact split.

    Args:
        sds (SDSTransform): the labelling.

    Keyword Args:
        **kwargs: the arguments of :class:`~torchrl.data.TensorDictReplayBuffer` (``storage``,
            ``sampler``, ``batch_size``, ...).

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

    def extend(self, data: TensorDictBase, *args, **kwargs):
        self.sds.validate(data)  # as a buffer with transform=sds does, through the transform's inv
        return super().extend(data, *args, **kwargs)

    def add(self, data: TensorDictBase):
        self.sds.validate(data)
        return super().add(data)

    def _sample(self, batch_size: int) -> tuple[TensorDictBase, dict]:
        num_fictitious = self.sds.num_fictitious(batch_size)
        num_relabelled = batch_size - num_fictitious
        num_drawn = self._rows_to_draw(num_relabelled)
        storage_rows = self._gatherable_storage_rows()
        if storage_rows is None:
            rows, info = super()._sample(num_drawn)
            batch = self.sds.assemble(rows.reshape(-1)[:num_relabelled], num_fictitious)
            index = info["index"]
        else:
            with self._replay_lock, self._write_lock:
                index, _ = self._sampler.sample(self._storage, num_drawn)
                if isinstance(index, tuple):  # e.g. SliceSampler's, even on a 1-D storage
                    (index,) = index
                batch = self.sds.assemble(storage_rows, num_fictitious, index=index[:num_relabelled])

        def with_fictitious_rows(drawn: torch.Tensor) -> torch.Tensor:
            drawn = drawn.reshape(-1)[:num_relabelled]
            return torch.cat([drawn.new_zeros(num_fictitious), drawn])

        index = tuple(map(with_fictitious_rows, index)) if isinstance(index, tuple) else with_fictitious_rows(index)
        return batch, {"index": index}

    def _rows_to_draw(self, num_relabelled: int) -> int:
        """How many rows to ask the sampler for: at least one (for the batch's structure), and a
        multiple of a slice sampler's slice length or slice count; the surplus is dropped."""
        multiple = getattr(self._sampler, "slice_len", None) or getattr(self._sampler, "num_slices", None) or 1
        return -(-max(num_relabelled, 1) // multiple) * multiple

    def _gatherable_storage_rows(self) -> TensorDictBase | None:
        """The storage's data when drawn rows can be gathered from it directly, else None."""
        storage = self._storage
        if len(self._transform) or self._sample_unit is not None:
            return None
        if not isinstance(storage, TensorStorage) or not storage.initialized or storage.ndim != 1:
            return None
        rows = storage._storage  # LazyTensorStorage's and LazyMemmapStorage's data
        return rows if isinstance(rows, TensorDictBase) else None
