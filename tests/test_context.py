"""ContextEncoder and CatContext: contexts as inputs of stock one-input networks, in buffers and envs."""

from __future__ import annotations

import pytest
import torch
from sds_testing import batched_env, pendulum, transformed
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import Bounded, Categorical, LazyTensorStorage, OneHot, TensorDictReplayBuffer, Unbounded
from torchrl.envs import Compose, GymEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs
from torchrl.modules import MLP

from torchrl_sds import CatContext, ContextEncoder, ContextGoalDataset, ContextTransform, SDSTransform

CONTEXT_SPECS = {
    "room_id": (Categorical(3, dtype=torch.int64), torch.tensor([0, 2, 1, 2]), 3),
    "target": (Unbounded(shape=(2,)), torch.randn(4, 2), 2),
    "embedding": (Unbounded(shape=(2, 3)), torch.randn(4, 2, 3), 6),
}


def encoded(context, spec):
    if isinstance(spec, Categorical):
        return torch.nn.functional.one_hot(context, spec.space.n).float()
    return context.reshape(*context.shape[: context.ndim - len(spec.shape)], -1).float()


@pytest.mark.parametrize("kind", list(CONTEXT_SPECS))
def test_encoder_one_hot_for_ids_as_is_for_vectors(kind):
    spec, contexts, features = CONTEXT_SPECS[kind]
    encoder = ContextEncoder(spec)
    assert encoder.out_features == features
    torch.testing.assert_close(encoder(contexts), encoded(contexts, spec))
    assert (ContextEncoder(spec, blind=True)(contexts) == 0).all()


@pytest.mark.parametrize("kind", list(CONTEXT_SPECS))
@pytest.mark.parametrize("batch_shape", [(6,), (2, 3)], ids=["flat", "2d"])
def test_in_a_buffer_after_sds_the_root_and_next_are_joined(kind, batch_shape):
    spec, contexts, features = CONTEXT_SPECS[kind]
    goal_data = ContextGoalDataset(contexts, torch.randn(4, 5))
    sds = SDSTransform(goal_data, action_spec=Bounded(-1.0, 1.0, shape=(2,)))
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(50), transform=Compose(sds, CatContext(spec)))
    rb.extend(
        TensorDict(
            observation=torch.randn(50, 5),
            action=torch.rand(50, 2),
            next=TensorDict(observation=torch.randn(50, 5), batch_size=[50]),
            batch_size=[50],
        )
    )
    batch = sds(rb.storage[torch.arange(6)].reshape(batch_shape))
    batch = CatContext(spec)(batch)
    for where in ((), ("next",)):
        joined = batch[(*where, "observation_context")]
        assert joined.shape == (*batch_shape, 5 + features)
        torch.testing.assert_close(joined[..., :5], batch[(*where, "observation")])
        torch.testing.assert_close(joined[..., 5:], encoded(batch[(*where, "context")], spec))
    sampled = rb.sample(8)  # the buffer's own pipeline joins the same way
    for where in ((), ("next",)):
        expected = torch.cat([sampled[(*where, "observation")], encoded(sampled[(*where, "context")], spec)], -1)
        torch.testing.assert_close(sampled[(*where, "observation_context")], expected)


def test_in_an_env_after_context_transform_every_step_is_joined():
    spec = Categorical(3, dtype=torch.int64)
    env = TransformedEnv(
        GymEnv("Pendulum-v1"),
        Compose(ContextTransform(sampler=lambda shape: torch.full(shape, 2), context_spec=spec), CatContext(spec)),
    )
    check_env_specs(env)
    assert env.observation_spec["observation_context"].shape == (6,)
    rollout = env.rollout(4)
    expected = torch.cat([rollout["next", "observation"], torch.tensor([0.0, 0.0, 1.0]).expand(4, 3)], -1)
    torch.testing.assert_close(rollout["next", "observation_context"], expected)
    torch.testing.assert_close(rollout["observation_context"][0, :3], rollout["observation"][0])


def test_several_entries_and_other_keys():
    spec = Unbounded(shape=(1,))
    join = CatContext(spec, in_keys=["a", ("nested", "b")], context_key="goal", out_key=("net", "input"))
    td = TensorDict(
        a=torch.zeros(2, 1),
        nested=TensorDict(b=torch.ones(2, 2), batch_size=[2]),
        goal=torch.full((2, 1), 7.0),
        batch_size=[2],
    )
    torch.testing.assert_close(join(td)["net", "input"], torch.tensor([[0.0, 1.0, 1.0, 7.0]] * 2))


def test_bad_input_is_refused_with_our_errors():
    spec = Categorical(3, dtype=torch.int64)
    with pytest.raises(ValueError, match="must be distinct"):
        CatContext(spec, out_key="observation")
    with pytest.raises(TypeError, match="TensorSpec of one context"):
        CatContext(torch.zeros(3))
    with pytest.raises(KeyError, match="no entry 'context' to join"):
        CatContext(spec)(TensorDict(observation=torch.zeros(2, 3), batch_size=[2]))


@pytest.mark.parametrize(
    "spec, context, error, match",
    [
        (
            Categorical(2),
            torch.tensor([0.7, 1.2, 0.1]),  # would be truncated to ids 0, 1, 0
            TypeError,
            r"'context' has dtype torch.float32.*Categorical spec of 2 ids.*integer ids in \[0, 2\)",
        ),
        (Categorical(2), torch.tensor([0, 2, 1, -1]), ValueError, r"'context': 2 of 4 rows hold ids outside \[0, 2\)"),
        (
            OneHot(3),
            torch.tensor([[0, 1, 0], [1, 1, 0], [0, 0, 1], [0, 0, 0]]),
            ValueError,
            r"'context': 2 of 4 rows hold no one-hot vector of 3 entries",
        ),
    ],
    ids=["fractional_ids", "ids_out_of_range", "not_one_hot"],
)
def test_contexts_that_do_not_fit_the_spec_are_refused(spec, context, error, match):
    batch = TensorDict(observation=torch.zeros(len(context), 2), context=context, batch_size=[len(context)])
    with pytest.raises(error, match=match + (r".*the first: \[1, 3\]" if error is ValueError else "")):
        CatContext(spec)(batch)
    if error is TypeError:  # the encoder of a network's input refuses them too (a check free under compile)
        with pytest.raises(TypeError, match="integer ids"):
            ContextEncoder(spec)(context)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"context_key": "observation"}, r"context_key and in_keys\[0\] are both 'observation'"),
        ({"out_key": "next"}, r"out_key='next' is or lies under 'next'"),
        (
            {"out_key": ("observation", "joined")},
            r"out_key=\('observation', 'joined'\) lies inside in_keys\[0\]='observation'",
        ),
    ],
    ids=["context_is_the_observation", "out_key_next", "out_key_inside_an_in_key"],
)
def test_keys_that_would_overwrite_an_entry_it_reads_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match + ".*must be distinct"):
        CatContext(Categorical(3), **kwargs)


ROOM = Categorical(3, dtype=torch.int64)


def context_then_join(**kwargs) -> Compose:
    """CatContext as it runs in an env: after the ContextTransform that sets the context."""
    return Compose(
        ContextTransform(sampler=lambda shape: torch.full(shape, 2), context_spec=ROOM), CatContext(ROOM, **kwargs)
    )


def joined_batch(n: int = 4) -> TensorDict:
    context = torch.tensor([0, 2, 1, 2])[:n]
    return TensorDict(
        observation=torch.zeros(n, 3),
        context=context,
        next=TensorDict(observation=torch.ones(n, 3), context=context, batch_size=[n]),
        batch_size=[n],
    )


def assert_joined(td, where=()):
    expected = torch.cat([td[(*where, "observation")], encoded(td[(*where, "context")], ROOM)], -1)
    torch.testing.assert_close(td[(*where, "observation_context")], expected)


def test_an_out_key_the_env_has_already_is_refused():
    env = TransformedEnv(pendulum(), Compose(StepCounter(), context_then_join(out_key="step_count")))
    with pytest.raises(ValueError, match=r"CatContext: out_key 'step_count' is an entry of the observation spec"):
        env.reset()  # the env's specs are built here


class TestCatContext:
    """TorchRL's template: in envs (after ContextTransform), alone, in a Compose, before a network,
    in a buffer (after SDSTransform, tested above); it has no inverse."""

    def checked(self, env):
        try:
            check_env_specs(env)
            assert env.observation_spec["observation_context"].shape[-1] == 3 + 3
        finally:
            env.close(raise_if_closed=False)

    def test_single_trans_env_check(self):
        self.checked(TransformedEnv(pendulum(), context_then_join()))

    def test_serial_trans_env_check(self):
        self.checked(batched_env("serial", transformed(pendulum, context_then_join)))

    def test_parallel_trans_env_check(self):
        self.checked(batched_env("parallel", transformed(pendulum, context_then_join)))

    def test_trans_serial_env_check(self):
        self.checked(TransformedEnv(batched_env("serial"), context_then_join()))

    def test_trans_parallel_env_check(self):
        self.checked(TransformedEnv(batched_env("parallel"), context_then_join()))

    def test_transform_no_env(self):
        batch = CatContext(ROOM)(joined_batch())
        assert_joined(batch)
        assert_joined(batch, ("next",))

    def test_transform_compose(self):
        batch = Compose(CatContext(ROOM))(joined_batch())
        assert_joined(batch)
        assert_joined(batch, ("next",))

    def test_transform_env(self):
        env = TransformedEnv(pendulum(), context_then_join())
        assert_joined(env.reset())
        assert_joined(env.rand_step(env.reset()), ("next",))

    def test_transform_model(self):
        net = TensorDictModule(MLP(out_features=1, num_cells=[8]), in_keys=["observation_context"], out_keys=["value"])
        batch = TensorDictSequential(CatContext(ROOM), net)(joined_batch())
        assert batch["value"].shape == (4, 1)
        assert_joined(batch)

    def test_transform_rb(self):
        buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(4), transform=CatContext(ROOM))
        buffer.extend(joined_batch())
        assert "observation_context" not in buffer.storage[:].keys()  # joined when sampled, not stored
        sample = buffer.sample(6)
        assert_joined(sample)
        assert_joined(sample, ("next",))

    def test_transform_inverse(self):
        data = joined_batch()
        assert (CatContext(ROOM).inv(data.clone()) == data).all()  # nothing to undo


class TestContextEncoder:
    def test_one_hot(self):
        encoder = ContextEncoder(Categorical(4, dtype=torch.int64))
        features = encoder(torch.tensor([[3, 1]]))
        assert features.shape == (1, 2, 4) and encoder.out_features == 4
        torch.testing.assert_close(features[0, 0], torch.tensor([0.0, 0.0, 0.0, 1.0]))

    def test_float_contexts_pass_through(self):
        encoder = ContextEncoder(Unbounded(shape=(2,)))
        context = torch.randn(3, 5, 2)
        torch.testing.assert_close(encoder(context), context)

    @pytest.mark.parametrize("spec", [Categorical(3, dtype=torch.int64), Unbounded(shape=(2,))], ids=["cat", "float"])
    def test_blind_has_the_same_shape_and_no_information(self, spec):
        context = spec.rand((6,))
        seeing, blind = ContextEncoder(spec)(context), ContextEncoder(spec, blind=True)(context)
        assert blind.shape == seeing.shape and not blind.any()
