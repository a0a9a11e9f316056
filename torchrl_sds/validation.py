"""Checks of data as it enters: errors that name the entry, the count and the first bad rows."""
from __future__ import annotations

import torch

__all__ = ["check_rows", "non_finite_rows"]

#: How many offending rows an error lists.
SHOWN_ROWS = 10


def non_finite_rows(value: torch.Tensor, batch_dims: int = 1) -> torch.Tensor | None:
    """A mask of the rows (the flattened first ``batch_dims`` dims) holding NaN or inf; None if
    ``value`` is not floating point."""
    if not value.is_floating_point():
        return None
    rows = value.shape[:batch_dims].numel()
    return (~torch.isfinite(value)).reshape(rows, -1).any(-1)


def check_rows(bad: torch.Tensor | None, name: str, problem: str) -> None:
    """Raises ``ValueError`` if any row of the flat mask ``bad`` is set, naming ``name``, how many
    rows and the first ones."""
    if bad is None or not bool(bad.any()):
        return
    rows = bad.nonzero().flatten()
    raise ValueError(
        f"{name}: {len(rows)} of {bad.numel()} rows {problem}; the first: {rows[:SHOWN_ROWS].tolist()}."
    )
