"""The discrete-action CGO task: the gridworld env, its four-rooms task, and the example on it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from conftest import load_script, run_script
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from torchrl_sds.tasks.evaluation import evaluate
from torchrl_sds.tasks.gridworld import FOUR_ROOMS_GRID, GridFourRoomsTask, GridWorldEnv, random_walks

UP, DOWN, LEFT, RIGHT = torch.eye(4, dtype=torch.long)


@pytest.mark.parametrize("batch_size", [(), (3,), (2, 2)], ids=str)
def test_env_specs(batch_size):
    check_env_specs(GridWorldEnv(batch_size=batch_size))


def test_walls_block_and_doorways_pass():
    env = GridWorldEnv(start_cell=(3, 4))
    td = env.reset()
    path = []
    for action in (RIGHT, RIGHT, UP, UP, UP, UP):  # through the doorway at (3, 5), then into the top wall
        td = env.step(td.set("action", action))["next"]
        path.append(env.cell(td["observation"]).tolist())
    assert path == [[3, 5], [3, 6], [2, 6], [1, 6], [1, 6], [1, 6]]


def test_partial_reset_moves_only_the_resetting_envs():
    env = GridWorldEnv(start_cell=(1, 1), batch_size=[2])
    td = env.step(env.reset().set("action", torch.stack([DOWN, DOWN])))["next"]
    td = env.reset(td.set("_reset", torch.tensor([[True], [False]])))
    assert env.cell(td["observation"]).tolist() == [[1, 1], [2, 1]]
    td = env.step(td.set("action", torch.stack([RIGHT, RIGHT])))["next"]  # the env's own state agrees
    assert env.cell(td["observation"]).tolist() == [[1, 2], [2, 2]]


def test_observation_holds_position_and_cell_one_hot():
    env = GridWorldEnv()
    cells = env.free_cells
    observation = env.observe(cells)
    assert torch.equal(env.cell(observation), cells)
    assert torch.equal(observation[:, 2:].argmax(-1), cells[:, 0] * len(FOUR_ROOMS_GRID) + cells[:, 1])


def test_rooms_and_goal_examples():
    task = GridFourRoomsTask()
    observe = task.env.observe
    corners = observe(torch.tensor([[1, 1], [1, 9], [9, 1], [9, 9], [3, 5], [5, 2]]))
    assert task.room(corners).tolist() == [0, 1, 2, 3, -1, -1]
    play = random_walks(5000, seed=1)
    goal_data = task.goal_examples(play["observation"], max_per_room=300, generator=torch.Generator().manual_seed(0))
    assert len(goal_data) == 1200
    assert task.success(goal_data.goals["observation"], goal_data.contexts).all()


def test_random_walks_are_transitions_of_the_env():
    play = random_walks(500, episode_length=25, seed=3)
    env = GridWorldEnv()
    moved = env.cell(play["next", "observation"]) - env.cell(play["observation"])
    assert moved.abs().sum(-1).le(1).all() and moved.abs().sum().gt(0)
    assert torch.equal(play["episode"], torch.arange(20).repeat_interleave(25))
    assert torch.equal(random_walks(500, episode_length=25, seed=3)["action"], play["action"])


def test_oracle_path_succeeds_and_standing_still_fails():
    """The evaluation scores a policy that walks to room 1 as a success, one that waits as a failure."""

    class ToRoom1(GridFourRoomsTask):
        test_sets = {"room_1": lambda n, generator=None: torch.ones(n, dtype=torch.long)}

    task = ToRoom1()
    route = {(1, 1): RIGHT, (1, 2): DOWN, (2, 2): DOWN, (3, 2): RIGHT, (3, 3): RIGHT, (3, 4): RIGHT, (3, 5): RIGHT}

    def walk_to_room_1(td):
        cells = task.env.cell(td["observation"]).reshape(-1, 2).tolist()
        return td.set("action", torch.stack([route.get(tuple(c), UP) for c in cells]).reshape(*td.batch_size, 4))

    def wait(td):
        return td.set("action", UP.expand(*td.batch_size, 4))

    for policy, expected in ((walk_to_room_1, 1.0), (wait, 0.0)):
        result = evaluate(
            task,
            None,
            policy,
            test_set="room_1",
            base_env=task.base_env,
            num_episodes=4,
            num_envs=4,
            augmented_actions=False,
        )
        assert result["success"] == expected


@pytest.fixture(scope="module")
def example():
    return load_script("paper/sds_gridworld.py")


def cli(*overrides, cwd=None):
    return run_script("paper/sds_gridworld.py", *overrides, cwd=cwd)


@pytest.mark.parametrize("multirun", [False, True], ids=["run", "multirun"])
def test_example_trains_evaluates_and_plots_through_the_command_line(tmp_path, multirun):
    tiny = ["eval_episodes=6", "hidden=16", "play_transitions=2000", "steps=20"]
    if multirun:  # each job in a folder named by its overrides (output_dir aside)
        done = cli("-m", "loss=iql,cql", *tiny, "output_dir=out", cwd=tmp_path)
        jobs = {",".join(sorted([*tiny, f"loss={loss}"])): loss for loss in ("iql", "cql")}
    else:
        done = cli("loss=cql", *tiny, "output_dir=out", cwd=tmp_path)
        jobs = {"": "cql"}
    assert done.returncode == 0, done.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no hydra outputs/<date> folder, no chdir
    for folder, loss in jobs.items():
        job = tmp_path / "out" / folder
        summary = json.loads((job / "summary.json").read_text())
        assert summary["config"]["loss"] == loss and summary["config"]["output_dir"] == str(Path("out") / folder)
        assert 0.0 <= summary["success"] <= 1.0 and set(summary["success_per_context"]) <= {"1", "2", "3"}
        assert (job / "values.png").stat().st_size > 10_000 and (job / ".hydra" / "config.yaml").exists()


@pytest.mark.parametrize("cql_weight, reaches_every_room", [(0.3, True), (1.0, False)], ids=["example", "torchrl"])
def test_discrete_cql_reaches_every_room_at_the_examples_weight_of_its_penalty(
    example, tmp_path, cql_weight, reaches_every_room
):
    # seed 0, the example's settings: at TorchRL's weight 1 the penalty flattens the gaps between the
    # actions' values until near-ties at walls flip, and a room fails (0.39 here; docs/findings.md)
    cfg = example.Config(loss="cql", cql_weight=cql_weight, seed=0, output_dir=str(tmp_path))
    per_room = example.main(cfg)["success_per_context"]
    assert all(success == 1.0 for success in per_room.values()) is reaches_every_room, per_room


def test_cql_deploys_greedy_over_real_actions_only(example):
    from torchrl.data import OneHot

    from torchrl_sds import CatContext, SDSTransform
    from torchrl_sds.goals import ContextGoalDataset

    task = GridFourRoomsTask()
    observation = task.env.observe(task.env.free_cells)
    sds = SDSTransform(ContextGoalDataset(torch.tensor([0]), observation[:1]), action_spec=OneHot(4, dtype=torch.long))
    join = CatContext(task.context_spec)
    loss_module, greedy = example.make_loss(example.Config(loss="cql", hidden=8), task, sds.augmented_action_spec, join)
    output_layer = [m for m in loss_module.value_network.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        output_layer.bias[-1] = 100.0  # a+ looks best everywhere
    td = join(
        TensorDict(
            observation=observation,
            context=torch.zeros(len(observation), dtype=torch.long),
            batch_size=[len(observation)],
        )
    )
    assert (loss_module.value_network(td.clone())["action"].argmax(-1) == 4).all()
    assert (greedy(td.clone())["action"].argmax(-1) < 4).all()


@pytest.mark.parametrize(
    "setting, value, message",
    [
        ("steps", 0, "steps must be positive"),
        ("loss", "dqn", "loss must be one of"),
        ("fictitious_ratio", -0.1, "fictitious_ratio must be in"),
        ("actor_rows", "fictitious", "actor_rows must be"),
    ],
)
def test_a_wrong_setting_is_refused_before_any_work(example, tmp_path, setting, value, message):
    with pytest.raises(ValueError, match=message):
        example.main(example.Config(output_dir=str(tmp_path / "run"), **{setting: value}))
    assert not (tmp_path / "run").exists()
