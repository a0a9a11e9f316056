"""Contextual goal-oriented tasks over gymnasium-robotics mazes: oracles, contexts, evaluation."""

from torchrl_sds.tasks.maze import MAZE_LAYOUTS, MazeGeometry, PDWaypointController
from torchrl_sds.tasks.maze_tasks import (
    JUNCTION_CELLS,
    FourQuartersTask,
    FourRoomsTask,
    MazeTask,
    OriginalTask,
    RandomCellsHeldOutTask,
    RandomCellsTask,
)
from torchrl_sds.tasks.registry import TASKS, make_task

__all__ = [
    "MAZE_LAYOUTS",
    "JUNCTION_CELLS",
    "TASKS",
    "FourQuartersTask",
    "FourRoomsTask",
    "MazeGeometry",
    "MazeTask",
    "OriginalTask",
    "PDWaypointController",
    "RandomCellsHeldOutTask",
    "RandomCellsTask",
    "make_task",
]
