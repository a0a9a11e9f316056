"""Every shipped CGO task by name: the maze tasks and their language versions.

Above :mod:`~torchrl_sds.tasks.maze_tasks` and :mod:`~torchrl_sds.tasks.language_tasks`,
which never import it. A new maze task is its class (a :class:`~torchrl_sds.tasks.MazeTask`)
and one entry of :data:`TASKS`.
"""

from __future__ import annotations

from torchrl_sds.language import SentenceEncoder
from torchrl_sds.tasks.language_tasks import make_language_task
from torchrl_sds.tasks.maze import MazeGeometry
from torchrl_sds.tasks.maze_tasks import (
    FourQuartersTask,
    FourRoomsTask,
    MazeTask,
    OriginalTask,
    RandomCellsHeldOutTask,
    RandomCellsTask,
)

__all__ = ["LANGUAGE_TASK_NAMES", "TASKS", "TASK_NAMES", "make_task"]

#: The maze tasks by name: the paper's three CGO settings, then the variants of ours.
TASKS: dict[str, type[MazeTask]] = {
    task.name: task for task in (OriginalTask, FourRoomsTask, RandomCellsTask, RandomCellsHeldOutTask, FourQuartersTask)
}
#: Language versions (:mod:`torchrl_sds.tasks.language_tasks`; the ``language`` extra).
LANGUAGE_TASK_NAMES = ("four_rooms_language", "random_cells_language")
#: Every name :func:`make_task` builds.
TASK_NAMES = (*TASKS, *LANGUAGE_TASK_NAMES)


def make_task(name: str, maze: str = "Medium", robot: str = "point") -> MazeTask:
    """A task of :data:`TASK_NAMES` on ``maze`` for ``robot``, with its own start cell and episode length.

    ``"four_rooms_language"`` and ``"random_cells_language"`` give the language versions,
    with all-MiniLM-L6-v2 encoding the instructions.

    Examples:
        >>> task = make_task("four_rooms", "UMaze")
        >>> task.name, task.context_spec.space.n, task.start_cell, task.episode_length
        ('four_rooms', 4, tensor([1, 1]), 300)
    """
    if name in LANGUAGE_TASK_NAMES:
        return make_language_task(name.removesuffix("_language"), maze, robot, encoder=SentenceEncoder())
    if name not in TASKS:
        raise ValueError(f"Unknown task {name!r}; expected one of {list(TASK_NAMES)}.")
    return TASKS[name](MazeGeometry.named(maze, robot), robot)
