"""torchrl-sds: Simple Data Sharing (SDS, a.k.a. CODA) for contextual goal-oriented offline RL.

Unlabeled dynamics transitions plus positive context-goal examples become batches of an
action-augmented MDP, on which stock TorchRL losses learn context-conditioned policies.
"""

from torchrl_sds.actions import FICTITIOUS_FLAG, AugmentedActionSpace, CanonicalAction
from torchrl_sds.buffer import SDSReplayBuffer
from torchrl_sds.context import CatContext, ContextEncoder
from torchrl_sds.env import AugmentedActionTransform, ContextTransform, real_action_spec
from torchrl_sds.goals import ContextGoalDataset
from torchrl_sds.loss import SDSLoss
from torchrl_sds.transform import REWARD_SCHEMES, RewardScheme, SDSTransform

__all__ = [
    "AugmentedActionSpace",
    "AugmentedActionTransform",
    "CanonicalAction",
    "CatContext",
    "ContextEncoder",
    "ContextGoalDataset",
    "ContextTransform",
    "FICTITIOUS_FLAG",
    "REWARD_SCHEMES",
    "RewardScheme",
    "SDSLoss",
    "SDSReplayBuffer",
    "SDSTransform",
    "real_action_spec",
]

__version__ = "0.1.0"
