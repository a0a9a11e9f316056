"""suite.load_task: one call gives a script the task's data and envs."""

from __future__ import annotations

import pytest
from torchrl.envs.utils import check_env_specs

from torchrl_sds import AugmentedActionSpace, CatContext, SDSTransform
from torchrl_sds.suite import load_task
from torchrl_sds.tasks.evaluation import OraclePolicy


@pytest.fixture(scope="module")
def loaded(tmp_path_factory):
    return load_task(
        "four_rooms",
        "UMaze",
        data_size="tiny",
        goal_source="oracle",
        data_root=str(tmp_path_factory.mktemp("minari")),
        progress=False,
    )


def test_data_are_unlabeled_transitions_and_goal_examples(loaded):
    assert set(loaded.transitions.keys()) == {"observation", "action", "next"}
    assert set(loaded.transitions["next"].keys()) == {"observation"}
    assert loaded.goal_data.goals["observation"].shape[-1] == loaded.play["observation"].shape[-1]
    assert loaded.task.success(loaded.goal_data.goals["observation"][:, :2], loaded.goal_data.contexts).all()


def test_env_takes_augmented_actions_and_rewards_the_context_goal(loaded):
    join = CatContext(loaded.context_spec)
    env = loaded.make_env(3, transforms=[join])
    try:
        check_env_specs(env)
        sds = SDSTransform(loaded.goal_data, env=env)
        assert env.action_spec.shape[-1] == loaded.action_spec.shape[-1] + 1 == sds.augmented_action_spec.shape[-1]
        oracle = OraclePolicy(loaded.task, AugmentedActionSpace(loaded.action_spec))
        rollout = env.rollout(100, oracle, break_when_any_done=False)
        success = rollout["next", "success"]
        assert success.any() and not success.all()  # the base env's own reward is for its own goal
        assert (rollout["next", "reward"] == success.float()).all()
        assert rollout["next", "observation_context"].shape[-1] == 4 + 4
    finally:
        env.close()


@pytest.mark.parametrize("entry", ["observation", "action"])
def test_bad_play_data_are_refused_as_they_load(loaded, monkeypatch, entry):
    """For every labelling: the baselines' buffers do not check what they are given."""
    from torchrl_sds import suite

    play = loaded.play.clone()
    play[entry][7] = float("nan") if entry == "observation" else 3.0  # outside [-1, 1]
    monkeypatch.setattr(suite, "load_or_record", lambda *args, **kwargs: play)
    with pytest.raises(ValueError, match=f"'{entry}': 1 of {play.numel()} rows .*the first: \\[7\\]"):
        suite.load_task("four_rooms", "UMaze", goal_source="oracle")
