"""SDSTransform tests, after TorchRL's TransformBase template, plus its documented semantics."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import (
    Bounded,
    Categorical,
    LazyMemmapStorage,
    LazyTensorStorage,
    MultiCategorical,
    OneHot,
    ReplayBuffer,
    TensorDictReplayBuffer,
    Unbounded,
)
from torchrl.envs import Compose, GymEnv, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.transforms import RenameTransform

from torchrl_sds import REWARD_SCHEMES, AugmentedActionSpace, ContextGoalDataset, SDSReplayBuffer, SDSTransform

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
    goal_reward, step_reward = REWARD_SCHEMES[transform.reward_scheme]
    goal_data = transform.goal_data

    # fictitious rows: a goal example, its context, a+, terminal reward
    goal_index = (-1 - flat["observation"][fict, 0]).long()
    assert ((goal_index >= 0) & (goal_index < NUM_GOALS)).all()
    torch.testing.assert_close(flat["observation"][fict], goal_data.goals["observation"][goal_index])
    torch.testing.assert_close(flat["next", "observation"][fict], flat["observation"][fict])
    assert (flat["context"][fict] == goal_data.contexts[goal_index]).all()
    assert (flat["action"][fict] == space.fictitious((num_fict,))).all()
    assert (flat["next", "reward"][fict] == goal_reward).all()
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
    assert (flat["next", "reward"][rel] == step_reward).all()
    for flag in ("done", "terminated", "truncated"):
        assert not flat["next", flag][rel].any()
    assert not flat["done"].any()  # stale root flag discarded
    assert (flat["next", "context"] == flat["context"]).all()
    assert flat["next", "reward"].shape == torch.Size([num, 1])
    assert flat["next", "reward"].dtype == torch.float32


class TestSDSTransform:
    """The TransformBase template of TorchRL's test suite."""

    @staticmethod
    def _env():
        return GymEnv("Pendulum-v1")

    ENV_ERR = "replay-buffer transform.*ContextTransform and AugmentedActionTransform"

    def test_single_trans_env_check(self):
        with pytest.raises(RuntimeError, match=self.ENV_ERR):
            TransformedEnv(self._env(), make_transform())

    def test_serial_trans_env_check(self):
        with pytest.raises(RuntimeError, match=self.ENV_ERR):
            SerialEnv(2, lambda: TransformedEnv(self._env(), make_transform())).reset()

    def test_parallel_trans_env_check(self):
        env = ParallelEnv(2, self._env)
        try:
            with pytest.raises(RuntimeError, match=self.ENV_ERR):
                TransformedEnv(env, make_transform())
        finally:
            env.close(raise_if_closed=False)

    def test_trans_serial_env_check(self):
        with pytest.raises(RuntimeError, match=self.ENV_ERR):
            TransformedEnv(SerialEnv(2, self._env), make_transform())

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
        # documented: inside an env (even nested in a Compose) it raises, never runs silently
        env = TransformedEnv(self._env(), Compose())
        with pytest.raises(RuntimeError, match=self.ENV_ERR):
            env.transform.append(Compose(make_transform()))
            env.rollout(2)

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
        transform = make_transform()
        buffer, data = make_buffer(transform)
        stored = buffer.storage[:].exclude("index")  # TensorDictReplayBuffer's own entry
        assert set(stored.keys(True, True)) == set(data.keys(True, True))
        assert (stored == data).all()


@pytest.mark.parametrize("seed", [0, 1])
def test_same_seed_same_batches(seed):
    batches = []
    for _ in range(2):
        torch.manual_seed(seed)
        buffer, _ = make_buffer(make_transform("categorical"), "categorical")
        batches.append(buffer.sample(64))
    assert (batches[0] == batches[1]).all()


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
    transform = SDSTransform(
        ContextGoalDataset(torch.arange(3), goals),
        action_spec=Bounded(0.0, 1.0, shape=(2,)),
        observation_keys=[("agent", "obs"), "pixels"],
        action_key="act",
        context_key=("agent", "task"),
        fictitious_key=("sds", "fictitious"),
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
@pytest.mark.parametrize("fast_path", [False, True], ids=["transform", "sds_replay_buffer"])
def test_separate_actor_batch_is_an_exact_split(kind, ratio, batch_size, fast_path):
    transform = make_transform(kind, fictitious_ratio=ratio, separate_actor_batch=True)
    if fast_path:
        buffer = SDSReplayBuffer(transform, storage=LazyTensorStorage(64))
        buffer.extend(make_dynamics(64, kind))
    else:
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
        with pytest.raises(KeyError, match="lacks the observation key.*'pixels'"):
            make_transform(observation_keys=["observation", "pixels"])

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


@pytest.mark.parametrize("path", ["transform", "sds_replay_buffer"])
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
def test_bad_data_is_refused_when_it_enters_the_buffer(path, kind, entry, message):
    """Nothing trains on NaN states, infinite actions, or actions outside the spec."""
    transform = make_transform(kind)
    if path == "transform":
        buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(16), transform=transform)
    else:
        buffer = SDSReplayBuffer(transform, storage=LazyTensorStorage(16))
    with pytest.raises(ValueError, match=message + ".*the first: \\[3, 5\\]"):
        buffer.extend(corrupt(kind, entry))
    assert len(buffer) == 0
    with pytest.raises(ValueError, match=message.split(":")[0]):
        buffer.add(corrupt(kind, entry)[3])


class TestSDSReplayBuffer:
    """The buffer that draws only the relabelled rows from storage gives SDS batches."""

    @staticmethod
    def make(kind="bounded", storage=LazyTensorStorage, ndim=1, n=64, **kwargs):
        transform = make_transform(kind, fictitious_ratio=kwargs.pop("fictitious_ratio", 0.5))
        buffer = SDSReplayBuffer(transform, storage=storage(n, ndim=ndim), **kwargs)
        data = make_dynamics(n, kind)
        buffer.extend(data if ndim == 1 else data.reshape(8, n // 8))
        return buffer, transform

    @pytest.mark.parametrize("kind", list(ACTION_SPECS))
    @pytest.mark.parametrize("ratio", [0.0, 0.3, 0.5, 1.0])
    @pytest.mark.parametrize("storage", [LazyTensorStorage, LazyMemmapStorage])
    @pytest.mark.parametrize("ndim", [1, 2])
    def test_semantics(self, kind, ratio, storage, ndim):
        buffer, transform = self.make(kind, storage, ndim, fictitious_ratio=ratio, batch_size=20)
        before = buffer.storage[:].clone()
        assert (buffer._gatherable_storage_rows() is not None) == (ndim == 1)  # the fast path
        batch = buffer.sample()
        assert_sds_semantics(batch, transform, kind, (20,))
        fict = batch["is_fictitious"]
        assert (batch["index"][fict] == 0).all()  # entries SDS does not write: zero
        # the index of each relabelled row points at its storage row ((i, j) in a 2-D storage)
        stored = buffer.storage._storage["observation"][tuple(batch["index"][~fict].reshape(-1, ndim).T)]
        assert (stored == batch["observation"][~fict]).all()
        assert (buffer.storage[:] == before).all(), "sampling modified the stored dynamics data"

    @pytest.mark.parametrize("kind", ["bounded", "one_hot"])
    @pytest.mark.parametrize("storage", [LazyTensorStorage, LazyMemmapStorage])
    def test_fast_path_gives_the_batches_of_the_storage_get_path(self, kind, storage):
        buffer, _ = self.make(kind, storage)
        batches = []
        for gather in (buffer._gatherable_storage_rows, lambda: None):
            buffer._gatherable_storage_rows = gather
            torch.manual_seed(3)
            batches.append(buffer.sample(33))
        assert set(batches[0].keys(True, True)) == set(batches[1].keys(True, True))
        assert (batches[0] == batches[1]).all()

    @pytest.mark.parametrize("fast_path", [True, False])
    def test_draws_only_the_relabelled_rows(self, fast_path):
        buffer, _ = self.make(fictitious_ratio=0.75)
        if not fast_path:
            buffer._gatherable_storage_rows = lambda: None
        drawn = []
        sample = buffer._sampler.sample
        buffer._sampler.sample = lambda storage, n: drawn.append(n) or sample(storage, n)
        assert buffer.sample(40).shape == (40,)
        assert drawn == [10]

    def test_other_transforms_run_on_the_drawn_rows(self):
        buffer, transform = self.make()
        buffer.append_transform(RenameTransform([("next", "reward")], ["stored_reward"], create_copy=True))
        assert buffer._gatherable_storage_rows() is None
        batch = buffer.sample(16)
        assert_sds_semantics(batch, transform, "bounded", (16,))
        # the copy was made from the drawn rows (stored reward 5), zero in the goal rows
        assert (batch["stored_reward"][~batch["is_fictitious"]] == 5.0).all()
        assert (batch["stored_reward"][batch["is_fictitious"]] == 0.0).all()

    def test_return_info(self):
        buffer, _ = self.make()
        batch, info = buffer.sample(16, return_info=True)
        assert (info["index"] == batch["index"]).all() and (info["index"][:8] == 0).all()

    def test_slice_sampler_ends_are_not_sds_flags(self):
        from torchrl.data import SliceSampler

        buffer, transform = self.make(sampler=SliceSampler(slice_len=4, traj_key="episode"), n=64)
        buffer.storage._storage["episode"] = torch.arange(64) // 16
        assert_sds_semantics(buffer.sample(16), transform, "bounded", (16,))

    @pytest.mark.parametrize("slices", [{"slice_len": 5}, {"num_slices": 4}], ids=["slice_len", "num_slices"])
    @pytest.mark.parametrize("batch_size, ratio", [(20, 0.3), (20, 0.5), (7, 0.0), (12, 0.9)])
    def test_slice_samplers_take_any_batch_size_with_the_exact_split(self, slices, batch_size, ratio):
        """The relabelled count need not divide the slice length: the surplus rows are dropped."""
        from torchrl.data import SliceSampler

        buffer, transform = self.make(sampler=SliceSampler(traj_key="episode", **slices), n=64, fictitious_ratio=ratio)
        buffer.storage._storage["episode"] = torch.arange(64) // 16
        assert_sds_semantics(buffer.sample(batch_size), transform, "bounded", (batch_size,))

    def test_bad_input(self):
        with pytest.raises(TypeError, match="sds must be an SDSTransform"):
            SDSReplayBuffer(Compose(), storage=LazyTensorStorage(8))
        buffer = SDSReplayBuffer(make_transform(), storage=LazyTensorStorage(8))
        buffer.extend(make_dynamics(8, "bounded"))
        with pytest.raises(RuntimeError, match="batch_size not specified"):
            buffer.sample()


def test_sds_replay_buffer_refuses_prioritized_sampling():
    from torchrl.data import PrioritizedSampler

    with pytest.raises(ValueError, match="prioritized"):
        # not constructed: this torchrl build may lack the segment trees PrioritizedSampler needs
        sampler = PrioritizedSampler.__new__(PrioritizedSampler)
        SDSReplayBuffer(make_transform(), storage=LazyTensorStorage(8), sampler=sampler)
