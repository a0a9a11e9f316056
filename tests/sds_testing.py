"""Dynamics data, goal examples and the check of every documented property of an SDS batch,
shared by the transform's and the buffer's tests."""

from __future__ import annotations

import functools

import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, LazyTensorStorage, OneHot, TensorDictReplayBuffer, Unbounded
from torchrl.envs import GymEnv, ParallelEnv, SerialEnv

from torchrl_sds import REWARD_SCHEMES, AugmentedActionSpace, ContextGoalDataset, SDSTransform

NUM_ACTIONS = 4
ACTION_SPECS = {
    "bounded": lambda: Bounded(-1.0, 1.0, shape=(2,)),
    "unbounded": lambda: Unbounded(shape=(2,)),
    "categorical": lambda: Categorical(NUM_ACTIONS),
    "one_hot": lambda: OneHot(NUM_ACTIONS),
}
NUM_GOALS = 5
GOAL_CONTEXTS = torch.tensor([0, 1, 1, 2, 2])


def actions_for(row_id: torch.Tensor, kind: str) -> torch.Tensor:
    """A real action that is a function of the row, so relabelled rows can be checked."""
    if kind in ("bounded", "unbounded"):
        return torch.stack([row_id.sin(), row_id.cos()], -1) * 0.9
    index = row_id.long() % NUM_ACTIONS
    return index if kind == "categorical" else torch.nn.functional.one_hot(index, NUM_ACTIONS).bool()


def make_dynamics(n: int, kind: str) -> TensorDict:
    """Rows whose first observation entry is the row id; stale rewards and done flags."""
    row_id = torch.arange(n, dtype=torch.float32)
    observation = torch.randn(n, 3)
    observation[:, 0] = row_id
    next_observation = torch.randn(n, 3)
    next_observation[:, 0] = row_id + 0.5
    return TensorDict(
        observation=observation,
        action=actions_for(row_id, kind),
        done=torch.ones(n, 1, dtype=torch.bool),
        next=TensorDict(
            observation=next_observation,
            reward=torch.full((n, 1), 5.0),
            done=torch.ones(n, 1, dtype=torch.bool),
            terminated=torch.ones(n, 1, dtype=torch.bool),
            truncated=torch.ones(n, 1, dtype=torch.bool),
            batch_size=[n],
        ),
        batch_size=[n],
    )


def make_goal_data(contexts=GOAL_CONTEXTS, dtype=torch.float32) -> ContextGoalDataset:
    """Goal rows whose first observation entry is ``-1 - goal index``."""
    goals = torch.randn(len(contexts), 3, dtype=dtype)
    goals[:, 0] = -1.0 - torch.arange(len(contexts), dtype=dtype)
    return ContextGoalDataset(contexts, goals)


def make_transform(kind="bounded", **kwargs) -> SDSTransform:
    return SDSTransform(make_goal_data(), action_spec=ACTION_SPECS[kind](), **kwargs)


def make_buffer(transform, kind="bounded", n=64, storage=LazyTensorStorage, rb=TensorDictReplayBuffer, ndim=1):
    data = make_dynamics(n, kind)
    if ndim == 2:
        data = data.reshape(8, n // 8)
    buffer = rb(storage=storage(n, ndim=ndim), transform=transform)
    buffer.extend(data)
    return buffer, data


def assert_sds_semantics(batch, transform, kind, expected_shape):
    """Checks every documented property of an SDS batch against the dynamics data."""
    assert batch.batch_size == torch.Size(expected_shape)
    flat = batch.reshape(-1)
    num = flat.numel()
    fict = flat["is_fictitious"]
    critic_rows = num // 2 if transform.separate_actor_batch else num
    num_fict = round(transform.fictitious_ratio * critic_rows)
    assert fict.dtype == torch.bool and int(fict.sum()) == num_fict
    assert fict[:num_fict].all()
    if transform.separate_actor_batch:  # the actor's batch: the last half, all relabelled
        assert (flat["is_actor_batch"] == (torch.arange(num) >= critic_rows)).all()
    else:
        assert "is_actor_batch" not in flat.keys()
    space = AugmentedActionSpace(ACTION_SPECS[kind]())
    rewards = REWARD_SCHEMES[transform.reward_scheme]
    goal_data = transform.goal_data

    # fictitious rows: a goal example, its context, a+, terminal reward
    goal_index = (-1 - flat["observation"][fict, 0]).long()
    assert ((goal_index >= 0) & (goal_index < NUM_GOALS)).all()
    torch.testing.assert_close(flat["observation"][fict], goal_data.goals["observation"][goal_index])
    torch.testing.assert_close(flat["next", "observation"][fict], flat["observation"][fict])
    assert (flat["context"][fict] == goal_data.contexts[goal_index]).all()
    assert (flat["action"][fict] == space.fictitious((num_fict,))).all()
    assert (flat["next", "reward"][fict] == rewards.goal_reward).all()
    assert flat["next", "done"][fict].all() and flat["next", "terminated"][fict].all()
    assert not flat["next", "truncated"][fict].any()

    # relabelled rows: the sampled transition untouched, a training context, step reward
    rel = ~fict
    row_id = flat["observation"][rel, 0]
    assert (row_id >= 0).all()
    torch.testing.assert_close(flat["next", "observation"][rel, 0], row_id + 0.5)
    expected_action = space.embed(actions_for(row_id.float(), kind))  # ids were float32 in make_dynamics
    assert (flat["action"][rel] == expected_action).all()
    assert torch.isin(flat["context"][rel], goal_data.contexts).all()
    assert (flat["next", "reward"][rel] == rewards.step_reward).all()
    for flag in ("done", "terminated", "truncated"):
        assert not flat["next", flag][rel].any()
    assert not flat["done"].any()  # stale root flag discarded
    assert (flat["next", "context"] == flat["context"]).all()
    assert flat["next", "reward"].shape == torch.Size([num, 1])
    assert flat["next", "reward"].dtype == torch.float32


def corrupt(kind, entry):
    """Dynamics data with rows 3 and 5 of ``entry`` broken the way users' data break."""
    data = make_dynamics(16, kind)
    if entry == "action":
        action = data["action"]
        if kind in ("bounded", "unbounded"):
            action[3] = float("inf") if kind == "unbounded" else 5.0  # five times outside the bounds
            action[5, 0] = float("nan")
        elif kind == "categorical":
            action[3] = action[5] = NUM_ACTIONS  # would pass for a+
        else:
            action[3] = True  # every entry hot
            action[5] = False  # none
    else:
        data[entry][3, 1] = float("nan")
        data[entry][5, 0] = float("inf")
    return data


def pendulum() -> GymEnv:
    return GymEnv("Pendulum-v1")


def batched_env(kind: str, make_env=pendulum, num_workers: int = 2):
    """``SerialEnv`` or ``ParallelEnv`` of ``make_env``; a parallel one forks its workers, which
    starts them in a fraction of the time spawning takes."""
    if kind == "serial":
        return SerialEnv(num_workers, make_env)
    return ParallelEnv(num_workers, make_env, mp_start_method="fork")


def transformed(make_env, make_transform) -> functools.partial:
    """A picklable factory of ``TransformedEnv(make_env(), make_transform())``."""
    return functools.partial(_transformed, make_env, make_transform)


def _transformed(make_env, make_transform):
    from torchrl.envs import TransformedEnv

    return TransformedEnv(make_env(), make_transform())


NUM_AGENTS = 3


def make_multi_agent_dynamics(n: int) -> TensorDict:
    """TorchRL's multi-agent layout: per-agent entries under ``"agents"``, of batch ``[n, A]``,
    with stale per-agent rewards and flags of shape ``[n, A, 1]``."""
    stale = {flag: torch.ones(n, NUM_AGENTS, 1, dtype=torch.bool) for flag in ("done", "terminated", "truncated")}
    return TensorDict(
        agents=TensorDict(
            observation=torch.randn(n, NUM_AGENTS, 3),
            action=torch.rand(n, NUM_AGENTS, 2) * 2 - 1,
            batch_size=[n, NUM_AGENTS],
        ),
        next=TensorDict(
            agents=TensorDict(
                observation=torch.randn(n, NUM_AGENTS, 3),
                reward=torch.full((n, NUM_AGENTS, 1), 5.0),
                **stale,
                batch_size=[n, NUM_AGENTS],
            ),
            batch_size=[n],
        ),
        batch_size=[n],
    )


def make_multi_agent_transform(**keys) -> SDSTransform:
    goals = TensorDict(
        agents=TensorDict(observation=torch.randn(NUM_GOALS, NUM_AGENTS, 3), batch_size=[NUM_GOALS, NUM_AGENTS]),
        batch_size=[NUM_GOALS],
    )
    return SDSTransform(
        ContextGoalDataset(GOAL_CONTEXTS, goals), action_spec=Bounded(-1.0, 1.0, shape=(NUM_AGENTS, 2))
    ).set_keys(
        observations=[("agents", "observation")],
        action=("agents", "action"),
        reward=("agents", "reward"),
        done=("agents", "done"),
        terminated=("agents", "terminated"),
        truncated=("agents", "truncated"),
        **keys,
    )


def assert_multi_agent_semantics(batch, transform, num: int) -> None:
    """Per-agent entries keep their ``[B, A]`` batch; rewards and flags are ``[B, A, 1]``, the
    same for every agent of a row."""
    per_agent = torch.Size([num, NUM_AGENTS])
    assert batch["agents"].batch_size == per_agent and batch["next", "agents"].batch_size == per_agent
    fict = batch["is_fictitious"]
    assert int(fict.sum()) == transform.num_fictitious(num)
    goals = transform.goal_data.goals["agents", "observation"]
    assert (batch["agents", "observation"][fict].unsqueeze(1) == goals.unsqueeze(0)).all(-1).all(-1).any(-1).all()
    space = transform.action_space
    assert batch["agents", "action"].shape == (num, NUM_AGENTS, 3)
    assert (batch["agents", "action"][fict] == space.fictitious((int(fict.sum()),))).all()
    assert (space.split(batch["agents", "action"][~fict])[1] == 0).all()
    rewards = transform.rewards
    expected_reward = torch.where(fict, rewards.goal_reward, rewards.step_reward).reshape(num, 1, 1)
    reward = batch["next", "agents", "reward"]
    assert reward.shape == (num, NUM_AGENTS, 1) and (reward == expected_reward).all()
    for flag in ("done", "terminated"):
        value = batch["next", "agents", flag]
        assert value.shape == (num, NUM_AGENTS, 1) and (value == fict.reshape(num, 1, 1)).all()
    assert batch["next", "agents", "truncated"].shape == (num, NUM_AGENTS, 1)
    assert not batch["next", "agents", "truncated"].any()
    assert batch["context"].shape == (num,)
