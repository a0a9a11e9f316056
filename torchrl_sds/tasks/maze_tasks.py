"""The paper's three CGO settings over gymnasium-robotics mazes: original, four_rooms, random_cells.

A task holds what the *benchmark* knows and the learner never sees: the goal-set oracle, the
training and test context distributions, the evaluation start, per-context time limits and
the scripted oracle's targets. It builds goal examples from dataset states (as in the paper)
and evaluates policies (see :mod:`torchrl_sds.tasks.evaluation`);
:func:`~torchrl_sds.tasks.registry.make_task` builds one by name.

States are learner observations whose first two entries are the robot's ``(x, y)``: the
point maze's own ``[x, y, vx, vy]``, or ``[x, y, *ant_observation]`` for the ant (D4RL's
29-dim layout).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torchrl.data import Categorical, TensorSpec, Unbounded

from torchrl_sds.goals import ContextGoalDataset
from torchrl_sds.tasks.maze import MazeGeometry

__all__ = ["MazeTask", "OriginalTask", "FourRoomsTask", "RandomCellsTask", "START_CELLS", "UncoveredGoalError"]

#: Steps the planner + waypoint controller needs per maze cell, rounded up from what the point
#: and the shipped ant controller take (docs/mazes.md has the measurements).
STEPS_PER_CELL = {"point": 20, "ant": 100}
#: Time limit = this factor x the oracle's shortest-path time from the start.
TIME_LIMIT_FACTOR = 1.5
# cdist's matmul shortcut is too coarse at a goal ball's boundary
_EXACT = "donot_use_mm_for_euclid_dist"


@dataclass
class MazeTask:
    """Common parts of the maze CGO tasks.

    Args:
        maze: the maze's geometry.
        robot: ``"point"`` or ``"ant"``.
        start_cell: the evaluation episodes' start cell (they start at its centre plus the
            environment's reset noise). Defaults to the first free cell (top-left).
        steps_per_cell: the time limits' pace (:meth:`time_limit`). Defaults to the robot's
            entry in :data:`STEPS_PER_CELL`.
    """

    maze: MazeGeometry
    robot: str = "point"
    start_cell: torch.Tensor | None = None
    steps_per_cell: float | None = None
    name: str = field(init=False, default="")

    def __post_init__(self):
        if self.start_cell is None:
            self.start_cell = self.maze.free_cells[0]
        self.start_cell = torch.as_tensor(self.start_cell)
        if self.steps_per_cell is None:
            self.steps_per_cell = STEPS_PER_CELL[self.robot]

    # -- what every task defines -------------------------------------------------------
    @property
    def context_spec(self) -> TensorSpec:
        raise NotImplementedError

    def success(self, xy: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """The goal-set oracle: is each ``xy`` in the goal set of its context."""
        raise NotImplementedError

    def sample_train_contexts(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        raise NotImplementedError

    @property
    def test_sets(self) -> dict:
        """``{name: sampler(n, generator)}``: the test context distributions."""
        raise NotImplementedError

    def oracle_target(self, context: torch.Tensor) -> torch.Tensor:
        """A point inside each context's goal set that the scripted oracle heads for."""
        raise NotImplementedError

    def sample_goal_xy(self, context: torch.Tensor, generator=None) -> torch.Tensor:
        """Uniform free points of each context's goal set (the oracle's own samples)."""
        raise NotImplementedError

    # -- shared ------------------------------------------------------------------------
    def time_limit(self, context: torch.Tensor) -> torch.Tensor:
        """Steps allowed per episode: ``1.5 x`` the oracle's time along the shortest path."""
        target_cell = self.maze.xy_to_cell(self.oracle_target(context))
        cells = self.maze.path_length(self.start_cell.expand_as(target_cell), target_cell)
        return torch.ceil(TIME_LIMIT_FACTOR * self.steps_per_cell * cells.clamp_min(1)).long()

    def max_time_limit(self) -> int:
        """The longest time limit of any context: the farthest free cell's."""
        farthest = self.maze.distance[self.maze.cell_index(self.start_cell)].max().clamp_min(1)
        return int(torch.ceil(TIME_LIMIT_FACTOR * self.steps_per_cell * farthest))

    def start_xy(self) -> torch.Tensor:
        return self.maze.cell_to_xy(self.start_cell)

    def oracle_goal_examples(self, states, num_examples=20_000, *, noise=0.05, generator=None):
        """Goal examples from outside the dynamics data: the harder, stitching variant.

        Positions are drawn by the oracle from the goal sets of training contexts; the other
        dimensions come from random dataset states, plus N(0, noise). So no example is a
        dataset state, and most positions are not near one.
        """
        contexts = self.sample_train_contexts(num_examples, generator)
        goals = states[torch.randint(len(states), (num_examples,), generator=generator)].clone()
        goals[:, 2:] += noise * torch.randn(goals[:, 2:].shape, generator=generator)
        goals[:, :2] = self.sample_goal_xy(contexts, generator)
        return ContextGoalDataset(contexts, goals)

    def _perturb(self, states, dims, noise, generator):
        perturbed = states.clone()
        perturbed[:, dims] += noise * torch.randn(perturbed[:, dims].shape, generator=generator)
        return perturbed

    def _subsample(self, index: torch.Tensor, max_examples: int, generator) -> torch.Tensor:
        if len(index) > max_examples:
            index = index[torch.randperm(len(index), generator=generator)[:max_examples]]
        return index


def _non_xy(states: torch.Tensor) -> slice:
    return slice(2, states.shape[-1])


class _BallTask(MazeTask):
    """A task whose context is a 2D point and whose goal set is the ball of ``radius`` around it."""

    radius: float

    @property
    def context_spec(self):
        return Unbounded(shape=(2,))

    def success(self, xy, context):
        return (xy - context).norm(dim=-1) <= self.radius

    def oracle_target(self, context):
        return context

    def sample_goal_xy(self, context, generator=None):
        xy = torch.empty_like(context)
        todo = torch.ones(len(context), dtype=torch.bool)
        while todo.any():  # rejection of points in walls; most of each ball is free
            n = int(todo.sum())
            angle = 2 * torch.pi * torch.rand(n, generator=generator)
            r = self.radius * torch.rand(n, generator=generator).sqrt()
            candidate = context[todo] + r[:, None] * torch.stack([angle.cos(), angle.sin()], -1)
            ok = self.maze.is_free(candidate)
            index = todo.nonzero().flatten()[ok]
            xy[index] = candidate[ok]
            todo[index] = False
        return xy


class OriginalTask(_BallTask):
    """One 2D target (the free cell farthest from the start); goal set = L2 ball of radius 0.5.

    Examples:
        >>> task = OriginalTask(MazeGeometry.named("Medium", "point"))
        >>> task.target
        tensor([ 1.5000, -2.5000])
        >>> task.success(torch.tensor([[1.4, -2.3], [0.0, 0.0]]), task.target.expand(2, 2))
        tensor([ True, False])
    """

    name = "original"
    radius = 0.5

    def __post_init__(self):
        super().__post_init__()
        start = self.maze.cell_index(self.start_cell)
        far = self.maze.distance[start].argmax()
        self.target = self.maze.cell_to_xy(self.maze.free_cells[far])

    def sample_train_contexts(self, n, generator=None):
        return self.target.expand(n, 2).clone()

    @property
    def test_sets(self):
        return {"target": self.sample_train_contexts}

    def goal_examples(self, states, *, max_examples=20_000, noise=0.05, generator=None):
        """Dataset states in the goal ball, N(0, noise) on their non-xy dims."""
        index = self.success(states[:, :2], self.target).nonzero().flatten()
        _require(index, "the target's goal ball")
        index = self._subsample(index, max_examples, generator)
        goals = self._perturb(states[index], _non_xy(states), noise, generator)
        return ContextGoalDataset(self.target.expand(len(index), 2).clone(), goals)


class FourRoomsTask(MazeTask):
    """The maze split into 4 rectangular rooms by its centre lines; context = room id.

    Rooms: 0 top-left, 1 top-right, 2 bottom-left, 3 bottom-right. Success = being inside
    the room. The score is the mean success over the three rooms that are not the start's.

    Examples:
        >>> task = FourRoomsTask(MazeGeometry.named("Medium", "point"))
        >>> task.room(torch.tensor([[-1.0, 1.0], [1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]]))
        tensor([0, 1, 2, 3])
        >>> task.start_room, task.test_rooms
        (0, tensor([1, 2, 3]))
    """

    name = "four_rooms"
    num_rooms = 4

    def __post_init__(self):
        super().__post_init__()
        self.start_room = int(self.room(self.start_xy()))
        self.test_rooms = torch.tensor([r for r in range(self.num_rooms) if r != self.start_room])
        # the oracle heads for each room's free cell nearest to the start
        start = self.maze.cell_index(self.start_cell)
        cell_rooms = self.room(self.maze.cell_to_xy(self.maze.free_cells))
        distance = self.maze.distance[start].clone()
        self._room_targets = torch.stack(
            [
                self.maze.cell_to_xy(self.maze.free_cells[torch.where(cell_rooms == r, distance, 10**6).argmin()])
                for r in range(self.num_rooms)
            ]
        )

    def room(self, xy: torch.Tensor) -> torch.Tensor:
        return (xy[..., 0] >= 0).long() + 2 * (xy[..., 1] < 0).long()

    @property
    def context_spec(self):
        return Categorical(self.num_rooms)

    def success(self, xy, context):
        return self.room(xy) == context

    def sample_train_contexts(self, n, generator=None):
        return torch.randint(self.num_rooms, (n,), generator=generator)

    @property
    def test_sets(self):
        def other_rooms(n, generator=None):
            return self.test_rooms[torch.randint(len(self.test_rooms), (n,), generator=generator)]

        return {"other_rooms": other_rooms}

    def oracle_target(self, context):
        return self._room_targets[context]

    def sample_goal_xy(self, context, generator=None):
        cell_rooms = self.room(self.maze.cell_to_xy(self.maze.free_cells))
        xy = torch.empty(len(context), 2)
        todo = torch.ones(len(context), dtype=torch.bool)
        while todo.any():  # cells on a centre line straddle two rooms: keep points in the right one
            for r in range(self.num_rooms):
                mine = (todo & (context == r)).nonzero().flatten()
                if len(mine):
                    candidate = self.maze.sample_free_xy(len(mine), generator, self.maze.free_cells[cell_rooms == r])
                    ok = self.room(candidate) == r
                    xy[mine[ok]] = candidate[ok]
                    todo[mine[ok]] = False
        return xy

    def goal_examples(self, states, *, max_per_room=20_000, noise=0.05, generator=None):
        """Dataset states in each room, N(0, noise) on all dims, at most ``max_per_room`` each."""
        rooms = self.room(states[:, :2])
        contexts, goals = [], []
        for r in range(self.num_rooms):
            index = self._subsample((rooms == r).nonzero().flatten(), max_per_room, generator)
            _require(index, f"room {r}")
            goals.append(self._perturb(states[index], slice(None), noise, generator))
            contexts.append(torch.full((len(index),), r))
        return ContextGoalDataset(torch.cat(contexts), torch.cat(goals))


class RandomCellsTask(_BallTask):
    """Contexts = random free 2D locations; goal set = L2 ball of half a cell (2 in AntMaze units).

    Training contexts cover the maze except a *shifted* area, the quarter of the free cells
    farthest from the start (by path length), and the cells touching it on the grid, so that
    no training goal ball reaches it. Test sets: ``"same"`` (the training distribution) and
    ``"shifted"`` (uniform over the shifted area).

    Examples:
        >>> task = RandomCellsTask(MazeGeometry.named("Medium", "point"))
        >>> g = torch.Generator().manual_seed(0)
        >>> train, shifted = task.sample_train_contexts(500, g), task.test_sets["shifted"](500, g)
        >>> bool(task.in_shifted_area(train).any()), bool(task.in_shifted_area(shifted).all())
        (False, True)
    """

    name = "random_cells"

    def __post_init__(self):
        super().__post_init__()
        self.radius = 0.5 * self.maze.scaling
        start = self.maze.cell_index(self.start_cell)
        distance = self.maze.distance[start]
        num_shifted = max(1, len(distance) // 4)
        shifted = distance.argsort(descending=True)[:num_shifted]
        is_shifted = torch.zeros(len(distance), dtype=torch.bool)
        is_shifted[shifted] = True
        # buffer: free cells touching the shifted area on the grid (diagonals and across
        # walls included, since goal balls ignore walls), so training balls never reach it
        cells = self.maze.free_cells
        gap = (cells[:, None, :] - cells[None, is_shifted, :]).abs().amax(-1)
        near = (gap <= 1).any(-1)
        self.shifted_cells = self.maze.free_cells[is_shifted]
        self.train_cells = self.maze.free_cells[~near]

    def in_shifted_area(self, xy):
        index = self.maze.cell_index(self.maze.xy_to_cell(xy))
        shifted_index = self.maze.cell_index(self.shifted_cells)
        return torch.isin(index, shifted_index)

    def sample_train_contexts(self, n, generator=None):
        return self.maze.sample_free_xy(n, generator, self.train_cells)

    @property
    def test_sets(self):
        return {
            "same": self.sample_train_contexts,
            "shifted": lambda n, generator=None: self.maze.sample_free_xy(n, generator, self.shifted_cells),
        }

    def goal_examples(
        self, states, *, num_contexts=4000, per_context=5, max_examples=20_000, noise=0.05, generator=None
    ):
        """For random training contexts, dataset states in their goal balls (non-xy noise)."""
        contexts = self.sample_train_contexts(num_contexts, generator)
        xy = states[:, :2]
        picked_contexts, picked = [], []
        # [chunk, N] distance tables: about 4M entries each, whatever the dataset size
        for context in contexts.split(max(1, 2**22 // len(xy))):
            inside = torch.cdist(context, xy, compute_mode=_EXACT) <= self.radius  # [chunk, N]
            # a uniform random subset of each context's in-ball states, via random scores
            scores = torch.where(inside, torch.rand(inside.shape, generator=generator), -1.0)
            top = scores.topk(min(per_context, scores.shape[1]), dim=1)
            valid = top.values >= 0
            picked.append(top.indices[valid])
            picked_contexts.append(context.unsqueeze(1).expand(-1, valid.shape[1], 2)[valid])
        index, contexts = torch.cat(picked), torch.cat(picked_contexts)
        _require(index, "any training context's goal ball")
        keep = self._subsample(torch.arange(len(index)), max_examples, generator)
        goals = self._perturb(states[index[keep]], _non_xy(states), noise, generator)
        return ContextGoalDataset(contexts[keep], goals)


#: Evaluation start cells: a central junction of each maze. From a corner (D4RL's start) the
#: maze's corridors funnel a context-blind wanderer toward some rooms (docs/mazes.md shows by
#: how much). Each lies inside one room (UMaze's middle row straddles the rooms' boundary, so
#: its start is the corner cell).
START_CELLS = {"UMaze": (1, 3), "Medium": (3, 3), "Large": (3, 6)}


class UncoveredGoalError(ValueError):
    """No dataset state lies in a goal set: the data cannot give that task's goal examples."""


def _require(index: torch.Tensor, where: str) -> None:
    if len(index) == 0:
        raise UncoveredGoalError(f"No dataset state lies in {where}: the data do not cover it.")
