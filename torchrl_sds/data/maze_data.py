"""The maze benchmark's data: play data on disk as Minari datasets, goal examples per task.

``python -m torchrl_sds.data.maze_data`` records the quick PointMaze dataset (if it is not on
disk yet), loads it back through :func:`~torchrl_sds.data.load_minari_transitions`, builds
the goal examples of the three tasks, saves them and draws each task as a PNG.
``--robot ant`` does the same for AntMaze, the ant driven by the shipped controller.
"""

from __future__ import annotations

import argparse
import fcntl
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from tqdm import tqdm

from torchrl_sds.data.minari_io import load_minari_transitions
from torchrl_sds.data.play import record_maze_dataset
from torchrl_sds.files import verify_manifest, write_manifest
from torchrl_sds.goals import ContextGoalDataset
from torchrl_sds.tasks.ant import controller_tag
from torchrl_sds.tasks.maze_tasks import MazeTask, UncoveredGoalError
from torchrl_sds.tasks.pictures import draw_task
from torchrl_sds.tasks.registry import TASKS, make_task

__all__ = ["SIZES", "dataset_id", "learner_transitions", "load_or_record", "build_goal_examples", "main"]

#: Dataset sizes in transitions ("tiny" is for tests).
SIZES = {"tiny": 2_000, "quick": 100_000, "full": 1_000_000}
#: Version of each kind's recording, the last part of its id: ``"play"`` data travel between
#: D4RL's start and goal cells since v1 (v0: the central junction and the cell farthest from it).
VERSIONS = {"play": 1}


def _recorder(robot: str, kind: str) -> str:
    """``"-<hash>"`` of the ant controller that records the data, so new weights mean new data."""
    if robot == "ant" and kind != "random":
        return f"-{controller_tag()}"
    return ""


def dataset_id(maze: str, robot: str = "point", kind: str = "diverse", size: str = "quick") -> str:
    """Our local Minari ids, e.g. ``"sds/pointmaze-medium-diverse-quick-v0"``.

    The ant's ids end with a hash of the shipped controller's weights, before the version
    (:data:`VERSIONS`).
    """
    return f"sds/{robot}maze-{maze.lower()}-{kind}-{size}{_recorder(robot, kind)}-v{VERSIONS.get(kind, 0)}"


def learner_transitions(raw: TensorDictBase, robot: str = "point") -> TensorDict:
    """What the learner sees of Minari maze transitions: state, action, next state, no reward.

    The state is the point maze's ``[x, y, vx, vy]``, or, for the ant, ``[x, y]`` followed by
    the ant's 27-dim observation (D4RL's 29-dim layout). The environment's own goal, reward
    and done flags are dropped: the play data carry none.
    """

    def state(observation: TensorDictBase) -> torch.Tensor:
        if robot == "ant":
            return torch.cat([observation["achieved_goal"], observation["observation"]], -1)
        return observation["observation"]

    return TensorDict(
        observation=state(raw["observation"]),
        action=raw["action"],
        episode=raw["episode"],
        step=raw["step"],
        next=TensorDict(observation=state(raw["next", "observation"]), batch_size=raw.batch_size),
        batch_size=raw.batch_size,
    )


def load_or_record(
    maze: str, *, robot="point", kind="diverse", size="quick", root="data/minari", seed=0, progress=True
) -> TensorDict:
    """The learner transitions of our dataset, recorded first if it is not on disk.

    Processes asking for the same dataset (e.g. benchmark workers) take turns: one records,
    the others wait and then load its data. Different datasets record in parallel. A data
    folder where no lock file can be made (read-only) is read without one. The files of a
    dataset recorded here are checked against the sizes and digests of its ``manifest.json``
    before they are read.
    """
    name = dataset_id(maze, robot, kind, size)
    folder = Path(root) / name

    def load():
        verify_manifest(folder, remedy=f"delete {str(folder)!r} to record the dataset again")
        return learner_transitions(load_minari_transitions(name, root=root), robot)

    Path(root).mkdir(parents=True, exist_ok=True)
    try:
        lock = open(Path(root) / f".recording-{name.replace('/', '_')}.lock", "w")
    except OSError:  # a read-only data folder: nothing records into it, so it is read as it is
        return load()
    with lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes, or its process dies
        try:
            return load()
        except FileNotFoundError:
            record_maze_dataset(
                name, maze=maze, robot=robot, kind=kind, num_steps=SIZES[size], seed=seed, root=root, progress=progress
            )
            write_manifest(folder)  # so that a later load detects a truncated or altered copy
            return load()


def build_goal_examples(
    task: MazeTask, states: torch.Tensor, *, source: str = "dataset", seed: int = 0
) -> ContextGoalDataset:
    """Goal examples of ``task`` from dataset ``states`` (``"dataset"``) or the oracle (``"oracle"``)."""
    generator = torch.Generator().manual_seed(seed)
    if source == "dataset":
        return task.goal_examples(states, generator=generator)
    if source == "oracle":
        return task.oracle_goal_examples(states, generator=generator)
    raise ValueError(f"source must be 'dataset' or 'oracle', got {source!r}.")


def goal_examples_path(
    out: str | Path, maze: str, kind: str, size: str, task: str, source: str, robot: str = "point"
) -> Path:
    return Path(out) / f"{robot}-{maze.lower()}-{kind}-{size}{_recorder(robot, kind)}" / f"{task}-{source}"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maze", default="Medium", choices=["UMaze", "Medium", "Large"])
    parser.add_argument("--robot", default="point", choices=["point", "ant"])
    parser.add_argument("--kind", default="diverse", choices=["diverse", "play"])
    parser.add_argument("--size", default="quick", choices=sorted(SIZES))
    parser.add_argument("--root", default="data/minari", help="Minari datasets folder")
    parser.add_argument("--out", default="data/goals", help="goal examples and pictures")
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seeds a new recording; existing datasets and goal folders are reused as they are",
    )
    parser.add_argument("--no-pictures", action="store_true")
    args = parser.parse_args(argv)

    transitions = load_or_record(
        args.maze, robot=args.robot, kind=args.kind, size=args.size, root=args.root, seed=args.seed
    )
    states = transitions["observation"]
    print(
        f"{dataset_id(args.maze, args.robot, args.kind, args.size)}: {len(states)} transitions, "
        f"mean |state| {states.abs().mean():.3f} (non-zero: loaded for real)"
    )
    jobs = [(name, source) for name in TASKS for source in ("dataset", "oracle")]
    for name, source in tqdm(jobs, desc="goal examples"):
        path = goal_examples_path(args.out, args.maze, args.kind, args.size, name, source, args.robot)
        if path.exists():
            continue  # never overwrite what is on disk
        task = make_task(name, args.maze, args.robot)
        try:
            goal_data = build_goal_examples(task, states, source=source, seed=args.seed)
        except UncoveredGoalError as error:  # e.g. play data that never go near the task's target
            tqdm.write(f"{name} ({source}): skipped, {error}")
            continue
        goal_data.save(path)
        tqdm.write(f"{name} ({source}): {len(goal_data)} goal examples -> {path}")
    if not args.no_pictures:
        for name in TASKS:
            task = make_task(name, args.maze, args.robot)
            path = goal_examples_path(args.out, args.maze, args.kind, args.size, name, "dataset", args.robot)
            if not path.exists():
                continue
            goal_data = ContextGoalDataset.load(path)
            robot = "" if args.robot == "point" else f"{args.robot}-"  # the point's pictures keep their names
            picture = (
                Path(args.out) / f"{name}-{robot}{args.maze.lower()}-{args.kind}-{args.size}"
                f"{_recorder(args.robot, args.kind)}.png"
            )
            draw_task(task, states, goal_data, picture)
            print(f"picture: {picture}")


if __name__ == "__main__":
    main()
