"""The augmented action space of SDS: the real actions plus one fictitious action ``a+``."""

from __future__ import annotations

import torch
from tensordict import NestedKey, TensorDictBase, unravel_key
from tensordict.nn import TensorDictModuleBase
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

__all__ = ["AugmentedActionSpace", "CanonicalAction", "FICTITIOUS_FLAG"]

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
        >>> real, is_fictitious = space.split(
        ...     torch.tensor([[0.3, -0.2, 0.0], [0.9, 0.9, 0.5]])
        ... )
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

    def is_fictitious(self, action: torch.Tensor) -> torch.Tensor:
        """Whether each augmented action is read as ``a+`` (by the env, the critic and the data
        checks alike): a continuous action whose extra channel is above half of
        :data:`FICTITIOUS_FLAG`, index ``n``, or a one-hot vector hot at its last entry.

        Returns a mask of the action's shape without the spec's event dimension.

        Examples:
            >>> from torchrl.data import Bounded
            >>> space = AugmentedActionSpace(Bounded(-1.0, 1.0, shape=(2,)))
            >>> space.is_fictitious(
            ...     torch.tensor([[0.3, 0.1, 0.0], [0.3, 0.1, 0.26], [0.0, 0.0, 0.25]])
            ... )
            tensor([False,  True, False])
        """
        if self.kind == "categorical":
            return action == self.n
        if self.kind == "continuous":
            return action[..., self.n] > _FLAG_THRESHOLD
        return action[..., self.n].bool()

    def canonical(self, action: torch.Tensor) -> torch.Tensor:
        """Each augmented action as the env reads it: exactly ``a+`` where
        :meth:`is_fictitious`, else the real action with the extra channel at 0.

        A critic that reads actions through this (:class:`CanonicalAction`) sees one point for
        every action the env takes as ``a+``, not only the data's exact ``a+``, and the real
        action alone for the others. On the data's actions (real ones, whose extra channel is
        0, and the exact ``a+``) it is the identity, bit for bit; discrete actions are their
        own canonical form.

        Examples:
            >>> from torchrl.data import Bounded
            >>> space = AugmentedActionSpace(Bounded(-1.0, 1.0, shape=(2,)))
            >>> space.canonical(
            ...     torch.tensor([[0.3, 0.1, 0.2], [0.3, 0.1, 0.9], [0.3, 0.1, -0.7]])
            ... )
            tensor([[0.3000, 0.1000, 0.0000],
                    [0.0000, 0.0000, 0.5000],
                    [0.3000, 0.1000, 0.0000]])
        """
        if self.kind != "continuous":
            return action
        real = torch.cat([action[..., : self.n], torch.zeros_like(action[..., self.n :])], -1)
        a_plus = self._fictitious.to(device=action.device, dtype=action.dtype)
        return torch.where(self.is_fictitious(action).unsqueeze(-1), a_plus, real)

    def split(self, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Maps augmented actions back to real ones.

        Returns:
            ``(real_action, is_fictitious)``: ``is_fictitious`` marks the elements that were
            ``a+`` (:meth:`is_fictitious`; shape: the action's shape without the spec's event
            dimension), and those elements of ``real_action`` hold the placeholder action.
        """
        placeholder = self._placeholder.to(action.device)
        is_fictitious = self.is_fictitious(action)
        if self.kind == "categorical":
            return torch.where(is_fictitious, placeholder, action), is_fictitious
        real = torch.where(is_fictitious.unsqueeze(-1), placeholder, action[..., : self.n])
        return real, is_fictitious


class CanonicalAction(TensorDictModuleBase):
    """Writes the canonical form of the augmented action (:meth:`AugmentedActionSpace.canonical`)
    for a critic to read: put it in front of any Q-network that acts in the augmented space.

    In the data ``a+`` is one exact point, while the env reads any action whose extra channel is
    above the threshold as ``a+``. A critic reading raw actions can learn a spike at the data's
    point that the actor's sampled actions (in CQL's backup and penalty) never meet; through
    this module it reads every action as the env does. On the data's actions it changes
    nothing, bit for bit, so a loss that reads Q only at data actions (IQL's) is unchanged.
    The input entry is left as it is: a loss may still read the sampled action there.

    Args:
        action_space (AugmentedActionSpace): the augmented action space.

    Keyword Args:
        in_key (NestedKey, optional): the augmented action. Defaults to ``"action"``.
        out_key (NestedKey, optional): where its canonical form goes. Defaults to
            ``"canonical_action"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictSequential
        >>> from torchrl.data import Bounded
        >>> from torchrl.modules import MLP, ValueOperator
        >>> space = AugmentedActionSpace(Bounded(-1.0, 1.0, shape=(2,)))
        >>> mlp = MLP(in_features=7, out_features=1, num_cells=[16])
        >>> critic = ValueOperator(
        ...     mlp,
        ...     in_keys=["observation", "canonical_action"],
        ...     out_keys=["state_action_value"],
        ... )
        >>> qvalue = TensorDictSequential(CanonicalAction(space), critic)
        >>> qvalue.in_keys
        ['action', 'observation']
        >>> # both read as a+
        >>> actions = torch.tensor([[0.1, 0.2, 0.3], [0.0, 0.0, 0.5]])
        >>> batch = TensorDict(
        ...     observation=torch.zeros(2, 4), action=actions, batch_size=[2]
        ... )
        >>> q = qvalue(batch)["state_action_value"]
        >>> torch.equal(q[0], q[1])
        True
    """

    def __init__(
        self,
        action_space: AugmentedActionSpace,
        *,
        in_key: NestedKey = "action",
        out_key: NestedKey = "canonical_action",
    ):
        super().__init__()
        if not isinstance(action_space, AugmentedActionSpace):
            raise TypeError(f"action_space must be an AugmentedActionSpace, got {type(action_space).__name__}.")
        if unravel_key(in_key) == unravel_key(out_key):
            raise ValueError(
                f"CanonicalAction: in_key and out_key are both {in_key!r}; the sampled action would be lost."
            )
        self.action_space = action_space
        self.in_keys = [in_key]
        self.out_keys = [out_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict.set(self.out_keys[0], self.action_space.canonical(tensordict.get(self.in_keys[0])))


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
