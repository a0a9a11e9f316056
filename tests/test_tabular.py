"""Exact value iteration on the transitions SDSTransform produces recovers the CGO problem.

A 5x5 gridworld with a wall, 4 real moves, and three contexts: two with overlapping goal
sets and one with a single goal example. The dynamics data hold every (state, move) pair and
no reward. Value iteration over the distinct transitions of a large SDS sample must give
``gamma ** dist(s, G_c)`` (``"zero_one"``) or its shifted counterpart (``"minus_one_zero"``),
and the greedy real-action policy must reach ``G_c`` from every state.
"""

from __future__ import annotations

from collections import defaultdict, deque

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, LazyTensorStorage, OneHot, TensorDictReplayBuffer
from torchrl.envs import Compose
from torchrl.envs.transforms import Transform

from torchrl_sds import ContextGoalDataset, SDSTransform

GAMMA = 0.9
SIZE = 5
WALLS = {(1, 1), (1, 2), (1, 3), (3, 2)}
MOVES = [(-1, 0), (1, 0), (0, -1), (0, 1)]
GOAL_SETS = {0: [(0, 4), (4, 4)], 1: [(4, 4), (4, 0)], 2: [(0, 0)]}
FREE = [(r, c) for r in range(SIZE) for c in range(SIZE) if (r, c) not in WALLS]


def step(cell, move):
    r, c = cell[0] + MOVES[move][0], cell[1] + MOVES[move][1]
    inside = 0 <= r < SIZE and 0 <= c < SIZE and (r, c) not in WALLS
    return (r, c) if inside else cell


def distances_to(goals):
    dist = {g: 0 for g in goals}
    queue = deque(goals)
    while queue:
        cell = queue.popleft()
        for move in range(len(MOVES)):
            # moves are reversible, so neighbours by forward moves are predecessors too
            nxt = step(cell, move)
            if nxt not in dist:
                dist[nxt] = dist[cell] + 1
                queue.append(nxt)
    return dist


def expected_value(dist, reward_scheme):
    if reward_scheme == "zero_one":
        return GAMMA**dist
    return -(1 - GAMMA**dist) / (1 - GAMMA)


def make_action_spec(kind):
    return Categorical(len(MOVES)) if kind == "categorical" else OneHot(len(MOVES))


def dynamics_data(kind):
    cells, moves, nexts = [], [], []
    for cell in FREE:
        for move in range(len(MOVES)):
            cells.append(cell)
            moves.append(move)
            nexts.append(step(cell, move))
    action = torch.tensor(moves)
    if kind == "one_hot":
        action = torch.nn.functional.one_hot(action, len(MOVES)).bool()
    n = len(cells)
    return TensorDict(
        observation=torch.tensor(cells, dtype=torch.float32),
        action=action,
        # the dynamics data carry no reward; a stale done flag must be discarded
        next=TensorDict(
            observation=torch.tensor(nexts, dtype=torch.float32),
            done=torch.ones(n, 1, dtype=torch.bool),
            batch_size=[n],
        ),
        batch_size=[n],
    )


def goal_data():
    contexts, goals = zip(*[(c, g) for c, cells in GOAL_SETS.items() for g in cells])
    return ContextGoalDataset(torch.tensor(contexts), torch.tensor(goals, dtype=torch.float32))


def sds_sample(kind, reward_scheme, extra_transform=None, batch_size=20_000, seed=0):
    torch.manual_seed(seed)
    transform = SDSTransform(goal_data(), action_spec=make_action_spec(kind), reward_scheme=reward_scheme)
    if extra_transform is not None:
        transform = Compose(transform, extra_transform)
    data = dynamics_data(kind)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(len(data)), transform=transform)
    rb.extend(data)
    return rb.sample(batch_size)


def empirical_mdp(batch):
    """{(state, context, action): (reward, next_state, terminal)}; raises if not deterministic."""
    action = batch["action"]
    if action.ndim == 2:  # one-hot
        action = action.long().argmax(-1)
    outcomes = defaultdict(set)
    rows = zip(
        map(tuple, batch["observation"].long().tolist()),
        batch["context"].tolist(),
        action.tolist(),
        batch["next", "reward"].squeeze(-1).tolist(),
        map(tuple, batch["next", "observation"].long().tolist()),
        batch["next", "terminated"].squeeze(-1).tolist(),
    )
    for state, context, a, reward, next_state, terminal in rows:
        outcomes[(state, context, a)].add((reward, next_state, terminal))
    stochastic = {k: v for k, v in outcomes.items() if len(v) > 1}
    assert not stochastic, f"(s, c, a) with several outcomes: {list(stochastic.items())[:3]}"
    return {k: next(iter(v)) for k, v in outcomes.items()}


def value_iteration(mdp, iterations=300):
    q = dict.fromkeys(mdp, 0.0)
    for _ in range(iterations):
        v = defaultdict(lambda: -float("inf"))
        for (state, context, _), value in q.items():
            v[(state, context)] = max(v[(state, context)], value)
        q = {
            key: reward + (0.0 if terminal else GAMMA * v[(next_state, key[1])])
            for key, (reward, next_state, terminal) in mdp.items()
        }
    v = defaultdict(lambda: -float("inf"))
    for (state, context, _), value in q.items():
        v[(state, context)] = max(v[(state, context)], value)
    return q, v


def check_recovers_cgo_values(batch, reward_scheme):
    mdp = empirical_mdp(batch)
    n_real = len(MOVES)
    for context in GOAL_SETS:  # full coverage, or the check below would be vacuous
        for cell in FREE:
            for move in range(n_real):
                assert (cell, context, move) in mdp, f"missing {(cell, context, move)}"
    q, v = value_iteration(mdp)
    for context, goals in GOAL_SETS.items():
        dist = distances_to(goals)
        for cell in FREE:
            want = expected_value(dist[cell], reward_scheme)
            assert v[(cell, context)] == pytest.approx(want, abs=1e-6), (cell, context)
        for start in FREE:  # the greedy real-action policy reaches G_c from every state
            cell = start
            for _ in range(len(FREE)):
                if cell in goals:
                    break
                move = max(range(n_real), key=lambda a: q[(cell, context, a)])
                cell = step(cell, move)
            assert cell in goals, f"greedy policy from {start} misses G_{context}"


@pytest.mark.parametrize("kind", ["categorical", "one_hot"])
@pytest.mark.parametrize("reward_scheme", ["zero_one", "minus_one_zero"])
def test_value_iteration_recovers_cgo_values(kind, reward_scheme):
    check_recovers_cgo_values(sds_sample(kind, reward_scheme), reward_scheme)


class _Mutation(Transform):
    """Corrupts SDS batches the way a buggy transform would."""

    def __init__(self, mutate):
        super().__init__()
        self.mutate = mutate

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.mutate(tensordict, tensordict["is_fictitious"])
        return tensordict


def _reward_on_every_row(td, fict):
    td["next", "reward"] = td["next", "reward"][fict][0].expand_as(td["next", "reward"]).clone()


def _fictitious_not_terminal(td, fict):
    td["next", "terminated"] = torch.zeros_like(td["next", "terminated"])
    td["next", "done"] = torch.zeros_like(td["next", "done"])


def _a_plus_collides_with_last_move(td, fict):
    action = td["action"].clone()
    if action.ndim == 1:
        action[fict] = len(MOVES) - 1
    else:
        action[fict] = torch.nn.functional.one_hot(torch.tensor(len(MOVES) - 1), len(MOVES) + 1).to(action.dtype)
    td["action"] = action


def _context_not_from_example(td, fict):
    context = td["context"].clone()
    context[fict] = torch.randint(len(GOAL_SETS), (int(fict.sum()),))
    td["context"] = context


@pytest.mark.parametrize(
    "mutation",
    [
        _reward_on_every_row,
        _fictitious_not_terminal,
        _a_plus_collides_with_last_move,
        _context_not_from_example,
    ],
)
@pytest.mark.parametrize("kind", ["categorical", "one_hot"])
def test_value_iteration_check_catches_mutations(mutation, kind):
    batch = sds_sample(kind, "zero_one", extra_transform=_Mutation(mutation))
    with pytest.raises(AssertionError):
        check_recovers_cgo_values(batch, "zero_one")
