"""A discrete-action CGO task: four rooms in a gridworld, for DiscreteIQLLoss and DiscreteCQLLoss.

:class:`GridWorldEnv` is a TorchRL env of a deterministic gridworld (actions up, down,
left, right as a one-hot; walls block). :class:`GridFourRoomsTask` is the maze
``four_rooms`` task on it: the context is a room id, the goal set that room's cells, and
evaluation episodes start in room 0 with a context among the other three. The play data are
random walks (:func:`random_walks`); the goal examples are play states in each room.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase

from torchrl_sds.goals import ContextGoalDataset

__all__ = ["FOUR_ROOMS_GRID", "GridFourRoomsTask", "GridWorldEnv", "random_walks"]

#: 11 x 11 four rooms with one doorway in each inner wall; "#" is a wall.
FOUR_ROOMS_GRID = (
    "###########",
    "#....#....#",
    "#....#....#",
    "#.........#",
    "#....#....#",
    "##.#####.##",
    "#....#....#",
    "#....#....#",
    "#.........#",
    "#....#....#",
    "###########",
)
# up, down, left, right
_MOVES = torch.tensor([[-1, 0], [1, 0], [0, -1], [0, 1]])


class GridWorldEnv(EnvBase):
    """A deterministic gridworld as a TorchRL env.

    The observation is the agent's ``(row, col)`` scaled into ``[-1, 1]`` followed by a
    one-hot of its cell (so that networks can represent values that change sharply across
    a wall, which they fit poorly from coordinates alone); the action a
    one-hot over up, down, left, right (integer dtype, as ``GymEnv`` makes them); a move into
    a wall leaves the agent in place. Rewards are zero and episodes never end by themselves:
    tasks add their goal test and time limit as transforms. Episodes start at ``start_cell``,
    or at a uniformly drawn free cell when it is ``None``.

    Examples:
        >>> import torch
        >>> env = GridWorldEnv(FOUR_ROOMS_GRID, start_cell=(1, 1), batch_size=[2])
        >>> env.cell(env.reset()["observation"])
        tensor([[1, 1],
                [1, 1]])
        >>> down, left = torch.tensor([0, 1, 0, 0]), torch.tensor([0, 0, 1, 0])
        >>> step = env.step(env.reset().set("action", torch.stack([down, left])))
        >>> env.cell(step["next", "observation"])  # the second one walked into the wall
        tensor([[2, 1],
                [1, 1]])
    """

    def __init__(self, layout=FOUR_ROOMS_GRID, *, start_cell=None, batch_size=(), device=None, seed=0):
        super().__init__(batch_size=torch.Size(batch_size), device=device)
        self.free = torch.tensor([[c != "#" for c in row] for row in layout])
        self.free_cells = self.free.nonzero()
        self.grid_shape = torch.tensor(self.free.shape)
        self.start_cell = None if start_cell is None else torch.as_tensor(start_cell)
        self.observation_spec = Composite(
            observation=Bounded(-1.0, 1.0, shape=(*self.batch_size, 2 + self.free.numel())), shape=self.batch_size
        )
        self.action_spec = OneHot(4, shape=(*self.batch_size, 4), dtype=torch.long)
        self.reward_spec = Unbounded(shape=(*self.batch_size, 1))
        flag = Categorical(2, shape=(*self.batch_size, 1), dtype=torch.bool)
        self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=self.batch_size)
        self._position = torch.zeros(*self.batch_size, 2, dtype=torch.long)
        self._set_seed(seed)

    def cell(self, observation: torch.Tensor) -> torch.Tensor:
        """``(row, col)`` of observations."""
        return ((observation[..., :2] + 1) / 2 * (self.grid_shape - 1)).round().long()

    def observe(self, cell: torch.Tensor) -> torch.Tensor:
        """``(row, col)`` scaled into ``[-1, 1]``, then a one-hot of the cell."""
        index = cell[..., 0] * self.grid_shape[1] + cell[..., 1]
        one_hot = torch.nn.functional.one_hot(index, self.free.numel()).float()
        return torch.cat([cell.float() / (self.grid_shape - 1) * 2 - 1, one_hot], -1)

    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        mask = torch.ones(self.batch_size, dtype=torch.bool) if mask is None else mask.reshape(self.batch_size).cpu()
        num = int(mask.sum())
        if self.start_cell is not None:
            cells = self.start_cell.expand(num, 2)
        else:
            cells = self.free_cells[torch.randint(len(self.free_cells), (num,), generator=self._generator)]
        self._position = self._position.clone()
        self._position[mask] = cells
        return TensorDict(
            observation=self.observe(self._position).to(self.device),
            **self._never_done(),
            batch_size=self.batch_size,
            device=self.device,
        )

    def _never_done(self) -> dict:
        done = torch.zeros(*self.batch_size, 1, dtype=torch.bool, device=self.device)
        return {"done": done, "terminated": done.clone(), "truncated": done.clone()}

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        move = _MOVES[tensordict.get("action").argmax(-1).cpu()]
        proposed = (self._position + move).clamp(min=0)
        proposed = torch.minimum(proposed, self.grid_shape - 1)
        blocked = ~self.free[proposed[..., 0], proposed[..., 1]]
        self._position = torch.where(blocked.unsqueeze(-1), self._position, proposed)
        return TensorDict(
            observation=self.observe(self._position).to(self.device),
            reward=torch.zeros(*self.batch_size, 1, device=self.device),
            **self._never_done(),
            batch_size=self.batch_size,
            device=self.device,
        )

    def _set_seed(self, seed: int | None) -> None:
        self._generator = torch.Generator().manual_seed(0 if seed is None else seed)


class GridFourRoomsTask:
    """``four_rooms`` on :data:`FOUR_ROOMS_GRID`: contexts are room ids 0-3 (rows then columns).

    Its :meth:`success` and :meth:`time_limit` are what
    :class:`~torchrl_sds.tasks.evaluation.GoalSetTermination` reads; doorway cells belong to
    no room.
    """

    name = "grid_four_rooms"
    robot = "grid"
    start_cell = torch.tensor([1, 1])

    def __init__(self, time_limit: int = 40):
        self.env = GridWorldEnv()
        self.limit = time_limit

    @property
    def context_spec(self) -> Categorical:
        return Categorical(4, shape=(), dtype=torch.int64)

    def room(self, observation: torch.Tensor) -> torch.Tensor:
        """Room id of observations, -1 in doorways."""
        row, col = self.env.cell(observation).unbind(-1)
        room = 2 * (row > 5).long() + (col > 5).long()
        return torch.where((row == 5) | (col == 5), -1, room)

    def success(self, observation: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        return self.room(observation) == context

    def time_limit(self, context: torch.Tensor) -> torch.Tensor:
        return torch.full(context.shape, self.limit)

    def max_time_limit(self) -> int:
        return self.limit

    def sample_train_contexts(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        return torch.randint(4, (n,), generator=generator)

    @property
    def test_sets(self) -> dict:
        return {"other_rooms": lambda n, generator=None: torch.randint(1, 4, (n,), generator=generator)}

    def base_env(self, num_envs: int) -> GridWorldEnv:
        """``num_envs`` grids starting at the start cell: ``evaluate(..., base_env=task.base_env)``."""
        return GridWorldEnv(start_cell=self.start_cell, batch_size=[num_envs])

    def goal_examples(
        self, states: torch.Tensor, *, max_per_room: int = 2000, generator: torch.Generator | None = None
    ) -> ContextGoalDataset:
        """Play states in each room, at most ``max_per_room`` per room."""
        rooms = self.room(states)
        contexts, goals = [], []
        for room in range(4):
            index = (rooms == room).nonzero().squeeze(-1)
            index = index[torch.randperm(len(index), generator=generator)[:max_per_room]]
            contexts.append(torch.full((len(index),), room))
            goals.append(states[index])
        return ContextGoalDataset(torch.cat(contexts), torch.cat(goals))


def random_walks(num_transitions: int, *, episode_length: int = 50, seed: int = 0) -> TensorDict:
    """Play data: uniformly random moves from uniformly drawn free cells, as flat ``(s, a, s')``.

    Examples:
        >>> play = random_walks(120, episode_length=50)
        >>> play.batch_size, play["episode"][[0, 49, 50]].tolist()
        (torch.Size([120]), [0, 0, 1])
    """
    num_envs = -(-num_transitions // episode_length)
    env = GridWorldEnv(batch_size=[num_envs], seed=seed)
    generator = torch.Generator().manual_seed(seed)

    def random_moves(tensordict):
        moves = torch.randint(4, (num_envs,), generator=generator)
        return tensordict.set("action", torch.nn.functional.one_hot(moves, 4))

    rollout = env.rollout(episode_length, random_moves, break_when_any_done=False)  # [num_envs, episode_length]
    play = rollout.select("observation", "action", ("next", "observation")).reshape(-1)[:num_transitions]
    play.set("episode", torch.arange(num_envs).repeat_interleave(episode_length)[:num_transitions])
    return play
