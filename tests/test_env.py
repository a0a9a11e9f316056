"""Env-side transforms: the episode's context in the observation, a+ kept from the base env."""

from __future__ import annotations

import itertools

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs import Compose, GymEnv, SerialEnv, TransformedEnv
from torchrl.envs.transforms import Transform
from torchrl.envs.utils import check_env_specs

from torchrl_sds import AugmentedActionSpace, AugmentedActionTransform, ContextTransform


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
        assert all((action == placeholder.to(action.dtype)).all() for action in recorder.actions)

    def test_real_actions_pass_unchanged(self, env_name, kwargs, a_plus, placeholder):
        recorder = _RecordBaseAction()
        env = TransformedEnv(GymEnv(env_name, **kwargs), Compose(recorder, AugmentedActionTransform()))
        env.set_seed(0)
        space = AugmentedActionSpace(GymEnv(env_name, **kwargs).action_spec)
        real_actions = [space.base_spec.rand() for _ in range(4)]
        actions = iter(real_actions)
        env.rollout(4, lambda td: td.set("action", space.embed(next(actions))), break_when_any_done=False)
        for sent, received in zip(real_actions, recorder.actions):
            assert (received == sent).all()
