"""The actor, Q and V networks of the maze benchmark, on the observation and the conditioning features."""

from __future__ import annotations

import math

from tensordict.nn import (
    AddStateIndependentNormalScale,
    NormalParamExtractor,
    TensorDictModule,
    TensorDictSequential,
)
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, TanhNormal, ValueOperator

from torchrl_sds.actions import AugmentedActionSpace, CanonicalAction

__all__ = ["ACTORS", "make_networks"]

#: The actor's distributions: ``"gaussian"``, the IQL authors' (and SDS's authors') policy, a Normal
#: whose mean is the MLP's output and whose log-std is one learned vector, clamped at -5;
#: ``"tanh_normal"``, TorchRL's sota-implementations' TanhNormal with a state-dependent scale.
ACTORS = ("gaussian", "tanh_normal")
#: The authors' lower bound on the Gaussian actor's log-std.
_LOG_STD_MIN = -5.0


def make_networks(
    conditioning: TensorDictModule,
    observation_dim: int,
    action_spec: TensorSpec,
    *,
    hidden: int = 256,
    depth: int = 2,
    actor: str = "gaussian",
    action_space: AugmentedActionSpace | None = None,
) -> tuple[ProbabilisticActor, TensorDictSequential, TensorDictSequential]:
    """An actor, a Q and a V network, each reading ``"observation"`` and ``conditioning``'s features.

    Each network first runs ``conditioning``, which writes ``"context_features"`` (the
    encoded context, or a goal), then an MLP of ``depth`` hidden layers of ``hidden`` units
    on the observation joined with those features (and the action, for Q), ReLU between layers. The actor acts in
    ``action_spec``'s box, which for SDS includes the ``a+`` slot; its distribution is one of
    :data:`ACTORS`:

    - ``"gaussian"`` (the default, the IQL and SDS authors' policy): a Normal whose mean is the
      MLP's output and whose scale is one learned vector for all states. Its deterministic
      action is the mean, clamped into the box. Advantage-weighted regression then fits the
      advantage-weighted mean of the data's actions, even where those are bang-bang (at the
      box's corners, as a waypoint controller's are).
    - ``"tanh_normal"``: a TanhNormal with a state-dependent scale (TorchRL's
      sota-implementations). On bang-bang data its maximum-likelihood fit spreads its scale
      wide and its mode, the deterministic action, goes to a corner of the box
      (``docs/findings.md``).

    Args:
        conditioning (TensorDictModule): writes ``"context_features"``; its module has
            ``out_features`` (a :class:`~torchrl_sds.ContextEncoder`).
        observation_dim (int): size of the flat observation.
        action_spec (TensorSpec): the spec of one action the actor outputs.

    Keyword Args:
        hidden (int, optional): width of each hidden layer. Defaults to 256.
        depth (int, optional): hidden layers per network. Defaults to 2.
        actor (str, optional): the actor's distribution, one of :data:`ACTORS`. Defaults to
            ``"gaussian"``.
        action_space (AugmentedActionSpace, optional): the augmented action space that
            ``action_spec`` is the spec of. With it, the Q network reads each action as the env
            does (:class:`~torchrl_sds.CanonicalAction`): exactly ``a+`` wherever the env would
            take ``a+``. Defaults to none: the Q network reads the action as it is (a labelling
            without ``a+``).

    Returns:
        ``(actor, qvalue, value)``, the networks of TorchRL's ``IQLLoss`` (``CQLLoss`` uses
        the first two).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded, Categorical
        >>> from torchrl_sds import ContextEncoder
        >>> conditioning = TensorDictModule(
        ...     ContextEncoder(Categorical(4, dtype=torch.int64)),
        ...     in_keys=["context"],
        ...     out_keys=["context_features"],
        ... )
        >>> actor, qvalue, value = make_networks(
        ...     conditioning, 4, Bounded(-1.0, 1.0, shape=(3,)), hidden=16
        ... )
        >>> batch = TensorDict(
        ...     observation=torch.zeros(5, 4),
        ...     context=torch.tensor([0, 1, 2, 3, 0]),
        ...     batch_size=[5],
        ... )
        >>> actor(batch)["action"].shape, value(batch)["state_value"].shape
        (torch.Size([5, 3]), torch.Size([5, 1]))
    """
    if actor not in ACTORS:
        raise ValueError(f"Unknown actor {actor!r}; expected one of {ACTORS}.")
    state_keys = ["observation", "context_features"]
    state_dim = observation_dim + conditioning.module.out_features
    action_dim = action_spec.shape[-1]

    def mlp(in_features, out_features):
        # ReLU, as the paper's networks (TorchRL's MLP defaults to Tanh)
        return MLP(
            in_features=in_features, out_features=out_features, num_cells=[hidden] * depth, activation_class=nn.ReLU
        )

    if actor == "gaussian":
        head = [
            TensorDictModule(mlp(state_dim, action_dim), in_keys=state_keys, out_keys=["params"]),
            TensorDictModule(
                AddStateIndependentNormalScale(action_dim, scale_lb=math.exp(_LOG_STD_MIN)),
                in_keys=["params"],
                out_keys=["loc", "scale"],
            ),
        ]
        distribution = {"distribution_class": IndependentNormal, "safe": True}  # safe: the mean, clamped
    else:
        head = [
            TensorDictModule(mlp(state_dim, 2 * action_dim), in_keys=state_keys, out_keys=["params"]),
            TensorDictModule(NormalParamExtractor(), in_keys=["params"], out_keys=["loc", "scale"]),
        ]
        distribution = {
            "distribution_class": TanhNormal,
            "distribution_kwargs": {"low": action_spec.space.low, "high": action_spec.space.high},
        }
    policy = ProbabilisticActor(
        TensorDictSequential(conditioning, *head), in_keys=["loc", "scale"], spec=action_spec, **distribution
    )
    reading = [] if action_space is None else [CanonicalAction(action_space)]
    action_key = "action" if action_space is None else "canonical_action"
    critic = ValueOperator(
        mlp(state_dim + action_dim, 1), in_keys=[*state_keys, action_key], out_keys=["state_action_value"]
    )
    qvalue = TensorDictSequential(conditioning, *reading, critic)
    value = TensorDictSequential(conditioning, ValueOperator(mlp(state_dim, 1), in_keys=state_keys))
    return policy, qvalue, value
