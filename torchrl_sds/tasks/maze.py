"""Maze geometry of gymnasium-robotics' PointMaze and AntMaze: cells, coordinates, a planner.

The layouts are gymnasium-robotics' own (``U_MAZE``, ``MEDIUM_MAZE``, ``LARGE_MAZE``): a grid
of wall (1) and free (0) cells, centred at the origin, each cell ``scaling`` units wide (1 for
the point, 4 for the ant). The planner is breadth-first search over free cells with 4-connected
moves, precomputed for all pairs, so that waypoints for a whole batch are one table lookup.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import torch

__all__ = ["MAZE_LAYOUTS", "ROBOT_SCALING", "MazeGeometry", "PDWaypointController"]

MAZE_LAYOUTS = {
    "UMaze": [
        [1, 1, 1, 1, 1],
        [1, 0, 0, 0, 1],
        [1, 1, 1, 0, 1],
        [1, 0, 0, 0, 1],
        [1, 1, 1, 1, 1],
    ],
    "Medium": [
        [1, 1, 1, 1, 1, 1, 1, 1],
        [1, 0, 0, 1, 1, 0, 0, 1],
        [1, 0, 0, 1, 0, 0, 0, 1],
        [1, 1, 0, 0, 0, 1, 1, 1],
        [1, 0, 0, 1, 0, 0, 0, 1],
        [1, 0, 1, 0, 0, 1, 0, 1],
        [1, 0, 0, 0, 1, 0, 0, 1],
        [1, 1, 1, 1, 1, 1, 1, 1],
    ],
    "Large": [
        [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1],
        [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 1],
        [1, 0, 1, 1, 0, 1, 0, 1, 0, 1, 0, 1],
        [1, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1],
        [1, 0, 1, 1, 1, 1, 0, 1, 1, 1, 0, 1],
        [1, 0, 0, 1, 0, 1, 0, 0, 0, 0, 0, 1],
        [1, 1, 0, 1, 0, 1, 0, 1, 0, 1, 1, 1],
        [1, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1],
        [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1],
    ],
}
#: Width of one maze cell in simulator units.
ROBOT_SCALING = {"point": 1.0, "ant": 4.0}
_MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))


@dataclass
class MazeGeometry:
    """Cells, coordinates and all-pairs shortest paths of one maze layout.

    Args:
        layout: rows of 1 (wall) and 0 (free), as in ``gymnasium_robotics.envs.maze.maps``.
        scaling: width of a cell in simulator units.
        name: the key of :data:`MAZE_LAYOUTS` it was built from (:meth:`named`), ``None``
            for another layout; the tasks look their per-maze definitions up by it.

    Examples:
        >>> maze = MazeGeometry.named("UMaze", "point")
        >>> maze.cell_to_xy(torch.tensor([[1, 1]]))
        tensor([[-1.,  1.]])
        >>> maze.xy_to_cell(torch.tensor([[-1.2, 0.9]]))
        tensor([[1, 1]])
        >>> int(maze.path_length(torch.tensor([1, 1]), torch.tensor([3, 1])))
        6
    """

    layout: list
    scaling: float
    name: str | None = None

    def __post_init__(self):
        self.rows, self.cols = len(self.layout), len(self.layout[0])
        free = [(r, c) for r in range(self.rows) for c in range(self.cols) if self.layout[r][c] != 1]
        self.free_cells = torch.tensor(free)
        # cell (r, c) -> index into free_cells, -1 for walls
        self._index = torch.full((self.rows, self.cols), -1, dtype=torch.long)
        self._index[self.free_cells[:, 0], self.free_cells[:, 1]] = torch.arange(len(free))
        self.distance, self.next_hop = self._all_pairs_bfs(free)

    @classmethod
    def named(cls, maze: str, robot: str) -> MazeGeometry:
        """``MazeGeometry.named("Medium", "ant")``: a gymnasium-robotics layout and robot."""
        if maze not in MAZE_LAYOUTS:
            raise ValueError(f"Unknown maze {maze!r}; expected one of {sorted(MAZE_LAYOUTS)}.")
        if robot not in ROBOT_SCALING:
            raise ValueError(f"Unknown robot {robot!r}; expected one of {sorted(ROBOT_SCALING)}.")
        return cls(MAZE_LAYOUTS[maze], ROBOT_SCALING[robot], maze)

    def _all_pairs_bfs(self, free):
        n = len(free)
        distance = torch.full((n, n), -1, dtype=torch.long)
        next_hop = torch.full((n, n), -1, dtype=torch.long)
        for target, cell in enumerate(free):  # BFS from each target: hop = parent toward it
            distance[target, target] = 0
            next_hop[target, target] = target
            queue = deque([cell])
            while queue:
                r, c = queue.popleft()
                here = int(self._index[r, c])
                for dr, dc in _MOVES:
                    nr, nc = r + dr, c + dc
                    there = int(self._index[nr, nc]) if 0 <= nr < self.rows and 0 <= nc < self.cols else -1
                    if there >= 0 and distance[there, target] < 0:
                        distance[there, target] = distance[here, target] + 1
                        next_hop[there, target] = here
                        queue.append((nr, nc))
        return distance, next_hop

    @property
    def half_extent(self) -> torch.Tensor:
        """``(x, y)`` half-widths of the maze: coordinates span ``[-half, half]``."""
        return torch.tensor([self.cols, self.rows], dtype=torch.float32) * self.scaling / 2

    def cell_to_xy(self, cells: torch.Tensor) -> torch.Tensor:
        """Centres of ``(row, col)`` cells, ``[..., 2]`` -> ``[..., 2]`` (x grows with col, y with -row)."""
        x = (cells[..., 1].float() + 0.5) * self.scaling - self.half_extent[0]
        y = self.half_extent[1] - (cells[..., 0].float() + 0.5) * self.scaling
        return torch.stack([x, y], -1)

    def xy_to_cell(self, xy: torch.Tensor) -> torch.Tensor:
        """The ``(row, col)`` cell containing each point, clamped into the grid."""
        col = torch.floor((xy[..., 0] + self.half_extent[0]) / self.scaling).long()
        row = torch.floor((self.half_extent[1] - xy[..., 1]) / self.scaling).long()
        return torch.stack([row.clamp(0, self.rows - 1), col.clamp(0, self.cols - 1)], -1)

    def cell_index(self, cells: torch.Tensor) -> torch.Tensor:
        """Index into :attr:`free_cells` of each ``(row, col)``; -1 for walls."""
        return self._index[cells[..., 0], cells[..., 1]]

    def is_free(self, xy: torch.Tensor) -> torch.Tensor:
        return self.cell_index(self.xy_to_cell(xy)) >= 0

    def path_length(self, from_cells: torch.Tensor, to_cells: torch.Tensor) -> torch.Tensor:
        """Shortest-path length in cells (4-connected moves)."""
        return self.distance[self.cell_index(from_cells), self.cell_index(to_cells)]

    def next_on_path(self, xy: torch.Tensor, target_xy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(centre, heads_for_target)``: the next cell's centre on a shortest path from ``xy``
        to ``target_xy``, and whether to head for the target itself instead (in the target's
        own cell, or either point inside a wall cell's contact margin; ``centre`` is then
        meaningless)."""
        here = self.cell_index(self.xy_to_cell(xy))
        there = self.cell_index(self.xy_to_cell(target_xy))
        hop = self.next_hop[here.clamp_min(0), there.clamp_min(0)]
        return self.cell_to_xy(self.free_cells[hop]), (here == there) | (here < 0) | (there < 0)

    def waypoint(self, xy: torch.Tensor, target_xy: torch.Tensor) -> torch.Tensor:
        """Where to head next on a shortest path from ``xy`` to ``target_xy``.

        The centre of the next cell on the path, or the target itself once in its cell.
        Points that sit in a wall cell (inside the contact margin) head for their target.
        """
        centre, heads_for_target = self.next_on_path(xy, target_xy)
        return torch.where(heads_for_target.unsqueeze(-1), target_xy, centre)

    def sample_free_xy(
        self, n: int, generator: torch.Generator | None = None, cells=None, *, spread: float = 1.0
    ) -> torch.Tensor:
        """Points in free cells: a cell uniform over ``cells`` (default all free cells), then a point
        uniform in the square of ``spread`` cells around its centre (``1``: the whole cell)."""
        cells = self.free_cells if cells is None else cells
        pick = cells[torch.randint(len(cells), (n,), generator=generator)]
        offset = (torch.rand(n, 2, generator=generator) - 0.5) * spread
        return self.cell_to_xy(pick) + offset * self.scaling * torch.tensor([1.0, -1.0])


@dataclass
class PDWaypointController:
    """The point mass's waypoint follower: ``a = clip(kp * (w - x) - kd * v)``, ``w`` from the planner.

    This is how D4RL's maze2d data were made. ``noise`` adds N(0, noise^2) to each action.

    Examples:
        >>> maze = MazeGeometry.named("UMaze", "point")
        >>> controller = PDWaypointController(maze)
        >>> controller(
        ...     torch.tensor([[-1.0, 1.0]]),
        ...     torch.zeros(1, 2),
        ...     torch.tensor([[-1.0, -1.0]]),
        ... )
        tensor([[1., 0.]])
    """

    maze: MazeGeometry
    kp: float = 10.0
    kd: float = 1.0
    noise: float = 0.0

    def __call__(self, xy, velocity, target_xy, generator: torch.Generator | None = None):
        waypoint = self.maze.waypoint(xy, target_xy)
        action = self.kp * (waypoint - xy) / self.maze.scaling - self.kd * velocity
        if self.noise:
            action = action + self.noise * torch.randn(action.shape, generator=generator)
        return action.clamp(-1.0, 1.0)
