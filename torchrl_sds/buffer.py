"""SDSReplayBuffer: SDS batches that draw only the relabelled rows from storage."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import PrioritizedSampler, TensorDictReplayBuffer
from torchrl.data.replay_buffers.storages import TensorStorage
from torchrl.data.replay_buffers.storages.utils import _get_default_collate
from torchrl.data.replay_buffers.utils import pin_memory_output

from torchrl_sds.transform import SDSTransform

__all__ = ["SDSReplayBuffer"]

# The per-row info TensorDictReplayBuffer._sample itself records about the drawn rows.
_BUFFER_INFO_KEYS = ("index", "index_generation")


class SDSReplayBuffer(TensorDictReplayBuffer):
    """A :class:`~torchrl.data.TensorDictReplayBuffer` whose samples are SDS batches.

    Batches with the semantics and exact split of a buffer with ``transform=sds`` (not the
    same random draws), but only the ``B - round(fictitious_ratio * B)`` relabelled rows are
    drawn from storage: the fictitious rows come from the goal examples, so sampling them from
    the dynamics data first, as a transform must, would be wasted work. On a one-dimensional
    :class:`~torchrl.data.LazyTensorStorage` or :class:`~torchrl.data.LazyMemmapStorage`, with
    the default collate function and no other transform, the drawn rows are gathered straight
    into the batch: the fast path (``docs/performance.md`` times it against sampling without
    SDS). Other storages, a ``collate_fn``, and other transforms (applied, after the collate
    function, to the drawn dynamics rows before labelling, as in a buffer with
    ``transform=Compose(*others, sds)``) go through the storage's ``get``. With
    ``pin_memory=True`` the batch is pinned.

    Entries SDS does not write are zero in fictitious rows, ``"index"`` (the storage index of
    each row, also in the info of ``sample(return_info=True)``) too, and so is
    ``"index_generation"`` with a writer that tracks generations: mask anything fed back to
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

    Raises:
        TypeError: if ``sds`` is not an :class:`~torchrl_sds.SDSTransform`.
        ValueError: at construction, with a prioritized sampler, or a ``batch_size`` whose
            batches would hold no goal row or no relabelled row at the transform's
            ``fictitious_ratio`` (:meth:`SDSTransform.check_batch_size
            <torchrl_sds.SDSTransform.check_batch_size>`; a sample of such an explicit size is
            warned); on ``extend`` and ``add``, data the transform refuses
            (:meth:`SDSTransform.validate <torchrl_sds.SDSTransform.validate>`), data of no
            transition included.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded, LazyTensorStorage
        >>> from torchrl_sds import ContextGoalDataset, SDSReplayBuffer, SDSTransform
        >>> sds = SDSTransform(
        ...     ContextGoalDataset(torch.arange(3), torch.randn(3, 4)),
        ...     action_spec=Bounded(-1.0, 1.0, shape=(2,)),
        ... )
        >>> rb = SDSReplayBuffer(sds, storage=LazyTensorStorage(100), batch_size=10)
        >>> _ = rb.extend(
        ...     TensorDict(
        ...         observation=torch.randn(100, 4),
        ...         action=torch.rand(100, 2),
        ...         next=TensorDict(observation=torch.randn(100, 4), batch_size=[100]),
        ...         batch_size=[100],
        ...     )
        ... )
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
        batch_size = kwargs.get("batch_size")
        if batch_size is not None:  # every default sample would lack goal or relabelled rows
            sds.check_batch_size(batch_size)
        super().__init__(**kwargs)
        self.sds = sds

    def extend(self, data: TensorDictBase, *args, **kwargs):
        """Adds the transitions of ``data`` to the storage, once :meth:`SDSTransform.validate
        <torchrl_sds.SDSTransform.validate>` has accepted every row; returns their indices."""
        self.sds.validate(data)  # as a buffer with transform=sds does, through the transform's inv
        return super().extend(data, *args, **kwargs)

    def add(self, data: TensorDictBase):
        """Adds one transition, validated as :meth:`extend` validates; returns its index."""
        self.sds.validate(data)
        return super().add(data)

    # Replaces TensorDictReplayBuffer._sample, and keeps what it does besides drawing the rows
    # (tests/test_buffer.py pins each against a stock buffer with transform=sds): the locks,
    # the writer's index generations in the info, the collate function and the other
    # transforms before labelling (on the storage-get path), pinned memory of the batch.
    @pin_memory_output
    def _sample(self, batch_size: int) -> tuple[TensorDictBase, dict]:
        num_fictitious = self.sds.num_fictitious(batch_size)
        num_relabelled = batch_size - num_fictitious
        num_drawn = self._rows_to_draw(num_relabelled)
        if not self._rows_are_gatherable():
            # with pin_memory, upstream pins the drawn rows here too; the batch is pinned below
            rows, drawn_info = super()._sample(num_drawn)
            batch = self.sds.batch_from_sample(rows.reshape(-1)[:num_relabelled], num_fictitious)
        else:
            with self._replay_lock, self._write_lock:  # the rows and the draw from one state of the storage
                storage_rows = self._storage.get(slice(None))  # a view (LazyTensorStorage, LazyMemmapStorage)
                index, _ = self._sampler.sample(self._storage, num_drawn)
                drawn_info = {"index": index}
                if self._writer.tracks_generations:
                    drawn_info["index_generation"] = self._writer.generations_of(index)
                flat_index = index[0] if isinstance(index, tuple) else index  # e.g. SliceSampler's, on 1-D
                batch = self.sds.batch_from_storage(storage_rows, flat_index[:num_relabelled], num_fictitious)

        def with_fictitious_rows(drawn: torch.Tensor) -> torch.Tensor:
            drawn = drawn.reshape(-1)[:num_relabelled]
            return torch.cat([drawn.new_zeros(num_fictitious), drawn])

        # The sampler's own per-row info (e.g. a slice sampler's trajectory ends) is dropped: SDS
        # sets the done flags. The buffer's (index, generations) get zero rows for the goal rows.
        info = {}
        for key in _BUFFER_INFO_KEYS:
            drawn = drawn_info.get(key)
            if drawn is not None:
                info[key] = (
                    tuple(map(with_fictitious_rows, drawn)) if isinstance(drawn, tuple) else with_fictitious_rows(drawn)
                )
        return batch, info

    def _rows_to_draw(self, num_relabelled: int) -> int:
        """How many rows to ask the sampler for: at least one (for the batch's structure), and a
        multiple of a slice sampler's slice length or slice count; the surplus is dropped."""
        multiple = getattr(self._sampler, "slice_len", None) or getattr(self._sampler, "num_slices", None) or 1
        return -(-max(num_relabelled, 1) // multiple) * multiple

    def _rows_are_gatherable(self) -> bool:
        """Whether drawn rows can be gathered from the storage's rows directly: a one-dimensional
        tensor storage of TensorDicts, the default collate function, no sample unit and no other
        transform. Else the storage-get path."""
        storage = self._storage
        if len(self._transform) or self._sample_unit is not None:
            return False
        if self._collate_fn is not _get_default_collate(storage):
            return False
        if not isinstance(storage, TensorStorage) or not storage.initialized or storage.ndim != 1:
            return False
        return isinstance(storage.get(slice(None)), TensorDictBase)
