"""Maze play data: recorded through Minari's DataCollector, loaded back exactly; AntMaze path."""

from __future__ import annotations

import minari
import pytest
import torch

from torchrl_sds.data.maze_data import build_goal_examples, learner_transitions, load_or_record
from torchrl_sds.data.minari_io import load_minari_transitions
from torchrl_sds.data.play import play_cells, record_maze_dataset
from torchrl_sds.tasks.evaluation import make_eval_env
from torchrl_sds.tasks.maze import MazeGeometry
from torchrl_sds.tasks.registry import make_task


class _TappedCollector(minari.DataCollector):
    """Minari's DataCollector, keeping a copy of what was stepped."""

    stepped = []

    def reset(self, *args, **kwargs):
        obs, info = super().reset(*args, **kwargs)
        self.stepped.append({"obs": [obs["observation"].copy()], "act": []})
        return obs, info

    def step(self, action):
        out = super().step(action)
        self.stepped[-1]["obs"].append(out[0]["observation"].copy())
        self.stepped[-1]["act"].append(action.copy())
        return out


@pytest.fixture
def tapped(monkeypatch):
    _TappedCollector.stepped = []
    monkeypatch.setattr(minari, "DataCollector", _TappedCollector)
    return _TappedCollector.stepped


@pytest.mark.parametrize("kind", ["diverse", "play"])
def test_recorded_play_data_load_back_exactly(tmp_path, tapped, kind):
    record_maze_dataset(
        "sds/test-v0", maze="UMaze", kind=kind, num_steps=250, episode_length=100, root=tmp_path, progress=False
    )
    raw = load_minari_transitions("sds/test-v0", root=tmp_path)
    episodes = [e for e in tapped if e["act"]]
    assert raw["episode"].unique().tolist() == list(range(len(episodes))) == [0, 1, 2]
    for i, episode in enumerate(episodes):
        rows = raw["episode"] == i
        observations = torch.tensor(episode["obs"], dtype=torch.float32)
        torch.testing.assert_close(raw["observation", "observation"][rows], observations[:-1], rtol=0, atol=0)
        torch.testing.assert_close(raw["next", "observation", "observation"][rows], observations[1:], rtol=0, atol=0)
        torch.testing.assert_close(
            raw["action"][rows], torch.tensor(episode["act"], dtype=torch.float32), rtol=0, atol=0
        )
    assert raw["observation", "observation"].abs().sum() > 0 and raw["action"].abs().sum() > 0
    assert raw["action"].abs().max() <= 1.0
    assert not raw["next", "terminated"].any()  # play data end by time limit only
    data = learner_transitions(raw)
    assert set(data.keys(True, True)) == {"observation", "action", "episode", "step", ("next", "observation")}


def test_play_data_travel_between_play_cells(tmp_path):
    maze = MazeGeometry.named("Medium", "point")
    cells = play_cells("Medium")
    assert len(cells) == len(maze.free_cells) // 4 and (play_cells("Medium") == cells).all()
    assert len(cells.unique(dim=0)) == len(cells) and ((cells[:, None] == maze.free_cells).all(-1).any(-1)).all()
    record_maze_dataset(
        "sds/play-v0",
        maze="Medium",
        kind="play",
        num_steps=400,
        episode_length=200,
        root=tmp_path,
        progress=False,
        seed=3,
    )
    raw = load_minari_transitions("sds/play-v0", root=tmp_path)
    starts = maze.xy_to_cell(raw["observation", "observation"][raw["step"] == 0][:, :2])
    assert all((cells == start).all(-1).any() for start in starts)


@pytest.mark.parametrize("maze", ["UMaze", "Medium", "Large"])
def test_play_cells_hold_the_evaluation_start_and_target(maze):
    task = make_task("original", maze)
    cells = play_cells(maze)
    assert (cells[0] == task.start_cell).all() and (cells[1] == task.maze.xy_to_cell(task.target)).all()
    assert len(cells) == max(4, len(task.maze.free_cells) // 4)


def test_existing_dataset_is_never_overwritten(tmp_path):
    record_maze_dataset("sds/keep-v0", maze="UMaze", num_steps=50, episode_length=50, root=tmp_path, progress=False)
    before = load_minari_transitions("sds/keep-v0", root=tmp_path)
    with pytest.raises(FileExistsError, match="never overwritten"):
        record_maze_dataset("sds/keep-v0", maze="UMaze", num_steps=50, root=tmp_path, progress=False, seed=1)
    assert (load_minari_transitions("sds/keep-v0", root=tmp_path) == before).all()


def test_a_damaged_recorded_dataset_is_refused_naming_the_file(tmp_path):
    load_or_record("UMaze", size="tiny", root=tmp_path, progress=False)
    (data,) = tmp_path.rglob("main_data.hdf5")
    data.write_bytes(data.read_bytes()[:-100])
    with pytest.raises(ValueError, match="main_data.hdf5.*truncated or corrupt.*delete .* to record the dataset again"):
        load_or_record("UMaze", size="tiny", root=tmp_path, progress=False)


def test_a_read_only_data_folder_is_read_without_a_lock(tmp_path, monkeypatch):
    """Root may write anywhere, so read-only is simulated: the lock file cannot be made."""
    import builtins

    from torchrl_sds.data import maze_data

    recorded = load_or_record("UMaze", size="tiny", root=tmp_path, progress=False)

    def no_writing(path, mode="r", *args, **kwargs):
        if "w" in mode:
            raise PermissionError(13, "Read-only file system", str(path))
        return builtins.open(path, mode, *args, **kwargs)

    monkeypatch.setattr(maze_data, "open", no_writing, raising=False)
    assert (load_or_record("UMaze", size="tiny", root=tmp_path) == recorded).all()


def test_bad_arguments():
    with pytest.raises(ValueError, match="Unknown kind"):
        record_maze_dataset("sds/x-v0", kind="expert")
    with pytest.raises(ValueError, match="Unknown task"):
        make_task("five_rooms")
    with pytest.raises(ValueError, match="source must be"):
        build_goal_examples(make_task("original"), torch.zeros(4, 4), source="model")


@pytest.mark.parametrize("maze", ["UMaze", "Medium"])
def test_tiny_data_give_four_rooms_goal_examples_for_the_rooms_other_than_the_start(tmp_path, maze):
    states = load_or_record(maze, size="tiny", root=tmp_path, progress=False)["observation"]
    task = make_task("four_rooms", maze)
    goal_data = build_goal_examples(task, states)
    assert goal_data.contexts.unique().tolist() == [1, 2, 3]
    assert task.success(goal_data.goals["observation"][:, :2], goal_data.contexts).all()
    assert not torch.isin(task.room(goal_data.goals["observation"][:, :2]), torch.tensor([-1, task.start_room])).any()
    # from the data's own states, perturbed: each example lies within a few noise widths of one
    nearest = torch.cdist(goal_data.goals["observation"], states, compute_mode="donot_use_mm_for_euclid_dist").min(1)
    assert (nearest.values > 0).all() and (nearest.values < 0.5).all()


def test_tasks_the_data_do_not_cover_are_skipped(tmp_path, monkeypatch, capsys):
    from torchrl_sds.data import maze_data
    from torchrl_sds.tasks.maze_tasks import OriginalTask, UncoveredGoalError
    from torchrl_sds.tasks.registry import TASKS

    far = torch.full((10, 4), 100.0)  # no state in any goal set
    with pytest.raises(UncoveredGoalError, match="do not cover"):
        build_goal_examples(make_task("original", "UMaze"), far)
    build = maze_data.build_goal_examples

    def original_uncovered(task, states, source, seed):
        return build(task, far if isinstance(task, OriginalTask) else states, source=source, seed=seed)

    monkeypatch.setattr(maze_data, "build_goal_examples", original_uncovered)
    out = tmp_path / "goals"
    maze_data.main(["--maze", "UMaze", "--size", "tiny", "--root", str(tmp_path / "minari"), "--out", str(out)])
    assert "original (dataset): skipped" in capsys.readouterr().out
    (folder,) = out.glob("point-umaze-*")
    assert {path.name for path in folder.iterdir()} == {
        f"{name}-{source}" for name in TASKS for source in ("dataset", "oracle")
    } - {"original-dataset"}
    assert {path.name.split("-")[0] for path in out.glob("*.png")} == set(TASKS) - {"original"}


def test_ant_data_are_named_by_the_controller_that_records_them(tmp_path):
    from torchrl_sds.data.maze_data import dataset_id
    from torchrl_sds.tasks.ant import CONTROLLER_WEIGHTS, controller_tag

    tag = controller_tag()
    assert dataset_id("Medium", "ant", "play") == f"sds/antmaze-medium-play-quick-{tag}-v1"
    assert dataset_id("Medium", "ant", "random") == "sds/antmaze-medium-random-quick-v0"
    assert dataset_id("Medium") == "sds/pointmaze-medium-diverse-quick-v0"
    other = tmp_path / "other.pt"
    other.write_bytes(CONTROLLER_WEIGHTS.read_bytes() + b"\0")
    assert controller_tag(other) != tag and len(tag) == 8


class TestAntMaze:
    """The same code path for the ant, on a tiny random-action dataset."""

    def test_dataset_tasks_and_eval_env(self, tmp_path):
        record_maze_dataset(
            "sds/ant-random-v0",
            maze="UMaze",
            robot="ant",
            kind="random",
            num_steps=40,
            episode_length=20,
            root=tmp_path,
            progress=False,
        )
        data = learner_transitions(load_minari_transitions("sds/ant-random-v0", root=tmp_path), "ant")
        assert data["observation"].shape == (40, 29)  # D4RL's layout: x, y, then 27 ant dims
        assert data["action"].shape == (40, 8)
        # x, y first: the ant starts near a free cell centre of the 4-unit grid
        maze = MazeGeometry.named("UMaze", "ant")
        assert maze.is_free(data["observation"][:, :2]).all()
        for name in ("original", "four_rooms", "random_cells"):
            task = make_task(name, "UMaze", robot="ant")
            goal_data = task.oracle_goal_examples(data["observation"], 16, generator=torch.Generator().manual_seed(0))
            assert goal_data.goals["observation"].shape == (16, 29)
        task = make_task("four_rooms", "UMaze", robot="ant")
        env = make_eval_env(task, "UMaze", num_envs=2, context_sampler=task.test_sets["other_rooms"])
        rollout = env.rollout(3)
        assert rollout["observation"].shape == (2, 3, 29) and rollout["action"].shape == (2, 3, 9)
        assert rollout["observation"].dtype == torch.float32
        assert rollout["next", "success"].shape == (2, 3, 1)
        env.close()

    def test_diverse_data_follow_waypoints_with_the_ant_controller(self, tmp_path):
        from torchrl.data import Bounded

        from torchrl_sds.tasks.ant import AntWaypointController, make_ant_actor

        maze = MazeGeometry.named("UMaze", "ant")
        actor = make_ant_actor(Bounded(-1.0, 1.0, shape=(8,)), hidden=16)  # untrained: the data path only
        calls = []

        class Recording(AntWaypointController):
            def __call__(self, xy, ant_observation, target_xy, generator=None):
                calls.append((xy, ant_observation))
                return super().__call__(xy, ant_observation, target_xy, generator)

        record_maze_dataset(
            "sds/ant-diverse-v0",
            maze="UMaze",
            robot="ant",
            kind="diverse",
            num_steps=30,
            episode_length=15,
            root=tmp_path,
            progress=False,
            controller=Recording(maze, actor, noise=0.1),
        )
        data = learner_transitions(load_minari_transitions("sds/ant-diverse-v0", root=tmp_path), "ant")
        assert data["observation"].shape == (30, 29) and len(calls) == 30
        # the controller saw the ant's (x, y) and its 27 other entries, as the data hold them
        torch.testing.assert_close(torch.stack([xy for xy, _ in calls]), data["observation"][:, :2])
        torch.testing.assert_close(torch.stack([rest for _, rest in calls]), data["observation"][:, 2:])

    @pytest.mark.parametrize("fall_at", [3, 7])
    def test_an_ant_that_falls_over_starts_a_new_episode(self, tmp_path, monkeypatch, fall_at):
        import torchrl_sds.data.play as play

        steps = []

        def has_fallen(ant_observation):  # a fall every fall_at steps
            steps.append(None)
            return len(steps) % fall_at == 0

        monkeypatch.setattr(play, "has_fallen", has_fallen)
        record_maze_dataset(
            "sds/ant-falls-v0",
            maze="UMaze",
            robot="ant",
            kind="random",
            num_steps=20,
            episode_length=10,
            root=tmp_path,
            progress=False,
        )
        data = load_minari_transitions("sds/ant-falls-v0", root=tmp_path)
        lengths = torch.bincount(data["episode"]).tolist()
        assert sum(lengths) == 20 and lengths[:-1] == [fall_at] * (len(lengths) - 1)
        assert lengths[-1] <= fall_at

    def test_an_ant_that_reaches_no_target_for_too_long_starts_a_new_episode(self, tmp_path, monkeypatch):
        import torchrl_sds.data.play as play

        monkeypatch.setattr(play, "ANT_STUCK_STEPS", 4)
        standing_still = lambda xy, rest, target, generator=None: torch.zeros(8)  # noqa: E731
        record_maze_dataset(
            "sds/ant-stuck-v0",
            maze="Medium",
            robot="ant",
            kind="diverse",
            num_steps=20,
            episode_length=10,
            root=tmp_path,
            progress=False,
            controller=standing_still,
        )
        lengths = torch.bincount(load_minari_transitions("sds/ant-stuck-v0", root=tmp_path)["episode"]).tolist()
        assert lengths == [5, 5, 5, 5]  # 5 steps without reaching the target: stuck
