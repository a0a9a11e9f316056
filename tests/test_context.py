"""ContextEncoder and CatContext: contexts as inputs of stock one-input networks, in buffers and envs."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, LazyTensorStorage, TensorDictReplayBuffer, Unbounded
from torchrl.envs import Compose, GymEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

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
    sampled = rb.sample(8)
    assert sampled["observation_context"].shape == (8, 5 + features)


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
