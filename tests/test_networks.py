"""make_networks: the actor distributions of ACTORS, their actions in the box, and what each fits to bang-bang data."""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.data import Bounded, Categorical
from torchrl.envs.utils import ExplorationType, set_exploration_type

from sds_paper.networks import ACTORS, make_networks
from torchrl_sds import ContextEncoder


def _networks(actor, action_dim=3, seed=0):
    torch.manual_seed(seed)
    conditioning = TensorDictModule(
        ContextEncoder(Categorical(4, dtype=torch.int64)), in_keys=["context"], out_keys=["context_features"]
    )
    return make_networks(conditioning, 2, Bounded(-1.0, 1.0, shape=(action_dim,)), hidden=32, actor=actor)


def _batch(n, observation_scale=1.0):
    return TensorDict(observation=observation_scale * torch.randn(n, 2), context=torch.arange(n) % 4, batch_size=[n])


@pytest.mark.parametrize("actor", ACTORS)
@pytest.mark.parametrize("mode", [ExplorationType.DETERMINISTIC, ExplorationType.RANDOM])
def test_actions_stay_in_the_box(actor, mode):
    policy, qvalue, value = _networks(actor)
    batch = _batch(64, observation_scale=1e3)  # far outside any data: large means, which the box bounds
    with set_exploration_type(mode), torch.no_grad():
        action = policy(batch.clone())["action"]
        assert qvalue(batch.clone().set("action", action))["state_action_value"].shape == (64, 1)
        assert value(batch.clone())["state_value"].shape == (64, 1)
    assert action.shape == (64, 3)
    assert action.abs().max() <= 1.0


def test_gaussian_deterministic_action_is_the_mean_clamped():
    policy, _, _ = _networks("gaussian")
    batch = _batch(64, observation_scale=1e3)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        out = policy(batch.clone())
    assert (out["loc"].abs() > 1.0).any()  # far from the data the mean leaves the box
    assert torch.equal(out["action"], out["loc"].clamp(-1.0, 1.0))
    assert torch.equal(out["scale"][0], out["scale"][1])  # one scale for every state


@pytest.mark.parametrize(("actor", "expected"), [("gaussian", "the mean"), ("tanh_normal", "a corner")])
def test_maximum_likelihood_on_bang_bang_actions(actor, expected):
    # a waypoint controller's actions sit at the box's corners: 70% (1, 1), 30% (-1, -1) at one state
    policy, _, _ = _networks(actor, action_dim=2)
    n = 512
    batch = TensorDict(observation=torch.zeros(n, 2), context=torch.zeros(n, dtype=torch.int64), batch_size=[n])
    action = torch.where(torch.arange(n).unsqueeze(-1) < 0.7 * n, 1.0, -1.0).expand(n, 2)
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-2)
    for _ in range(300):
        loss = -policy.get_dist(batch.clone()).log_prob(action).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        deterministic = policy(batch[:1].clone())["action"]
    if expected == "the mean":  # advantage-weighted regression then weights the data's actions
        torch.testing.assert_close(deterministic, action.mean(0, keepdim=True), atol=0.02, rtol=0)
    else:  # the mode of a TanhNormal fit wide: the majority's corner, whatever the minority does
        assert (deterministic > 0.95).all()


def test_unknown_actor_is_refused():
    with pytest.raises(ValueError, match="Unknown actor 'beta'"):
        _networks("beta")


def test_iqls_terms_are_bit_identical_with_and_without_the_canonical_reading_on_data_actions():
    from torchrl.objectives import IQLLoss

    from torchrl_sds import AugmentedActionSpace

    space = AugmentedActionSpace(Bounded(-1.0, 1.0, shape=(2,)))

    def terms(action_space):
        torch.manual_seed(0)
        conditioning = TensorDictModule(
            ContextEncoder(Categorical(4, dtype=torch.int64)), in_keys=["context"], out_keys=["context_features"]
        )
        networks = make_networks(conditioning, 2, space.spec, hidden=32, action_space=action_space)
        torch.manual_seed(1)
        n = 16
        fictitious = torch.arange(n) % 2 == 0
        actions = torch.where(fictitious[:, None], space.fictitious((n,)), space.embed(2 * torch.rand(n, 2) - 1))
        batch = _batch(n).update({"action": actions, "next": _batch(n).update({"reward": torch.rand(n, 1)})})
        batch["next", "done"] = batch["next", "terminated"] = fictitious[:, None]
        return IQLLoss(*networks)(batch)

    with_reading, without = terms(space), terms(None)
    for key in ("loss_actor", "loss_qvalue", "loss_value"):
        assert torch.equal(with_reading[key], without[key]), key
