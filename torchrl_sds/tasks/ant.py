"""The AntMaze ant's goal-reaching skill: its task, its policy network, and waypoint following.

``paper/ant_controller.py`` trains the policy with SAC on :class:`GoalReaching`;
:class:`AntWaypointController` then drives it along the maze planner's waypoints, which is
how D4RL made its antmaze play data and how
:func:`~torchrl_sds.data.play.record_maze_dataset` records ours for the ant.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torchrl.data import Bounded, TensorSpec
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal

from torchrl_sds._extras import missing_extra
from torchrl_sds.tasks.gym_mazes import make_maze_gym_env
from torchrl_sds.tasks.maze import MazeGeometry

try:
    import gymnasium as gym
except ImportError as error:
    raise missing_extra(__name__, "mazes", error) from error

__all__ = [
    "GoalReaching",
    "AntWaypointController",
    "goal_observation",
    "make_ant_actor",
    "load_ant_controller",
    "shipped_controller_record",
    "controller_tag",
    "has_fallen",
    "GOAL_DISTANCE",
    "REACHED",
    "MAX_GOAL_OFFSET",
    "CONTROLLER_WEIGHTS",
]

ARENA_CELLS = 7  # free cells per side of the training arena, walls around them
GOAL_DISTANCE = (2.0, 4.0)  # metres from the ant
REACHED = 0.5  # metres: D4RL's antmaze success radius
MAX_GOAL_OFFSET = 5.0  # the relative goal the policy sees is clipped to this length
HEALTHY_Z = (0.2, 1.0)  # torso height range of gymnasium's Ant: outside it the ant has fallen
ANT_OBSERVATION_DIM = 27  # AntMaze's "observation" without contact forces (x, y left out)
TORSO_VELOCITY = slice(13, 15)  # the torso's (vx, vy) in those 27 entries
ANT_ACTION_SPEC = Bounded(-1.0, 1.0, shape=(8,))  # the ant's joint torques
#: The trained policy's weights, shipped with the package; ``ant_controller.json`` beside them
#: says how they were made and how well they do. ``paper/ant_controller.py`` makes both.
CONTROLLER_WEIGHTS = Path(__file__).with_name("ant_controller.pt")


def goal_observation(ant_observation: torch.Tensor, xy: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """The policy's input: the ant's 27 entries, then ``goal - xy`` clipped to ``MAX_GOAL_OFFSET``.

    Examples:
        >>> goal = torch.tensor([6.0, 8.0])
        >>> goal_observation(torch.zeros(27), torch.zeros(2), goal)[-2:]
        tensor([3., 4.])
    """
    offset = goal - xy
    length = offset.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    return torch.cat([ant_observation, offset * (MAX_GOAL_OFFSET / length).clamp(max=1.0)], -1)


def make_ant_actor(action_spec: TensorSpec, hidden: int = 256) -> ProbabilisticActor:
    """The controller's policy: a 2-layer MLP on :func:`goal_observation` to a TanhNormal."""
    action_dim = action_spec.shape[-1]
    return ProbabilisticActor(
        TensorDictModule(
            torch.nn.Sequential(
                MLP(in_features=ANT_OBSERVATION_DIM + 2, out_features=2 * action_dim, num_cells=[hidden] * 2),
                NormalParamExtractor(),
            ),
            in_keys=["observation"],
            out_keys=["loc", "scale"],
        ),
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
    )


def has_fallen(ant_observation, max_tilt: float = 90.0) -> bool:
    """Whether the ant is down: its torso out of the healthy height range, or tilted over.

    Reads the torso's height and orientation quaternion ``(w, x, y, z)``, the first five of
    the 27 entries. On its back the torso can stay above the height range's floor, so the
    angle between the torso's up axis and the vertical is checked too: past ``max_tilt``
    degrees (default 90: on its side or back) the ant counts as down.

    Examples:
        >>> upright, on_its_back, tilted = torch.zeros(3, 27)
        >>> upright[:2] = torch.tensor([0.6, 1.0])  # quaternion (1, 0, 0, 0)
        >>> on_its_back[:3] = torch.tensor([0.3, 0.0, 1.0])  # half a turn about x
        >>> tilted[:3] = torch.tensor([0.6, 0.866, 0.5])  # 60 degrees about x
        >>> has_fallen(upright), has_fallen(on_its_back), has_fallen(tilted)
        (False, True, False)
        >>> has_fallen(tilted, max_tilt=45.0)
        True
    """
    height, _, qx, qy, _ = (float(v) for v in ant_observation[:5])
    up_axis_z = 1.0 - 2.0 * (qx * qx + qy * qy)  # the torso's up axis, world z component
    return not HEALTHY_Z[0] <= height <= HEALTHY_Z[1] or up_axis_z < math.cos(math.radians(max_tilt))


def load_ant_controller(path: str | Path | None = None) -> ProbabilisticActor:
    """The trained goal-reaching policy: :func:`make_ant_actor` with the weights at ``path``.

    Args:
        path: a state dict saved by ``paper/ant_controller.py`` (its ``ant_controller.pt``).
            Defaults to the weights shipped with the package (:data:`CONTROLLER_WEIGHTS`).

    Examples:
        >>> actor = load_ant_controller()
        >>> batch = TensorDict(observation=torch.zeros(3, 29), batch_size=[3])
        >>> actor(batch)["action"].shape
        torch.Size([3, 8])
    """
    path = Path(path or CONTROLLER_WEIGHTS)
    if not path.exists():
        raise FileNotFoundError(f"No ant controller weights at {path}; `python paper/ant_controller.py` trains them.")
    weights = torch.load(path, weights_only=True, map_location="cpu")
    hidden = weights["module.0.module.0.0.weight"].shape[0]
    actor = make_ant_actor(ANT_ACTION_SPEC, hidden)
    actor.load_state_dict(weights)
    return actor.eval()


def shipped_controller_record() -> dict:
    """How the shipped weights were made: frames, success over trials, the command."""
    return json.loads(CONTROLLER_WEIGHTS.with_suffix(".json").read_text())


def controller_tag(path: str | Path | None = None) -> str:
    """A short hash of the controller's weights (default: the shipped ones), naming its data.

    AntMaze datasets carry it in their ids, so data recorded by one controller are never
    taken for another's.
    """
    return hashlib.sha256(Path(path or CONTROLLER_WEIGHTS).read_bytes()).hexdigest()[:8]


class GoalReaching(gym.Wrapper):
    """The AntMaze ant reaching goals: in an open 7 x 7-cell arena, or along a maze's corridors.

    In the open arena (``maze=None``) each episode starts near the centre and goals are drawn
    2-4 m away. In a maze (``"UMaze"``, ``"Medium"``, ``"Large"``) episodes start in any free
    cell, targets are drawn near the centres of other cells, and the policy's goal is where
    :class:`AntWaypointController` heads on the planner's path to the target: the skill the
    ant's play data need, turns at walls included. Observation: :func:`goal_observation` of
    that goal. Reward: the speed toward it (m/s, at most ``max_speed``), minus
    ``overspeed_cost`` per m/s of the torso's horizontal speed above ``max_speed``, plus
    ``alive_bonus``, minus ``ctrl_cost * |a|^2``: a steady gait beats a bounding one, which
    flips in long runs. The episode ends (``terminated``) when the ant falls or tilts past
    ``max_tilt`` degrees (:func:`has_fallen`). With ``new_goal_on_success`` a target reached
    within ``REACHED`` is replaced by a new one (training); otherwise reaching it ends the
    episode (evaluation).
    ``info["success"]`` is True on the step a target is reached.

    Examples:
        >>> env = GoalReaching(maze="UMaze")
        >>> observation, _ = env.reset(seed=0)
        >>> distance = np.linalg.norm(env.goal - env.unwrapped.data.qpos[:2])
        >>> observation.shape, bool(distance <= 4.0)
        ((29,), True)
    """

    def __init__(
        self,
        *,
        maze: str | None = None,
        alive_bonus=0.5,
        ctrl_cost=0.05,
        max_speed=1.0,
        overspeed_cost=1.0,
        max_tilt=60.0,
        new_goal_on_success=True,
        max_episode_steps=10**6,
    ):
        if maze is None:
            layout = [[1] * (ARENA_CELLS + 2)] + [[1] + [0] * ARENA_CELLS + [1] for _ in range(ARENA_CELLS)]
            layout.append([1] * (ARENA_CELLS + 2))
            centre = (ARENA_CELLS + 2) // 2
            layout[centre][centre] = "r"
            self.planner = None
        else:
            geometry = MazeGeometry.named(maze, "ant")
            layout = [list(row) for row in geometry.layout]  # no reset cell marked: episodes start anywhere
            self.planner = AntWaypointController(geometry, actor=None)
        super().__init__(make_maze_gym_env(maze or "UMaze", "ant", max_episode_steps, maze_map=layout))
        self.half_width = ARENA_CELLS * self.env.unwrapped.maze.maze_size_scaling / 2 - 1.0  # 1 m from walls
        self.alive_bonus, self.ctrl_cost, self.max_tilt = alive_bonus, ctrl_cost, max_tilt
        self.max_speed, self.overspeed_cost = max_speed, overspeed_cost
        self.new_goal_on_success = new_goal_on_success
        self.dt = self.env.unwrapped.ant_env.dt
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (ANT_OBSERVATION_DIM + 2,), np.float64)

    def _draw_target(self, xy):
        if self.planner is not None:  # within 1 m of the centre of another free cell
            maze = self.planner.maze
            here = maze.xy_to_cell(torch.as_tensor(xy))
            others = maze.free_cells[(maze.free_cells != here).any(-1)]
            centre = maze.cell_to_xy(others[self.np_random.integers(len(others))]).numpy()
            return centre + self.np_random.uniform(-1.0, 1.0, 2)
        while True:  # a goal 2-4 m away, inside the arena
            angle, distance = self.np_random.uniform(0, 2 * np.pi), self.np_random.uniform(*GOAL_DISTANCE)
            goal = xy + distance * np.array([np.cos(angle), np.sin(angle)])
            if np.abs(goal).max() <= self.half_width:
                return goal

    def _aim(self, xy):
        """Point the policy's goal at the target, through the planner's waypoints in a maze."""
        if self.planner is None:
            self.goal = self.target
        else:
            self.goal = self.planner.goal(torch.as_tensor(xy), torch.as_tensor(self.target)).numpy()
        self.distance = np.linalg.norm(self.goal - xy)

    def _observe(self, obs):
        return goal_observation(
            *(torch.as_tensor(x) for x in (obs["observation"], obs["achieved_goal"], self.goal))
        ).numpy()

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.target = self._draw_target(obs["achieved_goal"])
        self._aim(obs["achieved_goal"])
        return self._observe(obs), {"success": np.array(False)}

    def step(self, action):
        obs, _, _, truncated, _ = self.env.step(action)
        xy = obs["achieved_goal"]
        distance = np.linalg.norm(self.goal - xy)  # to the goal the policy saw when it acted
        speed = min((self.distance - distance) / self.dt, self.max_speed)
        overspeed = max(float(np.linalg.norm(obs["observation"][TORSO_VELOCITY])) - self.max_speed, 0.0)
        reward = (
            speed - self.overspeed_cost * overspeed + self.alive_bonus - self.ctrl_cost * float(np.square(action).sum())
        )
        fallen = has_fallen(obs["observation"], self.max_tilt)  # on its back, too: no alive bonus for lying there
        success = np.linalg.norm(self.target - xy) <= REACHED
        terminated = fallen or (success and not self.new_goal_on_success)
        if success and self.new_goal_on_success:
            self.target = self._draw_target(xy)
        self._aim(xy)
        return self._observe(obs), reward, terminated, truncated, {"success": np.array(success)}


class AntWaypointController:
    """Drives the ant along the maze planner's waypoints with a goal-reaching policy.

    ``controller(xy, ant_observation, target_xy)`` gives the policy a goal on the line from the
    centre of the ant's cell to the next cell's centre on the planner's path (the corridor's
    axis), ``lookahead`` metres on from the ant less its distance from the axis (so an ant
    entering a turn's cell heads for its centre first, and the goal slides round the corner as
    it comes), between the two centres; or the target itself once in the target's cell. It
    returns the policy's deterministic action plus N(0, noise^2), clipped to [-1, 1]. Heading
    for the next centre straight away, as the point mass does, cuts the corners of turns at
    full speed: the ant flips.

    Args:
        maze (MazeGeometry): the maze (AntMaze scaling).
        actor: a policy from :func:`make_ant_actor` (trained by ``paper/ant_controller.py``).
        noise (float, optional): action noise. Defaults to ``0``.
        lookahead (float, optional): metres from the ant's projection to its goal. Defaults
            to ``2.0``, the near end of the goal distances the policy was trained on.

    Examples:
        >>> maze = MazeGeometry.named("UMaze", "ant")
        >>> controller = AntWaypointController(maze, make_ant_actor(ANT_ACTION_SPEC))
        >>> start = maze.cell_to_xy(torch.tensor([1, 1]))
        >>> target = maze.cell_to_xy(torch.tensor([3, 1]))
        >>> # on the axis, 2.2 m on from the centre
        >>> controller.goal(start + torch.tensor([0.5, 0.3]), target)
        tensor([-1.8000,  4.0000])
        >>> controller(start, torch.zeros(27), target).shape
        torch.Size([8])
    """

    def __init__(self, maze: MazeGeometry, actor, noise: float = 0.0, lookahead: float = 2.0):
        self.maze, self.actor, self.noise, self.lookahead = maze, actor, noise, lookahead

    def goal(self, xy: torch.Tensor, target_xy: torch.Tensor) -> torch.Tensor:
        """Where the policy heads from ``xy`` on its way to ``target_xy``."""
        next_centre, heads_for_target = self.maze.next_on_path(xy, target_xy)
        centre = self.maze.cell_to_xy(self.maze.xy_to_cell(xy))
        axis = next_centre - centre
        length = axis.norm(dim=-1, keepdim=True)
        direction = axis / length.clamp_min(1e-6)
        offset = xy - centre
        along = (offset * direction).sum(-1, keepdim=True)
        off_axis = (offset - along * direction).norm(dim=-1, keepdim=True)
        ahead = along + self.lookahead - off_axis
        on_axis = centre + torch.minimum(ahead.clamp_min(0.0), length) * direction
        return torch.where(heads_for_target.unsqueeze(-1), target_xy, on_axis)

    @torch.no_grad()
    def __call__(self, xy, ant_observation, target_xy, generator: torch.Generator | None = None) -> torch.Tensor:
        observation = goal_observation(ant_observation.float(), xy.float(), self.goal(xy.float(), target_xy.float()))
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            action = self.actor(TensorDict(observation=observation, batch_size=observation.shape[:-1]))["action"]
        if self.noise:
            action = action + self.noise * torch.randn(action.shape, generator=generator)
        return action.clamp(-1.0, 1.0)
