"""What follows the maze planner's waypoints, for each robot: the point's PD controller or the ant's policy.

Above :mod:`~torchrl_sds.tasks.maze` and :mod:`~torchrl_sds.tasks.ant`, which never import it.
"""

from __future__ import annotations

from torchrl_sds.tasks.ant import AntWaypointController, load_ant_controller
from torchrl_sds.tasks.maze import MazeGeometry, PDWaypointController

__all__ = ["waypoint_controller"]


def waypoint_controller(maze: MazeGeometry, robot: str, noise: float = 0.0):
    """What follows the planner's waypoints in ``maze`` for ``robot``.

    The point mass's :class:`~torchrl_sds.tasks.maze.PDWaypointController`, or the ant's
    :class:`~torchrl_sds.tasks.ant.AntWaypointController` with the trained policy shipped with
    the package. Either is called as ``controller(xy, rest_of_state, target_xy, generator)``
    and adds N(0, noise^2) to its actions.

    Examples:
        >>> maze = MazeGeometry.named("UMaze", "point")
        >>> type(waypoint_controller(maze, "point")).__name__
        'PDWaypointController'
    """
    if robot == "ant":
        return AntWaypointController(maze, load_ant_controller(), noise=noise)
    return PDWaypointController(maze, noise=noise)
