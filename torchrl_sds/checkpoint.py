"""Checkpoint writes that an interruption cannot corrupt."""
from __future__ import annotations

import os
from pathlib import Path

import torch

__all__ = ["save_atomically"]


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
