"""What a labelling of the replay buffer gives a training script, and SDS's labelling, the default.

A labelling turns a shipped task's unlabeled play data and positive examples
(:class:`~torchrl_sds.suite.LoadedTask`) into a replay buffer whose samples a stock offline-RL
loss trains on, plus what the networks need to read those samples: the action space they act
in, the module that encodes their conditioning input at ``"context_features"``, and, for goal
prediction, the module that turns a context into the goal the policy is conditioned on.
Each labelling is a function ``(loaded, settings) -> Labelling``, registered by name in
:data:`sds_paper.baselines.LABELLINGS`.
"""

from __future__ import annotations

from dataclasses import dataclass

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorDictReplayBuffer, TensorSpec
from torchrl.envs.transforms import Transform

from sds_paper.baselines.reward_labels import RewardLabelTransform
from torchrl_sds.actions import AugmentedActionSpace
from torchrl_sds.buffer import SDSReplayBuffer
from torchrl_sds.context import ContextEncoder
from torchrl_sds.suite import LoadedTask
from torchrl_sds.transform import SDSTransform

__all__ = [
    "Labelling",
    "LabellingSettings",
    "context_conditioning",
    "label_with_goal_test",
    "label_with_sds",
    "labelled_buffer",
]


@dataclass(frozen=True)
class LabellingSettings:
    """The settings every labelling reads (each uses those it needs).

    Attributes:
        batch_size (int): transitions per sample (the critic's batch).
        reward_scheme (str): a key of :data:`~torchrl_sds.REWARD_SCHEMES`.
        fictitious_ratio (float): SDS's share of goal examples per batch.
        separate_actor_batch (bool): SDS samples a second batch of relabelled rows for the
            actor (:class:`~torchrl_sds.SDSTransform`'s ``separate_actor_batch``).
        hidden (int): width of the hidden layers of the baselines' fitted models.
        fit_steps (int): gradient steps fitting those models.
        seed (int): seeds their fitting.
    """

    batch_size: int = 256
    reward_scheme: str = "minus_one_zero"
    fictitious_ratio: float = 0.5
    separate_actor_batch: bool = True
    hidden: int = 256
    fit_steps: int = 2000
    seed: int = 0


@dataclass
class Labelling:
    """A labelled replay buffer and what the networks need to learn from its samples.

    Attributes:
        buffer (ReplayBuffer): filled with the play data; each sample is a labelled batch.
        action_space (AugmentedActionSpace or None): SDS's augmented action space, ``None``
            where the actions stay real.
        conditioning (TensorDictModule): writes ``"context_features"``, what the networks read
            beside the observation.
        goal_module (TensorDictModule or None): writes the goal a goal-conditioned policy reads
            from the context (goal prediction); ``None`` otherwise.
        description (str): one line saying how the buffer is labelled, for the run's log.
    """

    buffer: ReplayBuffer
    action_space: AugmentedActionSpace | None
    conditioning: TensorDictModule
    goal_module: TensorDictModule | None
    description: str

    def action_spec(self, real_action_spec: TensorSpec) -> TensorSpec:
        """The spec of the actions the policy outputs: the augmented one, or ``real_action_spec``."""
        return real_action_spec if self.action_space is None else self.action_space.spec


def context_conditioning(context_spec: TensorSpec, *, blind: bool = False) -> TensorDictModule:
    """The networks' ``"context_features"``: the ``"context"`` as :class:`~torchrl_sds.ContextEncoder` encodes it."""
    return TensorDictModule(
        ContextEncoder(context_spec, blind=blind), in_keys=["context"], out_keys=["context_features"]
    )


def labelled_buffer(transitions: TensorDictBase, transform: Transform, batch_size: int) -> TensorDictReplayBuffer:
    """A buffer holding ``transitions`` whose samples of ``batch_size`` rows ``transform`` labels."""
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(transitions.numel()), transform=transform, batch_size=batch_size
    )
    buffer.extend(transitions)
    return buffer


def label_with_sds(loaded: LoadedTask, settings: LabellingSettings) -> Labelling:
    """SDS: :class:`~torchrl_sds.SDSTransform` mixes the goal examples in as fictitious ``a+`` steps.

    With ``settings.separate_actor_batch`` each sample is the critic's batch followed by the
    actor's, ``2 * batch_size`` rows in all.
    """
    sds = SDSTransform(
        loaded.goal_data,
        action_spec=loaded.action_spec,
        fictitious_ratio=settings.fictitious_ratio,
        reward_scheme=settings.reward_scheme,
        separate_actor_batch=settings.separate_actor_batch,
    )
    rows = settings.batch_size * (1 + settings.separate_actor_batch)
    # the fast path: batches of the same semantics gathered straight from the storage
    buffer = SDSReplayBuffer(sds, storage=LazyTensorStorage(loaded.transitions.numel()), batch_size=rows)
    buffer.extend(loaded.transitions)
    return Labelling(
        buffer=buffer,
        action_space=sds.action_space,
        conditioning=context_conditioning(loaded.context_spec),
        goal_module=None,
        description=repr(sds),
    )


def label_with_goal_test(loaded: LoadedTask, is_goal, settings: LabellingSettings, description: str) -> Labelling:
    """A :class:`RewardLabelTransform` labelling with ``is_goal(next_observation, context)`` as its goal test:
    what the oracle and the reward-model baselines share (real actions, the context encoded as it is)."""
    labels = RewardLabelTransform(loaded.goal_data, is_goal, reward_scheme=settings.reward_scheme)
    return Labelling(
        buffer=labelled_buffer(loaded.transitions, labels, settings.batch_size),
        action_space=None,
        conditioning=context_conditioning(loaded.context_spec),
        goal_module=None,
        description=description,
    )
