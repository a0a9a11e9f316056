"""The paper's three CGO settings over gymnasium-robotics mazes, and the quarters variant of four rooms.

A task holds what the *benchmark* knows and the learner never sees: the goal-set oracle, the
training and test context distributions, the evaluation start, the episodes' time limit and
the scripted oracle's targets. It builds goal examples from dataset states (as in the paper)
and evaluates policies (see :mod:`torchrl_sds.tasks.evaluation`);
:func:`~torchrl_sds.tasks.registry.make_task` builds one by name.

- ``original`` (:class:`OriginalTask`), ``four_rooms`` (:class:`FourRoomsTask`) and
  ``random_cells`` (:class:`RandomCellsTask`) are the paper's definitions
  (:mod:`~torchrl_sds.tasks.paper_mazes`, scaled to the maze's cells): D4RL's start cell,
  episodes of the environment's own length;
- ``random_cells_held_out`` (:class:`RandomCellsHeldOutTask`) holds the far quarter of the
  maze out of training and tests there;
- ``four_quarters`` (:class:`FourQuartersTask`) is the maze's four quarters as rooms, started
  at its central junction, with time limits paced by the scripted oracle.

States are learner observations whose first two entries are the robot's ``(x, y)``: the
point maze's own ``[x, y, vx, vy]``, or ``[x, y, *ant_observation]`` for the ant (D4RL's
29-dim layout).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torchrl.data import Categorical, TensorSpec, Unbounded

from torchrl_sds.goals import ContextGoalDataset
from torchrl_sds.tasks.gym_mazes import default_episode_length
from torchrl_sds.tasks.maze import MazeGeometry
from torchrl_sds.tasks.paper_mazes import (
    CELL_RADIUS,
    CONTEXT_SPREAD,
    D4RL_GOAL_CELLS,
    FAR_CORNERS,
    ORIGINAL_RADIUS,
    ROOMS,
    paper_to_cells,
    sample_d4rl_target_offsets,
)

__all__ = [
    "JUNCTION_CELLS",
    "FourQuartersTask",
    "FourRoomsTask",
    "MazeTask",
    "OriginalTask",
    "RandomCellsHeldOutTask",
    "RandomCellsTask",
    "UncoveredGoalError",
]

#: Steps the planner + waypoint controller needs per maze cell, rounded up from what the point
#: and the shipped ant controller take (docs/mazes.md has the measurements).
STEPS_PER_CELL = {"point": 20, "ant": 100}
#: Paced time limit = this factor x the oracle's shortest-path time from the start.
TIME_LIMIT_FACTOR = 1.5
#: The episode length that means "the environment's own" (:attr:`MazeTask.episode_length`).
ENVIRONMENT_LENGTH = "environment"
# cdist's matmul shortcut is too coarse at a goal ball's boundary
_EXACT = "donot_use_mm_for_euclid_dist"


@dataclass
class MazeTask:
    """Common parts of the maze CGO tasks.

    Args:
        maze: the maze's geometry.
        robot: ``"point"`` or ``"ant"``.
        start_cell: the evaluation episodes' start cell (they start at its centre plus the
            environment's reset noise). Defaults to the first free cell, ``(1, 1)`` in every
            shipped maze: D4RL's start.
        steps_per_cell: the paced time limits' pace (:meth:`time_limit`). Defaults to the
            robot's entry in :data:`STEPS_PER_CELL`.
        episode_length: every episode's step limit, whatever its context. ``"environment"``
            (the default): the maze's own, ``max_episode_steps`` of its gymnasium-robotics
            registration (the maze must be a named one); an ``int``: that many steps;
            ``None``: paced by the scripted oracle, ``1.5 x`` its shortest-path time to the
            context's goal set at ``steps_per_cell``.
    """

    maze: MazeGeometry
    robot: str = "point"
    start_cell: torch.Tensor | None = None
    steps_per_cell: float | None = None
    episode_length: int | str | None = ENVIRONMENT_LENGTH
    name: str = field(init=False, default="")

    def __post_init__(self):
        if self.start_cell is None:
            self.start_cell = self.maze.free_cells[0]
        self.start_cell = torch.as_tensor(self.start_cell)
        if self.steps_per_cell is None:
            self.steps_per_cell = STEPS_PER_CELL[self.robot]
        if self.episode_length == ENVIRONMENT_LENGTH:
            self.episode_length = default_episode_length(self._maze_name(), self.robot)

    def _maze_name(self) -> str:
        if self.maze.name is None:
            raise ValueError(
                f"{type(self).__name__} reads its definition for a named maze (MazeGeometry.named); "
                "this maze has no name."
            )
        return self.maze.name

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
        """Steps allowed per episode: :attr:`episode_length`, or paced by the scripted oracle."""
        if self.episode_length is not None:
            return torch.full(context.shape[: len(context.shape) - len(self.context_spec.shape)], self.episode_length)
        target_cell = self.maze.xy_to_cell(self.oracle_target(context))
        cells = self.maze.path_length(self.start_cell.expand_as(target_cell), target_cell)
        return torch.ceil(TIME_LIMIT_FACTOR * self.steps_per_cell * cells.clamp_min(1)).long()

    def max_time_limit(self) -> int:
        """The longest time limit of any context (the farthest free cell's, when paced)."""
        if self.episode_length is not None:
            return int(self.episode_length)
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
    """D4RL's task: reach the maze's goal; context = a 2D goal location, goal set = its L2 ball.

    The radius is the paper's 0.5 m of AntMaze's 4 m cells, scaled to the maze's cells. Test
    contexts (``"target"``) are D4RL's evaluation targets: the centre of its goal cell
    (:data:`~torchrl_sds.tasks.paper_mazes.D4RL_GOAL_CELLS`) plus D4RL's random offset,
    redrawn every episode. :attr:`target`, the middle of those offsets, stands for the one
    target D4RL's data were labelled with: goal examples are the dataset states within the
    radius of it, each with its own position as its context, as the authors take them.

    Examples:
        >>> task = OriginalTask(MazeGeometry.named("Medium", "point"))
        >>> task.target, task.radius, task.episode_length
        (tensor([ 2.6875, -2.6875]), 0.125, 600)
        >>> task.success(
        ...     torch.tensor([[2.7, -2.6], [2.5, -2.5]]), task.target.expand(2, 2)
        ... )
        tensor([ True, False])
    """

    name = "original"

    def __post_init__(self):
        super().__post_init__()
        self.radius = ORIGINAL_RADIUS * self.maze.scaling
        self.goal_cell = torch.tensor(D4RL_GOAL_CELLS[self._maze_name()])
        mean_offset = torch.full((2,), 0.25 / 2 + 0.125 / 2)  # of sample_d4rl_target_offsets
        self.target = self.maze.cell_to_xy(self.goal_cell + mean_offset)

    def sample_target_contexts(self, n, generator=None):
        """D4RL's evaluation targets: the goal cell's centre plus its random offset."""
        return self.maze.cell_to_xy(self.goal_cell + sample_d4rl_target_offsets(n, generator))

    def sample_train_contexts(self, n, generator=None):
        """Positions in the goal ball of :attr:`target`, as the goal examples' contexts are."""
        return self.sample_goal_xy(self.target.expand(n, 2), generator)

    @property
    def test_sets(self):
        return {"target": self.sample_target_contexts}

    def goal_examples(self, states, *, max_examples=20_000, noise=0.05, generator=None):
        """Dataset states within the radius of :attr:`target`, N(0, noise) on their non-xy dims;
        each example's context is its own position."""
        index = self.success(states[:, :2], self.target).nonzero().flatten()
        _require(index, "the target's goal ball")
        index = self._subsample(index, max_examples, generator)
        goals = self._perturb(states[index], _non_xy(states), noise, generator)
        return ContextGoalDataset(goals[:, :2].clone(), goals)


class FourRoomsTask(MazeTask):
    """The paper's four rooms: corner rooms that leave the corridors out; context = a room id.

    Rooms are the authors' rectangles (:data:`~torchrl_sds.tasks.paper_mazes.ROOMS`) scaled to
    the maze's cells: 0 top-left (the start's: D4RL's start cell lies on its corner; never a
    goal), 1 top-right, 2 bottom-left, 3 bottom-right. Success = being strictly inside the
    room. Goal examples, training contexts and test contexts are the three rooms that are not
    the start's (:attr:`test_rooms`); the score is the mean success over them.

    Examples:
        >>> task = FourRoomsTask(MazeGeometry.named("Medium", "point"))
        >>> # (x, y) lower and upper corners: 1.5 by 1.5 cells in the top right
        >>> task.rooms[1]
        tensor([[1.0000, 1.0000],
                [2.5000, 2.5000]])
        >>> # the corridors are in no room
        >>> task.room(torch.tensor([[2.0, 2.0], [-0.5, 0.5], [2.0, -2.0]]))
        tensor([ 1, -1,  3])
        >>> task.start_room, task.test_rooms, task.episode_length
        (0, tensor([1, 2, 3]), 600)
    """

    name = "four_rooms"
    num_rooms = 4
    start_room = 0

    def __post_init__(self):
        super().__post_init__()
        x_min, x_max, y_min, y_max = torch.tensor(ROOMS[self._maze_name()]).unbind(-1)
        corners = self.maze.cell_to_xy(paper_to_cells(torch.stack([x_min, y_min, x_max, y_max], -1).reshape(-1, 2, 2)))
        self.rooms = torch.stack([corners.amin(1), corners.amax(1)], 1)  # [room, (low, high), (x, y)]
        self.test_rooms = torch.tensor([r for r in range(self.num_rooms) if r != self.start_room])
        self._room_targets = torch.stack([self._target_in(r) for r in range(self.num_rooms)])

    def _target_in(self, room: int) -> torch.Tensor:
        """The middle of the room's part of its free cell nearest to the start (by path)."""
        half = self.maze.scaling / 2
        centres = self.maze.cell_to_xy(self.maze.free_cells)
        low = torch.maximum(centres - half, self.rooms[room, 0])
        high = torch.minimum(centres + half, self.rooms[room, 1])
        overlaps = (high > low).all(-1)
        distance = self.maze.distance[self.maze.cell_index(self.start_cell)]
        nearest = torch.where(overlaps, distance, 10**6).argmin()
        return (low[nearest] + high[nearest]) / 2

    def in_room(self, xy: torch.Tensor, room: torch.Tensor) -> torch.Tensor:
        low, high = self.rooms[room, 0], self.rooms[room, 1]
        return ((xy > low) & (xy < high)).all(-1)

    def room(self, xy: torch.Tensor) -> torch.Tensor:
        """The room each point is in, ``-1`` for none (the corridors)."""
        inside = self.in_room(xy.unsqueeze(-2), torch.arange(self.num_rooms))  # rooms do not overlap
        return torch.where(inside.any(-1), inside.float().argmax(-1), -1)

    @property
    def context_spec(self):
        return Categorical(self.num_rooms)

    def success(self, xy, context):
        return self.in_room(xy, context)

    def sample_train_contexts(self, n, generator=None):
        return self.test_rooms[torch.randint(len(self.test_rooms), (n,), generator=generator)]

    @property
    def test_sets(self):
        return {"other_rooms": self.sample_train_contexts}

    def oracle_target(self, context):
        return self._room_targets[context]

    def sample_goal_xy(self, context, generator=None):
        xy = torch.empty(len(context), 2)
        todo = torch.ones(len(context), dtype=torch.bool)
        while todo.any():  # uniform in the room's rectangle, rejecting its wall cells
            index = todo.nonzero().flatten()
            low, high = self.rooms[context[index], 0], self.rooms[context[index], 1]
            candidate = low + (high - low) * torch.rand(len(index), 2, generator=generator)
            ok = self.maze.is_free(candidate) & self.in_room(candidate, context[index])
            xy[index[ok]] = candidate[ok]
            todo[index[ok]] = False
        return xy

    def goal_examples(self, states, *, max_per_room=20_000, noise=0.05, generator=None):
        """Dataset states with N(0, noise) on all dims that lie in a goal room, at most
        ``max_per_room`` per room; the authors perturb first, then keep the states inside."""
        perturbed = self._perturb(states, slice(None), noise, generator)
        rooms = self.room(perturbed[:, :2])
        contexts, goals = [], []
        for r in self.test_rooms.tolist():
            index = self._subsample((rooms == r).nonzero().flatten(), max_per_room, generator)
            _require(index, f"room {r}")
            goals.append(perturbed[index])
            contexts.append(torch.full((len(index),), r))
        return ContextGoalDataset(torch.cat(contexts), torch.cat(goals))


#: ``four_quarters``' start cells: a central junction of each maze, inside one quarter
#: (UMaze's middle row straddles the quarters' boundary, so its start is a corner cell).
JUNCTION_CELLS = {"UMaze": (1, 3), "Medium": (3, 3), "Large": (3, 6)}


@dataclass
class FourQuartersTask(MazeTask):
    """The maze split into 4 rectangular rooms by its centre lines; context = room id.

    Rooms: 0 top-left, 1 top-right, 2 bottom-left, 3 bottom-right. Success = being inside
    the room. Episodes start at the maze's central junction (:data:`JUNCTION_CELLS`), inside
    room 0 (from a corner, the maze's corridors funnel a context-blind wanderer toward some
    rooms: docs/mazes.md shows by how much); their time limits are paced by the scripted oracle
    (``episode_length=None``). Goal examples cover all four rooms; the score is the mean
    success over the three rooms that are not the start's.

    Examples:
        >>> task = FourQuartersTask(MazeGeometry.named("Medium", "point"))
        >>> task.room(
        ...     torch.tensor([[-1.0, 1.0], [1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
        ... )
        tensor([0, 1, 2, 3])
        >>> task.start_cell, task.start_room, task.test_rooms, task.max_time_limit()
        (tensor([3, 3]), 0, tensor([1, 2, 3]), 210)
    """

    episode_length: int | str | None = None
    name = "four_quarters"
    num_rooms = 4

    def __post_init__(self):
        if self.start_cell is None and self.maze.name in JUNCTION_CELLS:
            self.start_cell = JUNCTION_CELLS[self.maze.name]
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
    """Contexts = random free 2D locations; goal set = their L2 ball of half a cell (the paper's 2 m).

    A context is a free cell's centre plus a uniform offset of a quarter cell each way (the
    authors' ``U(-1, 1)`` m), drawn over every free cell (:attr:`train_cells`), so the balls
    overlap and cover the free space. Goal examples: :attr:`num_contexts` such training
    contexts (by default as many as free cells, drawn with replacement, as the authors draw as many
    as their list holds),
    each with up to 20,000 perturbed dataset states in its ball. Test sets: ``"same"`` (the
    training distribution) and ``"shifted"`` (the paper's far sub-area of it: the training
    cells in the far corner, :data:`~torchrl_sds.tasks.paper_mazes.FAR_CORNERS`).

    Examples:
        >>> task = RandomCellsTask(MazeGeometry.named("Medium", "point"))
        >>> task.radius, len(task.train_cells), task.shifted_cells.tolist()
        (0.5, 26, [[4, 4], [4, 5], [4, 6], [5, 4], [5, 6], [6, 5], [6, 6]])
        >>> g = torch.Generator().manual_seed(0)
        >>> bool(task.in_shifted_area(task.test_sets["shifted"](500, g)).all())
        True
    """

    name = "random_cells"
    #: Hold the far quarter of the maze out of training (:class:`RandomCellsHeldOutTask`).
    holds_out_far_quarter = False

    def __post_init__(self):
        super().__post_init__()
        self.radius = CELL_RADIUS * self.maze.scaling
        cells = self.maze.free_cells
        if self.holds_out_far_quarter:
            distance = self.maze.distance[self.maze.cell_index(self.start_cell)]
            far = distance.argsort(descending=True)[: max(1, len(distance) // 4)]
            is_held_out = torch.zeros(len(cells), dtype=torch.bool)
            is_held_out[far] = True
            # buffer: free cells touching the held-out area on the grid (diagonals and across
            # walls included, since goal balls ignore walls), so training balls never reach it
            near = ((cells[:, None, :] - cells[None, is_held_out, :]).abs().amax(-1) <= 1).any(-1)
            self.held_out_cells, self.train_cells = cells[is_held_out], cells[~near]
        else:
            self.held_out_cells, self.train_cells = cells[:0], cells
        x_min, y_min = FAR_CORNERS[self._maze_name()]
        row_min, col_min = paper_to_cells(torch.tensor([x_min, y_min])).tolist()
        in_corner = (self.train_cells[:, 0] >= row_min) & (self.train_cells[:, 1] >= col_min)
        self.shifted_cells = self.train_cells[in_corner]

    def _in_cells(self, xy, cells):
        index = self.maze.cell_index(self.maze.xy_to_cell(xy))
        return torch.isin(index, self.maze.cell_index(cells))

    def in_shifted_area(self, xy):
        """Whether each point lies in a cell of the far sub-area."""
        return self._in_cells(xy, self.shifted_cells)

    def in_held_out_area(self, xy):
        """Whether each point lies in a held-out cell."""
        return self._in_cells(xy, self.held_out_cells)

    def _contexts_in(self, cells, n, generator):
        return self.maze.sample_free_xy(n, generator, cells, spread=CONTEXT_SPREAD)

    def sample_train_contexts(self, n, generator=None):
        return self._contexts_in(self.train_cells, n, generator)

    @property
    def num_contexts(self) -> int:
        """How many training contexts the goal examples are drawn for: as many as training cells
        (drawn with replacement, so some cells get none)."""
        return len(self.train_cells)

    @property
    def test_sets(self):
        return {
            "same": self.sample_train_contexts,
            "shifted": lambda n, generator=None: self._contexts_in(self.shifted_cells, n, generator),
        }

    def goal_examples(self, states, *, num_contexts=None, per_context=20_000, noise=0.05, generator=None):
        """For ``num_contexts`` random training contexts (default :attr:`num_contexts`), dataset
        states with N(0, noise) on all dims inside their goal balls, up to ``per_context`` each;
        the authors perturb first, then keep the states inside."""
        contexts = self.sample_train_contexts(num_contexts or self.num_contexts, generator)
        perturbed = self._perturb(states, slice(None), noise, generator)
        xy = perturbed[:, :2]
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
        index = torch.cat(picked)
        _require(index, "any training context's goal ball")
        return ContextGoalDataset(torch.cat(picked_contexts), perturbed[index])


class RandomCellsHeldOutTask(RandomCellsTask):
    """``random_cells`` with an area held out of training: the quarter of the free cells farthest
    from the start (by path length), and the cells touching it on the grid, so that no
    training goal ball reaches it. Test sets: ``"same"`` (the training distribution) and
    ``"held_out"`` (contexts in the held-out cells).

    Examples:
        >>> task = RandomCellsHeldOutTask(MazeGeometry.named("Medium", "point"))
        >>> g = torch.Generator().manual_seed(0)
        >>> train = task.sample_train_contexts(500, g)
        >>> held_out = task.test_sets["held_out"](500, g)
        >>> inside = task.in_held_out_area
        >>> bool(inside(train).any()), bool(inside(held_out).all())
        (False, True)
    """

    name = "random_cells_held_out"
    holds_out_far_quarter = True

    @property
    def test_sets(self):
        return {
            "same": self.sample_train_contexts,
            "held_out": lambda n, generator=None: self._contexts_in(self.held_out_cells, n, generator),
        }


class UncoveredGoalError(ValueError):
    """No dataset state lies in a goal set: the data cannot give that task's goal examples."""


def _require(index: torch.Tensor, where: str) -> None:
    if len(index) == 0:
        raise UncoveredGoalError(f"No dataset state lies in {where}: the data do not cover it.")
