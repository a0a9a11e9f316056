import pytest
import torch
from torchrl.data import (
    Binary,
    Bounded,
    Categorical,
    Composite,
    MultiCategorical,
    MultiOneHot,
    OneHot,
    Unbounded,
)
from torchrl.modules import TanhNormal

from torchrl_sds import FICTITIOUS_FLAG, AugmentedActionSpace

SPECS = {
    "bounded": lambda: Bounded(torch.tensor([-2.0, 0.5]), torch.tensor([2.0, 3.0]), shape=(2,)),
    "unbounded": lambda: Unbounded(shape=(3,)),
    "categorical": lambda: Categorical(5),
    "one_hot": lambda: OneHot(5),
}


@pytest.mark.parametrize("name", SPECS)
@pytest.mark.parametrize("batch_shape", [(), (7,), (2, 3)])
def test_embed_split_round_trip(name, batch_shape):
    space = AugmentedActionSpace(SPECS[name]())
    real = space.base_spec.rand(batch_shape)
    augmented = space.embed(real)
    assert space.spec.is_in(augmented)
    back, is_fictitious = space.split(augmented)
    torch.testing.assert_close(back, real.to(back.dtype))
    assert is_fictitious.shape == torch.Size(batch_shape)
    assert not is_fictitious.any()


@pytest.mark.parametrize("name", SPECS)
@pytest.mark.parametrize("batch_shape", [(), (4,), (2, 3)])
def test_fictitious_action_is_in_spec_and_recognised(name, batch_shape):
    space = AugmentedActionSpace(SPECS[name]())
    a_plus = space.fictitious(batch_shape)
    assert a_plus.shape == torch.Size([*batch_shape, *space.spec.shape])
    assert space.spec.is_in(a_plus)
    real, is_fictitious = space.split(a_plus)
    assert is_fictitious.all()
    assert space.base_spec.is_in(real)


def test_continuous_layout():
    space = AugmentedActionSpace(SPECS["bounded"]())
    assert space.spec.shape == torch.Size([3])
    torch.testing.assert_close(space.spec.space.low, torch.tensor([-2.0, 0.5, -1.0]))
    torch.testing.assert_close(space.spec.space.high, torch.tensor([2.0, 3.0, 1.0]))
    # real actions: 0 in the extra channel; a+: the zero action clamped into the bounds
    torch.testing.assert_close(space.embed(torch.tensor([1.0, 1.0])), torch.tensor([1.0, 1.0, 0.0]))
    torch.testing.assert_close(space.fictitious(), torch.tensor([0.0, 0.5, FICTITIOUS_FLAG]))


def test_a_plus_has_a_finite_tanh_log_prob_where_a_bound_has_none():
    """Why FICTITIOUS_FLAG sits inside the bounds: TorchRL clips TanhNormal.log_prob at a bound."""
    actor = TanhNormal(loc=torch.zeros(3), scale=torch.full((3,), 0.5), low=-1.0, high=1.0)
    at_flag = actor.log_prob(torch.tensor([FICTITIOUS_FLAG, 0.0, 0.0]))
    at_bound = actor.log_prob(torch.tensor([1.0, 0.0, 0.0]))
    assert -2.0 < at_flag.item() < 0.0
    assert at_bound.item() < -50.0


def test_discrete_layouts():
    categorical = AugmentedActionSpace(Categorical(5))
    assert categorical.spec.space.n == 6
    assert categorical.fictitious().item() == 5
    one_hot = AugmentedActionSpace(OneHot(5))
    assert one_hot.spec.shape == torch.Size([6])
    assert one_hot.fictitious().long().argmax().item() == 5
    assert one_hot.embed(torch.nn.functional.one_hot(torch.tensor(2), 5).bool())[-1] == 0


def test_batched_spec_keeps_leading_dims():
    space = AugmentedActionSpace(Bounded(-1.0, 1.0, shape=(4, 2)))
    assert space.spec.shape == torch.Size([4, 3])
    assert space.fictitious((5,)).shape == torch.Size([5, 4, 3])


def test_composite_spec_is_read_at_action_key():
    spec = Composite(agent=Composite(act=Bounded(-1.0, 1.0, shape=(2,))))
    space = AugmentedActionSpace(spec, action_key=("agent", "act"))
    assert space.spec.shape == torch.Size([3])
    with pytest.raises(KeyError, match="no entry 'action'"):
        AugmentedActionSpace(spec)


@pytest.mark.parametrize(
    "spec",
    [
        Binary(3),
        MultiCategorical([2, 3]),
        MultiOneHot([2, 3]),
        Bounded(0, 5, shape=(2,), dtype=torch.int64),
        Unbounded(shape=(2,), dtype=torch.int64),
    ],
    ids=lambda s: type(s).__name__,
)
def test_unsupported_specs_raise(spec):
    with pytest.raises(TypeError, match="Unsupported action spec"):
        AugmentedActionSpace(spec)


def test_check_names_key_and_problem():
    space = AugmentedActionSpace(Bounded(-1.0, 1.0, shape=(2,)))
    with pytest.raises(ValueError, match="'act'.*shape"):
        space.check(torch.zeros(4, 3), "act")
    with pytest.raises(TypeError, match="floating point"):
        space.check(torch.zeros(4, 2, dtype=torch.long))
    with pytest.raises(TypeError, match="integer"):
        AugmentedActionSpace(Categorical(3)).check(torch.zeros(4))


@pytest.mark.parametrize("name", SPECS)
@pytest.mark.parametrize("batch_shape", [(), (7,), (2, 3)])
def test_the_canonical_reading_is_the_identity_on_the_datas_actions(name, batch_shape):
    space = AugmentedActionSpace(SPECS[name]())
    real = space.embed(space.base_spec.rand(batch_shape))
    a_plus = space.fictitious(batch_shape)
    for action in (real, a_plus):
        canonical = space.canonical(action)
        assert canonical.dtype == action.dtype and torch.equal(canonical, action)  # bit for bit


@pytest.mark.parametrize("batch_shape", [(), (5,), (2, 3)])
@pytest.mark.parametrize(
    "flag, is_a_plus",
    [(0.0, False), (0.25, False), (0.2501, True), (0.5, True), (1.0, True), (-1.0, False), (0.1, False)],
)
def test_the_canonical_reading_takes_an_action_as_the_env_does(batch_shape, flag, is_a_plus):
    space = AugmentedActionSpace(SPECS["bounded"]())
    real = space.base_spec.rand(batch_shape)
    action = torch.cat([real, torch.full((*batch_shape, 1), flag)], -1)
    canonical = space.canonical(action)
    assert (space.is_fictitious(action) == is_a_plus).all()
    assert (space.split(action)[1] == is_a_plus).all()  # the env's reading (AugmentedActionTransform)
    expected = space.fictitious(batch_shape) if is_a_plus else space.embed(real)
    assert torch.equal(canonical, expected)
    assert (space.canonical(canonical) == canonical).all()  # a fixed point


def test_gradients_reach_the_real_channels_of_a_real_action_and_none_reach_its_flag():
    space = AugmentedActionSpace(SPECS["bounded"]())
    action = torch.tensor([[0.3, 1.0, 0.1], [0.0, 1.0, 0.4]], requires_grad=True)
    space.canonical(action).sum().backward()
    assert action.grad.tolist() == [[1.0, 1.0, 0.0], [0.0, 0.0, 0.0]]  # the second is a+: a constant


def test_canonical_action_writes_its_own_entry_and_refuses_to_overwrite_the_action():
    from tensordict import TensorDict

    from torchrl_sds import CanonicalAction

    space = AugmentedActionSpace(SPECS["bounded"]())
    action = torch.tensor([[0.3, 1.0, 0.4]])
    out = CanonicalAction(space)(TensorDict(action=action.clone(), batch_size=[1]))
    assert torch.equal(out["action"], action) and torch.equal(out["canonical_action"], space.fictitious((1,)))
    with pytest.raises(ValueError, match="in_key and out_key are both 'action'"):
        CanonicalAction(space, out_key="action")
