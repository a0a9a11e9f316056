"""The offline-RL losses SDS runs on: TorchRL's stock IQL and CQL, and the terms each step minimizes.

A new backbone is a branch of :func:`make_loss` and an entry of :data:`LOSS_TERMS`.
"""

from __future__ import annotations

from torch import nn
from torchrl.objectives import CQLLoss, IQLLoss, LossModule, SoftUpdate

__all__ = ["LOSS_TERMS", "make_loss"]

#: The terms a training step sums and minimizes, per backbone (``CQLLoss`` also returns
#: ``loss_actor_bc``, for an optional behaviour-cloning warm-up, left out here).
LOSS_TERMS = {
    "iql": ("loss_actor", "loss_qvalue", "loss_value"),
    "cql": ("loss_actor", "loss_qvalue", "loss_cql", "loss_alpha"),
}


def make_loss(
    name: str,
    actor: nn.Module,
    qvalue: nn.Module,
    value: nn.Module | None = None,
    *,
    gamma: float = 0.99,
    tau: float = 0.005,
    expectile: float = 0.9,
    temperature: float = 10.0,
) -> tuple[LossModule, SoftUpdate]:
    """A stock TorchRL loss on the given networks, with its value estimator and target updater.

    Args:
        name (str): a key of :data:`LOSS_TERMS`: ``"iql"`` (``IQLLoss``, which needs
            ``value``) or ``"cql"`` (``CQLLoss`` with TorchRL's defaults; no state-value
            network).
        actor (nn.Module): the actor (:func:`~sds_paper.networks.make_networks`).
        qvalue (nn.Module): the Q network.
        value (nn.Module, optional): the state-value network (IQL's).

    Keyword Args:
        gamma (float, optional): the discount. Defaults to 0.99.
        tau (float, optional): the target networks' EMA rate. Defaults to 0.005.
        expectile (float, optional): IQL's expectile. Defaults to 0.9.
        temperature (float, optional): IQL's inverse temperature ``beta``. Defaults to 10.

    Returns:
        ``(loss_module, target_updater)``: call ``target_updater.step()`` after each step.

    Examples:
        >>> import torch
        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl.data import Bounded, Categorical
        >>> from torchrl_sds import ContextEncoder
        >>> from sds_paper.networks import make_networks
        >>> conditioning = TensorDictModule(
        ...     ContextEncoder(Categorical(4, dtype=torch.int64)),
        ...     in_keys=["context"],
        ...     out_keys=["context_features"],
        ... )
        >>> networks = make_networks(
        ...     conditioning, 4, Bounded(-1.0, 1.0, shape=(3,)), hidden=16
        ... )
        >>> loss_module, target_updater = make_loss("iql", *networks)
        >>> type(loss_module).__name__, LOSS_TERMS["iql"]
        ('IQLLoss', ('loss_actor', 'loss_qvalue', 'loss_value'))
    """
    if name == "iql":
        loss_module = IQLLoss(actor, qvalue, value, expectile=expectile, temperature=temperature)
    elif name == "cql":
        loss_module = CQLLoss(actor, qvalue)
    else:
        raise ValueError(f"Unknown loss {name!r}; expected one of {list(LOSS_TERMS)}.")
    loss_module.make_value_estimator(gamma=gamma)
    return loss_module, SoftUpdate(loss_module, tau=tau)
