"""Contexts as network inputs: an encoder, and a transform that joins them to the observation."""

from __future__ import annotations

import torch
from tensordict import NestedKey, TensorDictBase, unravel_key
from torch import nn
from torchrl.data import Categorical, Composite, TensorSpec, Unbounded
from torchrl.envs.transforms import Transform

__all__ = ["CatContext", "ContextEncoder"]


class ContextEncoder(nn.Module):
    """Contexts as network inputs: one-hot vectors for ``Categorical`` contexts, flat floats otherwise.

    Integer room ids become one-hot vectors of ``context_spec.space.n`` entries; vector
    contexts (2-D targets, sentence embeddings such as those of
    :class:`~torchrl_sds.language.SentenceEncoder`, which are standardized already) are
    flattened to floats as they are. With ``blind=True`` the features are zeros of the same
    size, so a network built on them has the same shape and never sees the context.

    Args:
        context_spec (TensorSpec): the spec of one context, without batch dimensions.

    Keyword Args:
        blind (bool, optional): zero features. Defaults to ``False``.

    Examples:
        >>> import torch
        >>> from torchrl.data import Categorical
        >>> encoder = ContextEncoder(Categorical(3, dtype=torch.int64))
        >>> encoder(torch.tensor([2, 0]))
        tensor([[0., 0., 1.],
                [1., 0., 0.]])
        >>> ContextEncoder(Categorical(3, dtype=torch.int64), blind=True)(torch.tensor([2])).sum()
        tensor(0.)
    """

    def __init__(self, context_spec: TensorSpec, *, blind: bool = False):
        super().__init__()
        if not isinstance(context_spec, TensorSpec) or isinstance(context_spec, Composite):
            raise TypeError(f"context_spec must be the TensorSpec of one context, got {type(context_spec).__name__}.")
        self.num_categories = context_spec.space.n if isinstance(context_spec, Categorical) else None
        self.context_shape = context_spec.shape
        self.out_features = self.num_categories or max(1, self.context_shape.numel())
        self.blind = blind

    def forward(self, context: torch.Tensor) -> torch.Tensor:
        batch_shape = context.shape[: context.ndim - len(self.context_shape)]
        if self.num_categories is not None:
            features = nn.functional.one_hot(context.long(), self.num_categories).float()
        else:
            features = context.float().reshape(*batch_shape, self.out_features)
        return torch.zeros_like(features) if self.blind else features


class CatContext(Transform):
    """Writes the observation joined with the encoded context under one key.

    TorchRL's stock networks read one input key. ``CatContext`` concatenates the entries of
    ``in_keys`` (by default the observation) with the context as a :class:`ContextEncoder`
    encodes it (one-hot for integer ids, as-is for vectors), along the last dimension, and
    writes the result at ``out_key``. A stock single-input network then only changes its
    in-key from ``"observation"`` to ``out_key``.

    It works in both places a context-conditioned policy needs it:

    - in a replay buffer, after :class:`~torchrl_sds.SDSTransform` (in a
      :class:`~torchrl.envs.transforms.Compose`), it joins the batch's root entries and those
      under ``"next"``, so Q-targets read the next observation with its context;
    - in an environment, after :class:`~torchrl_sds.ContextTransform`, it joins each reset and
      step's observation, and adds ``out_key`` to the observation spec.

    Args:
        context_spec (TensorSpec): the spec of one context (e.g. ``task.context_spec``).

    Keyword Args:
        in_keys (list of NestedKey, optional): the entries joined before the context, each
            with a trailing feature dimension. Defaults to ``["observation"]``.
        context_key (NestedKey, optional): defaults to ``"context"``.
        out_key (NestedKey, optional): defaults to ``"observation_context"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Categorical
        >>> join = CatContext(Categorical(3, dtype=torch.int64))
        >>> batch = TensorDict(observation=torch.zeros(2, 2), context=torch.tensor([2, 0]),
        ...                    next=TensorDict(observation=torch.ones(2, 2), context=torch.tensor([2, 0]),
        ...                                    batch_size=[2]), batch_size=[2])
        >>> join(batch)["observation_context"]
        tensor([[0., 0., 0., 0., 1.],
                [0., 0., 1., 0., 0.]])
        >>> batch["next", "observation_context"][0]
        tensor([1., 1., 0., 0., 1.])
    """

    def __init__(
        self,
        context_spec: TensorSpec,
        *,
        in_keys: list[NestedKey] | None = None,
        context_key: NestedKey = "context",
        out_key: NestedKey = "observation_context",
    ):
        observation_keys = [unravel_key(key) for key in (in_keys or ["observation"])]
        self.context_key = unravel_key(context_key)
        self.out_key = unravel_key(out_key)
        if self.context_key in observation_keys or self.out_key in (*observation_keys, self.context_key):
            raise ValueError(
                f"out_key {self.out_key!r}, context_key {self.context_key!r} and in_keys "
                f"{observation_keys} must be distinct."
            )
        super().__init__(in_keys=[*observation_keys, self.context_key], out_keys=[self.out_key])
        self.observation_keys = observation_keys
        self.encoder = ContextEncoder(context_spec)

    def _call(self, tensordict: TensorDictBase) -> TensorDictBase:
        parts = []
        for key in self.in_keys:
            value = tensordict.get(key, None)
            if value is None:
                raise KeyError(
                    f"CatContext: no entry {key!r} to join; the tensordict holds "
                    f"{sorted(tensordict.keys(True, True), key=str)}."
                )
            parts.append(self.encoder(value) if key == self.context_key else value)
        dtype = parts[0].dtype
        return tensordict.set(self.out_key, torch.cat([part.to(dtype) for part in parts], -1))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        # A replay-buffer sample: the next state is joined too, for bootstrapped targets.
        self._call(tensordict)
        next_tensordict = tensordict.get("next", None)
        if next_tensordict is not None and self.context_key in next_tensordict.keys(True, True):
            self._call(next_tensordict)
        return tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        first = observation_spec[self.observation_keys[0]]
        features = sum(observation_spec[key].shape[-1] for key in self.observation_keys)
        observation_spec[self.out_key] = Unbounded(
            shape=(*first.shape[:-1], features + self.encoder.out_features),
            dtype=first.dtype,
            device=first.device,
        )
        return observation_spec

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(in_keys={self.observation_keys}, context_key={self.context_key!r}, "
            f"out_key={self.out_key!r}, context_features={self.encoder.out_features})"
        )
