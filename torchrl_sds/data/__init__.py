"""Offline datasets as TorchRL transitions."""
from torchrl_sds.data.minari_io import load_minari_transitions, minari_replay_buffer

__all__ = ["load_minari_transitions", "minari_replay_buffer"]
