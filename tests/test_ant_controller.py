"""examples/ant_controller.py: it trains the ant's policy with SAC, resumes, and records how."""

from __future__ import annotations

import pytest
import torch
from conftest import load_script
from torchrl.data import Bounded

from torchrl_sds.tasks.ant import make_ant_actor


@pytest.fixture(scope="module")
def ant():
    return load_script("examples/ant_controller.py")


def test_training_resumes_from_its_checkpoint(ant, tmp_path):
    settings = dict(
        init_random_frames=200,
        frames_per_batch=100,
        updates_per_frame=0.1,
        batch_size=32,
        hidden=32,
        compile=False,
        eval_every=10**9,
        final_trials=2,
        trial_steps=5,
        traversal_steps_per_cell=2,
        checkpoint_every=200,
        buffer_size=1000,
        logger="",
        output_dir=str(tmp_path),
    )
    ant.main(ant.Config(frames=300, **settings))
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    assert state["frames"] == 300
    summary = ant.main(ant.Config(frames=500, **settings))
    assert summary["frames"] == 500
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=False)["frames"] == 500
    assert (tmp_path / "ant_controller.pt").exists() and summary["final"]["trials"] == 2


def test_traversal_is_timed_by_the_steps_per_cell(ant):
    cfg = ant.Config(traversal_steps_per_cell=2, hidden=16)
    actor = make_ant_actor(Bounded(-1.0, 1.0, shape=(8,)), hidden=16)
    result = ant.evaluate_traversal(cfg, actor, trials=2, seed=0)
    # Medium, from the central junction to the farthest cell: 7 cells, 1.5 x 2 x 7 = 21 steps allowed
    assert result["path_cells"] == 7 and result["trials"] == 2
    assert result["time_limit"] == 21 and result["longest_episode"] == 21
    assert result["success"] == 0.0 and result["steps_per_cell"] is None


def test_the_record_names_the_command_that_reproduces_the_run(ant):
    assert ant.command_line(ant.Config()) == "python examples/ant_controller.py"
    command = ant.command_line(ant.Config(device="cuda", frames=1000))
    assert command == "python examples/ant_controller.py --frames 1000 --device cuda"
    assert ant.parse_args(command.split()[2:]) == ant.Config(device="cuda", frames=1000)


@pytest.mark.parametrize(
    "setting, value, message",
    [
        ("frames", 0, "--frames must be positive"),
        ("training_maze", "Huge", "--training-maze must be one of"),
        ("gamma", 1.5, "--gamma must be in"),
        ("init_random_frames", -1, "--init-random-frames must be non-negative"),
        ("compile", "on", "--compile must be a bool"),
    ],
)
def test_a_wrong_setting_is_refused_before_any_work(ant, tmp_path, setting, value, message):
    with pytest.raises(ValueError, match=message):
        ant.main(ant.Config(output_dir=str(tmp_path / "run"), **{setting: value}))
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("damage", ["garbage", "another_width"])
def test_a_checkpoint_it_cannot_resume_is_refused_before_any_work(ant, tmp_path, monkeypatch, damage):
    checkpoint = tmp_path / "checkpoint.pt"
    if damage == "garbage":
        checkpoint.write_bytes(b"not a checkpoint" * 9)
    else:  # a run of networks 64 wide; this one's are 32
        state = {key: None for key in ("frames", "loss_module", "optimizer", "rng", "history")}
        torch.save({**state, "config": {**ant.dataclasses.asdict(ant.Config()), "hidden": 64}}, checkpoint)
    monkeypatch.setattr(ant, "make_env", lambda *a, **k: pytest.fail("an env was built before the check"))
    message = (
        "is not a readable checkpoint" if damage == "garbage" else "another configuration \\(hidden: 64, not 32\\)"
    )
    with pytest.raises(RuntimeError, match=message):
        ant.main(ant.Config(hidden=32, logger="", output_dir=str(tmp_path)))
