"""The augmented action space of SDS: the real actions plus one fictitious action ``a+``."""

from __future__ import annotations

import torch
from tensordict import NestedKey
from torchrl.data import (
    Binary,
    Bounded,
    Categorical,
    Composite,
    MultiCategorical,
    MultiOneHot,
    OneHot,
    TensorSpec,
    Unbounded,
)

__all__ = ["AugmentedActionSpace", "FICTITIOUS_FLAG"]

#: Value of the extra action channel that marks ``a+`` for continuous actions. Real actions
#: carry ``0`` there. It sits strictly inside the channel's bounds ``[-1, 1]`` so that a
#: tanh-squashed actor assigns it a finite log-probability (at a bound, TorchRL's
#: ``TanhNormal.log_prob`` is clipped to a large negative value: ``docs/upstream.md``).
FICTITIOUS_FLAG = 0.5
# Augmented continuous actions above this flag value are read as ``a+``.
_FLAG_THRESHOLD = FICTITIOUS_FLAG / 2


class AugmentedActionSpace:
    """The action space of the action-augmented MDP: the real actions and ``a+``.

    SDS adds one fictitious action ``a+`` to the action space of the original problem.
    This class holds the augmented spec and converts actions between the two spaces:

    - continuous actions (:class:`~torchrl.data.Bounded` or :class:`~torchrl.data.Unbounded`,
      floating point, shape ``[..., d]``) get one extra trailing channel, shape
      ``[..., d + 1]``. Real actions carry ``0`` in it; ``a+`` carries
      :data:`FICTITIOUS_FLAG` there and, in its first ``d`` entries, the zero action clamped
      into the bounds. The extra channel is bounded in ``[-1, 1]`` for bounded specs.
    - :class:`~torchrl.data.Categorical` with ``n`` actions: ``a+`` is index ``n`` of a
      ``Categorical(n + 1)``.
    - :class:`~torchrl.data.OneHot` with ``n`` actions: ``a+`` is the last entry of a
      ``OneHot(n + 1)``; real actions are padded with a ``0``.

    Mapping back (:meth:`split`) turns ``a+`` into a placeholder real action: the zero action
    clamped into the bounds (continuous) or action ``0`` (discrete).

    Args:
        action_spec (TensorSpec): the spec of the real actions. A :class:`~torchrl.data.Composite`
            is read at ``action_key``.

    Keyword Args:
        action_key (NestedKey, optional): where the action sits in a composite spec.
            Defaults to ``"action"``.

    Examples:
        >>> import torch
        >>> from torchrl.data import Bounded
        >>> space = AugmentedActionSpace(Bounded(-1.0, 1.0, shape=(2,)))
        >>> space.spec.shape
        torch.Size([3])
        >>> space.embed(torch.tensor([[0.3, -0.2]]))
        tensor([[ 0.3000, -0.2000,  0.0000]])
        >>> space.fictitious((1,))
        tensor([[0.0000, 0.0000, 0.5000]])
        >>> real, is_fictitious = space.split(torch.tensor([[0.3, -0.2, 0.0], [0.9, 0.9, 0.5]]))
        >>> real, is_fictitious
        (tensor([[ 0.3000, -0.2000],
                [ 0.0000,  0.0000]]), tensor([False,  True]))
    """

    def __init__(self, action_spec: TensorSpec, *, action_key: NestedKey = "action"):
        if isinstance(action_spec, Composite):
            if action_key not in action_spec.keys(True, True):
                raise KeyError(
                    f"The composite action spec has no entry {action_key!r}; "
                    f"its leaves are {list(action_spec.keys(True, True))}."
                )
            action_spec = action_spec[action_key]
        self.base_spec = action_spec
        self.kind = _spec_kind(action_spec)
        device = action_spec.device
        if self.kind == "continuous":
            if action_spec.ndim == 0:
                raise ValueError("A continuous action spec needs a trailing action dimension, got shape [].")
            *lead, d = action_spec.shape
            self.n = d
            if isinstance(action_spec, Bounded):
                low = action_spec.space.low
                high = action_spec.space.high
                flag_low = torch.full((*lead, 1), -1.0, dtype=low.dtype, device=low.device)
                self.spec = Bounded(
                    torch.cat([low, flag_low], -1),
                    torch.cat([high, -flag_low], -1),
                    shape=(*lead, d + 1),
                    dtype=action_spec.dtype,
                    device=device,
                )
                self._placeholder = torch.zeros_like(low).clamp(low, high)
            else:
                self.spec = Unbounded(shape=(*lead, d + 1), dtype=action_spec.dtype, device=device)
                self._placeholder = torch.zeros(action_spec.shape, dtype=action_spec.dtype, device=device)
            flag = torch.full((*lead, 1), FICTITIOUS_FLAG, dtype=action_spec.dtype, device=device)
            self._fictitious = torch.cat([self._placeholder, flag], -1)
        elif self.kind == "categorical":
            self.n = action_spec.space.n
            self.spec = Categorical(self.n + 1, shape=action_spec.shape, dtype=action_spec.dtype, device=device)
            self._placeholder = torch.zeros(action_spec.shape, dtype=action_spec.dtype, device=device)
            self._fictitious = torch.full_like(self._placeholder, self.n)
        else:  # one-hot
            *lead, n = action_spec.shape
            self.n = n
            self.spec = OneHot(n + 1, shape=(*lead, n + 1), dtype=action_spec.dtype, device=device)
            self._placeholder = torch.zeros(action_spec.shape, dtype=action_spec.dtype, device=device)
            self._placeholder[..., 0] = 1
            self._fictitious = torch.zeros(self.spec.shape, dtype=action_spec.dtype, device=device)
            self._fictitious[..., n] = 1

    def __repr__(self) -> str:
        return f"{type(self).__name__}(kind={self.kind!r}, n={self.n}, spec={self.spec})"

    def check(self, action: torch.Tensor, key: NestedKey = "action") -> None:
        """Raises if ``action`` is not a batch of real actions of :attr:`base_spec`."""
        shape = self.base_spec.shape
        trailing = action.shape[action.ndim - len(shape) :] if len(shape) else shape
        if action.ndim < len(shape) or trailing != shape:
            raise ValueError(
                f"The action at {key!r} has shape {tuple(action.shape)}, whose trailing "
                f"dimensions should match the action spec's shape {tuple(shape)}."
            )
        if self.kind == "categorical" and action.is_floating_point():
            raise TypeError(
                f"The action at {key!r} has dtype {action.dtype}; Categorical actions must be integer indices."
            )
        if self.kind == "continuous" and not action.is_floating_point():
            raise TypeError(
                f"The action at {key!r} has dtype {action.dtype}; continuous actions must be floating point."
            )

    def invalid_rows(self, action: torch.Tensor) -> torch.Tensor:
        """A flat mask of the rows of ``action`` (a batch of real actions, any batch shape) that
        are not actions of :attr:`base_spec`: non-finite or outside a ``Bounded`` spec's bounds,
        indices outside ``[0, n)`` (index ``n`` would be read as ``a+``), or not one-hot."""
        event_dims = len(self.base_spec.shape)
        rows = action.shape[: action.ndim - event_dims].numel()
        if self.kind == "continuous":
            bad = ~torch.isfinite(action)
            if isinstance(self.base_spec, Bounded):
                space = self.base_spec.space
                bad |= (action < space.low.to(action.device)) | (action > space.high.to(action.device))
        elif self.kind == "categorical":
            bad = (action < 0) | (action >= self.n)
        else:
            bad = ~(((action == 0) | (action == 1)).all(-1) & (action.long().sum(-1) == 1))
        return bad.reshape(rows, -1).any(-1)

    def describe_valid(self) -> str:
        """What :meth:`invalid_rows` accepts, for error messages."""
        if self.kind == "continuous":
            if isinstance(self.base_spec, Bounded):
                space = self.base_spec.space
                return f"finite and within the bounds [{space.low.min().item():g}, {space.high.max().item():g}]"
            return "finite"
        if self.kind == "categorical":
            return f"indices in [0, {self.n}) (index {self.n} is a+)"
        return f"one-hot vectors of {self.n} entries"

    def embed(self, action: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
        """Maps real actions into the augmented space (never onto ``a+``), into ``out`` if given."""
        if out is None:
            shape = action.shape if self.kind == "categorical" else (*action.shape[:-1], self.n + 1)
            out = torch.empty(shape, dtype=self.spec.dtype, device=action.device)
        if self.kind == "categorical":
            return out.copy_(action)
        out[..., : self.n] = action
        out[..., self.n] = 0
        return out

    def fictitious(self, batch_shape: torch.Size | tuple = (), device: torch.device | None = None) -> torch.Tensor:
        """``a+`` for every element of a batch of shape ``batch_shape``."""
        a_plus = self._fictitious if device is None else self._fictitious.to(device)
        return a_plus.expand(torch.Size([*batch_shape, *a_plus.shape])).clone()

    def split(self, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Maps augmented actions back to real ones.

        Returns:
            ``(real_action, is_fictitious)``: ``is_fictitious`` marks the elements that were
            ``a+`` (shape: the action's shape without the spec's event dimension), and those
            elements of ``real_action`` hold the placeholder action.
        """
        placeholder = self._placeholder.to(action.device)
        if self.kind == "categorical":
            is_fictitious = action == self.n
            real = torch.where(is_fictitious, placeholder, action)
            return real, is_fictitious
        if self.kind == "continuous":
            is_fictitious = action[..., self.n] > _FLAG_THRESHOLD
        else:
            is_fictitious = action[..., self.n].bool()
        real = torch.where(is_fictitious.unsqueeze(-1), placeholder, action[..., : self.n])
        return real, is_fictitious


def _spec_kind(spec: TensorSpec) -> str:
    if isinstance(spec, (Bounded, Unbounded)) and spec.dtype.is_floating_point:
        return "continuous"
    if isinstance(spec, Categorical) and not isinstance(spec, (Binary, MultiCategorical)):
        return "categorical"
    if isinstance(spec, OneHot) and not isinstance(spec, MultiOneHot):
        return "one_hot"
    raise TypeError(
        f"Unsupported action spec {type(spec).__name__} (dtype {spec.dtype}). SDS supports "
        "floating-point Bounded/Unbounded, Categorical and OneHot action specs."
    )
