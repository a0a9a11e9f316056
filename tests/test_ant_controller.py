"""examples/ant_controller.py: the goal-reaching task the ant's SAC controller trains on, and resuming."""
from __future__ import annotations


import numpy as np
import pytest
import torch

from conftest import load_script


@pytest.fixture(scope="module")
def ant():
    return load_script("examples/ant_controller.py")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_goals_are_drawn_2_to_4_m_away_and_observed_relative_to_the_ant(ant, seed):
    env = ant.GoalReaching()
    observation, _ = env.reset(seed=seed)
    xy = env.unwrapped.ant_env.data.qpos[:2]
    assert ant.GOAL_DISTANCE[0] <= np.linalg.norm(env.goal - xy) <= ant.GOAL_DISTANCE[1]
    np.testing.assert_allclose(observation[-2:], env.goal - xy, atol=1e-6)
    assert observation.shape == (29,) and np.abs(env.goal).max() <= env.half_width


def test_reward_is_speed_toward_the_goal_plus_alive_bonus_minus_control_cost(ant):
    env = ant.GoalReaching(alive_bonus=0.5, ctrl_cost=0.05)
    env.reset(seed=0)
    before = env.distance
    action = np.full(8, 0.5)
    _, reward, terminated, _, info = env.step(action)
    expected = (before - env.distance) / env.dt + 0.5 - 0.05 * 8 * 0.25
    assert reward == pytest.approx(expected) and not terminated and not info["success"]


@pytest.mark.parametrize("training", [True, False])
def test_reaching_the_goal(ant, training):
    env = ant.GoalReaching(new_goal_on_success=training)
    env.reset(seed=0)
    reached = env.goal.copy()
    env.goal = env.unwrapped.ant_env.data.qpos[:2].copy()  # put the goal under the ant
    _, _, terminated, _, info = env.step(np.zeros(8))
    assert info["success"]
    assert terminated == (not training)
    if training:  # a new goal, 2-4 m away
        assert not np.allclose(env.goal, reached)
        assert ant.GOAL_DISTANCE[0] <= env.distance <= ant.GOAL_DISTANCE[1]


def test_training_resumes_from_its_checkpoint(ant, tmp_path):
    settings = dict(init_random_frames=200, frames_per_batch=100, updates_per_frame=0.1, batch_size=32, hidden=32,
                    eval_every=10**9, final_trials=2, trial_steps=5, checkpoint_every=200, buffer_size=1000,
                    logger="", output_dir=str(tmp_path))
    ant.main(ant.Config(frames=300, **settings))
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    assert state["frames"] == 300
    summary = ant.main(ant.Config(frames=500, **settings))
    assert summary["frames"] == 500
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=False)["frames"] == 500
    assert (tmp_path / "ant_controller.pt").exists() and summary["final"]["trials"] == 2
