"""The ant's goal-reaching task, policy and waypoint following (torchrl_sds.tasks.ant)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_sds.tasks.ant import (
    GOAL_DISTANCE,
    AntWaypointController,
    GoalReaching,
    goal_observation,
    has_fallen,
    load_ant_controller,
    make_ant_actor,
    shipped_controller_record,
)
from torchrl_sds.tasks.evaluation import OraclePolicy
from torchrl_sds.tasks.maze import MazeGeometry
from torchrl_sds.tasks.registry import make_task


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_goals_are_drawn_2_to_4_m_away_and_observed_relative_to_the_ant(seed):
    env = GoalReaching()
    observation, _ = env.reset(seed=seed)
    xy = env.unwrapped.ant_env.data.qpos[:2]
    assert GOAL_DISTANCE[0] <= np.linalg.norm(env.goal - xy) <= GOAL_DISTANCE[1]
    np.testing.assert_allclose(observation[-2:], env.goal - xy, atol=1e-6)
    assert observation.shape == (29,) and np.abs(env.goal).max() <= env.half_width


def test_reward_is_speed_toward_the_goal_plus_alive_bonus_minus_control_cost():
    env = GoalReaching(alive_bonus=0.5, ctrl_cost=0.05)
    env.reset(seed=0)
    before = env.distance
    action = np.full(8, 0.5)
    _, reward, terminated, _, info = env.step(action)
    expected = (before - env.distance) / env.dt + 0.5 - 0.05 * 8 * 0.25
    assert reward == pytest.approx(expected) and not terminated and not info["success"]


@pytest.mark.parametrize("max_speed", [0.5, 1.0])
def test_speed_toward_the_goal_earns_at_most_max_speed(max_speed):
    env = GoalReaching(alive_bonus=0.5, ctrl_cost=0.0, max_speed=max_speed)
    env.reset(seed=0)
    env.distance += 1.0  # as if the ant had come 1 m closer in one step: 20 m/s
    _, reward, _, _, _ = env.step(np.zeros(8))
    assert reward == pytest.approx(max_speed + 0.5)


@pytest.mark.parametrize("overspeed_cost", [0.0, 1.0, 2.0])
def test_torso_speed_above_max_speed_costs(overspeed_cost):
    env = GoalReaching(alive_bonus=0.0, ctrl_cost=0.0, max_speed=1.0, overspeed_cost=overspeed_cost)
    env.reset(seed=0)
    env.unwrapped.ant_env.data.qvel[:2] = (3.0, 0.0)  # sliding at 3 m/s
    before = env.distance
    observation, reward, _, _, _ = env.step(np.zeros(8))
    speed = np.linalg.norm(observation[13:15])
    assert speed > 1.0
    expected = min((before - env.distance) / env.dt, 1.0) - overspeed_cost * (speed - 1.0)
    assert reward == pytest.approx(expected, abs=1e-5)


@pytest.mark.parametrize("seed", [0, 1])
def test_in_a_maze_the_goal_leads_along_the_planner_path_to_a_target_in_another_cell(seed):
    env = GoalReaching(maze="Medium")
    observation, _ = env.reset(seed=seed)
    maze, xy = env.planner.maze, env.unwrapped.ant_env.data.qpos[:2].copy()
    target_cell, ant_cell = maze.xy_to_cell(torch.as_tensor(env.target)), maze.xy_to_cell(torch.as_tensor(xy))
    assert not torch.equal(target_cell, ant_cell) and maze.cell_index(target_cell) >= 0
    assert np.abs(env.target - maze.cell_to_xy(target_cell).numpy()).max() <= 1.0
    expected = env.planner.goal(torch.as_tensor(xy), torch.as_tensor(env.target)).numpy()
    np.testing.assert_allclose(env.goal, expected, atol=1e-5)
    np.testing.assert_allclose(
        observation[-2:],
        goal_observation(torch.zeros(27), torch.as_tensor(xy), torch.as_tensor(expected))[-2:].numpy(),
        atol=1e-5,
    )
    seen = env.goal.copy()
    _, reward, _, _, _ = env.step(np.zeros(8))
    new_xy = env.unwrapped.ant_env.data.qpos[:2]
    expected_reward = (np.linalg.norm(seen - xy) - np.linalg.norm(seen - new_xy)) / env.dt + env.alive_bonus
    assert reward == pytest.approx(expected_reward, abs=1e-4)  # toward the goal it was shown, before the next one


def test_maze_episodes_start_in_different_cells():
    env = GoalReaching(maze="Medium")
    starts = set()
    for seed in range(6):
        env.reset(seed=seed)
        starts.add(tuple(env.planner.maze.xy_to_cell(torch.as_tensor(env.unwrapped.ant_env.data.qpos[:2])).tolist()))
    assert len(starts) > 1


@pytest.mark.parametrize("training", [True, False])
def test_reaching_the_goal(training):
    env = GoalReaching(new_goal_on_success=training)
    env.reset(seed=0)
    reached = env.goal.copy()
    env.target = env.unwrapped.ant_env.data.qpos[:2].copy()  # put the target under the ant
    _, _, terminated, _, info = env.step(np.zeros(8))
    assert info["success"]
    assert terminated == (not training)
    if training:  # a new goal, 2-4 m away
        assert not np.allclose(env.goal, reached)
        assert GOAL_DISTANCE[0] <= env.distance <= GOAL_DISTANCE[1]


@pytest.mark.parametrize("quaternion, fallen", [((1.0, 0.0, 0.0, 0.0), False), ((0.0, 1.0, 0.0, 0.0), True)])
def test_an_ant_on_its_back_ends_the_episode(quaternion, fallen):
    env = GoalReaching()
    env.reset(seed=0)
    data = env.unwrapped.ant_env.data
    data.qpos[2], data.qpos[3:7] = 0.5, quaternion  # in the healthy height range either way
    _, _, terminated, _, _ = env.step(np.zeros(8))
    assert terminated == fallen


def test_goal_observation_clips_far_goals_to_5_m():
    ant_state = torch.randn(3, 27)
    xy = torch.tensor([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    goal = torch.tensor([[3.0, 4.0], [1.0, 11.0], [-30.0, 40.0]])
    observation = goal_observation(ant_state, xy, goal)
    assert torch.equal(observation[:, :27], ant_state)
    torch.testing.assert_close(observation[:, 27:], torch.tensor([[3.0, 4.0], [0.0, 5.0], [-3.0, 4.0]]))


class OffsetPolicy(torch.nn.Module):
    """A stand-in for the trained policy: its action's first two entries are the goal offset."""

    def forward(self, observation):
        return torch.nn.functional.pad(observation[..., 27:] / 10, (0, 6))


def test_waypoint_controller_feeds_the_policy_its_goal_on_the_way_to_the_planner_waypoint():
    from tensordict.nn import TensorDictModule

    maze = MazeGeometry.named("UMaze", "ant")
    controller = AntWaypointController(maze, TensorDictModule(OffsetPolicy(), ["observation"], ["action"]))
    start, target = maze.cell_to_xy(torch.tensor([[1, 1]])), maze.cell_to_xy(torch.tensor([[3, 1]]))
    action = controller(start, torch.zeros(1, 27), target)
    waypoint = maze.waypoint(start, target)
    assert not torch.allclose(waypoint, target)  # the wall between them: the path goes round
    torch.testing.assert_close(action[:, :2], (controller.goal(start, target) - start) / 10)
    torch.testing.assert_close(controller.goal(start, target), start + 2.0 * (waypoint - start) / 4.0)  # 2 m on
    assert action.shape == (1, 8) and (action[:, 2:] == 0).all()


# UMaze (ant): free cells (1, 1)-(1, 3), (2, 3), (3, 1)-(3, 3); centres 4 m apart, (1, 1) at (-4, 4)
@pytest.mark.parametrize(
    "xy, target, goal",
    [
        ((-4.0, 4.0), (-4.0, -4.0), (-2.0, 4.0)),  # lookahead along the corridor to the next cell
        ((-3.0, 5.5), (-4.0, -4.0), (-2.5, 4.0)),  # off the axis: back onto it, the nearer the farther off
        ((2.5, 4.5), (-4.0, -4.0), (4.0, 4.0)),  # entering a turn's cell: its centre first, not the corner
        ((3.0, 3.0), (-4.0, -4.0), (4.0, 2.0)),  # round the turn: along the new heading
        ((-3.0, -3.5), (-4.5, -4.0), (-4.5, -4.0)),  # in the target's cell: the target
        ((4.5, -2.5), (0.0, -4.0), (4.0, -4.0)),  # a target on the next centre is still reached round the corner
    ],
)
def test_waypoint_goals_follow_the_corridors_axes(xy, target, goal):
    controller = AntWaypointController(MazeGeometry.named("UMaze", "ant"), actor=None, lookahead=2.0)
    torch.testing.assert_close(controller.goal(torch.tensor([xy]), torch.tensor([target])), torch.tensor([goal]))


def test_the_ant_actor_takes_the_goal_observation():
    actor = make_ant_actor(Bounded(-1.0, 1.0, shape=(8,)), hidden=16)
    action = actor(TensorDict(observation=torch.randn(4, 29), batch_size=[4]))["action"]
    assert action.shape == (4, 8) and action.abs().max() <= 1


def test_saved_weights_load_into_the_same_policy(tmp_path):
    torch.manual_seed(0)
    actor = make_ant_actor(Bounded(-1.0, 1.0, shape=(8,)), hidden=16)
    torch.save(actor.state_dict(), tmp_path / "ant_controller.pt")
    loaded = load_ant_controller(tmp_path / "ant_controller.pt")
    observation = TensorDict(observation=torch.randn(5, 29), batch_size=[5])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        torch.testing.assert_close(loaded(observation.clone())["action"], actor(observation.clone())["action"])
    with pytest.raises(FileNotFoundError, match="paper/ant_controller.py"):
        load_ant_controller(tmp_path / "missing.pt")


def test_the_package_ships_a_controller_and_how_it_was_made():
    actor = load_ant_controller()
    assert actor(TensorDict(observation=torch.zeros(2, 29), batch_size=[2]))["action"].shape == (2, 8)
    record = shipped_controller_record()
    assert record["command"].startswith("python paper/ant_controller.py") and record["frames"] > 0


@pytest.mark.parametrize(
    "height, quaternion, fallen",
    [
        (0.75, (1.0, 0.0, 0.0, 0.0), False),
        (0.25, (1.0, 0.0, 0.0, 0.0), False),
        (0.75, (0.0, 0.0, 0.0, 1.0), False),  # turned about the vertical: still upright
        (0.1, (1.0, 0.0, 0.0, 0.0), True),
        (1.2, (1.0, 0.0, 0.0, 0.0), True),
        (0.3, (0.0, 1.0, 0.0, 0.0), True),
        (0.3, (0.0, 0.0, 1.0, 0.0), True),  # on its back, in range
        (0.5, (0.9239, 0.3827, 0.0, 0.0), False),  # tilted 45 degrees
    ],
)
def test_has_fallen_reads_the_torso_height_and_orientation(height, quaternion, fallen):
    assert has_fallen(torch.tensor([height, *quaternion, *[0.0] * 22])) == fallen


@pytest.mark.parametrize("max_tilt, fallen", [(90.0, False), (60.0, True), (80.0, False)])
def test_training_episodes_end_when_the_ant_tilts_too_far(max_tilt, fallen):
    env = GoalReaching(max_tilt=max_tilt)
    env.reset(seed=0)
    data = env.unwrapped.ant_env.data
    half_angle = np.radians(75.0) / 2  # 75 degrees about the x axis, high enough not to touch the floor
    data.qpos[2], data.qpos[3:7] = 0.95, (np.cos(half_angle), np.sin(half_angle), 0.0, 0.0)
    data.qvel[:] = 0.0
    _, _, terminated, _, _ = env.step(np.zeros(8))
    assert terminated == fallen


def test_the_oracle_drives_the_ant_with_its_whole_state():
    task = make_task("four_rooms", "Medium", robot="ant")
    seen = []

    def controller(xy, rest, target, generator=None):
        seen.append((xy, rest, target))
        return torch.zeros(*xy.shape[:-1], 8)

    observation = torch.randn(3, 29)
    context = task.test_rooms
    OraclePolicy(task, controller=controller)(TensorDict(observation=observation, context=context, batch_size=[3]))
    ((xy, rest, target),) = seen
    assert torch.equal(xy, observation[:, :2]) and torch.equal(rest, observation[:, 2:])
    torch.testing.assert_close(target, task.oracle_target(context))
