"""SDSLoss: each term of a stock loss reduced over its own rows, the actor's never over a+."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from test_losses import ACTION_SPECS, OBS_DIM, continuous_nets, make_loss, sds_buffer
from torchrl.data import LazyTensorStorage, OneHot, TensorDictReplayBuffer
from torchrl.modules import MLP, OneHotCategorical, ProbabilisticActor
from torchrl.objectives import BCLoss, CQLLoss, DiscreteIQLLoss, LossModule, SACLoss, SoftUpdate

from torchrl_sds import ContextGoalDataset, SDSLoss, SDSTransform
from torchrl_sds.loss import ACTOR_TERMS

LOSSES = list(ACTION_SPECS)


def batch_and_losses(name, **transform_kwargs):
    rb, spec = sds_buffer(ACTION_SPECS[name](), batch_size=64, **transform_kwargs)
    return rb.sample(), make_loss(name, spec)


def seeded(module, batch, seed=1):
    torch.manual_seed(seed)  # CQL's terms sample actions: the same draws for every call
    return module(batch.clone())


@pytest.mark.parametrize("name", LOSSES)
def test_output_has_the_wrapped_modules_entries(name):
    batch, loss_module = batch_and_losses(name)
    stock_keys = set(seeded(loss_module, batch).keys())
    wrapped = seeded(SDSLoss(loss_module), batch)
    assert set(wrapped.keys()) == stock_keys
    assert all(wrapped[key].shape == () for key in wrapped.keys() if key.startswith("loss_"))


@pytest.mark.parametrize("name", LOSSES)
def test_actor_terms_average_relabelled_rows_and_the_others_all_rows(name):
    batch, loss_module = batch_and_losses(name)
    relabelled = ~batch["is_fictitious"]
    per_row = seeded(SDSLoss(loss_module), batch)  # reduction="none" inside; set it to compare
    loss_module.reduction = "none"
    rows = seeded(loss_module, batch)
    loss_module.reduction = "mean"
    for key in (k for k in per_row.keys() if k.startswith("loss_") and rows[k].ndim):
        expected = rows[key][relabelled].mean() if key in ACTOR_TERMS else rows[key].mean()
        torch.testing.assert_close(per_row[key], expected, msg=key)


@pytest.mark.parametrize("name", LOSSES)
def test_the_critic_terms_equal_the_stock_modules(name):
    """loss_qvalue, loss_value and loss_cql mix fictitious and relabelled rows: never masked."""
    batch, loss_module = batch_and_losses(name)
    stock = seeded(loss_module, batch)
    wrapped = seeded(SDSLoss(loss_module), batch)
    critic_terms = [k for k in stock.keys() if k.startswith("loss_") and k not in ACTOR_TERMS]
    assert critic_terms
    for key in critic_terms:
        torch.testing.assert_close(wrapped[key], stock[key], msg=key)


@pytest.mark.parametrize("name", ["iql", "cql", "discrete_iql"])
def test_row_i_of_the_actor_term_depends_on_row_i_only(name):
    batch, loss_module = batch_and_losses(name)
    loss_module.reduction = "none"
    wrapped = SDSLoss(loss_module)  # reduction "none": per-row terms, zero outside their rows
    before = seeded(wrapped, batch)["loss_actor"]
    assert (before[batch["is_fictitious"]] == 0).all() and (before[~batch["is_fictitious"]] != 0).all()
    changed = batch.clone()
    row = int((~batch["is_fictitious"]).nonzero()[0])
    changed["observation"][row] += 1.0
    after = seeded(wrapped, changed)["loss_actor"]
    others = torch.arange(len(batch)) != row
    torch.testing.assert_close(after[others], before[others])
    assert after[row] != before[row]


@pytest.mark.parametrize("name", LOSSES)
def test_a_separate_actor_batch_gives_each_term_its_own_batch(name):
    batch, loss_module = batch_and_losses(name, separate_actor_batch=True)
    half = len(batch) // 2
    assert batch["is_actor_batch"][half:].all() and not batch["is_actor_batch"][:half].any()
    assert not batch["is_fictitious"][half:].any()
    stock = set(seeded(loss_module, batch).keys())
    wrapped = seeded(SDSLoss(loss_module), batch)
    assert set(wrapped.keys()) == stock
    # each term on its own batch alone, as the stock module computes it: bit for bit
    loss_module.reduction = "mean"  # SDSLoss set it to "none"
    torch.manual_seed(1)
    critic_batch, actor_batch = batch[:half].clone(), batch[half:].clone()
    if name == "cql":  # only the kept terms, each drawing its random actions in the wrapper's order
        critic = {"loss_qvalue": loss_module.q_loss(critic_batch)[0], "loss_cql": loss_module.cql_loss(critic_batch)[0]}
        actor = {"loss_actor_bc": loss_module.actor_bc_loss(actor_batch)[0]}
        actor["loss_actor"], metadata = loss_module.actor_loss(actor_batch)
        actor["loss_alpha"], _ = loss_module.alpha_loss(metadata, mask_tensordict=actor_batch)
    else:  # IQL's terms draw nothing: the whole module on each batch, what the wrapper computed before
        critic, actor = loss_module(critic_batch), loss_module(actor_batch)
    for key in (k for k in wrapped.keys() if k.startswith("loss_")):
        expected = actor[key] if key in ACTOR_TERMS else critic[key]
        torch.testing.assert_close(wrapped[key], expected, rtol=0, atol=0, msg=key)
    loss_module.reduction = "none"  # per-row terms: each is zero outside its own batch
    per_row = seeded(SDSLoss(loss_module), batch)
    assert per_row.batch_size == batch.batch_size and (per_row["loss_qvalue"][half:] == 0).all()
    if "loss_actor" in per_row.keys():
        assert (per_row["loss_actor"][:half] == 0).all() and (per_row["loss_actor"][half:] != 0).all()


@pytest.mark.parametrize("reduction", ["mean", "sum"])
def test_the_wrapped_modules_reduction_is_kept(reduction):
    batch, loss_module = batch_and_losses("iql")
    loss_module.reduction = "none"
    rows = seeded(loss_module, batch)
    loss_module.reduction = reduction
    wrapped = seeded(SDSLoss(loss_module), batch)
    relabelled = ~batch["is_fictitious"]
    reduce = torch.mean if reduction == "mean" else torch.sum
    torch.testing.assert_close(wrapped["loss_actor"], reduce(rows["loss_actor"][relabelled]))
    torch.testing.assert_close(wrapped["loss_value"], reduce(rows["loss_value"]))


def test_attributes_and_parameters_are_the_wrapped_modules():
    _, loss_module = batch_and_losses("iql")
    wrapped = SDSLoss(loss_module)
    assert wrapped.actor_network_params is loss_module.actor_network_params
    assert wrapped.value_network is loss_module.value_network
    assert {id(p) for p in wrapped.parameters()} == {id(p) for p in loss_module.parameters()}
    assert set(wrapped.state_dict()) == {f"loss_module.{key}" for key in loss_module.state_dict()}
    updater = SoftUpdate(wrapped.loss_module, tau=0.5)
    target = loss_module.target_value_network_params.clone()
    with torch.no_grad():
        for p in loss_module.value_network_params.values(True, True):
            p.add_(1.0)
    updater.step()
    assert not torch.allclose(
        loss_module.target_value_network_params["module", "0", "weight"], target["module", "0", "weight"]
    )


def test_bad_input_is_refused_with_our_errors():
    batch, loss_module = batch_and_losses("iql")
    with pytest.raises(TypeError, match="LossModule"):
        SDSLoss(torch.nn.Linear(2, 2))
    with pytest.raises(TypeError, match="SDSLoss already"):
        SDSLoss(SDSLoss(loss_module))
    with pytest.raises(KeyError, match="no mask of fictitious rows at 'is_fictitious'"):
        SDSLoss(make_loss("iql", ACTION_SPECS["iql"]()))(batch.exclude("is_fictitious"))
    actor, qvalue, _ = continuous_nets(ACTION_SPECS["cql"]())
    with pytest.raises(ValueError, match="with_lagrange=False"):
        SDSLoss(CQLLoss(actor, qvalue, with_lagrange=True))


class ClonesTheActions(BCLoss):
    """A user's loss built on a stock TorchRL loss that SDSLoss does not support."""


@pytest.mark.parametrize(
    "make, name",
    [
        (lambda actor, qvalue: BCLoss(actor), "BCLoss"),
        (lambda actor, qvalue: ClonesTheActions(actor), r"ClonesTheActions \(a BCLoss\)"),
        (lambda actor, qvalue: SACLoss(actor, qvalue), "SACLoss"),
    ],
    ids=["bc", "bc_subclass", "sac"],
)
def test_a_torchrl_loss_it_cannot_reduce_per_row_is_refused(make, name):
    """BCLoss's per-row term is its actor's, but named loss_bc: it would be averaged over a+ too."""
    actor, qvalue, _ = continuous_nets(ACTION_SPECS["iql"]())
    with pytest.raises(
        TypeError,
        match=rf"loss_module: SDSLoss cannot reduce the terms of {name} over their own rows.*"
        r"supports IQLLoss, CQLLoss \(with with_lagrange=False\), DiscreteIQLLoss and DiscreteCQLLoss",
    ):
        SDSLoss(make(actor, qvalue))


class PerRowLoss(LossModule):
    """A user's loss written on LossModule: a per-row actor term, reduced as ``reduction`` asks."""

    def __init__(self):
        super().__init__()
        self.net = torch.nn.Linear(OBS_DIM, 1)
        self.reduction = "mean"

    def per_row(self, tensordict):
        return self.net(tensordict["observation"]).squeeze(-1) ** 2

    def forward(self, tensordict):
        loss = self.per_row(tensordict)
        return TensorDict(loss_actor=loss if self.reduction == "none" else loss.mean())


class AlwaysMeanLoss(PerRowLoss):
    """The same loss, but one that ignores ``reduction``: its actor term is always the mean."""

    def forward(self, tensordict):
        return TensorDict(loss_actor=self.per_row(tensordict).mean())


def test_a_custom_loss_with_per_row_terms_is_reduced_over_their_rows():
    batch, _ = batch_and_losses("iql")
    loss_module = PerRowLoss()
    expected = loss_module.per_row(batch)[~batch["is_fictitious"]].mean()
    torch.testing.assert_close(SDSLoss(loss_module)(batch)["loss_actor"], expected)


def test_a_custom_loss_that_ignores_reduction_is_refused_at_its_first_call():
    batch, _ = batch_and_losses("iql")
    wrapped = SDSLoss(AlwaysMeanLoss())  # a loss written on LossModule is judged by what it returns
    with pytest.raises(
        ValueError,
        match=r"AlwaysMeanLoss ignores `reduction`: with reduction='none' it returned 'loss_actor' of shape \(\), "
        r"not per-row terms of the batch shape \(64,\)",
    ):
        wrapped(batch)


@pytest.mark.parametrize("wrap", [False, True], ids=["stock", "sds_loss"])
def test_a_stock_update_puts_the_actors_mass_on_a_plus_unless_wrapped(wrap):
    """The collapse the wrapper prevents: with the actor averaged over every row, it learns a+."""
    num_actions, observation_dim = 4, 3
    data = TensorDict(
        observation=torch.randn(512, observation_dim),
        action=OneHot(num_actions, dtype=torch.long).rand((512,)),
        next=TensorDict(observation=torch.randn(512, observation_dim), batch_size=[512]),
        batch_size=[512],
    )
    goal_data = ContextGoalDataset(torch.randint(2, (64,)).float().unsqueeze(-1), torch.randn(64, observation_dim))
    sds = SDSTransform(goal_data, action_spec=OneHot(num_actions, dtype=torch.long), reward_scheme="minus_one_zero")
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(512), transform=sds, batch_size=128)
    rb.extend(data)
    spec, state = sds.augmented_action_spec, ["observation", "context"]

    def mlp(out_features):
        return MLP(in_features=observation_dim + 1, out_features=out_features, num_cells=[32])

    actor = ProbabilisticActor(
        TensorDictModule(mlp(num_actions + 1), in_keys=state, out_keys=["logits"]),
        in_keys=["logits"],
        spec=spec,
        distribution_class=OneHotCategorical,
    )
    qvalue = TensorDictModule(mlp(num_actions + 1), in_keys=state, out_keys=["state_action_value"])
    value = TensorDictModule(mlp(1), in_keys=state, out_keys=["state_value"])
    loss_module = DiscreteIQLLoss(actor, qvalue, value, action_space=spec, expectile=0.9, temperature=3.0)
    loss_module.make_value_estimator(gamma=0.9)
    updater = SoftUpdate(loss_module, tau=0.05)
    losses_of = SDSLoss(loss_module) if wrap else loss_module
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=3e-3)
    for _ in range(200):
        losses = losses_of(rb.sample())
        optimizer.zero_grad()
        (losses["loss_actor"] + losses["loss_qvalue"] + losses["loss_value"]).backward()
        optimizer.step()
        updater.step()
    states = TensorDict(
        observation=data["observation"], context=goal_data.contexts[:1].expand(512, 1), batch_size=[512]
    )
    with loss_module.actor_network_params.to_module(loss_module.actor_network):
        p_a_plus = loss_module.actor_network.get_dist(states).probs[:, -1].mean()
    # from 0.2 (uniform over five actions) at initialization
    if wrap:
        assert p_a_plus < 0.1
    else:
        assert p_a_plus > 0.5


def test_a_subclass_whose_forward_adds_a_term_keeps_it_with_a_separate_actor_batch():
    from torchrl.objectives import IQLLoss

    class WithExtraTerm(IQLLoss):
        def forward(self, tensordict):
            out = super().forward(tensordict)
            out["loss_extra"] = out["loss_qvalue"] * 0 + 1.0
            return out

    batch, stock = batch_and_losses("iql", separate_actor_batch=True)
    loss_module = WithExtraTerm(stock.actor_network, stock.qvalue_network, stock.value_network)
    wrapped = seeded(SDSLoss(loss_module), batch)
    assert "loss_extra" in wrapped.keys() and wrapped["loss_extra"] == 1.0
