"""Contextual goal-oriented tasks: environments, play data, goal examples and oracles."""
from torchrl_sds.tasks.point_nav import STEP_SIZE, PointNavEnv, PointNavTask

__all__ = ["PointNavEnv", "PointNavTask", "STEP_SIZE"]
