"""The SDS + IQL maze example: it trains, and a resumed run equals an uninterrupted one."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pickle
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from conftest import compose_config, folder_held_by_another_process, load_script
from omegaconf import OmegaConf

from sds_paper.backbones import LOSS_TERMS
from torchrl_sds.files import save_atomically


@pytest.fixture(scope="module")
def example():
    return load_script("paper/sds_maze.py")


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    return str(tmp_path_factory.mktemp("minari"))


def tiny_config(example, data_root, output_dir, **overrides):
    settings = dict(
        maze="UMaze",
        data_size="tiny",
        goal_source="oracle",
        data_root=data_root,
        steps=30,
        batch_size=32,
        hidden=32,
        eval_every=30,
        eval_episodes=2,
        checkpoint_every=10,
        output_dir=str(output_dir),
    )
    settings.update(overrides)
    return example.Config(**settings)


def final_weights(output_dir):
    return torch.load(Path(output_dir) / "loss_module.pt", weights_only=True)


def test_resume_reproduces_the_uninterrupted_run(example, data_root, tmp_path):
    # the interruption is a run to 20 steps, so the actor's rate must not follow the steps (cosine would)
    constant = dict(actor_lr_schedule="constant")
    example.main(tiny_config(example, data_root, tmp_path / "straight", **constant))
    # "interrupted" after 20 steps (checkpoints at 10 and 20), moved, then run again to 30
    example.main(tiny_config(example, data_root, tmp_path / "interrupted", steps=20, **constant))
    (tmp_path / "interrupted").rename(tmp_path / "resumed")
    example.main(tiny_config(example, data_root, tmp_path / "resumed", **constant))
    straight, resumed = final_weights(tmp_path / "straight"), final_weights(tmp_path / "resumed")
    assert straight.keys() == resumed.keys()
    for key in straight:
        torch.testing.assert_close(resumed[key], straight[key], rtol=0, atol=0, msg=key)
    # and the weights did move: the check is not vacuous
    fresh = tiny_config(example, data_root, tmp_path / "short", steps=10)
    example.main(fresh)
    assert any(not torch.equal(final_weights(tmp_path / "short")[k], straight[k]) for k in straight)


@pytest.mark.parametrize("schedule", ["cosine", "constant"])
def test_the_actors_learning_rate_follows_its_schedule_and_the_critics_stays(example, data_root, tmp_path, schedule):
    cfg = tiny_config(example, data_root, tmp_path, steps=20, lr=1e-3, actor_lr_schedule=schedule)
    example.main(cfg)
    actor, critics = torch.load(tmp_path / "checkpoint.pt", weights_only=True)["optimizer"]["param_groups"]
    last = 0.5 * (1 + math.cos(math.pi * 19 / 20)) if schedule == "cosine" else 1.0  # the rate of step 20
    assert actor["lr"] == pytest.approx(1e-3 * last) and critics["lr"] == 1e-3
    weights = final_weights(tmp_path)
    assert len(actor["params"]) == sum(k.startswith("actor_network_params") for k in weights)


# rows a run killed after step 20's checkpoint logged: whole, then one torn by the kill ("3" of
# "30,..."), or a blank one
@pytest.mark.parametrize("logged_after", ["25,0.123\n", "25,0.123\n3", "25,0.123\n\n"], ids=["whole", "torn", "blank"])
def test_logs_after_a_resume_hold_each_step_once(example, data_root, tmp_path, logged_after):
    example.main(tiny_config(example, data_root, tmp_path, steps=20, logger="csv", log_every=5))
    scalars = tmp_path / "logs" / "scalars"
    with open(scalars / "loss_qvalue.csv", "a") as log:
        log.write(logged_after)
    example.main(tiny_config(example, data_root, tmp_path, steps=30, logger="csv", log_every=5))
    for path in scalars.glob("*.csv"):
        steps = [int(float(row.split(",")[0])) for row in path.read_text().splitlines()]
        assert steps == sorted(set(steps)), path.name
    assert [row.split(",")[0] for row in (scalars / "loss_qvalue.csv").read_text().splitlines()] == [
        "5",
        "10",
        "15",
        "20",
        "25",
        "30",
    ]


def test_cqls_critic_loss_stays_bounded_when_it_reads_actions_as_the_env_does(example, data_root, tmp_path):
    # Read raw, a+ is one point of the data that CQL's sampled actions never meet: on these settings
    # the critic's loss climbs to 6.5 by step 800 (14.6 by 1000). Read canonically it stays at 1.3 or less.
    cfg = tiny_config(example, data_root, tmp_path, loss="cql", steps=800, batch_size=128, hidden=64, log_every=100)
    example.main(cfg)
    logged = (tmp_path / "logs" / "scalars" / "loss_qvalue.csv").read_text().splitlines()
    losses = [float(row.split(",")[1]) for row in logged]
    assert len(losses) == 8 and max(losses) < 3.0, losses


def test_a_rerun_with_fewer_steps_than_its_checkpoint_is_refused_not_mislabelled(example, data_root, tmp_path):
    example.main(tiny_config(example, data_root, tmp_path, steps=20))
    with pytest.raises(RuntimeError, match=r"checkpoint.pt is at step 20, past steps=10: a run cannot resume back"):
        example.main(tiny_config(example, data_root, tmp_path, steps=10))
    assert json.loads((tmp_path / "summary.json").read_text())["config"]["steps"] == 20


def test_a_run_folder_another_process_writes_into_is_refused_before_any_work(example, data_root, tmp_path):
    with folder_held_by_another_process(tmp_path) as pid:
        with pytest.raises(RuntimeError, match=rf"another process \(pid {pid}\) is writing into"):
            example.main(tiny_config(example, data_root, tmp_path))
    assert not (tmp_path / "checkpoint.pt").exists() and not (tmp_path / "logs").exists()


# Makes torch.save write half of its bytes and then SIGKILL its own process, and saves a
# checkpoint as the examples do: a writer killed in the middle of a write.
_KILLED_WRITER = """
import io, os, signal, sys
from pathlib import Path
import torch
from torchrl_sds.files import save_atomically

def save_half_then_die(state, file):
    data = io.BytesIO()
    torch.serialization.save(state, data)
    file.write(data.getvalue()[: len(data.getvalue()) // 2])
    file.flush()
    os.kill(os.getpid(), signal.SIGKILL)

torch.save = save_half_then_die
save_atomically(Path(sys.argv[1]), {"step": 2, "weights": torch.zeros(10_000)})
"""


def test_checkpoint_write_killed_half_way_keeps_the_last_good_one(tmp_path):
    checkpoint = tmp_path / "checkpoint.pt"
    good = {"step": 1, "weights": torch.arange(10_000.0)}
    save_atomically(checkpoint, good)
    writer = subprocess.run([sys.executable, "-c", _KILLED_WRITER, str(checkpoint)], capture_output=True, text=True)
    assert writer.returncode == -signal.SIGKILL, writer.stderr
    (partial,) = tmp_path.glob(".checkpoint.pt.*.partial")  # the killed writer's own side file
    assert 0 < partial.stat().st_size  # the killed write did start
    with pytest.raises(
        (RuntimeError, OSError, EOFError, pickle.UnpicklingError)
    ):  # and what it left is not a checkpoint
        torch.load(partial, weights_only=True)
    kept = torch.load(checkpoint, weights_only=True)
    assert kept["step"] == 1 and torch.equal(kept["weights"], good["weights"])
    # the next save replaces the good checkpoint and leaves the dead writer's side file while it is recent
    save_atomically(checkpoint, {"step": 3, "weights": torch.ones(3)})
    assert partial.exists()
    os.utime(partial, (partial.stat().st_atime - 120, partial.stat().st_mtime - 120))
    save_atomically(checkpoint, {"step": 3, "weights": torch.ones(3)})  # then it goes
    assert torch.load(checkpoint, weights_only=True)["step"] == 3 and not partial.exists()


def test_summary_and_plots(example, data_root, tmp_path):
    example.main(tiny_config(example, data_root, tmp_path, task="random_cells", steps=10))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["success"]) == {"same", "shifted"}
    assert 0.0 <= summary["success"]["same"] <= 1.0 and summary["dataset_transitions"] == 2000
    assert summary["steps_per_second"] == pytest.approx(10 / summary["train_seconds"], rel=0.1)
    for picture in ("sds_maze.png", "value_maps.png"):
        assert (tmp_path / picture).stat().st_size > 10_000
    assert not list(tmp_path.glob("*.partial")) and not list(tmp_path.glob(".*.partial"))  # whole, then renamed


@pytest.mark.parametrize("damage", ["empty", "truncated", "garbage", "foreign"])
def test_a_damaged_checkpoint_is_refused_before_any_work(example, data_root, tmp_path, monkeypatch, damage):
    example.main(tiny_config(example, data_root, tmp_path, steps=10))
    checkpoint = tmp_path / "checkpoint.pt"
    data = checkpoint.read_bytes()
    checkpoint.write_bytes(
        {"empty": b"", "truncated": data[: len(data) // 2], "garbage": b"not a checkpoint" * 9, "foreign": b""}[damage]
    )
    if damage == "foreign":
        torch.save({"weights": torch.zeros(2)}, checkpoint)
    monkeypatch.setattr(example, "load_task", lambda *a, **k: pytest.fail("data loaded before the check"))
    message = "lacks \\['step'" if damage == "foreign" else "is not a readable checkpoint"
    with pytest.raises(RuntimeError, match=f"checkpoint.pt.*{message}.*delete .* to start over"):
        example.main(tiny_config(example, data_root, tmp_path, steps=20))


def test_a_run_whose_losses_diverge_stops_unfinished(example, data_root, tmp_path):
    with pytest.raises(FloatingPointError, match="non-finite losses at step"):
        example.main(tiny_config(example, data_root, tmp_path, steps=10, log_every=5, lr=1e30))
    assert not (tmp_path / "summary.json").exists()


def test_a_checkpoint_of_older_code_is_trained_again_from_the_start(example, data_root, tmp_path, capsys):
    example.main(tiny_config(example, data_root, tmp_path, steps=10))
    checkpoint = tmp_path / "checkpoint.pt"
    torch.save({**torch.load(checkpoint, weights_only=True), "code": "older"}, checkpoint)
    capsys.readouterr()
    with pytest.warns(UserWarning, match="saved by code 'older'.*the run starts over"):
        example.main(tiny_config(example, data_root, tmp_path, steps=20))
    assert "resumed from" not in capsys.readouterr().out
    assert torch.load(checkpoint, weights_only=True)["code"] == example.code_version(example.__file__, labelling="sds")


def test_resume_refuses_another_configuration(example, data_root, tmp_path):
    example.main(tiny_config(example, data_root, tmp_path, steps=10))
    with pytest.raises(RuntimeError, match="another configuration"):
        example.main(tiny_config(example, data_root, tmp_path, steps=20, fictitious_ratio=0.3))


def test_resume_refuses_a_checkpoint_trained_on_other_data(example, data_root, tmp_path):
    example.main(tiny_config(example, data_root, tmp_path, steps=10))
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    state["dataset"] = state["dataset"].replace("-v0", "-old-v0")  # as recorded by an older controller
    torch.save(state, tmp_path / "checkpoint.pt")
    with pytest.raises(RuntimeError, match="was trained on .*-old-v0"):
        example.main(tiny_config(example, data_root, tmp_path, steps=20))


def test_a_resumed_run_counts_the_training_time_before_its_interruption(example, data_root, tmp_path):
    example.main(tiny_config(example, data_root, tmp_path, steps=10))
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    state["train_seconds"] = 1000.0  # as if the first 10 steps had taken that long
    torch.save(state, tmp_path / "checkpoint.pt")
    example.main(tiny_config(example, data_root, tmp_path, steps=20))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert 1000.0 < summary["train_seconds"] < 1000.0 + 600.0
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["train_seconds"] > 1000.0


def test_a_checkpoint_written_before_a_setting_existed_resumes_at_its_default(example, data_root, tmp_path):
    example.main(tiny_config(example, data_root, tmp_path, steps=10))
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    del state["config"]["robot"]  # as written before the setting existed
    torch.save(state, tmp_path / "checkpoint.pt")
    assert example.main(tiny_config(example, data_root, tmp_path, steps=20))["history"][-1][0] == 20
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    del state["config"]["depth"]
    torch.save(state, tmp_path / "checkpoint.pt")
    with pytest.raises(RuntimeError, match="another configuration"):  # a non-default value is another run
        example.main(tiny_config(example, data_root, tmp_path, steps=30, depth=3))


@pytest.mark.parametrize(
    "labels, loss",
    [
        ("sds", "cql"),
        ("oracle", "iql"),
        ("context_agnostic", "iql"),
        ("rp", "iql"),
        ("uds_rp", "iql"),
        ("pds", "iql"),
        ("goal_prediction", "iql"),
        ("goal_prediction_state", "iql"),
    ],
)
def test_every_labelling_and_loss_trains_and_logs(example, data_root, tmp_path, labels, loss):
    summary = example.main(
        tiny_config(example, data_root, tmp_path, steps=10, labels=labels, loss=loss, reward_model_steps=5, log_every=5)
    )
    assert summary["config"]["labels"] == labels and 0.0 <= summary["success"]["other_rooms"] <= 1.0
    scalars = tmp_path / "logs" / "scalars"
    for term in LOSS_TERMS[loss]:
        steps, values = zip(*(map(float, line.split(",")) for line in (scalars / f"{term}.csv").read_text().split()))
        assert steps == (5.0, 10.0) and all(torch.isfinite(torch.tensor(values)))
    assert (scalars / "success" / "other_rooms.csv").read_text().startswith("10,")
    assert (tmp_path / "value_maps.png").exists() == (loss == "iql")


@pytest.mark.parametrize("labels, action_dims", [("sds", 9), ("goal_prediction", 8)])
def test_antmaze_runs_on_the_ant_state_and_torques(example, data_root, tmp_path, labels, action_dims):
    # the tiny dataset is recorded by the controller shipped with the package
    summary = example.main(
        tiny_config(example, data_root, tmp_path, robot="ant", steps=10, labels=labels, reward_model_steps=5)
    )
    assert summary["config"]["robot"] == "ant" and summary["dataset_transitions"] == 2000
    assert 0.0 <= summary["success"]["other_rooms"] <= 1.0
    weights = final_weights(tmp_path)
    actor_out = [v for k, v in weights.items() if k.startswith("actor_network_params") and k.endswith("weight")][-1]
    assert actor_out.shape[0] == action_dims  # the mean of the ant's 8 torques (and SDS's a+ slot)
    (scale,) = [v for k, v in weights.items() if k.startswith("actor_network_params") and k.endswith("_scale")]
    assert scale.shape == (action_dims,)  # the Gaussian actor's one scale for every state
    q_in = [v for k, v in weights.items() if k.startswith("qvalue_network_params") and k.endswith("weight")][0]
    v_in = [v for k, v in weights.items() if k.startswith("value_network_params") and k.endswith("weight")][0]
    assert q_in.shape[-1] - v_in.shape[-1] == action_dims  # Q reads (x, y, 27 ant dims, context) and the action
    assert v_in.shape[-1] > 29
    assert (tmp_path / "value_maps.png").exists()


@pytest.mark.parametrize(
    "setting, value, message",
    [
        ("labels", "sdss", "labels must be one of \\['sds', "),
        ("actor_rows", "fictitious", "actor_rows must be one of"),
        ("data_size", "huge", "data_size must be one of"),
        ("steps", 0, "steps must be positive, got 0"),
        ("steps", -5, "steps must be positive, got -5"),
        ("batch_size", 0, "batch_size must be positive"),
        ("checkpoint_every", 0, "checkpoint_every must be positive"),
        ("eval_episodes", 0, "eval_episodes must be positive"),
        ("hidden", 0, "hidden must be positive"),
        ("fictitious_ratio", 1.5, "fictitious_ratio must be in \\[0, 1\\]"),
        ("seed", -1, "seed must be non-negative"),
        ("compile", "on", "compile must be a bool"),
    ],
)
def test_a_wrong_setting_is_refused_before_any_work(example, data_root, tmp_path, setting, value, message):
    """Nothing is loaded, trained or written, and no summary marks the run finished."""
    with pytest.raises(ValueError, match=message):
        example.main(tiny_config(example, data_root, tmp_path / "run", **{setting: value}))
    assert not (tmp_path / "run").exists()


SCRIPT = Path(__file__).parents[1] / "paper" / "sds_maze.py"


def composed(overrides, with_hydra=False):
    return compose_config("paper/configs/sds_maze", overrides, with_hydra)


@pytest.mark.parametrize(
    "overrides, expected",
    [
        ([], {"steps": 15000, "eval_every": 5000, "batch_size": 256, "depth": 2, "actor_rows": "separate"}),
        (["preset=paper"], {"steps": 2_000_000, "batch_size": 1024, "lr": 1e-4, "depth": 3, "data_size": "full"}),
        (
            ["preset=paper", "steps=10", "actor_rows=relabelled"],
            {"steps": 10, "batch_size": 1024, "actor_rows": "relabelled"},
        ),
        (["ablation=loss_cql"], {"loss": "cql", "actor": "gaussian", "fictitious_ratio": 0.5}),
        (["ablation=loss_cql_tanh_normal"], {"loss": "cql", "actor": "tanh_normal"}),
        (["compile=true"], {"compile": True}),
    ],
    ids=["quick", "paper", "paper+override", "ablation", "two-setting ablation", "bool"],
)
def test_presets_and_overrides(example, overrides, expected):
    config = composed(overrides)
    cfg = OmegaConf.to_object(config)
    assert isinstance(cfg, example.Config) and {key: getattr(cfg, key) for key in expected} == expected


@pytest.mark.parametrize(
    "sweep", sorted(p.stem for p in (SCRIPT.parent / "configs" / "sds_maze" / "sweep").glob("*.yaml"))
)
def test_every_sweep_sweeps_settings_and_records_each_job_by_its_overrides(example, sweep):
    config = composed([f"sweep={sweep}"], with_hydra=True)
    params = config.hydra.sweeper.params
    assert params and set(params) <= {f.name for f in dataclasses.fields(example.Config)} | {"ablation"}
    assert config.hydra.launcher._target_.endswith("JoblibLauncher")
    folder = load_script("paper/results.py").PAGES[sweep].get("records", sweep)  # where the pages look
    assert OmegaConf.to_container(config)["record"] == f"paper/records/{folder}/${{hydra:job.override_dirname}}.json"
    assert config.output_dir == f"outputs/sweeps/{sweep}"


def test_the_slurm_recipe_composes_with_the_submitit_launcher():
    launcher = ["hydra/launcher=submitit_slurm", "hydra.launcher.partition=cpu", "hydra.launcher.cpus_per_task=1"]
    config = composed(["sweep=full", *launcher], with_hydra=True)
    assert config.hydra.launcher._target_.endswith("SlurmLauncher") and config.hydra.launcher.cpus_per_task == 1
