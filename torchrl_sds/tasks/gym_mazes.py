"""gymnasium-robotics' PointMaze and AntMaze: their ids and the env factory the tasks and data use.

The bottom of :mod:`torchrl_sds.tasks`: it imports nothing of the package, so the ant's task,
the evaluation envs and the data recorder (:mod:`torchrl_sds.data.play`) all build their
mazes here. gymnasium is imported only when a maze is made, so that the tasks' geometry and the
gridworld need none of the ``mazes`` extra.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from torchrl_sds._extras import missing_extra

if TYPE_CHECKING:
    import gymnasium as gym

__all__ = ["default_episode_length", "env_id", "make_maze_gym_env"]

_ENV_IDS = {"point": "PointMaze_{}-v3", "ant": "AntMaze_{}-v5"}


def env_id(maze: str, robot: str) -> str:
    """The gymnasium-robotics id, e.g. ``env_id("Medium", "point") == "PointMaze_Medium-v3"``."""
    if robot not in _ENV_IDS:
        raise ValueError(f"Unknown robot {robot!r}; expected one of {sorted(_ENV_IDS)}.")
    return _ENV_IDS[robot].format(maze)


def default_episode_length(maze: str, robot: str) -> int:
    """The maze's own episode length: ``max_episode_steps`` of its gymnasium-robotics registration.

    Examples:
        >>> (
        ...     default_episode_length("Medium", "point"),
        ...     default_episode_length("Medium", "ant"),
        ... )
        (600, 1000)
    """
    return int(_registered_gymnasium().spec(env_id(maze, robot)).max_episode_steps)


def make_maze_gym_env(maze: str, robot: str, max_episode_steps: int, **kwargs) -> gym.Env:
    """A gymnasium-robotics maze that never ends on its own built-in goal.

    The ant's observation leaves out contact forces, as D4RL's antmaze does (27 dims).
    """
    gymnasium = _registered_gymnasium()
    if robot == "ant":
        kwargs.setdefault("include_cfrc_ext_in_observation", False)
    return gymnasium.make(
        env_id(maze, robot),
        continuing_task=True,
        reset_target=False,
        max_episode_steps=max_episode_steps,
        **kwargs,
    )


def _registered_gymnasium():
    """gymnasium, with gymnasium-robotics' envs registered."""
    try:
        import gymnasium
        import gymnasium_robotics
    except ImportError as error:
        raise missing_extra(__name__, "mazes", error) from error
    gymnasium.register_envs(gymnasium_robotics)
    return gymnasium
