"""paper/ant_controller.py: it trains the ant's policy with SAC, resumes, and records how."""

from __future__ import annotations

import json
import shlex

import pytest
import torch
from conftest import compose_config, load_script, run_script
from omegaconf import OmegaConf
from torchrl.data import Bounded

from torchrl_sds.tasks.ant import make_ant_actor

# a run of a few hundred frames, evaluated on two trials of a few steps
TINY = dict(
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
)


@pytest.fixture(scope="module")
def ant():
    return load_script("paper/ant_controller.py")


def cli(*overrides, cwd=None):
    return run_script("paper/ant_controller.py", *overrides, cwd=cwd)


def test_training_resumes_from_its_checkpoint(ant, tmp_path):
    settings = dict(TINY, output_dir=str(tmp_path))
    ant.main(ant.Config(frames=300, **settings))
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert state["frames"] == 300
    summary = ant.main(ant.Config(frames=500, **settings))
    assert summary["frames"] == 500
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["frames"] == 500
    assert (tmp_path / "ant_controller.pt").exists() and summary["final"]["trials"] == 2
    weights = (tmp_path / "ant_controller.pt").read_bytes()
    evaluated = ant.main(ant.Config(frames=0, **settings))  # only the evaluations, of the same weights
    assert evaluated["frames"] == 500 and evaluated["final"] == summary["final"]
    assert (tmp_path / "ant_controller.pt").read_bytes() == weights


def test_traversal_is_timed_by_the_steps_per_cell(ant):
    cfg = ant.Config(traversal_steps_per_cell=2, hidden=16)
    actor = make_ant_actor(Bounded(-1.0, 1.0, shape=(8,)), hidden=16)
    result = ant.evaluate_traversal(cfg, actor, trials=2, seed=0)
    # Medium, from D4RL's start (1, 1) to its goal (6, 6): 10 cells, 1.5 x 2 x 10 = 30 steps allowed
    assert result["path_cells"] == 10 and result["trials"] == 2
    assert result["time_limit"] == 30 and result["longest_episode"] == 30
    assert result["success"] == 0.0 and result["steps_per_cell"] is None


@pytest.mark.parametrize(
    "settings, overrides",
    [
        ({}, ""),
        ({"device": "cuda", "frames": 1000}, " frames=1000 device=cuda"),
        ({"lr": 1e-5, "compile": False, "logger": ""}, " lr=1e-05 compile=False logger="),
        ({"output_dir": "runs/a b"}, " 'output_dir=runs/a b'"),
    ],
    ids=["defaults", "int_and_str", "float_bool_and_empty", "spaced_path"],
)
def test_the_record_names_the_command_that_reproduces_the_run(ant, settings, overrides):
    command = ant.command_line(ant.Config(**settings))
    assert command == "python paper/ant_controller.py" + overrides
    assert OmegaConf.to_object(compose_config("paper/configs/ant_controller", shlex.split(command)[2:])) == (
        ant.Config(**settings)
    )


@pytest.mark.parametrize(
    "setting, value, message",
    [
        ("frames", -1, "frames must be non-negative"),
        ("frames_per_batch", 0, "frames_per_batch must be positive"),
        ("training_maze", "Huge", "training_maze must be one of"),
        ("gamma", 1.5, "gamma must be in"),
        ("init_random_frames", -1, "init_random_frames must be non-negative"),
        ("compile", "on", "compile must be a bool"),
    ],
)
def test_a_wrong_setting_is_refused_before_any_work(ant, tmp_path, setting, value, message):
    with pytest.raises(ValueError, match=message):
        ant.main(ant.Config(output_dir=str(tmp_path / "run"), **{setting: value}))
    assert not (tmp_path / "run").exists()


def test_a_run_through_the_command_line_writes_only_its_folder_and_records_its_command(ant, tmp_path):
    overrides = ["frames=200", *(f"{key}={value}" for key, value in TINY.items()), "output_dir=run"]
    done = cli(*overrides, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no hydra outputs/<date> folder, no chdir
    run = tmp_path / "run"
    assert (run / ".hydra" / "config.yaml").exists() and (run / "ant_controller.pt").exists()
    summary = json.loads((run / "summary.json").read_text())
    assert summary["frames"] == 200
    assert summary["command"] == ant.command_line(ant.Config(frames=200, **TINY, output_dir="run"))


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
