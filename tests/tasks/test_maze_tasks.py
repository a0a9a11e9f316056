"""Maze CGO tasks: geometry and planner, oracles, context samplers, goal examples, evaluation."""

from __future__ import annotations

import pytest
import torch
from torchrl.data import Bounded

from torchrl_sds import AugmentedActionSpace
from torchrl_sds.tasks.evaluation import OraclePolicy, evaluate, make_eval_env, wilson_interval
from torchrl_sds.tasks.maze import MAZE_LAYOUTS, MazeGeometry
from torchrl_sds.tasks.maze_tasks import FourRoomsTask, OriginalTask, RandomCellsTask
from torchrl_sds.tasks.registry import make_task

MAZES = ["UMaze", "Medium", "Large"]


def exact_cdist(a, b):
    # the default matmul shortcut is off by ~1e-3, too coarse to tell "verbatim" apart
    return torch.cdist(a, b, compute_mode="donot_use_mm_for_euclid_dist")


def dataset_like_states(maze: MazeGeometry, n=20_000, seed=0):
    """Point-maze states [x, y, vx, vy] spread over the free cells (no simulator needed)."""
    generator = torch.Generator().manual_seed(seed)
    xy = maze.sample_free_xy(n, generator)
    return torch.cat([xy, torch.randn(n, 2, generator=generator)], -1)


class TestMazeGeometry:
    @pytest.mark.parametrize("name", MAZES)
    @pytest.mark.parametrize("robot", ["point", "ant"])
    def test_cell_xy_round_trip(self, name, robot):
        maze = MazeGeometry.named(name, robot)
        assert (maze.xy_to_cell(maze.cell_to_xy(maze.free_cells)) == maze.free_cells).all()
        generator = torch.Generator().manual_seed(0)
        assert maze.is_free(maze.sample_free_xy(500, generator)).all()

    @pytest.mark.parametrize("name", MAZES)
    def test_shortest_paths_are_consistent(self, name):
        maze = MazeGeometry.named(name, "point")
        d, hop = maze.distance, maze.next_hop
        assert (d >= 0).all(), "the maze is connected"
        assert (d == d.T).all() and (d.diagonal() == 0).all()
        n = len(maze.free_cells)
        source, target = torch.meshgrid(torch.arange(n), torch.arange(n), indexing="ij")
        off_diagonal = source != target
        # one hop goes to a neighbour and gets one step closer
        step = (maze.free_cells[hop] - maze.free_cells[source]).abs().sum(-1)
        assert (step[off_diagonal] == 1).all()
        assert (d[hop, target][off_diagonal] == d[off_diagonal] - 1).all()

    def test_known_layout_matches_gymnasium_robotics(self):
        maps = pytest.importorskip("gymnasium_robotics.envs.maze.maps")
        assert MAZE_LAYOUTS == {"UMaze": maps.U_MAZE, "Medium": maps.MEDIUM_MAZE, "Large": maps.LARGE_MAZE}

    def test_waypoint_is_next_cell_centre_then_target(self):
        maze = MazeGeometry.named("UMaze", "point")
        start, target = maze.cell_to_xy(torch.tensor([[1, 1]])), torch.tensor([[-1.1, -0.9]])
        torch.testing.assert_close(maze.waypoint(start, target), maze.cell_to_xy(torch.tensor([[1, 2]])))
        near = maze.cell_to_xy(torch.tensor([[3, 1]])) + 0.1
        torch.testing.assert_close(maze.waypoint(near, target), target)


class TestOracles:
    def test_original_ball(self):
        task = OriginalTask(MazeGeometry.named("Medium", "point"))
        far = task.maze.distance[task.maze.cell_index(task.start_cell)].max()
        assert task.maze.path_length(task.start_cell, task.maze.xy_to_cell(task.target)) == far
        offsets = torch.tensor([[0.0, 0.0], [0.49, 0.0], [0.0, -0.51], [0.36, 0.36]])
        context = task.target.expand(4, 2)
        assert task.success(task.target + offsets, context).tolist() == [True, True, False, False]

    @pytest.mark.parametrize("name", MAZES)
    def test_rooms_partition_the_maze(self, name):
        task = FourRoomsTask(MazeGeometry.named(name, "point"))
        xy = task.maze.sample_free_xy(4000, torch.Generator().manual_seed(0))
        rooms = task.room(xy)
        assert set(rooms.unique().tolist()) == {0, 1, 2, 3}
        for r in range(4):  # exactly one room says yes
            assert (task.success(xy, torch.full((len(xy),), r)) == (rooms == r)).all()
        assert task.start_room == 0 and task.test_rooms.tolist() == [1, 2, 3]
        assert (task.room(task.oracle_target(torch.arange(4))) == torch.arange(4)).all()

    def test_random_cells_balls_overlap_and_scale(self):
        point = RandomCellsTask(MazeGeometry.named("Medium", "point"))
        ant = RandomCellsTask(MazeGeometry.named("Medium", "ant"), robot="ant")
        assert point.radius == 0.5 and ant.radius == 2.0  # the paper's radius 2, in ant units
        a, b = torch.tensor([[0.5, 0.5]]), torch.tensor([[0.9, 0.5]])
        middle = torch.tensor([[0.7, 0.5]])
        assert point.success(middle, a) and point.success(middle, b)


class TestContextSamplers:
    @pytest.mark.parametrize("name", MAZES)
    def test_shifted_contexts_disjoint_from_training(self, name):
        task = RandomCellsTask(MazeGeometry.named(name, "point"))
        generator = torch.Generator().manual_seed(0)
        train = task.sample_train_contexts(5000, generator)
        shifted = task.test_sets["shifted"](5000, generator)
        assert not task.in_shifted_area(train).any() and task.in_shifted_area(shifted).all()
        # no training goal ball reaches a shifted context: the areas are a cell apart
        assert exact_cdist(train, shifted).min() > 2 * task.radius - 1e-6
        # shifted contexts are the far ones
        start = task.maze.cell_index(task.start_cell)
        dist = lambda xy: task.maze.distance[start, task.maze.cell_index(task.maze.xy_to_cell(xy))]  # noqa: E731
        assert dist(shifted).float().mean() > dist(train).float().mean() + 2

    def test_test_sets(self):
        maze = MazeGeometry.named("Medium", "point")
        assert list(OriginalTask(maze).test_sets) == ["target"]
        assert list(RandomCellsTask(maze).test_sets) == ["same", "shifted"]
        rooms = FourRoomsTask(maze).test_sets["other_rooms"](1000, torch.Generator().manual_seed(0))
        assert set(rooms.unique().tolist()) == {1, 2, 3}

    def test_time_limit_is_1_5x_oracle_path_time(self):
        task = OriginalTask(MazeGeometry.named("Medium", "point"))
        cells = int(task.maze.path_length(task.start_cell, task.maze.xy_to_cell(task.target)))
        assert int(task.time_limit(task.target[None])) == int(1.5 * 20 * cells)


@pytest.mark.parametrize("name", ["original", "four_rooms", "random_cells"])
class TestGoalExamples:
    def test_goal_examples_satisfy_oracle_and_are_perturbed(self, name):
        task = make_task(name, "Medium")
        states = dataset_like_states(task.maze)
        generator = torch.Generator().manual_seed(0)
        goal_data = task.goal_examples(states, generator=generator)
        goals = goal_data.goals["observation"]
        assert 0 < len(goal_data) <= (4 * 20_000 if name == "four_rooms" else 20_000)
        # perturbed: no goal example is verbatim a dataset state
        assert not (exact_cdist(goals, states).min(1).values < 1e-6).any()
        if name == "four_rooms":  # noise on all dims; most still in their room
            assert task.success(goals[:, :2], goal_data.contexts).float().mean() > 0.95
        else:  # noise on the non-xy dims only: positions are dataset positions in the goal set
            assert task.success(goals[:, :2], goal_data.contexts).all()
            assert (exact_cdist(goals[:, :2], states[:, :2]).min(1).values < 1e-6).all()
        noise = (goals[:, 2:] - states[exact_cdist(goals[:, :2], states[:, :2]).argmin(1), 2:]).std()
        assert 0.03 < noise < 0.07 if name != "four_rooms" else True

    def test_oracle_goal_examples_are_outside_the_data(self, name):
        task = make_task(name, "Medium")
        states = dataset_like_states(task.maze, n=5000)
        goal_data = task.oracle_goal_examples(states, 2000, generator=torch.Generator().manual_seed(1))
        goals = goal_data.goals["observation"]
        assert task.success(goals[:, :2], goal_data.contexts).all()
        assert task.maze.is_free(goals[:, :2]).all()
        assert (exact_cdist(goals, states).min(1).values > 1e-3).all()  # no dataset state
        # positions are the oracle's, not dataset positions (those would be at distance 0)
        assert (exact_cdist(goals[:, :2], states[:, :2]).min(1).values < 1e-6).float().mean() < 0.01


@pytest.mark.parametrize("name", ["original", "four_rooms", "random_cells"])
def test_scripted_oracle_reaches_goal_sets(name):
    task = make_task(name, "Medium")
    space = AugmentedActionSpace(Bounded(-1.0, 1.0, shape=(2,)))
    for test_set in task.test_sets:
        result = evaluate(task, "Medium", OraclePolicy(task, space), test_set=test_set, num_episodes=8, num_envs=8)
        assert result["success"] == 1.0, (test_set, result)
        # success ends the episode early: well inside the time limits
        limits = task.time_limit(result["episode_context"])
        assert (result["episode_length"] < limits).all()


def test_eval_env_keeps_a_plus_from_the_base_env_and_ends_on_success():
    task = make_task("original", "UMaze")
    env = make_eval_env(task, "UMaze", num_envs=2)
    space = AugmentedActionSpace(Bounded(-1.0, 1.0, shape=(2,)))
    assert env.action_spec.shape[-1] == 3
    rollout = env.rollout(5, lambda td: td.set("action", space.fictitious(td.batch_size)))
    # a+ reaches the base env as the zero force: the point stays (nearly) still
    assert rollout["next", "observation"][..., 2:].abs().max() < 1e-6
    assert not rollout["next", "success"].any()
    env.close()


def test_wilson_interval():
    low, high = wilson_interval(50, 100)
    assert low < 0.5 < high and high - low == pytest.approx(0.19, abs=0.01)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0


def test_pictures(tmp_path):
    from torchrl_sds.tasks.pictures import draw_task, draw_value_maps

    task = make_task("four_rooms", "Medium")
    states = dataset_like_states(task.maze, n=2000)
    goal_data = task.goal_examples(states, generator=torch.Generator().manual_seed(0))
    picture = draw_task(task, states, goal_data, tmp_path / "task.png")
    calls = []

    def value_fn(xy, context):
        calls.append(int(context))
        return -(xy - task.oracle_target(context)).norm(dim=-1)

    maps = draw_value_maps(task, value_fn, torch.arange(4), tmp_path / "values.png", resolution=20)
    assert picture.stat().st_size > 10_000 and maps.stat().st_size > 10_000
    assert calls == [0, 1, 2, 3]


@pytest.mark.parametrize("name", ["original", "four_rooms", "random_cells"])
@pytest.mark.parametrize("maze", MAZES)
def test_oracle_goal_positions_are_in_the_goal_set(name, maze):
    task = make_task(name, maze)
    generator = torch.Generator().manual_seed(0)
    contexts = task.sample_train_contexts(5000, generator)
    xy = task.sample_goal_xy(contexts, generator)
    assert task.success(xy, contexts).all() and task.maze.is_free(xy).all()


@pytest.mark.parametrize("name", ["original", "four_rooms", "random_cells"])
@pytest.mark.parametrize("robot", ["point", "ant"])
def test_time_limits_follow_the_steps_per_cell(name, robot):
    import dataclasses

    from torchrl_sds.tasks.maze_tasks import STEPS_PER_CELL, TIME_LIMIT_FACTOR

    task = make_task(name, "Medium", robot)
    slow = dataclasses.replace(task, steps_per_cell=3 * STEPS_PER_CELL[robot])
    contexts = task.sample_train_contexts(16, torch.Generator().manual_seed(0))
    cells = task.maze.path_length(task.start_cell.expand(16, 2), task.maze.xy_to_cell(task.oracle_target(contexts)))
    expected = torch.ceil(TIME_LIMIT_FACTOR * 3 * STEPS_PER_CELL[robot] * cells.clamp_min(1)).long()
    assert torch.equal(slow.time_limit(contexts), expected)
    assert slow.max_time_limit() > task.max_time_limit()
