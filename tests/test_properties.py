"""Property-based tests (hypothesis): over random specs, batch shapes, ratios, dtypes and
context shapes, SDSTransform either returns a batch with every documented property or raises
one of our errors naming what is at fault; never an opaque torch error, never silent garbage."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from tensordict.utils import unravel_key
from test_transform import ACTION_SPECS, GOAL_CONTEXTS, assert_sds_semantics, make_dynamics, make_goal_data
from torchrl.data import (
    LazyTensorStorage,
    RandomSampler,
    SamplerWithoutReplacement,
    SliceSampler,
    TensorDictReplayBuffer,
)

from torchrl_sds import REWARD_SCHEMES, ContextGoalDataset, SDSReplayBuffer, SDSTransform

PROPERTY_SETTINGS = settings(
    max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
batch_shapes = st.lists(st.integers(1, 4), min_size=1, max_size=3)
dtypes = st.sampled_from([torch.float32, torch.float64])


def goal_data(dtype, vector_contexts: bool) -> ContextGoalDataset:
    """test_transform's goal examples in ``dtype``, with scalar or 2-vector contexts."""
    contexts = torch.stack([GOAL_CONTEXTS.float(), -GOAL_CONTEXTS.float()], -1) if vector_contexts else GOAL_CONTEXTS
    return make_goal_data(contexts, dtype)


def dynamics(batch_shape, kind, dtype):
    data = make_dynamics(math.prod(batch_shape), kind).reshape(batch_shape)
    for key in ("observation", ("next", "observation")):
        data[key] = data[key].to(dtype)
    return data


@PROPERTY_SETTINGS
@given(
    kind=st.sampled_from(sorted(ACTION_SPECS)),
    batch_shape=batch_shapes,
    ratio=st.floats(0.0, 1.0),
    reward_scheme=st.sampled_from(sorted(REWARD_SCHEMES)),
    dtype=dtypes,
    vector_contexts=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_valid_input_gives_documented_batches(kind, batch_shape, ratio, reward_scheme, dtype, vector_contexts, seed):
    torch.manual_seed(seed)
    transform = SDSTransform(
        goal_data(dtype, vector_contexts),
        action_spec=ACTION_SPECS[kind](),
        fictitious_ratio=ratio,
        reward_scheme=reward_scheme,
    )
    batch = transform(dynamics(batch_shape, kind, dtype))
    assert_sds_semantics(batch, transform, kind, batch_shape)
    assert batch["observation"].dtype == dtype
    assert batch["context"].shape == (*batch_shape, *transform.goal_data.context_shape)


# (what is corrupted, how, and what our error message must name)
CORRUPTIONS = {
    "observation dtype": (lambda d: d.set("observation", d["observation"].to(torch.float16)), r"dtype"),
    "observation shape": (lambda d: d.set("observation", d["observation"][..., :2]), r"'observation' has shape"),
    "next observation missing": (lambda d: d.exclude(("next", "observation")), r"\('next', 'observation'\)"),
    "action missing": (lambda d: d.exclude("action"), r"'action'"),
    "action shape": (lambda d: d.set("action", torch.cat([d["action"], d["action"]], -1)), r"'action' has shape"),
}


@PROPERTY_SETTINGS
@given(
    kind=st.sampled_from(["bounded", "unbounded"]),
    batch_shape=batch_shapes,
    ratio=st.floats(0.0, 1.0),
    corruption=st.sampled_from(sorted(CORRUPTIONS)),
)
def test_bad_batch_raises_our_error(kind, batch_shape, ratio, corruption):
    corrupt, names = CORRUPTIONS[corruption]
    transform = SDSTransform(goal_data(torch.float32, False), action_spec=ACTION_SPECS[kind](), fictitious_ratio=ratio)
    with pytest.raises((KeyError, ValueError), match=names) as error:
        transform(corrupt(dynamics(batch_shape, kind, torch.float32)))
    assert "torchrl_sds" in str(error.traceback[-1].path)  # raised by our checks, not inside torch


@PROPERTY_SETTINGS
@given(ratio=st.one_of(st.floats(max_value=-1e-9), st.floats(min_value=1 + 1e-9), st.just(float("nan"))))
def test_ratio_outside_unit_interval_is_refused(ratio):
    with pytest.raises(ValueError, match=r"fictitious_ratio must be in \[0, 1\]"):
        SDSTransform(goal_data(torch.float32, False), action_spec=ACTION_SPECS["bounded"](), fictitious_ratio=ratio)


@PROPERTY_SETTINGS
@given(
    kind=st.sampled_from(sorted(ACTION_SPECS)),
    n=st.integers(2, 40),
    data=st.data(),
    entry=st.sampled_from(["observation", "next_observation", "action"]),
    path=st.sampled_from(["transform", "sds_replay_buffer"]),
)
def test_extend_refuses_any_corrupt_rows_naming_them(kind, n, data, entry, path):
    """NaN or inf states, and actions outside the spec, at any rows: our error, with their count and rows."""
    rows = sorted(data.draw(st.sets(st.integers(0, n - 1), min_size=1, max_size=n)))
    dynamics = make_dynamics(n, kind)
    if entry == "action":
        action = dynamics["action"]
        if kind == "bounded":
            action[rows] = data.draw(st.sampled_from([float("nan"), 1.5, -7.0]))
        elif kind == "unbounded":
            action[rows] = data.draw(st.sampled_from([float("nan"), float("inf")]))
        elif kind == "categorical":
            action[rows] = data.draw(st.sampled_from([-1, 4, 9]))
        else:
            action[rows] = data.draw(st.booleans())  # all hot or none
        key = "'action'"
    else:
        where = "observation" if entry == "observation" else ("next", "observation")
        dynamics[where][rows, data.draw(st.integers(0, 2))] = data.draw(st.sampled_from([float("nan"), float("inf")]))
        key = "'observation'" if entry == "observation" else r"\('next', 'observation'\)"
    transform = SDSTransform(goal_data(torch.float32, False), action_spec=ACTION_SPECS[kind]())
    storage = LazyTensorStorage(n)
    buffer = (
        TensorDictReplayBuffer(storage=storage, transform=transform)
        if path == "transform"
        else SDSReplayBuffer(transform, storage=storage)
    )
    with pytest.raises(ValueError, match=rf"{key}: {len(rows)} of {n} rows .*the first: \[{rows[0]}") as error:
        buffer.extend(dynamics)
    assert "torchrl_sds" in str(error.traceback[-1].path)
    assert len(buffer) == 0


@PROPERTY_SETTINGS
@given(
    kind=st.sampled_from(sorted(ACTION_SPECS)),
    ratio=st.floats(0.0, 1.0),
    batch_size=st.integers(1, 40),
    separate=st.booleans(),
    sampler=st.sampled_from(["random", "without_replacement", "slices"]),
    slice_len=st.integers(1, 8),
    seed=st.integers(0, 2**16),
)
def test_sds_replay_buffer_takes_any_batch_size(kind, ratio, batch_size, separate, sampler, slice_len, seed):
    """Any sampler TorchRL ships that the fast path accepts, any batch size: the exact split, or our error."""
    torch.manual_seed(seed)
    samplers = {
        "random": lambda: RandomSampler(),
        "without_replacement": lambda: SamplerWithoutReplacement(),
        "slices": lambda: SliceSampler(slice_len=slice_len, traj_key="episode"),
    }
    transform = SDSTransform(
        goal_data(torch.float32, False),
        action_spec=ACTION_SPECS[kind](),
        fictitious_ratio=ratio,
        separate_actor_batch=separate,
    )
    buffer = SDSReplayBuffer(transform, storage=LazyTensorStorage(128), sampler=samplers[sampler]())
    dynamics = make_dynamics(128, kind)
    dynamics["episode"] = torch.arange(128) // 16
    buffer.extend(dynamics)
    if separate and batch_size % 2:
        with pytest.raises(ValueError, match=f"must be even, got {batch_size}"):
            buffer.sample(batch_size)
        return
    assert_sds_semantics(buffer.sample(batch_size).exclude("episode"), transform, kind, (batch_size,))


names = st.sampled_from(["c", "goal", "ctx_1"])
nested_keys = st.one_of(names, st.tuples(st.sampled_from(["agent", "obs"]), names))


@PROPERTY_SETTINGS
@given(
    context_key=nested_keys,
    fictitious_key=nested_keys,
    action_key=nested_keys,
    batch_shape=batch_shapes,
    ratio=st.floats(0.0, 1.0),
    separate=st.booleans(),
)
def test_any_keys_are_written_where_asked(context_key, fictitious_key, action_key, batch_shape, ratio, separate):
    """Nested or plain keys of the user's choice: SDS writes there and nowhere else, or refuses clearly."""
    keys = {context_key, fictitious_key, action_key}
    transform_keys = dict(context=context_key, fictitious=fictitious_key, action=action_key)
    numel = math.prod(batch_shape)
    data = dynamics(batch_shape, "bounded", torch.float32)
    action = data.pop("action")
    assume(len(keys) == 3)  # distinct keys (a collision is the user's error, tested elsewhere)
    data[action_key] = action
    transform = SDSTransform(
        goal_data(torch.float32, False),
        action_spec=ACTION_SPECS["bounded"](),
        fictitious_ratio=ratio,
        separate_actor_batch=separate,
    ).set_keys(**transform_keys)
    if separate and numel % 2:
        with pytest.raises(ValueError, match="must be even"):
            transform(data)
        return
    batch = transform(data)
    flat = batch.reshape(-1)
    critic_rows = numel // 2 if separate else numel
    assert int(flat[fictitious_key].sum()) == round(ratio * critic_rows)
    assert flat[context_key].shape == (numel,) and flat["next", context_key].shape == (numel,)
    assert flat[action_key].shape == (numel, 3)
    # the keys written are the ones asked for (and the actor batch's mask), no other
    written = {unravel_key(key) for key in batch.keys(True, True)} - {unravel_key(k) for k in data.keys(True, True)}
    asked = {context_key, ("next", context_key), fictitious_key} | ({"is_actor_batch"} if separate else set())
    assert written == {unravel_key(key) for key in asked}
    is_fictitious = flat[fictitious_key]
    assert (flat[action_key][is_fictitious] == transform.action_space.fictitious((int(is_fictitious.sum()),))).all()
