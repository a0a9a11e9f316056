"""UDS+RP: a reward model fitted with unlabeled dynamics states as negatives (arXiv 2408.07753)."""

from __future__ import annotations

from sds_paper.baselines.labelling import Labelling, LabellingSettings
from sds_paper.baselines.reward_models import label_with_reward_model
from torchrl_sds.suite import LoadedTask

__all__ = ["label_with_uds_rp"]


def label_with_uds_rp(loaded: LoadedTask, settings: LabellingSettings) -> Labelling:
    """One model, with as many (dynamics state, training context) negatives as positives; 5th percentile."""
    return label_with_reward_model(loaded, settings, ensemble_size=1, pessimism=0.0, percentile=5.0, negatives=True)
