"""SDSTransform: TorchRL's transform-test template (``TransformBase`` of its test suite), then the
documented semantics, shapes taken from the data, and the errors."""

from __future__ import annotations

import pytest
import torch
from sds_testing import (
    ACTION_SPECS,
    GOAL_CONTEXTS,
    NUM_ACTIONS,
    NUM_AGENTS,
    NUM_GOALS,
    assert_multi_agent_semantics,
    assert_sds_semantics,
    batched_env,
    corrupt,
    make_buffer,
    make_dynamics,
    make_goal_data,
    make_multi_agent_dynamics,
    make_multi_agent_transform,
    make_transform,
    pendulum,
    transformed,
)
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import (
    Bounded,
    LazyMemmapStorage,
    LazyTensorStorage,
    MultiCategorical,
    OneHot,
    ReplayBuffer,
    TensorDictReplayBuffer,
)
from torchrl.envs import Compose, GymEnv, TransformedEnv
from torchrl.envs.transforms import RenameTransform
from torchrl.modules import MLP

from torchrl_sds import REWARD_SCHEMES, ContextGoalDataset, RewardScheme, SDSTransform
from torchrl_sds.transform import ReplayBufferTransform

ENV_ERROR = "SDSTransform is a replay-buffer transform.*ContextTransform and AugmentedActionTransform"


class TestSDSTransform:
    """TorchRL's template. SDSTransform labels stored data: its contract in an env, alone, in a
    batched env, or appended later inside a Compose, is a clear error before anything runs."""

    def test_single_trans_env_check(self):
        with pytest.raises(RuntimeError, match=ENV_ERROR):
            TransformedEnv(pendulum(), make_transform())

    def test_serial_trans_env_check(self):
        with pytest.raises(RuntimeError, match=ENV_ERROR):
            batched_env("serial", transformed(pendulum, make_transform)).reset()

    def test_parallel_trans_env_check(self):
        # the first worker env is built in this process, to read the specs: it raises there
        with pytest.raises(RuntimeError, match=ENV_ERROR):
            batched_env("parallel", transformed(pendulum, make_transform)).reset()

    def test_trans_serial_env_check(self):
        with pytest.raises(RuntimeError, match=ENV_ERROR):
            TransformedEnv(batched_env("serial"), make_transform())

    def test_trans_parallel_env_check(self):
        env = batched_env("parallel")
        try:
            with pytest.raises(RuntimeError, match=ENV_ERROR):
                TransformedEnv(env, Compose(make_transform()))
        finally:
            env.close(raise_if_closed=False)

    @pytest.mark.parametrize("kind", list(ACTION_SPECS))
    @pytest.mark.parametrize("batch_shape", [(8,), (7,), (3, 5), ()])
    @pytest.mark.parametrize("ratio", [0.0, 0.3, 0.5, 1.0])
    @pytest.mark.parametrize("reward_scheme", list(REWARD_SCHEMES))
    def test_transform_no_env(self, kind, batch_shape, ratio, reward_scheme):
        transform = make_transform(kind, fictitious_ratio=ratio, reward_scheme=reward_scheme)
        data = make_dynamics(64, kind)[torch.randint(64, batch_shape)]
        batch = transform(data)
        assert_sds_semantics(batch, transform, kind, batch_shape)

    def test_transform_compose(self):
        transform = Compose(make_transform(), RenameTransform(["context"], ["task"], create_copy=True))
        batch = transform(make_dynamics(16, "bounded"))
        assert_sds_semantics(batch, transform[0], "bounded", (16,))
        assert (batch["task"] == batch["context"]).all()

    def test_transform_env(self):
        # appended to an env's Compose after the env was built: it raises, never runs silently
        env = TransformedEnv(pendulum(), Compose())
        with pytest.raises(RuntimeError, match=ENV_ERROR):
            env.transform.append(Compose(make_transform()))
            env.rollout(2)

    @pytest.mark.parametrize("kind", ["bounded", "categorical"])
    def test_transform_model(self, kind):
        """Before a critic that reads the labelled batch: it sees the augmented action and the context."""
        transform = make_transform(kind)
        net = MLP(out_features=1, num_cells=[8])  # lazy: its input size is read from the batch

        def q_value(observation, action, context):
            return net(torch.cat([observation, action.float().reshape(len(action), -1), context.float()[:, None]], -1))

        critic = TensorDictModule(
            q_value, in_keys=["observation", "action", "context"], out_keys=["state_action_value"]
        )
        model = TensorDictSequential(transform, critic)
        batch = model(make_dynamics(10, kind))
        assert batch["state_action_value"].shape == (10, 1)
        assert batch["action"].shape[1:] == transform.augmented_action_spec.shape
        assert_sds_semantics(batch.exclude("state_action_value"), transform, kind, (10,))

    @pytest.mark.parametrize("rb", [ReplayBuffer, TensorDictReplayBuffer])
    @pytest.mark.parametrize("storage", [LazyTensorStorage, LazyMemmapStorage])
    @pytest.mark.parametrize("kind", list(ACTION_SPECS))
    @pytest.mark.parametrize("ndim", [1, 2])
    def test_transform_rb(self, rb, storage, kind, ndim):
        transform = make_transform(kind)
        buffer, data = make_buffer(transform, kind, storage=storage, rb=rb, ndim=ndim)
        before = buffer.storage[:].clone()
        batch = buffer.sample(32)
        assert_sds_semantics(batch, transform, kind, (32,))
        sliced = buffer[0:4]  # a slice of the storage is a view: it must not be written into
        assert_sds_semantics(sliced, transform, kind, sliced.batch_size)
        after = buffer.storage[:]
        assert (after == before).all(), "sampling modified the stored dynamics data"
        assert "context" not in after.keys()

    def test_transform_inverse(self):
        """The inverse, run as data enter a buffer, stores them unchanged after checking them."""
        transform = make_transform()
        buffer, data = make_buffer(transform)
        stored = buffer.storage[:].exclude("index")  # TensorDictReplayBuffer's own entry
        assert set(stored.keys(True, True)) == set(data.keys(True, True))
        assert (stored == data).all()
        assert (transform.inv(data) == data).all()
        with pytest.raises(ValueError, match="non-finite"):
            transform.inv(corrupt("bounded", "observation"))


def test_reward_schemes_name_their_values():
    assert REWARD_SCHEMES == {
        "zero_one": RewardScheme(goal_reward=1.0, step_reward=0.0),
        "minus_one_zero": RewardScheme(goal_reward=0.0, step_reward=-1.0),
    }
    for name, rewards in REWARD_SCHEMES.items():
        transform = make_transform(reward_scheme=name)
        assert transform.rewards is rewards
        batch = transform(make_dynamics(4, "bounded"))
        assert batch["next", "reward"].squeeze(-1).tolist() == [rewards.goal_reward] * 2 + [rewards.step_reward] * 2


@pytest.mark.parametrize(
    "stored, row_shape, dtype",
    [
        ({}, (1,), torch.float32),  # nothing stored: TorchRL's [B, 1]
        ({"reward": torch.zeros(8, 1)}, (1,), torch.float32),
        ({"reward": torch.zeros(8, dtype=torch.float64), "done": torch.zeros(8, dtype=torch.bool)}, (), torch.float64),
        ({"done": torch.zeros(8, 2, 1, dtype=torch.bool)}, (2, 1), torch.float32),  # the reward takes done's
    ],
    ids=["none", "b_1", "b", "from_done"],
)
def test_reward_and_flag_shapes_follow_the_data(stored, row_shape, dtype):
    data = make_dynamics(8, "bounded").exclude(
        *[("next", key) for key in ("reward", "done", "terminated", "truncated")]
    )
    data["next"].update(stored)
    transform = make_transform()
    batch = transform(data)
    fict = batch["is_fictitious"].reshape(8, *[1] * len(row_shape))
    reward = batch["next", "reward"]
    assert reward.shape == (8, *row_shape) and reward.dtype == dtype
    assert (reward == torch.where(fict, 1.0, 0.0).to(dtype)).all()
    for flag in ("done", "terminated", "truncated"):
        value = batch["next", flag]
        assert value.shape == (8, *row_shape) and value.dtype == torch.bool
        assert (value == (fict & (flag != "truncated"))).all()


@pytest.mark.parametrize("batch_shape", [(10,), (2, 5)])
def test_multi_agent_layout(batch_shape):
    transform = make_multi_agent_transform()
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(32), transform=transform)
    buffer.extend(make_multi_agent_dynamics(32))
    assert_multi_agent_semantics(buffer.sample(10), transform, 10)
    batch = transform(make_multi_agent_dynamics(10).reshape(batch_shape))
    assert batch.batch_size == batch_shape and batch["agents"].batch_size == (*batch_shape, NUM_AGENTS)
    assert_multi_agent_semantics(batch.reshape(-1), transform, 10)


def test_a_context_inside_a_per_agent_entry_is_refused():
    transform = make_multi_agent_transform(context=("agents", "context"))
    with pytest.raises(ValueError, match="\\('agents', 'context'\\) of shape \\(4,\\).*batch shape \\(4, 3\\)"):
        transform(make_multi_agent_dynamics(4))


def test_is_a_replay_buffer_transform():
    transform = make_transform()
    assert isinstance(transform, ReplayBufferTransform)
    assert transform.goal_data_on(torch.device("cpu")) is transform.goal_data_on(torch.device("cpu"))


def test_same_seed_same_batches_another_seed_others():
    batches = []
    for seed in (0, 0, 1):
        torch.manual_seed(seed)
        buffer, _ = make_buffer(make_transform("categorical"), "categorical")
        batches.append(buffer.sample(64))
    assert (batches[0] == batches[1]).all()
    assert not (batches[0] == batches[2]).all()


def test_uniform_draws_over_goal_rows():
    transform = make_transform(fictitious_ratio=0.5)
    batch = transform(make_dynamics(64, "bounded")[torch.randint(64, (40_000,))])
    fict = batch["is_fictitious"]
    goal_index = (-1 - batch["observation"][fict, 0]).long()
    goal_freq = torch.bincount(goal_index, minlength=NUM_GOALS).float() / fict.sum()
    torch.testing.assert_close(goal_freq, torch.full((NUM_GOALS,), 1 / NUM_GOALS), atol=0.01, rtol=0)
    # relabelled contexts are drawn over goal rows, so context 0 (1 row of 5) has p = 0.2
    context_freq = torch.bincount(batch["context"][~fict], minlength=3).float() / (~fict).sum()
    torch.testing.assert_close(context_freq, torch.tensor([0.2, 0.4, 0.4]), atol=0.01, rtol=0)


def test_context_sampler_for_continuous_contexts():
    goal_data = ContextGoalDataset(torch.rand(NUM_GOALS, 2), make_goal_data().goals)
    sampler_calls = []

    def sampler(n):
        sampler_calls.append(n)
        return torch.full((n, 2), 7.0)

    transform = SDSTransform(goal_data, action_spec=ACTION_SPECS["bounded"](), context_sampler=sampler)
    batch = transform(make_dynamics(10, "bounded"))
    assert sampler_calls == [5]
    assert (batch["context"][~batch["is_fictitious"]] == 7.0).all()
    fict_index = (-1 - batch["observation"][batch["is_fictitious"], 0]).long()
    torch.testing.assert_close(batch["context"][batch["is_fictitious"]], goal_data.contexts[fict_index])


def test_nested_observation_keys():
    n = 16
    data = TensorDict(
        agent=TensorDict(obs=torch.randn(n, 3), batch_size=[n]),
        pixels=torch.randint(0, 255, (n, 4, 4), dtype=torch.uint8),
        act=torch.rand(n, 2),
        next=TensorDict(
            agent=TensorDict(obs=torch.randn(n, 3), batch_size=[n]),
            pixels=torch.randint(0, 255, (n, 4, 4), dtype=torch.uint8),
            batch_size=[n],
        ),
        batch_size=[n],
    )
    goals = TensorDict(
        agent=TensorDict(obs=torch.randn(3, 3), batch_size=[3]),
        pixels=torch.randint(0, 255, (3, 4, 4), dtype=torch.uint8),
        batch_size=[3],
    )
    transform = SDSTransform(ContextGoalDataset(torch.arange(3), goals), action_spec=Bounded(0.0, 1.0, shape=(2,)))
    transform.set_keys(
        observations=[("agent", "obs"), "pixels"],
        action="act",
        context=("agent", "task"),
        fictitious=("sds", "fictitious"),
    )
    batch = transform(data)
    fict = batch["sds", "fictitious"]
    index = batch["agent", "task"][fict]
    assert (batch["agent", "obs"][fict] == goals["agent", "obs"][index]).all()
    assert (batch["pixels"][fict] == goals["pixels"][index]).all()
    assert (batch["next", "agent", "obs"][fict] == goals["agent", "obs"][index]).all()
    assert (batch["agent", "obs"][~fict] == data["agent", "obs"][fict.sum() :]).all()
    assert batch["act"].shape == torch.Size([n, 3])
    assert (batch["next", "agent", "task"] == batch["agent", "task"]).all()


def test_goal_data_follows_batch_device(device):
    transform = make_transform()
    batch = transform(make_dynamics(16, "bounded").to(device))
    assert batch["observation"].device == device and batch["context"].device == device
    assert_sds_semantics(batch.cpu(), transform, "bounded", (16,))


@pytest.mark.parametrize("kind", list(ACTION_SPECS))
@pytest.mark.parametrize("ratio", [0.0, 0.3, 0.5, 1.0])
@pytest.mark.parametrize("batch_size", [2, 10, 64])
def test_separate_actor_batch_is_an_exact_split(kind, ratio, batch_size):
    transform = make_transform(kind, fictitious_ratio=ratio, separate_actor_batch=True)
    buffer, _ = make_buffer(transform, kind)
    assert_sds_semantics(buffer.sample(batch_size), transform, kind, (batch_size,))
    with pytest.raises(ValueError, match="must be even, got 7"):
        buffer.sample(7)


@pytest.mark.parametrize("augmented_env", [False, True], ids=["real_env", "augmented_env"])
def test_built_from_the_env_the_policy_runs_in(augmented_env):
    from torchrl_sds import AugmentedActionTransform

    env = GymEnv("Pendulum-v1")
    if augmented_env:
        env = TransformedEnv(env, AugmentedActionTransform())
    from_env = SDSTransform(make_goal_data(), env=env)
    from_spec = SDSTransform(make_goal_data(), action_spec=Bounded(-2.0, 2.0, shape=(1,)))
    assert from_env.augmented_action_spec == from_spec.augmented_action_spec
    with pytest.raises(TypeError, match="exactly one of action_spec"):
        SDSTransform(make_goal_data(), env=env, action_spec=Bounded(-2.0, 2.0, shape=(1,)))
    with pytest.raises(TypeError, match="exactly one of action_spec"):
        SDSTransform(make_goal_data())


def test_augmented_action_spec_is_exposed():
    transform = make_transform("one_hot")
    assert isinstance(transform.augmented_action_spec, OneHot)
    assert transform.augmented_action_spec.space.n == NUM_ACTIONS + 1


class TestBadInput:
    def test_ratio_outside_unit_interval(self):
        for ratio in (-0.1, 1.5, float("nan")):
            with pytest.raises(ValueError, match="fictitious_ratio must be in \\[0, 1\\]"):
                make_transform(fictitious_ratio=ratio)

    def test_unknown_reward_scheme(self):
        with pytest.raises(ValueError, match="reward_scheme must be one of"):
            make_transform(reward_scheme="one_zero")

    def test_unsupported_action_spec(self):
        with pytest.raises(TypeError, match="Unsupported action spec MultiCategorical"):
            SDSTransform(make_goal_data(), action_spec=MultiCategorical([2, 2]))

    def test_goal_data_lacks_observation_key(self):
        transform = make_transform()
        with pytest.raises(KeyError, match="lacks the observation key.*'pixels'"):
            transform.set_keys(observations=["observation", "pixels"])
        assert transform.tensor_keys.observations == ("observation",) and "pixels" not in transform.in_keys

    def test_goal_data_type(self):
        with pytest.raises(TypeError, match="ContextGoalDataset"):
            SDSTransform(torch.zeros(3), action_spec=ACTION_SPECS["bounded"]())

    def test_batch_lacks_observation_key(self):
        data = make_dynamics(8, "bounded").exclude(("next", "observation"))
        with pytest.raises(KeyError, match="no entry \\('next', 'observation'\\)"):
            make_transform()(data)

    def test_batch_lacks_action(self):
        with pytest.raises(KeyError, match="no entry 'action'"):
            make_transform()(make_dynamics(8, "bounded").exclude("action"))

    def test_goal_shape_unlike_dynamics(self):
        transform = SDSTransform(
            ContextGoalDataset(GOAL_CONTEXTS, torch.randn(NUM_GOALS, 4)),
            action_spec=ACTION_SPECS["bounded"](),
        )
        with pytest.raises(ValueError, match="shape \\(4,\\).*'observation' has shape \\(3,\\)"):
            transform(make_dynamics(8, "bounded"))

    def test_goal_dtype_unlike_dynamics(self):
        transform = SDSTransform(
            ContextGoalDataset(GOAL_CONTEXTS, torch.randn(NUM_GOALS, 3, dtype=torch.float64)),
            action_spec=ACTION_SPECS["bounded"](),
        )
        with pytest.raises(ValueError, match="dtype torch.float64.*dtype torch.float32"):
            transform(make_dynamics(8, "bounded"))

    def test_action_unlike_spec(self):
        transform = SDSTransform(make_goal_data(), action_spec=Bounded(-1.0, 1.0, shape=(5,)))
        with pytest.raises(ValueError, match="'action' has shape \\(4, 2\\).*spec's shape \\(5,\\)"):
            transform(make_dynamics(8, "bounded"))

    def test_context_sampler_wrong_output(self):
        transform = make_transform(context_sampler=lambda n: torch.zeros(n, 2))
        with pytest.raises(ValueError, match="context_sampler\\(4\\) returned shape \\(4, 2\\)"):
            transform(make_dynamics(8, "bounded"))

    @pytest.mark.parametrize(
        "keys, match",
        [
            ({"context": "observation"}, r"observations\[0\] and context are both 'observation'"),
            ({"context": "action"}, r"action and context are both 'action'"),
            ({"fictitious": "context"}, r"fictitious and context are both 'context'"),
            ({"actor_batch": "is_fictitious"}, r"actor_batch and fictitious are both 'is_fictitious'"),
            ({"done": "reward"}, r"done and reward are both 'reward'"),
            ({"context": ("observation", "room")}, r"context=\('observation', 'room'\) lies inside "),
            ({"fictitious": "next"}, r"fictitious='next' is or lies under 'next'"),
        ],
        ids=["context_observation", "context_action", "mask_context", "two_masks", "done_reward", "nested", "next"],
    )
    def test_keys_that_would_overwrite_one_another(self, keys, match):
        transform = make_transform(separate_actor_batch=True)
        before = (transform.tensor_keys, transform.in_keys, transform.out_keys)
        with pytest.raises(ValueError, match=rf"SDSTransform: {match}.*must be distinct"):
            transform.set_keys(**keys)
        assert (transform.tensor_keys, transform.in_keys, transform.out_keys) == before  # refused whole

    def test_an_unknown_key_name_is_refused_naming_the_accepted_ones(self):
        with pytest.raises(ValueError, match=r"unknown name\(s\) \['context_key'\]; it accepts \['action', "):
            make_transform().set_keys(context_key="c")

    def test_the_actor_batch_mask_may_share_an_entry_when_there_is_no_actor_batch(self):
        transform = make_transform().set_keys(actor_batch="is_fictitious")  # not written: no actor batch
        assert transform.tensor_keys.actor_batch == "is_fictitious" and "is_actor_batch" not in transform.out_keys


@pytest.mark.parametrize(
    "ratio, separate, match",
    [
        (1.0, False, "every row is fictitious: no batch holds a relabelled row.*loss_actor = 0"),
        (1.0, True, "every row of the critic's batch is fictitious: the critic never sees a dynamics transition"),
        (0.0, False, "no batch holds a goal row: no transition earns the goal reward"),
    ],
    ids=["one", "one_separate", "zero"],
)
def test_a_ratio_that_leaves_no_goal_or_relabelled_row_is_warned_when_set(ratio, separate, match):
    with pytest.warns(UserWarning, match=rf"fictitious_ratio={ratio}: {match}"):
        transform = make_transform(fictitious_ratio=ratio, separate_actor_batch=separate)
    with pytest.warns(UserWarning, match=rf"fictitious_ratio={ratio}"):
        transform.fictitious_ratio = ratio


@pytest.mark.parametrize(
    "kind, entry, message",
    [
        ("bounded", "observation", "'observation': 2 of 16 rows hold non-finite values"),
        ("bounded", ("next", "observation"), "\\('next', 'observation'\\): 2 of 16 rows hold non-finite"),
        ("bounded", "action", "'action': 2 of 16 rows hold no real action.*within the bounds \\[-1, 1\\]"),
        ("unbounded", "action", "'action': 2 of 16 rows hold no real action.*finite"),
        ("categorical", "action", "'action': 2 of 16 rows.*indices in \\[0, 4\\) \\(index 4 is a\\+\\)"),
        ("one_hot", "action", "'action': 2 of 16 rows.*one-hot vectors of 4 entries"),
    ],
)
def test_bad_data_is_refused_when_it_enters_the_buffer(kind, entry, message):
    """Nothing trains on NaN states, infinite actions, or actions outside the spec."""
    transform = make_transform(kind)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(16), transform=transform)
    with pytest.raises(ValueError, match=message + ".*the first: \\[3, 5\\]"):
        buffer.extend(corrupt(kind, entry))
    assert len(buffer) == 0
    with pytest.raises(ValueError, match=message.split(":")[0]):
        buffer.add(corrupt(kind, entry)[3])


def test_upstream_new_unsafe_builds_what_the_checked_constructor_builds():
    """Pins tensordict's private ``TensorDict._new_unsafe``, which ``batch_from_storage`` uses to skip
    per-entry validation: the same TensorDict as the public constructor's, sharing the given tensors."""
    observation, nested = torch.randn(4, 3), TensorDict(reward=torch.zeros(4, 1), batch_size=[4])
    fields = {"observation": observation, "next": nested}
    unchecked = TensorDict._new_unsafe(fields, batch_size=torch.Size([4]), device=None)
    checked = TensorDict(fields, batch_size=[4])
    assert type(unchecked) is TensorDict and unchecked.batch_size == checked.batch_size
    assert set(unchecked.keys(True, True)) == set(checked.keys(True, True)) and (unchecked == checked).all()
    assert unchecked["observation"].data_ptr() == observation.data_ptr()
    assert unchecked["next"] is nested or unchecked["next", "reward"].data_ptr() == nested["reward"].data_ptr()
