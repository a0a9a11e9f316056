import pytest
import torch
from tensordict import TensorDict

from torchrl_sds import ContextGoalDataset


def make(n=6):
    goals = TensorDict(
        observation=torch.randn(n, 3),
        nested=TensorDict(pos=torch.randn(n, 2), batch_size=[n]),
        batch_size=[n],
    )
    return ContextGoalDataset(torch.arange(n) % 3, goals)


def test_plain_tensor_goals_mean_observation():
    data = ContextGoalDataset(torch.randn(4, 2), torch.randn(4, 5))
    assert list(data.goals.keys()) == ["observation"]
    assert data.context_shape == torch.Size([2])


def test_from_tensordict_round_trip():
    data = make()
    td = data.goals.clone()
    td["ctx"] = data.contexts
    rebuilt = ContextGoalDataset.from_tensordict(td, context_key="ctx")
    assert (rebuilt.contexts == data.contexts).all()
    assert (rebuilt.goals == data.goals).all()
    with pytest.raises(KeyError, match="No context at 'context'"):
        ContextGoalDataset.from_tensordict(td)


def test_indexing():
    data = make()
    subset = data[data.contexts == 1]
    assert len(subset) == 2 and (subset.contexts == 1).all()
    torch.testing.assert_close(subset.goals["nested", "pos"], data.goals["nested", "pos"][[1, 4]])
    assert len(data[0]) == 1


def test_save_load(tmp_path):
    data = make()
    data.save(tmp_path / "goals")
    loaded = ContextGoalDataset.load(tmp_path / "goals")
    assert (loaded.contexts == data.contexts).all()
    assert (loaded.goals == data.goals).all()
    with pytest.raises(FileNotFoundError, match="No saved ContextGoalDataset"):
        ContextGoalDataset.load(tmp_path / "missing")


def test_save_never_overwrites_by_accident(tmp_path):
    first, second = make(), make()[:2]
    first.save(tmp_path / "goals")
    with pytest.raises(FileExistsError, match="exists and is not empty"):
        second.save(tmp_path / "goals")
    assert len(ContextGoalDataset.load(tmp_path / "goals")) == len(first)  # untouched
    second.save(tmp_path / "goals", overwrite=True)
    assert len(ContextGoalDataset.load(tmp_path / "goals")) == 2


def test_to_device(device):
    moved = make().to(device)
    assert moved.contexts.device == device
    assert moved.goals["nested", "pos"].device == device


@pytest.mark.parametrize(
    "contexts, goals, error, match",
    [
        (torch.zeros(0), torch.zeros(0, 3), ValueError, "at least one example"),
        (torch.zeros(3), torch.zeros(4, 3), ValueError, "3 contexts but goals of batch size"),
        (
            torch.tensor([0.0, float("nan")]),
            torch.zeros(2, 3),
            ValueError,
            "contexts: 1 of 2 rows hold non-finite.*\\[1\\]",
        ),
        (
            torch.zeros(2),
            torch.tensor([[0.0], [float("inf")]]),
            ValueError,
            "goals\\['observation'\\]: 1 of 2 rows hold non-finite.*\\[1\\]",
        ),
        (torch.zeros(2, dtype=torch.bool), torch.zeros(2, 3), TypeError, "floating point or integer"),
        ([0, 1], torch.zeros(2, 3), TypeError, "torch.Tensor"),
        (torch.tensor(1), torch.zeros(1, 3), ValueError, "scalar"),
        (torch.zeros(2), {"observation": torch.zeros(2)}, TypeError, "TensorDict or a torch.Tensor"),
    ],
)
def test_bad_input_is_named(contexts, goals, error, match):
    with pytest.raises(error, match=match):
        ContextGoalDataset(contexts, goals)


@pytest.mark.parametrize("damage", ["truncated", "one_byte_changed", "deleted"])
def test_a_damaged_saved_folder_is_refused_naming_the_file(tmp_path, damage):
    ContextGoalDataset(torch.arange(100), torch.randn(100, 4)).save(tmp_path / "goals")
    file = next((tmp_path / "goals").rglob("observation.memmap"))
    data = file.read_bytes()
    if damage == "truncated":
        file.write_bytes(data[: len(data) // 2])
    elif damage == "one_byte_changed":
        file.write_bytes(data[:10] + bytes([data[10] ^ 1]) + data[11:])
    else:
        file.unlink()
    message = {
        "truncated": "truncated or corrupt \\(800 bytes where 1600",
        "one_byte_changed": "bytes changed",
        "deleted": "is missing",
    }[damage]
    with pytest.raises(ValueError, match=f"observation.memmap.*{message}.*save the goal examples again"):
        ContextGoalDataset.load(tmp_path / "goals")
