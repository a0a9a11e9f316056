"""D4RL-style play data for gymnasium-robotics mazes, recorded as Minari datasets.

The robot follows waypoints of the maze planner, with Gaussian action noise: the point mass
with a PD controller (how D4RL's maze2d data were made), the ant with the goal-reaching policy
trained by ``paper/ant_controller.py`` (how D4RL's antmaze data were made):

- ``"diverse"``: each new target is a uniformly random free cell, episodes start anywhere;
- ``"play"``: targets and starts are drawn from a fixed, hand-picked-like subset of the
  cells (:func:`play_cells`: the evaluation's start and target, and others chosen by a fixed
  seed, a quarter of the cells), as D4RL's antmaze ``play`` data command the robot between
  hand-picked locations;
- ``"random"``: uniformly random actions, for any robot.

The data carry no context and no terminal flag: episodes end by time limit (or, for the ant,
when it falls over or reaches no target for :data:`ANT_STUCK_STEPS` steps), and the
environment's own reward (its built-in goal) is recorded by Minari but ignored by SDS.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import torch
from tqdm import tqdm

from torchrl_sds.data.minari_io import _import_minari
from torchrl_sds.tasks.ant import has_fallen
from torchrl_sds.tasks.controllers import waypoint_controller
from torchrl_sds.tasks.gym_mazes import env_id, make_maze_gym_env
from torchrl_sds.tasks.maze import MazeGeometry
from torchrl_sds.tasks.registry import make_task

__all__ = ["KINDS", "NOISE", "ANT_STUCK_STEPS", "play_cells", "record_maze_dataset"]

KINDS = ("play", "diverse", "random")
#: Default action noise per robot; the ant's is that of Minari's re-creation of D4RL's antmaze data.
NOISE = {"point": 0.3, "ant": 0.2}
#: An ant that reaches no target for this many steps is stuck (on a wall, say): a new episode starts.
ANT_STUCK_STEPS = 500


def play_cells(maze: str, seed: int = 1234) -> torch.Tensor:
    """The fixed subset of ``maze``'s cells that ``"play"`` data travel between, ``[k, 2]``.

    The evaluation's start cell and the ``original`` task's target cell, then cells drawn by
    ``seed``: a quarter of the free cells in all, at least 4. D4RL's hand-picked locations
    include its evaluation goal; without it, play data need never come near the target.

    Examples:
        >>> play_cells("UMaze").tolist()[:2]  # D4RL's start, then its goal
        [[1, 1], [3, 1]]
    """
    task = make_task("original", maze)
    free = task.maze.free_cells
    first = task.maze.cell_index(torch.stack([task.start_cell, task.maze.xy_to_cell(task.target)]))
    others = torch.randperm(len(free), generator=torch.Generator().manual_seed(seed))
    order = torch.cat([first, others[~torch.isin(others, first)]])
    return free[order[: max(4, len(free) // 4)]]


@contextlib.contextmanager
def _minari_root(root: str | Path | None):
    if root is None:
        yield
        return
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(Path(root).resolve())  # minari needs it absolute
    try:
        yield
    finally:
        if previous is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous


def record_maze_dataset(
    dataset_id: str,
    *,
    maze: str = "Medium",
    robot: str = "point",
    kind: str = "diverse",
    num_steps: int = 100_000,
    episode_length: int = 1000,
    noise: float | None = None,
    seed: int = 0,
    root: str | Path | None = None,
    progress: bool = True,
    controller=None,
):
    """Records ``num_steps`` steps of maze play data as the Minari dataset ``dataset_id``.

    Args:
        dataset_id: a Minari id, ``"namespace/name-v0"``.

    Keyword Args:
        maze: ``"UMaze"``, ``"Medium"`` or ``"Large"``.
        robot: ``"point"`` or ``"ant"``.
        kind: one of :data:`KINDS`.
        num_steps: total number of transitions (the last episode is cut to fit).
        episode_length: steps per episode.
        noise: standard deviation of the Gaussian noise on the controller's actions (default:
            the robot's entry in :data:`NOISE`).
        seed: seeds the environment, the targets and the noise.
        root: the Minari datasets folder (default: Minari's, or ``MINARI_DATASETS_PATH``).
        progress: show a progress bar.
        controller: what follows the planner's waypoints, called as
            ``controller(xy, rest_of_state, target_xy, generator)``; by default
            :func:`~torchrl_sds.tasks.controllers.waypoint_controller` for the robot, with ``noise``
            (for the ant: the trained policy shipped with the package).

    Returns:
        the created :class:`minari.MinariDataset`.

    Raises:
        FileExistsError: if ``dataset_id`` already exists under the root: it is never
            overwritten.

    Examples:
        >>> import tempfile
        >>> root = tempfile.mkdtemp()
        >>> data = record_maze_dataset(
        ...     "sds/pointmaze-umaze-diverse-v0",
        ...     maze="UMaze",
        ...     num_steps=300,
        ...     episode_length=100,
        ...     root=root,
        ...     progress=False,
        ... )
        >>> data.total_steps, data.total_episodes
        (300, 3)
    """
    minari = _import_minari()

    if kind not in KINDS:
        raise ValueError(f"Unknown kind {kind!r}; expected one of {KINDS}.")
    with _minari_root(root):
        if dataset_id in minari.list_local_datasets():
            raise FileExistsError(
                f"The Minari dataset {dataset_id!r} already exists under "
                f"{root or 'the Minari root'}; it is never overwritten. Delete it or pick another id."
            )
        geometry = MazeGeometry.named(maze, robot)
        cells = play_cells(maze) if kind == "play" else geometry.free_cells
        noise = NOISE[robot] if noise is None else noise
        if controller is None and kind != "random":
            controller = waypoint_controller(geometry, robot, noise)
        generator = torch.Generator().manual_seed(seed)
        env = minari.DataCollector(make_maze_gym_env(maze, robot, episode_length), record_infos=False)
        env.action_space.seed(seed)
        steps, episode = 0, 0
        bar = tqdm(total=num_steps, desc=f"recording {dataset_id}", disable=not progress, mininterval=1)
        while steps < num_steps:
            start = cells[torch.randint(len(cells), (1,), generator=generator)][0]
            obs, _ = env.reset(seed=seed + episode, options={"reset_cell": start.numpy()})
            target = geometry.sample_free_xy(1, generator, cells)[0]
            since_target = 0
            for _ in range(min(episode_length, num_steps - steps)):
                if kind == "random":
                    action = env.action_space.sample()
                else:
                    xy = torch.as_tensor(obs["achieved_goal"], dtype=torch.float32)
                    state = torch.as_tensor(obs["observation"], dtype=torch.float32)
                    if (xy - target).norm() < 0.5 * geometry.scaling:
                        target = geometry.sample_free_xy(1, generator, cells)[0]
                        since_target = 0
                    # the point's velocity follows its (x, y); the ant's observation leaves (x, y) out
                    rest = state[2:4] if robot == "point" else state
                    action = controller(xy, rest, target, generator).numpy()
                obs, *_ = env.step(action)
                steps, since_target = steps + 1, since_target + 1
                bar.update()
                stuck = kind != "random" and since_target > ANT_STUCK_STEPS
                if robot == "ant" and (has_fallen(obs["observation"]) or stuck):
                    break  # an ant on its back (or stuck) stays there: start the next episode
            episode += 1
        bar.close()
        dataset = env.create_dataset(
            dataset_id=dataset_id,
            eval_env=env.spec,
            author="torchrl-sds",
            author_email="torchrl-sds@users.noreply.github.com",
            code_permalink="https://github.com/torchrl-sds/torchrl-sds",
            algorithm_name="random-actions" if kind == "random" else f"sds-{kind}-planner-{type(controller).__name__}",
            description=(
                f"{kind} data on {env_id(maze, robot)}: {num_steps} steps, episodes of "
                f"{episode_length} steps, action noise {noise}, seed {seed}. Made by torchrl-sds."
            ),
        )
        env.close()
    return dataset
