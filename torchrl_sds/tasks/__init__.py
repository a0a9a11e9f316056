"""Contextual goal-oriented tasks over gymnasium-robotics mazes: oracles, contexts, evaluation."""

from torchrl_sds.tasks.maze import MAZE_LAYOUTS, MazeGeometry, PDWaypointController
from torchrl_sds.tasks.maze_tasks import START_CELLS, FourRoomsTask, MazeTask, OriginalTask, RandomCellsTask
from torchrl_sds.tasks.registry import TASKS, make_task

__all__ = [
    "MAZE_LAYOUTS",
    "START_CELLS",
    "TASKS",
    "FourRoomsTask",
    "MazeGeometry",
    "MazeTask",
    "OriginalTask",
    "PDWaypointController",
    "RandomCellsTask",
    "make_task",
]
