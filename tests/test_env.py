"""Env-side transforms: the episode's context in the observation, a+ kept from the base env."""

from __future__ import annotations

import functools
import itertools

import pytest
import torch
from sds_testing import batched_env, pendulum, transformed
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.data import Categorical, LazyTensorStorage, TensorDictReplayBuffer, Unbounded
from torchrl.envs import Compose, GymEnv, SerialEnv, TransformedEnv
from torchrl.envs.transforms import Transform
from torchrl.envs.utils import check_env_specs
from torchrl.modules import MLP

from torchrl_sds import AugmentedActionSpace, AugmentedActionTransform, ContextTransform

CONTEXT = torch.tensor([0.5, -0.5])
OUTSIDE_AN_ENV = "ContextTransform chooses the context at each reset.*SDSTransform writes the context"
NO_ENV_SPEC = "AugmentedActionTransform reads its action spec from the env.*append it to a TransformedEnv"


def fixed_context() -> ContextTransform:
    return ContextTransform(CONTEXT)


def checked(env) -> None:
    """check_env_specs, then the env's workers closed."""
    try:
        check_env_specs(env)
    finally:
        env.close(raise_if_closed=False)


class _RecordBaseAction(Transform):
    """Placed next to the base env: records the action the base env receives."""

    def __init__(self):
        super().__init__()
        self.actions = []

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.actions.append(tensordict["action"].clone())
        return tensordict


def counting_sampler():
    counter = itertools.count()

    def sampler(batch_shape):
        n = batch_shape.numel()
        values = torch.tensor([next(counter) for _ in range(n)], dtype=torch.float32)
        return values.reshape(*batch_shape, 1).expand(*batch_shape, 2)

    return sampler


class TestContextTransform:
    """TorchRL's template, then the context's life cycle. An env transform: outside an env it raises."""

    def test_single_trans_env_check(self):
        checked(TransformedEnv(pendulum(), fixed_context()))

    def test_serial_trans_env_check(self):
        checked(batched_env("serial", transformed(pendulum, fixed_context)))

    def test_parallel_trans_env_check(self):
        checked(batched_env("parallel", transformed(pendulum, fixed_context)))

    def test_trans_serial_env_check(self):
        checked(TransformedEnv(batched_env("serial"), fixed_context()))

    def test_trans_parallel_env_check(self):
        checked(TransformedEnv(batched_env("parallel"), fixed_context()))

    def test_transform_no_env(self):
        transform = fixed_context()
        reset = transform._reset(TensorDict(batch_size=[3]), TensorDict(batch_size=[3]))
        assert (reset["context"] == CONTEXT).all() and reset["context"].shape == (3, 2)
        with pytest.raises(RuntimeError, match=OUTSIDE_AN_ENV):
            transform(TensorDict(observation=torch.zeros(3, 2), batch_size=[3]))

    def test_transform_compose(self):
        transform = Compose(fixed_context())
        reset = transform._reset(TensorDict(batch_size=[3]), TensorDict(batch_size=[3]))
        assert (reset["context"] == CONTEXT).all()
        with pytest.raises(RuntimeError, match=OUTSIDE_AN_ENV):
            transform(TensorDict(batch_size=[3]))

    def test_transform_env(self):
        env = TransformedEnv(pendulum(), fixed_context())
        assert (env.reset()["context"] == CONTEXT).all()
        step = env.rand_step(env.reset())
        assert (step["next", "context"] == CONTEXT).all()

    def test_transform_model(self):
        """A policy that reads the context: a constant action of the context's first entry."""
        env = TransformedEnv(pendulum(), fixed_context())
        policy = TensorDictModule(lambda context: context[..., :1] * 2, in_keys=["context"], out_keys=["action"])
        rollout = env.rollout(3, policy)
        assert (rollout["action"] == 1.0).all()

    def test_transform_rb(self):
        buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(8), transform=fixed_context())
        buffer.extend(TensorDict(observation=torch.zeros(8, 3), batch_size=[8]))  # no inverse: stored as is
        with pytest.raises(RuntimeError, match=OUTSIDE_AN_ENV):
            buffer.sample(4)

    def test_transform_inverse(self):
        data = TensorDict(action=torch.zeros(3, 1), batch_size=[3])
        assert (fixed_context().inv(data.clone()) == data).all()  # nothing to map back

    def test_fixed_context(self):
        env = TransformedEnv(GymEnv("Pendulum-v1"), ContextTransform(torch.tensor([0.5, -0.5])))
        check_env_specs(env)
        rollout = env.rollout(5)
        assert (rollout["context"] == torch.tensor([0.5, -0.5])).all()
        assert (rollout["next", "context"] == rollout["context"]).all()

    def test_new_context_per_episode_on_partial_resets(self):
        env = TransformedEnv(
            SerialEnv(3, lambda: GymEnv("CartPole-v1")),
            ContextTransform(sampler=counting_sampler(), context_spec=Unbounded(shape=(2,))),
        )
        check_env_specs(env)
        env.set_seed(0)
        rollout = env.rollout(60, break_when_any_done=False)  # random CartPole ends often
        done = rollout["next", "done"].squeeze(-1)
        assert done.any(), "the test needs episodes that end"
        context = rollout["context"][..., 0]
        changed = context[:, 1:] != context[:, :-1]
        # a new context exactly where that env's episode restarted, nowhere else
        assert (changed == done[:, :-1]).all()
        assert (rollout["next", "context"] == rollout["context"]).all()

    def test_context_set_by_user(self):
        env = TransformedEnv(GymEnv("Pendulum-v1"), ContextTransform(context_spec=Unbounded(shape=(3,))))
        given = torch.tensor([1.0, 2.0, 3.0])
        reset = env.reset(TensorDict(context=given))
        assert (reset["context"] == given).all()
        rollout = env.rollout(3, tensordict=reset, auto_reset=False)
        assert (rollout["context"] == given).all()
        with pytest.raises(KeyError, match="pass the context at 'context'"):
            env.reset()

    def test_a_context_set_by_user_leaves_the_sampler_uncalled(self):
        calls = []

        def sampler(batch_shape):
            calls.append(batch_shape)
            return torch.zeros(*batch_shape, 2)

        env = TransformedEnv(
            GymEnv("Pendulum-v1"), ContextTransform(sampler=sampler, context_spec=Unbounded(shape=(2,)))
        )
        reset = env.reset(TensorDict(context=torch.tensor([1.0, 2.0])))
        assert (reset["context"] == torch.tensor([1.0, 2.0])).all() and calls == []
        env.reset()
        assert calls == [torch.Size([])]

    @pytest.mark.parametrize("ids, fractional", [([0.7, 1.2, 0.1], 3), ([0.0, 1.0, 0.5], 1), ([0.0, 1.0, 1.0], 0)])
    def test_sampled_ids_that_are_not_whole_numbers_are_refused(self, ids, fractional):
        env = TransformedEnv(
            SerialEnv(3, lambda: GymEnv("Pendulum-v1")),
            ContextTransform(sampler=lambda shape: torch.tensor(ids), context_spec=Categorical(2)),
        )
        if not fractional:
            assert env.reset()["context"].tolist() == [0, 1, 1]
            return
        with pytest.raises(ValueError, match=f"The sampled contexts: {fractional} of 3 rows are not whole numbers"):
            env.reset()

    def test_bad_arguments(self):
        with pytest.raises(ValueError, match="not both"):
            ContextTransform(torch.zeros(2), sampler=counting_sampler())
        with pytest.raises(ValueError, match="context_spec is required"):
            ContextTransform(sampler=counting_sampler())
        env = TransformedEnv(
            GymEnv("Pendulum-v1"),
            ContextTransform(sampler=lambda shape: torch.zeros(5), context_spec=Unbounded(shape=(2,))),
        )
        with pytest.raises(ValueError, match="has shape \\(5,\\); expected \\(2,\\)"):
            env.reset()


@pytest.mark.parametrize(
    "env_name, kwargs, a_plus, placeholder",
    [
        ("Pendulum-v1", {}, torch.tensor([0.0, 0.5]), torch.tensor([0.0])),
        ("CartPole-v1", {"categorical_action_encoding": True}, torch.tensor(2), torch.tensor(0)),
        ("CartPole-v1", {}, torch.tensor([False, False, True]), torch.tensor([True, False])),
    ],
    ids=["bounded", "categorical", "one_hot"],
)
class TestAugmentedActionTransform:
    """TorchRL's template, then the mapping of a+. Its spec comes from the env: outside one it raises."""

    @staticmethod
    def env_of(env_name, kwargs):
        return functools.partial(GymEnv, env_name, **kwargs)

    def test_single_trans_env_check(self, env_name, kwargs, a_plus, placeholder):
        checked(TransformedEnv(GymEnv(env_name, **kwargs), AugmentedActionTransform()))

    def test_serial_trans_env_check(self, env_name, kwargs, a_plus, placeholder):
        checked(batched_env("serial", transformed(self.env_of(env_name, kwargs), AugmentedActionTransform)))

    def test_parallel_trans_env_check(self, env_name, kwargs, a_plus, placeholder):
        checked(batched_env("parallel", transformed(self.env_of(env_name, kwargs), AugmentedActionTransform)))

    def test_trans_serial_env_check(self, env_name, kwargs, a_plus, placeholder):
        checked(TransformedEnv(batched_env("serial", self.env_of(env_name, kwargs)), AugmentedActionTransform()))

    def test_trans_parallel_env_check(self, env_name, kwargs, a_plus, placeholder):
        checked(TransformedEnv(batched_env("parallel", self.env_of(env_name, kwargs)), AugmentedActionTransform()))

    def test_transform_no_env(self, env_name, kwargs, a_plus, placeholder):
        transform = AugmentedActionTransform()
        data = TensorDict(action=a_plus.expand(2, *a_plus.shape).clone(), batch_size=[2])
        assert (transform(data.clone()) == data).all()  # forward: nothing to do
        with pytest.raises(RuntimeError, match=NO_ENV_SPEC):
            transform.inv(data)

    def test_transform_compose(self, env_name, kwargs, a_plus, placeholder):
        data = TensorDict(action=a_plus.expand(2, *a_plus.shape).clone(), batch_size=[2])
        with pytest.raises(RuntimeError, match=NO_ENV_SPEC):
            Compose(AugmentedActionTransform()).inv(data)

    def test_transform_model(self, env_name, kwargs, a_plus, placeholder):
        """A policy network built from the env's (augmented) action spec runs in it."""
        env = TransformedEnv(GymEnv(env_name, **kwargs), AugmentedActionTransform())
        spec = env.action_spec
        kind = AugmentedActionSpace(GymEnv(env_name, **kwargs).action_spec).kind
        net = MLP(out_features=spec.shape[-1] if kind == "continuous" else spec.space.n, num_cells=[8])

        def act(observation):
            out = net(observation)
            if kind == "continuous":
                return out.tanh()  # inside the bounds of every channel
            index = out.argmax(-1)
            return index if kind == "categorical" else torch.nn.functional.one_hot(index, spec.space.n).to(spec.dtype)

        rollout = env.rollout(3, TensorDictModule(act, in_keys=["observation"], out_keys=["action"]))
        assert rollout["action"].shape[1:] == spec.shape and spec.is_in(rollout["action"])

    def test_transform_rb(self, env_name, kwargs, a_plus, placeholder):
        buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(8), transform=AugmentedActionTransform())
        with pytest.raises(RuntimeError, match=NO_ENV_SPEC):  # extend maps actions back: it needs the env's spec
            buffer.extend(TensorDict(action=a_plus.expand(8, *a_plus.shape).clone(), batch_size=[8]))

    def test_transform_inverse(self, env_name, kwargs, a_plus, placeholder):
        env = TransformedEnv(GymEnv(env_name, **kwargs), AugmentedActionTransform())
        actions = torch.stack([a_plus, AugmentedActionSpace(GymEnv(env_name, **kwargs).action_spec).embed(placeholder)])
        mapped = env.transform.inv(TensorDict(action=actions, batch_size=[2]))
        assert (mapped["action"] == placeholder.to(mapped["action"].dtype)).all()  # a+ and the placeholder

    def test_env_specs(self, env_name, kwargs, a_plus, placeholder):
        env = TransformedEnv(GymEnv(env_name, **kwargs), AugmentedActionTransform())
        check_env_specs(env)
        base = GymEnv(env_name, **kwargs).action_spec
        assert env.action_spec == AugmentedActionSpace(base).spec

    def test_a_plus_never_reaches_base_env(self, env_name, kwargs, a_plus, placeholder):
        recorder = _RecordBaseAction()
        env = TransformedEnv(GymEnv(env_name, **kwargs), Compose(recorder, AugmentedActionTransform()))
        env.set_seed(0)

        def policy(td):
            return td.set("action", a_plus.clone())

        rollout = env.rollout(4, policy)
        assert (rollout["action"] == a_plus).all()  # the policy's action is what is logged
        assert len(recorder.actions) == rollout.shape[-1]  # every step reached the base env
        assert all((action == placeholder.to(action.dtype)).all() for action in recorder.actions)

    def test_real_actions_pass_unchanged(self, env_name, kwargs, a_plus, placeholder):
        recorder = _RecordBaseAction()
        env = TransformedEnv(GymEnv(env_name, **kwargs), Compose(recorder, AugmentedActionTransform()))
        env.set_seed(0)
        space = AugmentedActionSpace(GymEnv(env_name, **kwargs).action_spec)
        real_actions = [space.base_spec.rand() for _ in range(4)]
        actions = iter(real_actions)
        env.rollout(4, lambda td: td.set("action", space.embed(next(actions))), break_when_any_done=False)
        assert len(recorder.actions) == len(real_actions)
        for sent, received in zip(real_actions, recorder.actions):
            assert (received == sent).all()
