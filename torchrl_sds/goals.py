"""Positive context-goal examples: the ``D_goal`` half of a CGO dataset."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase

from torchrl_sds.files import (
    current_umask,
    load_memmap_safely,
    remove_dead_writers_leftovers,
    side_name,
    verify_manifest,
    write_manifest,
)
from torchrl_sds.validation import check_rows, non_finite_rows

__all__ = ["ContextGoalDataset"]


class ContextGoalDataset:
    """Positive examples ``(c, g)`` of a contextual goal-oriented problem: ``g`` is in ``G_c``.

    The goals are stored as a :class:`~tensordict.TensorDict` with the same observation keys
    as the dynamics data, so that :class:`~torchrl_sds.SDSTransform` can write them into a
    sampled batch key by key. There are no negatives: SDS needs none.

    Args:
        contexts (torch.Tensor): ``[N, *context_shape]``, floating point (e.g. a 2D target or a
            sentence embedding) or integer (e.g. a room id).
        goals (TensorDictBase or torch.Tensor): goal states with batch size ``[N]``. A plain
            tensor means ``{"observation": goals}``.

    Raises:
        ValueError: if there are no examples, if the counts of contexts and goals differ, or
            if a floating-point entry is not finite.
        TypeError: if the contexts are not a floating-point or integer tensor.

    Examples:
        >>> import torch
        >>> from torchrl_sds import ContextGoalDataset
        >>> data = ContextGoalDataset(torch.tensor([0, 0, 1]), torch.randn(3, 4))
        >>> len(data), data.context_shape, data.goals["observation"].shape
        (3, torch.Size([]), torch.Size([3, 4]))
        >>> data[data.contexts == 0].contexts
        tensor([0, 0])
    """

    def __init__(self, contexts: torch.Tensor, goals: TensorDictBase | torch.Tensor):
        if not isinstance(contexts, torch.Tensor):
            raise TypeError(f"contexts must be a torch.Tensor, got {type(contexts).__name__}.")
        if contexts.dtype == torch.bool or contexts.is_complex():
            raise TypeError(f"contexts must be floating point or integer, got dtype {contexts.dtype}.")
        if isinstance(goals, torch.Tensor):
            goals = TensorDict({"observation": goals}, batch_size=goals.shape[:1])
        if not isinstance(goals, TensorDictBase):
            raise TypeError(f"goals must be a TensorDict or a torch.Tensor, got {type(goals).__name__}.")
        if contexts.ndim == 0:
            raise ValueError("contexts must have a leading example dimension, got a scalar.")
        num_examples = contexts.shape[0]
        if num_examples == 0:
            raise ValueError("A ContextGoalDataset needs at least one example, got 0 contexts.")
        if goals.batch_dims == 0 or goals.batch_size[0] != num_examples:
            raise ValueError(
                f"Got {num_examples} contexts but goals of batch size "
                f"{tuple(goals.batch_size)}; both must hold one row per example."
            )
        if goals.batch_dims > 1:
            goals = goals.clone(recurse=False)
            goals.batch_size = [num_examples]
        if not list(goals.keys(True, True)):
            raise ValueError("goals hold no entries.")
        check_rows(non_finite_rows(contexts), "contexts", "hold non-finite values (NaN or inf)")
        for key, value in goals.items(True, True):
            check_rows(non_finite_rows(value), f"goals[{key!r}]", "hold non-finite values (NaN or inf)")
        if contexts.device != goals.device and goals.device is not None:
            contexts = contexts.to(goals.device)
        self._data = TensorDict(
            {"context": contexts, "goal": goals},
            batch_size=[num_examples],
            device=goals.device,
        )

    @classmethod
    def from_tensordict(cls, data: TensorDictBase, *, context_key: NestedKey = "context") -> ContextGoalDataset:
        """Builds the dataset from one TensorDict: contexts at ``context_key``, goals in the rest.

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> td = TensorDict(
            ...     context=torch.zeros(5, 2),
            ...     observation=torch.ones(5, 3),
            ...     batch_size=[5],
            ... )
            >>> ContextGoalDataset.from_tensordict(td).goals["observation"].shape
            torch.Size([5, 3])
        """
        if context_key not in data.keys(True):
            raise KeyError(f"No context at {context_key!r}; the TensorDict holds {list(data.keys(True, True))}.")
        goals = data.exclude(context_key)
        return cls(data.get(context_key), goals)

    @property
    def contexts(self) -> torch.Tensor:
        """The contexts, ``[N, *context_shape]``."""
        return self._data["context"]

    @property
    def goals(self) -> TensorDictBase:
        """The goal states, a TensorDict of batch size ``[N]``."""
        return self._data["goal"]

    @property
    def context_shape(self) -> torch.Size:
        return self.contexts.shape[1:]

    @property
    def device(self) -> torch.device | None:
        return self._data.device

    def __len__(self) -> int:
        return self._data.batch_size[0]

    def __getitem__(self, index) -> ContextGoalDataset:
        data = self._data[index]
        if data.batch_dims != 1:
            data = data.reshape(-1)
        return ContextGoalDataset(data["context"], data["goal"])

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(num_examples={len(self)}, "
            f"context_shape={tuple(self.context_shape)}, context_dtype={self.contexts.dtype}, "
            f"goal_keys={list(self.goals.keys(True, True))}, device={self.device})"
        )

    def to(self, device: torch.device | str) -> ContextGoalDataset:
        """A copy on ``device`` (or ``self`` if it is already there)."""
        if self.device is not None and torch.device(device) == self.device:
            return self
        moved = self._data.to(device)
        return ContextGoalDataset(moved["context"], moved["goal"])

    def save(self, path: str | Path, *, overwrite: bool = False) -> None:
        """Writes the examples to the folder ``path`` (a TensorDict memory map), whole or not at all.

        A folder that exists and is not empty is refused unless ``overwrite=True``, so no
        earlier data is lost by accident. The folder is written beside ``path`` under a name of
        this writer alone and renamed into place, so a killed save leaves the old folder as it
        was. Replacing a folder takes two renames (the old one aside, the new one in): between
        them, an instant, ``path`` is missing, and a save killed there leaves the old folder
        beside it as ``.<name>.<pid>.<random>.partial-replaced``. A symbolic link at ``path`` is
        refused. The folder gets the mode of one that ``mkdir`` makes.
        """
        path = Path(path)
        if path.is_symlink():
            raise FileExistsError(f"{str(path)!r} is a symbolic link; refusing to write through it.")
        if path.exists() and (not path.is_dir() or any(path.iterdir())) and not overwrite:
            raise FileExistsError(f"{str(path)!r} exists and is not empty; pass overwrite=True to replace it.")
        path.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=path.parent, prefix=side_name(path), suffix=".partial"))
        replaced = staging.with_name(staging.name + "-replaced")
        try:
            os.chmod(staging, 0o777 & ~current_umask())  # mkdtemp's are private (0700)
            self._data.memmap(staging, copy_existing=True)
            write_manifest(staging)  # so that load detects a truncated or altered copy
            if path.exists():
                os.replace(path, replaced)
            try:
                os.replace(staging, path)
            except BaseException:
                if replaced.exists():  # the old folder back where it was
                    os.replace(replaced, path)
                raise
        finally:
            for leftover in (staging, replaced):
                if leftover.is_dir():
                    shutil.rmtree(leftover)
                elif leftover.exists():
                    leftover.unlink()
        remove_dead_writers_leftovers(path)

    @classmethod
    def load(cls, path: str | Path) -> ContextGoalDataset:
        """Reads examples written by :meth:`save`, into memory, after checking that no file of
        the folder was truncated or changed since (its ``manifest.json``).

        Goal data are what users download and share, so nothing in the folder can run code: it
        is read as plain tensors only (:func:`~torchrl_sds.files.load_memmap_safely`), and a
        folder holding anything else (a pickled entry, a stray file) raises a ``ValueError``
        naming the file.
        """
        path = Path(path)
        if not path.is_dir():
            raise FileNotFoundError(f"No saved ContextGoalDataset at {str(path)!r}.")
        verify_manifest(path, remedy="save the goal examples again (ContextGoalDataset.save)")
        data = load_memmap_safely(path)
        if "context" not in data.keys() or "goal" not in data.keys():
            raise ValueError(
                f"{str(path)!r} does not hold a ContextGoalDataset (expected 'context' and "
                f"'goal' entries, found {list(data.keys())})."
            )
        return cls(data["context"], data["goal"])
