"""PDS: a pessimistic ensemble of reward models with dynamics negatives (arXiv 2408.07753)."""

from __future__ import annotations

from sds_paper.baselines.labelling import Labelling, LabellingSettings
from sds_paper.baselines.reward_models import label_with_reward_model
from torchrl_sds.suite import LoadedTask

__all__ = ["label_with_pds"]


def label_with_pds(loaded: LoadedTask, settings: LabellingSettings) -> Labelling:
    """Ten models scored as mean minus 15 standard deviations; a goal above the positives' 15th percentile."""
    return label_with_reward_model(loaded, settings, ensemble_size=10, pessimism=15.0, percentile=15.0, negatives=True)
