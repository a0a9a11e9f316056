"""Checkpoints: writes that an interruption cannot corrupt, and the random states to resume exactly."""
from __future__ import annotations

import os
from pathlib import Path
from typing import BinaryIO, Callable

import torch

__all__ = ["save_atomically", "write_text_atomically", "cuda_rng_state", "set_cuda_rng_state", "drop_logged_after"]


def _replace_atomically(path: str | Path, write: Callable[[BinaryIO], None]) -> None:
    """``write`` into a side file, made durable (fsync), then renamed over ``path`` (atomic)."""
    path = Path(path)
    partial = path.with_name(path.name + ".partial")
    with open(partial, "wb") as file:
        write(file)
        file.flush()
        os.fsync(file.fileno())
    os.replace(partial, path)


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
    _replace_atomically(path, lambda file: torch.save(state, file))


def write_text_atomically(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` as :func:`save_atomically` saves: whole or not at all.

    Examples:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "summary.json"
        >>> write_text_atomically(path, '{"success": 0.5}')
        >>> path.read_text()
        '{"success": 0.5}'
    """
    _replace_atomically(path, lambda file: file.write(text.encode()))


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


def drop_logged_after(scalars_dir: str | Path, step: int) -> int:
    r"""Removes from each ``step,value`` CSV file under ``scalars_dir`` (TorchRL's CSV logger's
    ``scalars/``) the rows of steps after ``step``; returns how many went.

    A run killed after its last checkpoint had logged steps that its resumed run, starting
    from that checkpoint, logs again: without this the logs hold those rows twice.

    Examples:
        >>> import tempfile
        >>> folder = Path(tempfile.mkdtemp())
        >>> _ = (folder / "loss.csv").write_text("10,0.5\n20,0.4\n30,0.3\n")
        >>> drop_logged_after(folder, 20), (folder / "loss.csv").read_text()
        (1, '10,0.5\n20,0.4\n')
    """
    dropped = 0
    for path in sorted(Path(scalars_dir).rglob("*.csv")):
        rows = path.read_text().splitlines()
        kept = [row for row in rows if float(row.split(",", 1)[0]) <= step]
        if len(kept) < len(rows):
            write_text_atomically(path, "".join(row + "\n" for row in kept))
            dropped += len(rows) - len(kept)
    return dropped
