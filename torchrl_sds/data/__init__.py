"""Offline datasets as TorchRL transitions: Minari I/O and the maze play data."""

from torchrl_sds.data.maze_data import build_goal_examples, learner_transitions, load_or_record
from torchrl_sds.data.minari_io import load_minari_transitions, minari_replay_buffer
from torchrl_sds.data.play import record_maze_dataset

__all__ = [
    "build_goal_examples",
    "learner_transitions",
    "load_minari_transitions",
    "load_or_record",
    "minari_replay_buffer",
    "record_maze_dataset",
]
