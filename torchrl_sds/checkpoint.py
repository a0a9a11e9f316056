"""Checkpoints: writes that an interruption cannot corrupt, and the random states to resume exactly."""
from __future__ import annotations

import os
from pathlib import Path

import torch

__all__ = ["save_atomically", "cuda_rng_state", "set_cuda_rng_state"]


def save_atomically(path: str | Path, state) -> None:
    """``torch.save(state, path)`` through a side file renamed over ``path``.

    A write killed half-way never replaces the last good file (the rename is atomic; fsync
    makes the new file durable before it).

    Examples:
        >>> import tempfile, torch
        >>> path = Path(tempfile.mkdtemp()) / "checkpoint.pt"
        >>> save_atomically(path, {"step": 3})
        >>> torch.load(path)["step"]
        3
    """
    path = Path(path)
    partial = path.with_name(path.name + ".partial")
    with open(partial, "wb") as file:
        torch.save(state, file)
        file.flush()
        os.fsync(file.fileno())
    os.replace(partial, path)


def cuda_rng_state() -> list[torch.Tensor] | None:
    """Every GPU's random state (sampling on a GPU draws from it), or ``None`` without CUDA.

    Examples:
        >>> set_cuda_rng_state(cuda_rng_state())  # a no-op round trip, with or without a GPU
    """
    return torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None


def set_cuda_rng_state(state: list[torch.Tensor] | None) -> None:
    """Restores :func:`cuda_rng_state`'s result; ``None`` (a checkpoint without one) leaves it."""
    if state is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([s.cpu() for s in state])
