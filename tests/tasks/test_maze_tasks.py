"""Maze CGO tasks: geometry and planner, oracles, context samplers, goal examples, evaluation."""

from __future__ import annotations

import dataclasses

import gymnasium
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs import GymWrapper

from torchrl_sds import AugmentedActionSpace
from torchrl_sds.tasks.evaluation import (
    Evaluator,
    OraclePolicy,
    WanderingPolicy,
    _VectorGymWrapper,
    draw_episodes,
    evaluate,
    evaluate_test_sets,
    make_eval_env,
    wilson_interval,
)
from torchrl_sds.tasks.gym_mazes import env_id
from torchrl_sds.tasks.maze import MAZE_LAYOUTS, MazeGeometry
from torchrl_sds.tasks.maze_tasks import (
    JUNCTION_CELLS,
    STEPS_PER_CELL,
    TIME_LIMIT_FACTOR,
    FourQuartersTask,
    FourRoomsTask,
    OriginalTask,
    RandomCellsTask,
)
from torchrl_sds.tasks.paper_mazes import D4RL_GOAL_CELLS, D4RL_START_CELL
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


PAPER_TASKS = ["original", "four_rooms", "random_cells"]
TASK_NAMES = [*PAPER_TASKS, "random_cells_held_out", "four_quarters"]


class TestEpisodes:
    @pytest.mark.parametrize("maze", MAZES)
    @pytest.mark.parametrize("robot", ["point", "ant"])
    def test_paper_tasks_start_at_d4rls_start_and_last_the_registered_length(self, maze, robot):
        gym = pytest.importorskip("gymnasium")
        registered = gym.spec(env_id(maze, robot)).max_episode_steps
        for name in TASK_NAMES[:-1]:
            task = make_task(name, maze, robot)
            assert task.start_cell.tolist() == list(D4RL_START_CELL) and task.episode_length == registered
            contexts = task.sample_train_contexts(16, torch.Generator().manual_seed(0))
            assert (task.time_limit(contexts) == registered).all() and task.max_time_limit() == registered

    def test_four_quarters_starts_at_the_junction_with_paced_limits(self):
        task = make_task("four_quarters", "Medium")
        assert task.start_cell.tolist() == list(JUNCTION_CELLS["Medium"]) and task.episode_length is None
        cells = task.maze.path_length(
            task.start_cell.expand(4, 2), task.maze.xy_to_cell(task.oracle_target(torch.arange(4)))
        )
        assert torch.equal(task.time_limit(torch.arange(4)), torch.ceil(1.5 * 20 * cells.clamp_min(1)).long())

    @pytest.mark.parametrize("name", TASK_NAMES)
    @pytest.mark.parametrize("robot", ["point", "ant"])
    def test_paced_time_limits_follow_the_steps_per_cell(self, name, robot):
        task = dataclasses.replace(make_task(name, "Medium", robot), episode_length=None)
        slow = dataclasses.replace(task, steps_per_cell=3 * STEPS_PER_CELL[robot])
        contexts = task.sample_train_contexts(16, torch.Generator().manual_seed(0))
        cells = task.maze.path_length(task.start_cell.expand(16, 2), task.maze.xy_to_cell(task.oracle_target(contexts)))
        expected = torch.ceil(TIME_LIMIT_FACTOR * 3 * STEPS_PER_CELL[robot] * cells.clamp_min(1)).long()
        assert torch.equal(slow.time_limit(contexts), expected)
        assert slow.max_time_limit() > task.max_time_limit()


class TestOriginal:
    @pytest.mark.parametrize("maze", MAZES)
    @pytest.mark.parametrize("robot", ["point", "ant"])
    def test_d4rls_goal_and_the_papers_radius_scaled(self, maze, robot):
        task = make_task("original", maze, robot)
        scaling = task.maze.scaling
        assert task.radius == 0.5 * scaling / 4  # 0.5 m of 4 m cells
        goal = torch.tensor(D4RL_GOAL_CELLS[maze])
        assert (task.maze.xy_to_cell(task.target) == goal).all()
        # D4RL's evaluation targets: the goal cell's centre plus up to 3/8 cell toward higher columns and rows
        targets = task.test_sets["target"](2000, torch.Generator().manual_seed(0))
        offset = (targets - task.maze.cell_to_xy(goal)) / scaling * torch.tensor([1.0, -1.0])
        assert (offset >= 0).all() and (offset <= 0.375).all() and offset.max() > 0.3
        assert torch.allclose(offset.mean(0), torch.full((2,), 0.1875), atol=0.01)

    def test_goal_examples_are_dataset_states_in_the_ball_their_own_position_the_context(self):
        task = make_task("original", "Medium")
        states = dataset_like_states(task.maze)
        goal_data = task.goal_examples(states, generator=torch.Generator().manual_seed(0))
        goals = goal_data.goals["observation"]
        assert len(goal_data) > 0 and torch.equal(goal_data.contexts, goals[:, :2])
        assert task.success(goals[:, :2], task.target).all()
        assert (exact_cdist(goals[:, :2], states[:, :2]).min(1).values < 1e-6).all()  # dataset positions
        assert not (exact_cdist(goals, states).min(1).values < 1e-6).any()  # perturbed non-xy dims


class TestFourRooms:
    def test_the_authors_rooms_scaled_to_the_cells(self):
        point, ant = make_task("four_rooms", "Medium"), make_task("four_rooms", "Medium", "ant")
        # the authors' room 2, x in [14, 20] and y in [0, 6] metres from the start cell's centre
        start = point.start_xy()
        torch.testing.assert_close(point.rooms[1], start + torch.tensor([[14.0, -6.0], [20.0, 0.0]]) / 4)
        torch.testing.assert_close(ant.rooms, 4 * point.rooms)  # the same rooms, 4 m cells

    @pytest.mark.parametrize("maze", MAZES)
    def test_rooms_leave_the_corridors_and_the_start_out(self, maze):
        task = make_task("four_rooms", maze)
        xy = task.maze.sample_free_xy(20_000, torch.Generator().manual_seed(0))
        room = task.room(xy)
        for r in range(4):  # rooms do not overlap: a point is in one room at most
            assert torch.equal(task.success(xy, torch.full((len(xy),), r)), room == r)
        in_goal_room = torch.isin(room, task.test_rooms)
        assert in_goal_room.any() and (room == -1).float().mean() > 0.3  # the corridors are in no room
        # the whole start cell, the reset noise included, is in no goal room
        start = task.maze.sample_free_xy(2000, torch.Generator().manual_seed(1), task.start_cell[None])
        assert not torch.isin(task.room(start), task.test_rooms).any()
        assert task.start_room == 0 and task.test_rooms.tolist() == [1, 2, 3]
        assert (task.room(task.oracle_target(torch.arange(4))) == torch.arange(4)).all()

    def test_contexts_and_goal_examples_only_for_the_rooms_other_than_the_start(self):
        task = make_task("four_rooms", "Medium")
        states = dataset_like_states(task.maze)
        goal_data = task.goal_examples(states, generator=torch.Generator().manual_seed(0))
        goals = goal_data.goals["observation"]
        assert goal_data.contexts.unique().tolist() == [1, 2, 3]
        assert task.success(goals[:, :2], goal_data.contexts).all()  # perturbed, then kept if inside
        assert not (exact_cdist(goals, states).min(1).values < 1e-6).any()  # all dims perturbed
        generator = torch.Generator().manual_seed(0)
        for contexts in (task.sample_train_contexts(1000, generator), task.test_sets["other_rooms"](1000, generator)):
            assert contexts.unique().tolist() == [1, 2, 3]


class TestRandomCells:
    def test_balls_of_half_a_cell_overlap(self):
        point, ant = make_task("random_cells", "Medium"), make_task("random_cells", "Medium", "ant")
        assert point.radius == 0.5 and ant.radius == 2.0  # the paper's radius 2 m, in ant units
        a, b = torch.tensor([[0.5, 0.5]]), torch.tensor([[0.9, 0.5]])
        assert point.success(torch.tensor([[0.7, 0.5]]), a) and point.success(torch.tensor([[0.7, 0.5]]), b)

    @pytest.mark.parametrize("maze", MAZES)
    def test_training_contexts_cover_every_free_cell_near_its_centre(self, maze):
        task = make_task("random_cells", maze)
        contexts = task.sample_train_contexts(20_000, torch.Generator().manual_seed(0))
        cells = task.maze.xy_to_cell(contexts)
        assert len(cells.unique(dim=0)) == len(task.maze.free_cells)
        assert ((contexts - task.maze.cell_to_xy(cells)).abs() <= 0.25 * task.maze.scaling).all()

    @pytest.mark.parametrize("maze", MAZES)
    def test_shifted_contexts_are_the_far_corner_of_the_training_distribution(self, maze):
        task = make_task("random_cells", maze)
        generator = torch.Generator().manual_seed(0)
        train, shifted = task.sample_train_contexts(5000, generator), task.test_sets["shifted"](5000, generator)
        assert task.in_shifted_area(shifted).all() and task.in_shifted_area(train).any()
        shifted_cells = task.maze.xy_to_cell(shifted).unique(dim=0)
        assert torch.equal(shifted_cells, task.shifted_cells)  # cells of the training distribution, all of them
        row_min, col_min = {"UMaze": (3, 1), "Medium": (4, 4), "Large": (6, 6)}[maze]
        assert (shifted_cells[:, 0] >= row_min).all() and (shifted_cells[:, 1] >= col_min).all()
        start = task.maze.cell_index(task.start_cell)
        dist = lambda xy: task.maze.distance[start, task.maze.cell_index(task.maze.xy_to_cell(xy))]  # noqa: E731
        assert dist(shifted).float().mean() > dist(train).float().mean() + 1

    @pytest.mark.parametrize("maze", MAZES)
    def test_held_out_contexts_are_out_of_every_training_ball(self, maze):
        task = make_task("random_cells_held_out", maze)
        generator = torch.Generator().manual_seed(0)
        train, held_out = task.sample_train_contexts(5000, generator), task.test_sets["held_out"](5000, generator)
        assert not task.in_held_out_area(train).any() and task.in_held_out_area(held_out).all()
        assert exact_cdist(train, held_out).min() > 2 * task.radius  # no training goal ball reaches one
        assert list(task.test_sets) == ["same", "held_out"]

    def test_goal_examples_per_training_context(self):
        task = make_task("random_cells", "Medium")
        states = dataset_like_states(task.maze)
        goal_data = task.goal_examples(states, generator=torch.Generator().manual_seed(0))
        goals = goal_data.goals["observation"]
        assert len(goal_data.contexts.unique(dim=0)) == task.num_contexts == len(task.maze.free_cells)
        assert task.success(goals[:, :2], goal_data.contexts).all()
        assert not (exact_cdist(goals, states).min(1).values < 1e-6).any()  # all dims perturbed


def test_test_sets():
    maze = MazeGeometry.named("Medium", "point")
    assert list(OriginalTask(maze).test_sets) == ["target"]
    assert list(RandomCellsTask(maze).test_sets) == ["same", "shifted"]
    assert list(FourRoomsTask(maze).test_sets) == list(FourQuartersTask(maze).test_sets) == ["other_rooms"]


def test_four_quarters_partition_the_maze():
    for name in MAZES:
        task = FourQuartersTask(MazeGeometry.named(name, "point"))
        xy = task.maze.sample_free_xy(4000, torch.Generator().manual_seed(0))
        rooms = task.room(xy)
        assert set(rooms.unique().tolist()) == {0, 1, 2, 3}
        for r in range(4):  # exactly one room says yes
            assert (task.success(xy, torch.full((len(xy),), r)) == (rooms == r)).all()
        assert task.start_room == int(task.room(task.start_xy())) == {"UMaze": 1, "Medium": 0, "Large": 1}[name]
        assert task.test_rooms.tolist() == [r for r in range(4) if r != task.start_room]
        assert (task.room(task.oracle_target(torch.arange(4))) == torch.arange(4)).all()


@pytest.mark.parametrize("name", TASK_NAMES)
def test_goal_examples_are_perturbed_dataset_states_in_their_goal_sets(name):
    task = make_task(name, "Medium")
    states = dataset_like_states(task.maze)
    goal_data = task.goal_examples(states, generator=torch.Generator().manual_seed(0))
    goals = goal_data.goals["observation"]
    assert len(goal_data) > 0
    assert not (exact_cdist(goals, states).min(1).values < 1e-6).any()  # no goal example is verbatim a state
    inside = task.success(goals[:, :2], goal_data.contexts).float().mean()
    assert inside > 0.95 if name == "four_quarters" else inside == 1.0  # the quarters perturb after choosing


@pytest.mark.parametrize("name", TASK_NAMES)
def test_oracle_goal_examples_are_outside_the_data(name):
    task = make_task(name, "Medium")
    states = dataset_like_states(task.maze, n=5000)
    goal_data = task.oracle_goal_examples(states, 2000, generator=torch.Generator().manual_seed(1))
    goals = goal_data.goals["observation"]
    assert task.success(goals[:, :2], goal_data.contexts).all()
    assert task.maze.is_free(goals[:, :2]).all()
    assert (exact_cdist(goals, states).min(1).values > 1e-3).all()  # no dataset state
    # positions are the oracle's, not dataset positions (those would be at distance 0)
    assert (exact_cdist(goals[:, :2], states[:, :2]).min(1).values < 1e-6).float().mean() < 0.01


@pytest.mark.parametrize("name", TASK_NAMES)
def test_scripted_oracle_reaches_goal_sets(name):
    task = make_task(name, "Medium")
    space = AugmentedActionSpace(Bounded(-1.0, 1.0, shape=(2,)))
    for test_set in task.test_sets:
        result = evaluate(task, "Medium", OraclePolicy(task, space), test_set=test_set, num_episodes=8, num_envs=8)
        assert result["success"] == 1.0, (test_set, result)
        # success ends the episode early: well inside the time limits
        limits = task.time_limit(result["episode_context"])
        assert (result["episode_length"] < limits).all()


class TestSameEpisodesForEveryPolicy:
    @pytest.mark.parametrize("name", ["four_rooms", "random_cells"])
    def test_two_policies_meet_the_same_starts_and_contexts(self, name):
        task = make_task(name, "UMaze")
        space = AugmentedActionSpace(Bounded(-1.0, 1.0, shape=(2,)))
        test_set = next(iter(task.test_sets))
        runs = [
            evaluate(task, "UMaze", policy, test_set=test_set, num_episodes=7, num_envs=3, seed=5)
            for policy in (OraclePolicy(task, space), WanderingPolicy(task, space, seed=1))
        ]
        oracle, wanderer = runs
        # the policies finish their episodes at different times, in a different order...
        assert not torch.equal(oracle["episode_length"], wanderer["episode_length"])
        # ...and meet the same sequence of episodes, the one drawn up front from the seed
        episodes = draw_episodes(task, test_set, 7, num_envs=3, seed=5)
        for run in runs:
            assert torch.equal(run["episode_context"], episodes["contexts"][:7])
        assert torch.equal(oracle["episode_start_xy"], wanderer["episode_start_xy"])
        assert len(oracle["episode_start_xy"].unique(dim=0)) == 7  # the reset noise differs per episode
        assert (task.maze.xy_to_cell(oracle["episode_start_xy"]) == task.start_cell).all()

    @pytest.mark.parametrize("name", ["four_rooms", "random_cells"])
    def test_an_evaluator_meets_in_its_mazes_what_new_mazes_meet_call_after_call(self, name):
        task = make_task(name, "UMaze")
        space = AugmentedActionSpace(Bounded(-1.0, 1.0, shape=(2,)))
        wanderer = lambda: WanderingPolicy(task, space, seed=1)  # noqa: E731 (a fresh one: it draws as it goes)
        expected = evaluate_test_sets(task, "UMaze", wanderer(), num_episodes=7, seed=5)
        with Evaluator(task, "UMaze", num_episodes=7, seed=5) as evaluator:
            calls = [evaluator(wanderer()), evaluator(OraclePolicy(task, space)), evaluator(wanderer())]
        assert list(calls[0]) == list(task.test_sets)
        for result in (calls[0], calls[2]):  # before and after another policy's episodes in the same mazes
            for test_set, run in result.items():
                for key in ("episode_success", "episode_length", "episode_context", "episode_start_xy"):
                    assert torch.equal(run[key], expected[test_set][key]), (test_set, key)
        assert all(run["success"] == 1.0 for run in calls[1].values())

    def test_another_seed_draws_other_episodes(self):
        task = make_task("random_cells", "UMaze")
        first, other = (draw_episodes(task, "same", 10, num_envs=5, seed=seed) for seed in (0, 1))
        assert not torch.equal(first["contexts"], other["contexts"]) and first["env_seeds"] != other["env_seeds"]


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


def test_the_eval_env_steps_its_mazes_as_one_vector_env_and_resets_them_with_their_contexts():
    task = make_task("four_rooms", "UMaze")
    env = make_eval_env(task, "UMaze", num_envs=3)
    assert isinstance(env.base_env._env, gymnasium.vector.SyncVectorEnv) and env.batch_size == (3,)
    contexts = torch.tensor([1, 3, 1])
    env.set_seed(0)
    first = env.reset(TensorDict(context=contexts, batch_size=[3]))
    env.set_seed(0)
    again = env.reset(TensorDict(context=contexts, batch_size=[3]))
    assert torch.equal(first["context"], contexts) and torch.equal(first["observation"], again["observation"])
    assert torch.allclose(first["observation"][:, :2], task.start_xy().expand(3, 2), atol=0.3)  # reset noise
    env.close()


def test_upstream_gym_wrapper_of_a_vector_env_without_autoreset_fails_on_a_reset_without_a_mask():
    vector = gymnasium.vector.SyncVectorEnv(
        [lambda: gymnasium.make("CartPole-v1")] * 2, autoreset_mode=gymnasium.vector.AutoresetMode.DISABLED
    )
    with pytest.raises(AttributeError, match="'NoneType' object has no attribute 'view'"):
        GymWrapper(vector).reset(TensorDict(batch_size=[2]))  # what _VectorGymWrapper works around
    assert _VectorGymWrapper(vector).reset(TensorDict(batch_size=[2]))["observation"].shape == (2, 4)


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


@pytest.mark.parametrize("name", TASK_NAMES)
@pytest.mark.parametrize("maze", MAZES)
def test_oracle_goal_positions_are_in_the_goal_set(name, maze):
    task = make_task(name, maze)
    generator = torch.Generator().manual_seed(0)
    contexts = task.sample_train_contexts(5000, generator)
    xy = task.sample_goal_xy(contexts, generator)
    assert task.success(xy, contexts).all() and task.maze.is_free(xy).all()
