"""SDSReplayBuffer: SDS batches drawing only the relabelled rows, and the upstream sampling
behaviours its own ``_sample`` keeps, each checked against a stock buffer with ``transform=sds``."""

from __future__ import annotations

import pytest
import torch
from sds_testing import (
    ACTION_SPECS,
    assert_multi_agent_semantics,
    assert_sds_semantics,
    corrupt,
    make_dynamics,
    make_multi_agent_dynamics,
    make_multi_agent_transform,
    make_transform,
)
from tensordict import TensorDict
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.writers import TensorDictRoundRobinWriter
from torchrl.envs import Compose
from torchrl.envs.transforms import RenameTransform

from torchrl_sds import SDSReplayBuffer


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
        assert buffer._rows_are_gatherable() == (ndim == 1)  # the fast path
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
        assert buffer._rows_are_gatherable()  # else both batches would come from the storage's get path
        batches = []
        for gather in (buffer._rows_are_gatherable, lambda: False):
            buffer._rows_are_gatherable = gather
            torch.manual_seed(3)
            batches.append(buffer.sample(33))
        assert set(batches[0].keys(True, True)) == set(batches[1].keys(True, True))
        assert (batches[0] == batches[1]).all()

    @pytest.mark.parametrize("fast_path", [True, False])
    def test_draws_only_the_relabelled_rows(self, fast_path):
        buffer, _ = self.make(fictitious_ratio=0.75)
        assert buffer._rows_are_gatherable()
        if not fast_path:
            buffer._rows_are_gatherable = lambda: False
        drawn = []
        sample = buffer._sampler.sample
        buffer._sampler.sample = lambda storage, n: drawn.append(n) or sample(storage, n)
        assert buffer.sample(40).shape == (40,)
        assert drawn == [10]

    def test_other_transforms_run_on_the_drawn_rows(self):
        buffer, transform = self.make()
        buffer.append_transform(RenameTransform([("next", "reward")], ["stored_reward"], create_copy=True))
        assert not buffer._rows_are_gatherable()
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


@pytest.mark.parametrize("fast_path", [True, False], ids=["fast_path", "storage_get"])
def test_multi_agent_layout(fast_path):
    transform = make_multi_agent_transform()
    buffer = SDSReplayBuffer(transform, storage=LazyTensorStorage(32))
    buffer.extend(make_multi_agent_dynamics(32))
    assert buffer._rows_are_gatherable()
    if not fast_path:
        buffer._rows_are_gatherable = lambda: False
    assert_multi_agent_semantics(buffer.sample(10), transform, 10)


@pytest.mark.parametrize("kind", list(ACTION_SPECS))
@pytest.mark.parametrize("ratio", [0.0, 0.3, 1.0])
@pytest.mark.parametrize("batch_size", [2, 10])
def test_separate_actor_batch_is_an_exact_split(kind, ratio, batch_size):
    transform = make_transform(kind, fictitious_ratio=ratio, separate_actor_batch=True)
    buffer = SDSReplayBuffer(transform, storage=LazyTensorStorage(64))
    buffer.extend(make_dynamics(64, kind))
    assert_sds_semantics(buffer.sample(batch_size), transform, kind, (batch_size,))
    with pytest.raises(ValueError, match="must be even, got 7"):
        buffer.sample(7)


@pytest.mark.parametrize("kind, entry", [("bounded", "observation"), ("categorical", "action")])
def test_bad_data_is_refused_when_it_enters_the_buffer(kind, entry):
    buffer = SDSReplayBuffer(make_transform(kind), storage=LazyTensorStorage(16))
    with pytest.raises(ValueError, match=f"'{entry}': 2 of 16 rows.*the first: \\[3, 5\\]"):
        buffer.extend(corrupt(kind, entry))
    assert len(buffer) == 0
    with pytest.raises(ValueError, match=f"'{entry}'"):
        buffer.add(corrupt(kind, entry)[3])


@pytest.mark.parametrize("path", ["transform", "sds_replay_buffer"])
def test_empty_play_data_are_refused_when_they_enter(path):
    storage = LazyTensorStorage(16)
    transform = make_transform()
    buffer = (
        TensorDictReplayBuffer(storage=storage, transform=transform)
        if path == "transform"
        else SDSReplayBuffer(transform, storage=storage)
    )
    with pytest.raises(ValueError, match=r"The play data hold 0 transitions \(batch size \(0,\)\)"):
        buffer.extend(make_dynamics(0, "bounded"))


# (sample size, ratio, separate actor batch, message): each batch lacks goal or relabelled rows
TOO_SMALL = {
    "no_goal_row": (
        1,
        0.5,
        False,
        r"batch_size=1 at fictitious_ratio=0.5 gives 0 goal rows per batch \(round\(0.5 \* 1\) = 0\)",
    ),
    "no_goal_row_separate": (
        2,
        0.5,
        True,
        r"batch_size=2 with separate_actor_batch \(a critic batch of 1\) at fictitious_ratio=0.5 gives 0 goal rows "
        r"per batch \(round\(0.5 \* 1\) = 0\)",
    ),
    "no_relabelled_row": (
        2,
        0.9,
        False,
        r"batch_size=2 at fictitious_ratio=0.9 gives 0 relabelled rows per batch \(2 - round\(0.9 \* 2\) = 0\)",
    ),
}


@pytest.mark.parametrize("case", list(TOO_SMALL))
def test_a_batch_size_that_leaves_no_goal_or_relabelled_row(case):
    """Refused where a buffer's batch size is set; warned when only a sample's size shows it."""
    batch_size, ratio, separate, match = TOO_SMALL[case]
    transform = make_transform(fictitious_ratio=ratio, separate_actor_batch=separate)
    with pytest.raises(ValueError, match=match):
        SDSReplayBuffer(transform, storage=LazyTensorStorage(16), batch_size=batch_size)
    for buffer in (
        TensorDictReplayBuffer(storage=LazyTensorStorage(16), transform=transform, batch_size=batch_size),
        SDSReplayBuffer(transform, storage=LazyTensorStorage(16)),
    ):
        buffer.extend(make_dynamics(16, "bounded"))
        with pytest.warns(UserWarning, match=match):
            assert_sds_semantics(buffer.sample(batch_size), transform, "bounded", (batch_size,))


def mark_collated(rows: TensorDict) -> TensorDict:
    """A collate function whose work shows in the batch."""
    return rows.set("collated", torch.ones(rows.shape, dtype=torch.bool))


def mark_pinned(self, *args, **kwargs):
    """Stands for ``TensorDict.pin_memory`` (which needs an accelerator): marks what it pins."""
    return self.set("pinned", torch.ones(self.shape, dtype=torch.bool))


# What TensorDictReplayBuffer._sample does besides drawing rows, which SDSReplayBuffer._sample
# replaces: each setting brings one behaviour, and its path (fast: gathered from the storage).
UPSTREAM_BEHAVIOURS = {
    "default": ({}, True),
    "index_generations": ({"writer": lambda: TensorDictRoundRobinWriter(track_generations=True)}, True),
    "collate_fn": ({"collate_fn": lambda: mark_collated}, False),
    "collate_then_transforms": (
        {
            "collate_fn": lambda: mark_collated,
            "transform": lambda: RenameTransform(["collated"], ["seen_by_transform"], create_copy=True),
        },
        False,
    ),
    "pin_memory": ({"pin_memory": lambda: True}, True),
}


@pytest.mark.parametrize("behaviour", list(UPSTREAM_BEHAVIOURS))
@pytest.mark.parametrize("path", ["fast_path", "storage_get"])
def test_sampling_keeps_what_a_stock_buffer_does(behaviour, path, monkeypatch):
    """Fails when TorchRL's sampling gains or changes a behaviour that SDSReplayBuffer._sample,
    which replaces it, does not follow: batch entries, info entries, their shapes and dtypes."""
    monkeypatch.setattr(TensorDict, "pin_memory", mark_pinned)
    settings, fast_path_applies = UPSTREAM_BEHAVIOURS[behaviour]
    if path == "fast_path" and not fast_path_applies:
        pytest.skip("this behaviour goes through the storage's get")
    transform = make_transform()
    data = make_dynamics(64, "bounded")

    def make(buffer_type, *transforms):
        kwargs = {name: make_value() for name, make_value in settings.items() if name != "transform"}
        buffer = buffer_type(storage=LazyTensorStorage(64), transform=Compose(*transforms), **kwargs)
        buffer.extend(data)
        return buffer

    others = [settings["transform"]()] if "transform" in settings else []
    stock = make(TensorDictReplayBuffer, *others, transform)
    sds = make(lambda **kwargs: SDSReplayBuffer(transform, **kwargs), *others)
    assert sds._rows_are_gatherable() == fast_path_applies
    if path == "storage_get":
        sds._rows_are_gatherable = lambda: False
    (stock_batch, stock_info), (batch, info) = (buffer.sample(16, return_info=True) for buffer in (stock, sds))

    def layout(tensors):
        return {key: (value.shape, value.dtype) for key, value in tensors.items()}

    assert layout(batch.flatten_keys()) == layout(stock_batch.flatten_keys())
    assert layout(info) == layout(stock_info)
    assert_sds_semantics(batch.exclude("collated", "seen_by_transform", "pinned"), transform, "bounded", (16,))
    fict = batch["is_fictitious"]
    for key in info:  # the buffer's per-row info, zero in the goal rows
        assert (info[key][fict] == 0).all() and (batch[key] == info[key].reshape(16, -1).squeeze(-1)).all()
    if behaviour == "index_generations":
        relabelled_index = info["index"][~fict]
        assert (info["index_generation"][~fict] == sds._writer.generations_of(relabelled_index)).all()
    if behaviour.startswith("collate"):
        assert (batch["collated"] == ~fict).all()
    if behaviour == "collate_then_transforms":
        assert (batch["seen_by_transform"] == ~fict).all()
    if behaviour == "pin_memory":
        assert batch["pinned"].all() and stock_batch["pinned"].all()  # the batch, not only its rows


@pytest.mark.skipif(not torch.cuda.is_available(), reason="pinned memory needs an accelerator")
@pytest.mark.parametrize("fast_path", [True, False])
def test_pin_memory(fast_path):
    buffer = SDSReplayBuffer(make_transform(), storage=LazyTensorStorage(64), pin_memory=True)
    buffer.extend(make_dynamics(64, "bounded"))
    if not fast_path:
        buffer._rows_are_gatherable = lambda: False
    batch = buffer.sample(16)
    assert all(value.is_pinned() for value in batch.values(True, True))
