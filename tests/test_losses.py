"""TorchRL's stock offline losses, unmodified, train on SDSTransform batches."""

from __future__ import annotations

import pytest
import torch
from conftest import load_script
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torchrl.data import Bounded, Categorical, LazyTensorStorage, OneHot, TensorDictReplayBuffer
from torchrl.modules import MLP, OneHotCategorical, ProbabilisticActor, QValueActor, TanhNormal, ValueOperator
from torchrl.objectives import CQLLoss, DiscreteCQLLoss, DiscreteIQLLoss, IQLLoss

from torchrl_sds import ContextGoalDataset, SDSTransform

OBS_DIM, CONTEXT_DIM, ACTION_DIM, NUM_ACTIONS, HIDDEN = 4, 2, 2, 3, 32
STATE_DIM = OBS_DIM + CONTEXT_DIM


def mlp(out_features, in_features=STATE_DIM):
    # TorchRL's MLP concatenates its inputs, so one module reads (observation, context, ...)
    return MLP(in_features=in_features, out_features=out_features, num_cells=[HIDDEN])


def sds_buffer(action_spec, n=256, batch_size=64, **transform_kwargs):
    data = TensorDict(
        observation=torch.randn(n, OBS_DIM),
        action=action_spec.rand((n,)),
        next=TensorDict(observation=torch.randn(n, OBS_DIM), batch_size=[n]),
        batch_size=[n],
    )
    goal_data = ContextGoalDataset(torch.rand(8, CONTEXT_DIM), torch.randn(8, OBS_DIM))
    transform = SDSTransform(goal_data, action_spec=action_spec, **transform_kwargs)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(n), transform=transform, batch_size=batch_size)
    rb.extend(data)
    return rb, transform.augmented_action_spec


def continuous_nets(spec):
    state = ["observation", "context"]
    actor = ProbabilisticActor(
        TensorDictSequential(
            TensorDictModule(mlp(2 * spec.shape[-1]), in_keys=state, out_keys=["params"]),
            TensorDictModule(NormalParamExtractor(), in_keys=["params"], out_keys=["loc", "scale"]),
        ),
        in_keys=["loc", "scale"],
        spec=spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": spec.space.low, "high": spec.space.high},
        return_log_prob=False,
    )
    qvalue = ValueOperator(mlp(1, STATE_DIM + spec.shape[-1]), in_keys=[*state, "action"])
    value = ValueOperator(mlp(1), in_keys=state)
    return actor, qvalue, value


def discrete_nets(spec):
    state = ["observation", "context"]
    n = spec.space.n
    actor = ProbabilisticActor(
        TensorDictModule(mlp(n), in_keys=state, out_keys=["logits"]),
        in_keys=["logits"],
        spec=spec,
        distribution_class=OneHotCategorical,
    )
    qvalue = TensorDictModule(mlp(n), in_keys=state, out_keys=["state_action_value"])
    value = ValueOperator(mlp(1), in_keys=state)
    return actor, qvalue, value


def make_loss(name, spec):
    if name == "iql":
        return IQLLoss(*continuous_nets(spec), expectile=0.9, temperature=10.0)
    if name == "cql":
        actor, qvalue, _ = continuous_nets(spec)
        return CQLLoss(actor, qvalue)
    if name == "discrete_iql":
        return DiscreteIQLLoss(*discrete_nets(spec), action_space=spec, expectile=0.9, temperature=10.0)
    q_net = TensorDictSequential(
        TensorDictModule(lambda o, c: torch.cat([o, c], -1), in_keys=["observation", "context"], out_keys=["state"]),
        QValueActor(mlp(spec.space.n), in_keys=["state"], spec=spec),
    )
    return DiscreteCQLLoss(q_net, action_space=spec)


ACTION_SPECS = {
    "iql": lambda: Bounded(-1.0, 1.0, shape=(ACTION_DIM,)),
    "cql": lambda: Bounded(-1.0, 1.0, shape=(ACTION_DIM,)),
    # integer one-hot, as GymEnv makes them: DiscreteIQLLoss cannot argmax a bool one-hot
    "discrete_iql": lambda: OneHot(NUM_ACTIONS, dtype=torch.long),
    "discrete_cql": lambda: OneHot(NUM_ACTIONS, dtype=torch.long),
}


@pytest.mark.parametrize("name", list(ACTION_SPECS))
def test_stock_loss_trains_on_sds_batches(name):
    rb, spec = sds_buffer(ACTION_SPECS[name]())
    loss_module = make_loss(name, spec)
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=1e-3)
    for _ in range(3):
        loss_td = loss_module(rb.sample())
        loss_keys = [key for key in loss_td.keys() if key.startswith("loss_")]
        assert loss_keys
        total = sum(loss_td[key] for key in loss_keys)
        assert torch.isfinite(total)
        optimizer.zero_grad()
        total.backward()
        grads = [p.grad for p in loss_module.parameters() if p.grad is not None]
        assert grads and all(torch.isfinite(g).all() for g in grads)
        assert any(g.abs().sum() > 0 for g in grads)
        optimizer.step()


def test_discrete_categorical_actions_with_discrete_iql():
    rb, spec = sds_buffer(Categorical(NUM_ACTIONS))
    assert spec.space.n == NUM_ACTIONS + 1
    one_hot_spec = OneHot(NUM_ACTIONS + 1)
    loss_module = DiscreteIQLLoss(*discrete_nets(one_hot_spec), action_space="categorical")
    batch = rb.sample()
    assert (batch["action"][batch["is_fictitious"]] == NUM_ACTIONS).all()
    loss_td = loss_module(batch)
    assert torch.isfinite(loss_td["loss_qvalue"] + loss_td["loss_value"])


def test_iql_target_of_goal_examples_is_the_a_plus_reward():
    """IQL's Q-target r + gamma * (1 - terminated) * V(s') is exactly 1 on fictitious rows."""
    rb, spec = sds_buffer(ACTION_SPECS["iql"]())
    loss_module = make_loss("iql", spec)
    batch = rb.sample()
    target = loss_module.value_estimator.value_estimate(
        batch.clone(), target_params=loss_module.target_value_network_params
    ).squeeze(-1)
    fict = batch["is_fictitious"]
    assert (target[fict] == 1).all()
    with torch.no_grad():
        next_value = loss_module.value_network(batch["next"].clone())["state_value"].squeeze(-1)
    gamma = loss_module.value_estimator.gamma
    torch.testing.assert_close(target[~fict], gamma * next_value[~fict])


def rows_feeding(loss_fn, batch, row=0):
    """Indices of the batch rows whose observation the per-row loss of ``row`` depends on."""
    batch = batch.clone()
    observation = batch["observation"].clone().requires_grad_(True)
    batch["observation"] = observation
    (grad,) = torch.autograd.grad(loss_fn(batch)[row], observation, allow_unused=True)
    return [] if grad is None else (grad.abs().sum(-1) > 0).nonzero().flatten().tolist()


@pytest.mark.parametrize("name", ["iql", "cql", "discrete_iql"])
def test_per_row_actor_loss_is_local(name):
    """Masking the actor loss with ``reduction="none"`` is sound: row i only sees row i."""
    rb, spec = sds_buffer(ACTION_SPECS[name]())
    loss_module = make_loss(name, spec)
    loss_module.reduction = "none"
    assert rows_feeding(lambda td: loss_module.actor_loss(td)[0], rb.sample(), row=3) == [3]


def test_cql_reduction_none_mixes_rows_in_loss_cql():
    """Upstream behaviour in torchrl 0.14.1, checked so we notice when it changes: the
    per-row ``loss_cql`` of ``reduction="none"`` depends on every row, so it must not be
    masked per row; only the actor loss is masked for relabelled-only training."""
    rb, spec = sds_buffer(ACTION_SPECS["cql"]())
    loss_module = make_loss("cql", spec)
    loss_module.reduction = "none"

    def loss_cql(td):
        loss_module.q_loss(td)  # writes the predictions cql_loss reads
        return loss_module.cql_loss(td)[0]

    assert len(rows_feeding(loss_cql, rb.sample())) > 1


@pytest.mark.parametrize("workaround", [False, True], ids=["torchrl", "read_target_network"])
def test_discrete_cql_target_ignores_target_network(workaround):
    """Upstream behaviour in torchrl 0.14.1, checked so we notice when it changes:
    DiscreteCQLLoss passes its target parameters as ``params=``, which the TD(0) estimator
    does not read, so the value target comes from the online network. The gridworld example's
    workaround (``read_target_network``) makes it read them; once TorchRL does, the first case
    fails and the workaround can go."""
    rb, spec = sds_buffer(ACTION_SPECS["discrete_cql"]())
    loss_module = make_loss("discrete_cql", spec)
    if workaround:
        load_script("paper/sds_gridworld.py").read_target_network(loss_module)
    batch = rb.sample()
    before = loss_module.value_loss(batch.clone())[1]["target_value"]
    loss_module.target_value_network_params.apply_(lambda p: p.data.add_(10.0))
    after = loss_module.value_loss(batch.clone())[1]["target_value"]
    assert bool(after != before) is workaround


def test_cql_losss_private_alpha_is_the_alpha_its_forward_reports():
    """SDSLoss reports ``CQLLoss._alpha`` beside the terms it computes one by one; this pins that
    private property to what TorchRL's own forward reports as ``alpha``."""
    rb, spec = sds_buffer(ACTION_SPECS["cql"]())
    loss_module = make_loss("cql", spec)
    with torch.no_grad():
        loss_module.log_alpha.fill_(0.3)
    assert torch.equal(loss_module(rb.sample())["alpha"], loss_module._alpha)
