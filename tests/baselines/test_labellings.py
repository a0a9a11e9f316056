"""The registry of labellings: every name builds a buffer the same networks can learn from."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from sds_paper.baselines import LABELLINGS, make_labelling
from torchrl_sds.suite import ACTION_SPECS, LoadedTask
from torchrl_sds.tasks import OriginalTask, make_task

BATCH = 8
#: The labellings whose networks never see the context.
BLIND = ("context_agnostic", "sds_blind")


@pytest.fixture(scope="module")
def loaded():
    task = make_task("four_rooms", "UMaze")
    num = 600
    xy = task.maze.sample_free_xy(num, torch.Generator().manual_seed(0))
    state = torch.cat([xy, torch.zeros(num, 2)], -1)
    play = TensorDict(
        observation=state,
        action=torch.rand(num, 2) * 2 - 1,
        episode=torch.arange(num) // 100,
        step=torch.arange(num) % 100,
        next=TensorDict(observation=state.roll(-1, 0), batch_size=[num]),
        batch_size=[num],
    )
    return LoadedTask(task, "UMaze", play, task.goal_examples(state, generator=torch.Generator().manual_seed(1)))


def test_sds_is_the_default_entry():
    assert next(iter(LABELLINGS)) == "sds"


@pytest.mark.parametrize("name", list(LABELLINGS))
def test_every_labelling_gives_batches_the_networks_read(loaded, name):
    labelling = make_labelling(name, loaded, batch_size=BATCH, fit_steps=5, hidden=8)
    batch = labelling.buffer.sample()
    if labelling.goal_module is not None:  # goal prediction: the policy's goal from the context
        goal = labelling.goal_module(TensorDict(context=loaded.goal_data.contexts[:3], batch_size=[3]))
        state_dims = loaded.play["observation"].shape[-1]
        goal_dims = state_dims if name == "goal_prediction_state" else 2  # a whole state, a position
        assert goal["desired_goal"].shape == (3, goal_dims)
    batch = labelling.conditioning(batch)
    rows = BATCH * (2 if name in ("sds", "sds_blind") else 1)  # SDS: the actor's batch after the critic's
    real = ACTION_SPECS["point"]
    assert batch.shape == (rows,)
    assert batch["action"].shape[-1] == labelling.action_spec(real).shape[-1]
    assert (labelling.action_space is not None) == (name in ("sds", "sds_blind"))
    assert batch["context_features"].shape[0] == rows
    assert batch["context_features"].any() == (name not in BLIND)  # blind: zeros
    assert {("next", "reward"), ("next", "done"), ("next", "terminated")} <= set(batch.keys(True, True))
    assert labelling.description


def test_context_agnostic_rewards_the_original_goal_whatever_the_context(loaded):
    torch.manual_seed(0)
    labelling = make_labelling("context_agnostic", loaded, batch_size=len(loaded.play), reward_scheme="zero_one")
    batch = labelling.buffer.sample()
    original = OriginalTask(loaded.task.maze)
    reached = original.success(batch["next", "observation"][:, :2], original.target)
    assert reached.any() and not reached.all()  # the data reach the original goal now and then
    assert torch.equal(batch["next", "reward"].squeeze(-1), reached.float())
    assert torch.equal(batch["next", "terminated"].squeeze(-1), reached)
    # the four_rooms contexts play no part in it: a room's own states earn nothing
    in_own_room = loaded.task.success(batch["next", "observation"][:, :2], batch["context"])
    assert (in_own_room & ~reached).any() and not batch["next", "reward"].squeeze(-1)[in_own_room & ~reached].any()


def test_an_unknown_name_is_refused(loaded):
    with pytest.raises(ValueError, match="Unknown labelling 'sdss'; expected one of \\['sds', "):
        make_labelling("sdss", loaded)
