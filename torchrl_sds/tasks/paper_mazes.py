"""The paper's maze definitions, as facts: D4RL's start and goal cells, the rooms, the far corner, the radii.

The paper's settings are AntMaze's, in D4RL's frame: metres, cells 4 m wide, the origin at the
centre of the start cell ``(1, 1)``, ``x`` along the columns and ``y`` along the rows. The
tables here keep the authors' numbers in that frame, and :func:`paper_to_cells` turns them
into fractional ``(row, col)`` cells, which :meth:`~torchrl_sds.tasks.MazeGeometry.cell_to_xy`
places in any of our mazes: so the point (1-unit cells) and the ant (4-unit cells) get the
same definitions, scaled by the cell size. Where the authors' code defines nothing (UMaze's
rooms and far corner), the entries are ours, marked as such; docs/mazes.md lists every source.
"""

from __future__ import annotations

import torch

__all__ = [
    "CELL_RADIUS",
    "CONTEXT_SPREAD",
    "D4RL_GOAL_CELLS",
    "D4RL_START_CELL",
    "FAR_CORNERS",
    "ORIGINAL_RADIUS",
    "PAPER_CELL_METRES",
    "ROOMS",
    "paper_to_cells",
    "sample_d4rl_target_offsets",
]

#: Width of a maze cell in the paper's frame (AntMaze, ``maze_size_scaling=4.0``).
PAPER_CELL_METRES = 4.0
#: D4RL's start cell (``R``) in every maze.
D4RL_START_CELL = (1, 1)
#: D4RL's goal cell (``G``) of each maze.
D4RL_GOAL_CELLS = {"UMaze": (3, 1), "Medium": (6, 6), "Large": (7, 9)}
#: ``original``: the goal ball's radius, in cells (0.5 m).
ORIGINAL_RADIUS = 0.5 / PAPER_CELL_METRES
#: ``random_cells``: the goal ball's radius, in cells (2 m: half a cell, so that balls overlap).
CELL_RADIUS = 2.0 / PAPER_CELL_METRES
#: ``random_cells``: a context is a cell's centre plus a uniform offset of this width per axis, in cells
#: (the authors' ``U(-1, 1)`` metres).
CONTEXT_SPREAD = 2.0 / PAPER_CELL_METRES
#: ``four_rooms``: each room as ``(x_min, x_max, y_min, y_max)`` metres in the paper's frame, in the
#: order 0 top-left (the start's), 1 top-right, 2 bottom-left, 3 bottom-right (the authors' contexts
#: 1-4). UMaze's are ours: its four corner cells.
ROOMS = {
    "Medium": ((0.0, 12.0, 0.0, 8.0), (14.0, 20.0, 0.0, 6.0), (0.0, 4.0, 18.0, 20.0), (13.0, 20.0, 13.0, 20.0)),
    "Large": ((0.0, 12.0, 0.0, 8.0), (24.0, 36.0, 0.0, 9.0), (0.0, 6.0, 16.0, 24.0), (28.0, 36.0, 16.0, 24.0)),
    "UMaze": ((-2.0, 2.0, -2.0, 2.0), (6.0, 10.0, -2.0, 2.0), (-2.0, 2.0, 6.0, 10.0), (6.0, 10.0, 6.0, 10.0)),
}
#: ``random_cells``' far sub-area: the cells whose centre has ``x >= x_min`` and ``y >= y_min`` metres
#: in the paper's frame. UMaze's is ours: its bottom arm, the goal's.
FAR_CORNERS = {"Medium": (10.0, 10.0), "Large": (18.0, 18.0), "UMaze": (-2.0, 6.0)}


def paper_to_cells(metres: torch.Tensor) -> torch.Tensor:
    """``(x, y)`` metres in the paper's frame -> fractional ``(row, col)`` cells (centres at integers).

    Examples:
        >>> paper_to_cells(torch.tensor([[0.0, 0.0], [14.0, 6.0]]))
        tensor([[1.0000, 1.0000],
                [2.5000, 4.5000]])
    """
    metres = torch.as_tensor(metres, dtype=torch.float32)
    start = torch.tensor(D4RL_START_CELL, dtype=torch.float32)
    return start + metres.flip(-1) / PAPER_CELL_METRES


def sample_d4rl_target_offsets(n: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """Offsets, ``[n, 2]`` ``(row, col)`` cells, of D4RL's evaluation targets from the goal cell's centre.

    D4RL draws each axis as ``U(0, 1/4) + U(0, 1/8)`` cells, toward higher rows and columns
    (``_rowcol_to_xy(add_random_noise=True)`` then ``goal_sampler``'s own noise).
    """
    return 0.25 * torch.rand(n, 2, generator=generator) + 0.125 * torch.rand(n, 2, generator=generator)
