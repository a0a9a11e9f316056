"""SDSLoss: a stock TorchRL loss whose actor trains on relabelled rows only, as the paper's does."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import NestedKey, NonTensorData, TensorDict, TensorDictBase
from torchrl.objectives import CQLLoss, DiscreteCQLLoss, DiscreteIQLLoss, IQLLoss, LossModule

__all__ = ["ACTOR_TERMS", "PER_ROW_LOSSES", "SDSLoss"]

#: Output entries of TorchRL's losses that belong to the actor: they are averaged over the
#: actor's rows. ``loss_alpha`` tunes the actor's entropy (CQL); ``loss_cql`` is the critic's.
ACTOR_TERMS = ("loss_actor", "loss_actor_bc", "loss_alpha")

#: TorchRL's losses that SDSLoss wraps: with ``reduction="none"`` each returns per-row terms, and
#: its actor's terms are those of :data:`ACTOR_TERMS`. Others of TorchRL's (``BCLoss``, whose
#: actor term is ``loss_bc``; ``SACLoss``, ...) are refused; a loss written on ``LossModule``
#: itself is checked by what it returns.
PER_ROW_LOSSES = (IQLLoss, CQLLoss, DiscreteIQLLoss, DiscreteCQLLoss)


class SDSLoss(LossModule):
    """Wraps a stock TorchRL loss so that its actor never trains on the fictitious action ``a+``.

    The paper trains the actor (IQL's advantage-weighted regression, CQL's policy term) on
    relabelled dynamics transitions only: on a fictitious row the data action is ``a+``, so an
    actor trained there learns to emit it, and a stock update that averages the actor term over
    all rows of an :class:`~torchrl_sds.SDSTransform` batch trains a policy that does nothing
    useful in the real env (``docs/drop_in.md`` has the measured collapse). ``SDSLoss`` makes
    that rule part of the loss, so a stock update (the sum of the ``loss_*`` entries, or a
    script's own three terms) stays unchanged:

    - the terms of :data:`ACTOR_TERMS` (``loss_actor``, CQL's ``loss_actor_bc`` and
      ``loss_alpha``) are reduced over the *actor rows*;
    - every other term (the Q and value regressions, ``loss_cql``, which spans the fictitious
      and the relabelled rows alike) is reduced over the *critic rows*.

    Which rows those are comes from the batch:

    - by default (``SDSTransform(..., separate_actor_batch=False)``) the critic rows are the
      whole batch and the actor rows its relabelled rows, ``~batch["is_fictitious"]``;
    - with ``SDSTransform(..., separate_actor_batch=True)``, as in the authors' code, a sample
      of ``2B`` elements holds the critic's batch of ``B`` (fictitious and relabelled rows) and
      a separate batch of ``B`` relabelled rows for the actor (the last ``B`` of the flattened
      batch, marked at ``"is_actor_batch"``), so the actor sees as many rows per step as a
      baseline's actor does. Each term is then computed on its own batch alone (some terms,
      such as CQL's ``loss_cql``, mix the rows of the batch they are computed on), through the
      wrapped loss's own term methods, so that nothing is computed that is thrown away: the
      critic's terms on the critic's batch, the actor's on the actor's (with the actor batch's
      ``entropy``).

    The wrapped module computes per-row terms (its ``reduction`` is set to ``"none"``) and
    the wrapper reduces them the way the wrapped module was asked to (``"mean"``, the
    default, ``"sum"``, or ``"none"``: per-row terms that are zero outside their rows). Its
    output has the same entries as the wrapped module's. Scalar diagnostics (``entropy``,
    ``alpha``) are the wrapped module's own, over all rows.

    .. note:: The reductions are masked sums (no boolean indexing, no host-device sync), so
        the wrapper compiles with ``torch.compile`` like the wrapped module. With a separate
        actor batch an update costs about what the wrapped module's update on ``B`` rows costs:
        each term once, on ``B`` rows (``docs/performance.md`` has the FLOP counts).

    Attributes of the wrapped module (``actor_network_params``, ``make_value_estimator``,
    ``value_network``, ...) are read through the wrapper, and its parameters and state dict
    are the wrapped module's under the prefix ``loss_module.``. Build target-network
    updaters on the wrapped module: ``SoftUpdate(sds_loss.loss_module, tau=...)``.

    Args:
        loss_module (LossModule): TorchRL's ``IQLLoss``, ``CQLLoss`` (with
            ``with_lagrange=False``), ``DiscreteIQLLoss`` or ``DiscreteCQLLoss`` (which has no
            actor: nothing of it is masked) (:data:`PER_ROW_LOSSES`), a subclass of one, or a
            loss written on ``LossModule`` itself whose ``forward`` returns per-row terms when
            its ``reduction`` is ``"none"`` and names its actor's terms as :data:`ACTOR_TERMS`
            does; built on networks that act in
            :attr:`SDSTransform.augmented_action_spec <torchrl_sds.SDSTransform.augmented_action_spec>`.

    The masks it reads are :class:`~torchrl_sds.SDSTransform`'s defaults; set others as
    TorchRL's losses set their keys, ``sds_loss.set_keys(fictitious=..., actor_batch=...)``
    (:class:`SDSLoss._AcceptedKeys`). The wrapped module's own keys are its own:
    ``sds_loss.loss_module.set_keys(...)``.

    Raises:
        TypeError: at construction, if ``loss_module`` is not a ``LossModule``, is an
            ``SDSLoss`` already, or is (or derives from) one of TorchRL's losses other than
            those of :data:`PER_ROW_LOSSES`, whose terms SDSLoss cannot reduce over their rows.
        ValueError: at construction, if the wrapped module's ``reduction`` is not ``"mean"``,
            ``"sum"`` or ``"none"``, or it is a ``CQLLoss`` with ``with_lagrange=True``; when
            called, if one of its ``loss_*`` terms is not per-row (a loss that ignores
            ``reduction``: a check of shapes, static under ``torch.compile``).
        KeyError: when called, if the batch has no mask of fictitious rows.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import (
        ...     NormalParamExtractor,
        ...     TensorDictModule,
        ...     TensorDictSequential,
        ... )
        >>> from torchrl.data import Bounded, LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl.modules import (
        ...     MLP,
        ...     ProbabilisticActor,
        ...     TanhNormal,
        ...     ValueOperator,
        ... )
        >>> from torchrl.objectives import IQLLoss, SoftUpdate
        >>> from torchrl_sds import ContextGoalDataset, SDSLoss, SDSTransform
        >>> _ = torch.manual_seed(0)
        >>> sds = SDSTransform(
        ...     ContextGoalDataset(torch.randn(4, 1), torch.randn(4, 3)),
        ...     action_spec=Bounded(-1.0, 1.0, shape=(2,)),
        ... )
        >>> rb = TensorDictReplayBuffer(
        ...     storage=LazyTensorStorage(100), transform=sds, batch_size=32
        ... )
        >>> _ = rb.extend(
        ...     TensorDict(
        ...         observation=torch.randn(100, 3),
        ...         action=torch.rand(100, 2) * 2 - 1,
        ...         next=TensorDict(observation=torch.randn(100, 3), batch_size=[100]),
        ...         batch_size=[100],
        ...     )
        ... )
        >>> spec = sds.augmented_action_spec
        >>> state = ["observation", "context"]  # 3 + 1 features
        >>> actor = ProbabilisticActor(
        ...     TensorDictSequential(
        ...         TensorDictModule(MLP(4, 6, num_cells=[16]), state, ["params"]),
        ...         TensorDictModule(
        ...             NormalParamExtractor(), ["params"], ["loc", "scale"]
        ...         ),
        ...     ),
        ...     in_keys=["loc", "scale"],
        ...     spec=spec,
        ...     distribution_class=TanhNormal,
        ...     distribution_kwargs={"low": spec.space.low, "high": spec.space.high},
        ... )
        >>> qvalue = ValueOperator(
        ...     MLP(7, 1, num_cells=[16]), in_keys=[*state, "action"]
        ... )
        >>> value = ValueOperator(MLP(4, 1, num_cells=[16]), in_keys=state)
        >>> loss_module = SDSLoss(IQLLoss(actor, qvalue, value))
        >>> target_updater = SoftUpdate(loss_module.loss_module, tau=0.005)
        >>> losses = loss_module(rb.sample())
        >>> sorted(losses.keys())
        ['entropy', 'loss_actor', 'loss_qvalue', 'loss_value']
        >>> total = losses["loss_actor"] + losses["loss_qvalue"] + losses["loss_value"]
        >>> total.backward()
    """

    @dataclass
    class _AcceptedKeys:
        """The entries SDSLoss reads; set them with ``set_keys``.

        Attributes:
            fictitious (NestedKey): the mask of fictitious rows. Defaults to ``"is_fictitious"``.
            actor_batch (NestedKey): the mask of the actor's separate batch, when the batch has
                one. Defaults to ``"is_actor_batch"``.
        """

        fictitious: NestedKey = "is_fictitious"
        actor_batch: NestedKey = "is_actor_batch"

    default_keys = _AcceptedKeys

    def __init__(self, loss_module: LossModule):
        if not isinstance(loss_module, LossModule):
            raise TypeError(f"loss_module must be a torchrl LossModule, got {type(loss_module).__name__}.")
        if isinstance(loss_module, SDSLoss):
            raise TypeError("loss_module is an SDSLoss already.")
        # The nearest of TorchRL's classes it derives from: LossModule itself for a custom loss.
        stock = next(cls for cls in type(loss_module).__mro__ if cls.__module__.startswith("torchrl."))
        if stock is not LossModule and stock not in PER_ROW_LOSSES:
            described = type(loss_module).__name__ + ("" if stock is type(loss_module) else f" (a {stock.__name__})")
            raise TypeError(
                f"loss_module: SDSLoss cannot reduce the terms of {described} over their own rows. Of TorchRL's "
                "losses it supports IQLLoss, CQLLoss (with with_lagrange=False), DiscreteIQLLoss and "
                f"DiscreteCQLLoss, whose per-row terms (reduction='none') and actor terms {ACTOR_TERMS} it knows; "
                "a loss written on LossModule itself must return per-row terms when its reduction is 'none'."
            )
        reduction = getattr(loss_module, "reduction", "mean")
        if reduction not in ("mean", "sum", "none"):
            raise ValueError(f"The wrapped module's reduction must be 'mean', 'sum' or 'none', got {reduction!r}.")
        if getattr(loss_module, "with_lagrange", False):
            raise ValueError(
                "SDSLoss reduces per-row terms (the wrapped module's reduction='none'), which TorchRL's "
                "CQLLoss cannot return with with_lagrange=True: its loss_alpha_prime is one scalar in a "
                "batch-shaped output. Build CQLLoss with with_lagrange=False."
            )
        super().__init__()
        self.loss_module = loss_module
        self.reduction = reduction
        self._scalar_output_mode = getattr(loss_module, "scalar_output_mode", None)
        loss_module.reduction = "none"
        if hasattr(loss_module, "scalar_output_mode"):  # keep its scalar diagnostics
            loss_module.scalar_output_mode = "non_tensor"

    def __getattr__(self, name: str):
        try:
            return super().__getattr__(name)
        except AttributeError:
            if name == "loss_module":
                raise
            return getattr(self._modules["loss_module"], name)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass  # SDSLoss has no value estimator: the wrapped module's keys are set on it

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The wrapped module's output on an SDS batch, each term reduced over its own rows.

        Args:
            tensordict (TensorDictBase): a sample of a buffer with an
                :class:`~torchrl_sds.SDSTransform` (or an :class:`~torchrl_sds.SDSReplayBuffer`),
                with its mask of fictitious rows and, with a separate actor batch, its mask of
                the actor's rows.

        Returns:
            A TensorDict with the wrapped module's entries: the actor's terms reduced over the
            actor rows, the others over the critic rows, the scalar diagnostics as they are.
        """
        keys = self.tensor_keys
        fictitious = tensordict.get(keys.fictitious, None)
        if fictitious is None:
            raise KeyError(
                f"SDSLoss: the batch has no mask of fictitious rows at {keys.fictitious!r}; "
                f"it holds {sorted(tensordict.keys(True, True), key=str)}. Sample it from a buffer "
                "with an SDSTransform (or an SDSReplayBuffer)."
            )
        if tensordict.get(keys.actor_batch, None) is None:
            terms, scalars = self._split(self.loss_module(tensordict), tensordict.batch_size)
            return self._output(terms, scalars, ~fictitious, None, tensordict.batch_size)
        # The wrapped module sees each batch alone: some terms (CQL's loss_cql) mix the rows of
        # the batch they are computed on, so rows of the other batch must not enter them.
        flat = tensordict.reshape(-1)
        half = flat.batch_size[0] // 2
        critic, actor, scalars = self._terms_on_their_batches(flat[:half], flat[half:])
        if self.reduction != "none":  # each term over all rows of its own batch
            return self._output({**actor, **critic}, scalars, None, None, None)
        # per-row terms over the whole sample: each is zero outside its own batch
        terms = {
            key: torch.cat(
                [torch.zeros_like(value), value] if key in actor else [value, torch.zeros_like(value)]
            ).reshape(*tensordict.batch_size, *value.shape[1:])
            for key, value in {**actor, **critic}.items()
        }
        actor_rows = (torch.arange(2 * half, device=fictitious.device) >= half).reshape(tensordict.batch_size)
        return self._output(terms, scalars, actor_rows, ~actor_rows, tensordict.batch_size)

    def _terms_on_their_batches(self, critic_batch: TensorDictBase, actor_batch: TensorDictBase):
        """``(critic terms, actor terms, scalars)``, each term computed on its own batch alone.

        Of TorchRL's losses only the kept terms are computed, through the loss's own term
        methods: for IQL the Q and value regressions on the critic's rows and the actor's
        regression on the actor's, for CQL the Q regression and the CQL penalty on the
        critic's rows and the actor's, behaviour-cloning and entropy terms on the actor's,
        for discrete CQL (no actor) the critic's rows alone. The scalar diagnostics are then
        the actor batch's (``entropy``) and the loss's own (``alpha``). A loss whose ``forward``
        is not TorchRL's own (a subclass's), or whose output a forward hook rewrites, runs whole on each batch, and its
        other entries are the critic batch's. The batch's ``td_error`` (priority) is not written:
        SDS batches refuse prioritized samplers.
        """
        loss = self.loss_module
        log_prob_key = getattr(getattr(loss, "tensor_keys", None), "log_prob", None)
        # the term methods stand for the forward only where it is TorchRL's own and nothing
        # rewrites its output (a forward hook, as select_out_keys registers; TorchRL's own
        # pre-hook only checks for a target updater)
        stock_forward = not loss._forward_hooks
        if stock_forward and type(loss).forward in (IQLLoss.forward, DiscreteIQLLoss.forward):
            loss_actor, _ = loss.actor_loss(actor_batch)
            critic = {"loss_qvalue": loss.qvalue_loss(critic_batch)[0], "loss_value": loss.value_loss(critic_batch)[0]}
            entropy = -actor_batch.get(log_prob_key).detach().mean()
            return critic, {"loss_actor": loss_actor}, {"entropy": entropy}
        if stock_forward and type(loss).forward is CQLLoss.forward:
            critic = {"loss_qvalue": loss.q_loss(critic_batch)[0], "loss_cql": loss.cql_loss(critic_batch)[0]}
            loss_actor_bc, _ = loss.actor_bc_loss(actor_batch)
            loss_actor, metadata = loss.actor_loss(actor_batch)
            loss_alpha, _ = loss.alpha_loss(metadata, mask_tensordict=actor_batch)
            actor = {"loss_actor": loss_actor, "loss_actor_bc": loss_actor_bc, "loss_alpha": loss_alpha}
            # CQLLoss._alpha: the clamped entropy weight its forward reports (pinned in tests/test_losses.py)
            return critic, actor, {"alpha": loss._alpha, "entropy": -metadata[log_prob_key].detach().mean()}
        critic, scalars = self._split(loss(critic_batch), critic_batch.batch_size)
        if isinstance(loss, DiscreteCQLLoss):  # no actor: nothing of it on the actor's rows
            return critic, {}, scalars
        actor, _ = self._split(loss(actor_batch), actor_batch.batch_size)
        actor = {key: value for key, value in actor.items() if key in ACTOR_TERMS}
        return {key: value for key, value in critic.items() if key not in actor}, actor, scalars

    def _output(self, terms: dict, scalars: dict, actor_rows, critic_rows, batch_size) -> TensorDictBase:
        """The terms reduced over their rows (``None``: all), with the other entries beside them."""
        reduced = {
            key: self._reduce(value, actor_rows if key in ACTOR_TERMS else critic_rows) for key, value in terms.items()
        }
        if self.reduction != "none":
            return TensorDict({**reduced, **scalars})
        out = TensorDict(reduced, batch_size=batch_size)
        if self._scalar_output_mode == "non_tensor":
            for key, value in scalars.items():
                out.set_non_tensor(key, value)
        return out

    def _split(self, output: TensorDictBase, batch_size: torch.Size) -> tuple[dict, dict]:
        """The wrapped module's output: (per-row entries, other entries as they are)."""
        terms, scalars = {}, {}
        for key, value in output.items():
            if isinstance(value, NonTensorData):
                scalars[key] = value.data
            elif value.ndim and value.shape[: len(batch_size)] == batch_size:
                terms[key] = value
            elif isinstance(key, str) and key.startswith("loss_"):
                # A term that is not per-row would reach the update as it is: averaged over a+ too.
                name = type(self.loss_module).__name__
                raise ValueError(
                    f"SDSLoss: {name} ignores `reduction`: with reduction='none' it returned {key!r} of shape "
                    f"{tuple(value.shape)}, not per-row terms of the batch shape {tuple(batch_size)}, so SDSLoss "
                    f"cannot reduce it over its own rows. Make {name}.forward return per-row terms when "
                    "self.reduction is 'none'."
                )
            else:
                scalars[key] = value
        return terms, scalars

    def _reduce(self, value: torch.Tensor, rows: torch.Tensor | None) -> torch.Tensor:
        if rows is not None:
            rows = rows.reshape(*rows.shape, *([1] * (value.ndim - rows.ndim)))
            # select rather than multiply: a term may be non-finite on rows it does not cover
            value = torch.where(rows, value, torch.zeros((), dtype=value.dtype, device=value.device))
        if self.reduction == "none":
            return value
        if self.reduction == "sum":
            return value.sum()
        if rows is None:
            return value.mean()
        return value.sum() / rows.expand_as(value).sum().clamp_min(1)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({type(self.loss_module).__name__}, reduction={self.reduction!r})"
