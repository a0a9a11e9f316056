"""Every private name of torch, TorchRL and tensordict that the core uses, pinned: each test fails
when upstream renames it or changes what the core relies on (the list: docs/upstream.md)."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import LazyTensorStorage, ListStorage, RandomSampler, RoundRobinWriter, TensorDictReplayBuffer
from torchrl.data.replay_buffers.storages.utils import _get_default_collate
from torchrl.envs import Compose

from torchrl_sds import files

ROOT = Path(__file__).parents[1]
# The buffer's own state that SDSReplayBuffer reads from its TorchRL base class.
BUFFER_PRIVATES = {
    "_sample",
    "_storage",
    "_sampler",
    "_writer",
    "_transform",
    "_sample_unit",
    "_collate_fn",
    "_replay_lock",
    "_write_lock",
}


def private_attributes_read(path: Path, owner: str) -> set[str]:
    """The ``owner._name`` attributes a module reads and never assigns itself."""
    tree = ast.parse(path.read_text())
    read, assigned = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            if isinstance(node.value, ast.Name) and node.value.id == owner:
                (assigned if isinstance(node.ctx, ast.Store) else read).add(node.attr)
        if isinstance(node, ast.FunctionDef):
            assigned.add(node.name)
    return read - assigned


def test_sds_replay_buffer_reads_only_the_pinned_privates_of_its_base_class():
    assert private_attributes_read(ROOT / "torchrl_sds" / "buffer.py", "self") == BUFFER_PRIVATES - {"_sample"}
    assert "super()._sample(" in (ROOT / "torchrl_sds" / "buffer.py").read_text()


def make_buffer(**kwargs) -> TensorDictReplayBuffer:
    storage, sampler, writer = LazyTensorStorage(10), RandomSampler(), RoundRobinWriter()
    buffer = TensorDictReplayBuffer(storage=storage, sampler=sampler, writer=writer, **kwargs)
    buffer.extend(TensorDict(x=torch.arange(10.0), batch_size=[10]))
    return buffer


def test_the_buffer_holds_what_it_was_given_under_the_pinned_names():
    buffer = make_buffer()
    assert type(buffer._storage) is LazyTensorStorage and type(buffer._sampler) is RandomSampler
    assert type(buffer._writer) is RoundRobinWriter and hasattr(buffer._writer, "tracks_generations")
    assert isinstance(buffer._transform, Compose) and len(buffer._transform) == 0
    assert buffer._sample_unit is None
    for lock in (buffer._replay_lock, buffer._write_lock):
        with lock:  # context managers, as the fast path takes them
            pass


@pytest.mark.parametrize("storage", [LazyTensorStorage(10), ListStorage(10)])
def test_the_default_collate_function_is_the_one_get_default_collate_returns(storage):
    buffer = TensorDictReplayBuffer(storage=storage)
    assert buffer._collate_fn is _get_default_collate(storage)


def test_the_base_class_sample_draws_batch_size_rows_and_returns_them_with_their_info():
    torch.manual_seed(0)
    rows, info = make_buffer()._sample(4)
    assert rows.batch_size == torch.Size([4]) and rows["x"].tolist() == info["index"].tolist()


def test_a_modules_forward_hooks_are_the_dict_register_forward_hook_fills():
    module = nn.Linear(2, 2)
    assert not module._forward_hooks
    module.register_forward_hook(lambda *args: None)
    assert len(module._forward_hooks) == 1


def test_tensordict_memmap_names_its_type_as_the_safe_reader_expects(tmp_path):
    TensorDict(x=torch.zeros(3), batch_size=[3]).memmap(tmp_path / "data")
    meta = json.loads((tmp_path / "data" / "meta.json").read_text())
    assert meta["_type"] == files._TENSORDICT_TYPE


def test_new_unsafe_is_pinned_where_the_transform_uses_it():
    assert "TensorDict._new_unsafe(" in (ROOT / "torchrl_sds" / "transform.py").read_text()
    source = (ROOT / "tests" / "test_transform.py").read_text()
    assert "def test_upstream_new_unsafe_builds_what_the_checked_constructor_builds" in source
