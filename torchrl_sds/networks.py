"""The actor, Q and V networks of the maze benchmark, on the observation and the conditioning features."""

from __future__ import annotations

from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torchrl.data import TensorSpec
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

__all__ = ["make_networks"]


def make_networks(
    conditioning: TensorDictModule, observation_dim: int, action_spec: TensorSpec, *, hidden: int = 256, depth: int = 2
) -> tuple[ProbabilisticActor, TensorDictSequential, TensorDictSequential]:
    """An actor, a Q and a V network, each reading ``"observation"`` and ``conditioning``'s features.

    Each network first runs ``conditioning``, which writes ``"context_features"`` (the
    encoded context, or a goal), then an MLP of ``depth`` hidden layers of ``hidden`` units
    on the observation joined with those features (and the action, for Q). The actor is a
    TanhNormal policy over ``action_spec``'s box, which for SDS includes the ``a+`` slot.

    Args:
        conditioning (TensorDictModule): writes ``"context_features"``; its module has
            ``out_features`` (a :class:`~torchrl_sds.ContextEncoder`).
        observation_dim (int): size of the flat observation.
        action_spec (TensorSpec): the spec of one action the actor outputs.

    Keyword Args:
        hidden (int, optional): width of each hidden layer. Defaults to 256.
        depth (int, optional): hidden layers per network. Defaults to 2.

    Returns:
        ``(actor, qvalue, value)``, the networks of TorchRL's ``IQLLoss`` (``CQLLoss`` uses
        the first two).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded, Categorical
        >>> from torchrl_sds import ContextEncoder
        >>> conditioning = TensorDictModule(ContextEncoder(Categorical(4, dtype=torch.int64)),
        ...                                 in_keys=["context"], out_keys=["context_features"])
        >>> actor, qvalue, value = make_networks(conditioning, 4, Bounded(-1.0, 1.0, shape=(3,)), hidden=16)
        >>> batch = TensorDict(observation=torch.zeros(5, 4), context=torch.tensor([0, 1, 2, 3, 0]), batch_size=[5])
        >>> actor(batch)["action"].shape, value(batch)["state_value"].shape
        (torch.Size([5, 3]), torch.Size([5, 1]))
    """
    state_keys = ["observation", "context_features"]
    state_dim = observation_dim + conditioning.module.out_features
    action_dim = action_spec.shape[-1]

    def mlp(in_features, out_features):
        return MLP(in_features=in_features, out_features=out_features, num_cells=[hidden] * depth)

    actor = ProbabilisticActor(
        TensorDictSequential(
            conditioning,
            TensorDictModule(mlp(state_dim, 2 * action_dim), in_keys=state_keys, out_keys=["params"]),
            TensorDictModule(NormalParamExtractor(), in_keys=["params"], out_keys=["loc", "scale"]),
        ),
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
    )
    qvalue = TensorDictSequential(
        conditioning, ValueOperator(mlp(state_dim + action_dim, 1), in_keys=[*state_keys, "action"])
    )
    value = TensorDictSequential(conditioning, ValueOperator(mlp(state_dim, 1), in_keys=state_keys))
    return actor, qvalue, value
