"""Contexts as network inputs: an encoder, and a transform that joins them to the observation."""

from __future__ import annotations

import torch
from tensordict import NestedKey, TensorDictBase, unravel_key
from torch import nn
from torchrl.data import Categorical, Composite, OneHot, TensorSpec, Unbounded
from torchrl.envs.transforms import Transform

from torchrl_sds.validation import check_keys, check_rows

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

    Raises:
        TypeError: at construction, if ``context_spec`` is not the spec of one context; when
            called, if the contexts of a ``Categorical`` spec are floating point (0.7 would be
            read as id 0): a check of the dtype, free under ``torch.compile``. :meth:`check`
            also checks the values.

    Examples:
        >>> import torch
        >>> from torchrl.data import Categorical
        >>> encoder = ContextEncoder(Categorical(3, dtype=torch.int64))
        >>> encoder(torch.tensor([2, 0]))
        tensor([[0., 0., 1.],
                [1., 0., 0.]])
        >>> blind = ContextEncoder(Categorical(3, dtype=torch.int64), blind=True)
        >>> blind(torch.tensor([2])).sum()
        tensor(0.)
    """

    def __init__(self, context_spec: TensorSpec, *, blind: bool = False):
        super().__init__()
        if not isinstance(context_spec, TensorSpec) or isinstance(context_spec, Composite):
            raise TypeError(f"context_spec must be the TensorSpec of one context, got {type(context_spec).__name__}.")
        self.num_categories = context_spec.space.n if isinstance(context_spec, Categorical) else None
        self.one_hot = isinstance(context_spec, OneHot)
        self.context_shape = context_spec.shape
        self.out_features = self.num_categories or max(1, self.context_shape.numel())
        self.blind = blind

    def check(self, context: torch.Tensor, key: NestedKey = "context") -> None:
        """Raises unless ``context`` (at ``key``, for the message) is a batch of contexts of the spec.

        ``TypeError`` if the contexts of a ``Categorical`` spec are floating point;
        ``ValueError``, naming how many rows fail and the first ones, if a ``Categorical`` id is
        outside ``[0, n)`` or a ``OneHot`` context is not one-hot. The values are checked on CPU
        tensors only: on an accelerator reading the result would wait for the device at every
        batch (out-of-range ids then fail in ``one_hot`` itself, as a device-side assert).
        """
        self._check_dtype(context, key)
        if context.device.type != "cpu" or (self.num_categories is None and not self.one_hot):
            return
        batch_dims = context.ndim - len(self.context_shape)
        if self.num_categories is not None:
            bad, problem = (context < 0) | (context >= self.num_categories), f"ids outside [0, {self.num_categories})"
        else:
            bad = ~(((context == 0) | (context == 1)).all(-1) & (context.sum(-1) == 1))
            problem = f"no one-hot vector of {self.out_features} entries"
        if bad.ndim > batch_dims:  # contexts of several ids: a row fails if any does
            bad = bad.flatten(batch_dims).any(-1)
        check_rows(bad.reshape(-1), repr(key), f"hold {problem}, unlike the context spec")

    def _check_dtype(self, context: torch.Tensor, key: NestedKey) -> None:
        if self.num_categories is not None and context.is_floating_point():
            raise TypeError(
                f"The context at {key!r} has dtype {context.dtype}, but the context spec is a Categorical spec "
                f"of {self.num_categories} ids: contexts must be integer ids in [0, {self.num_categories}) "
                "(0.7 would be read as id 0)."
            )

    def forward(self, context: torch.Tensor) -> torch.Tensor:
        self._check_dtype(context, "context")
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

    Raises:
        ValueError: at construction, if two of ``in_keys``, ``context_key`` and ``out_key`` name
            the same entry, one lies inside another, or one is or lies under ``"next"``; when
            the specs of the env it is appended to are built, if the observation spec has an
            entry at ``out_key`` already; when called, if contexts do not fit ``context_spec``
            (:meth:`ContextEncoder.check`).
        TypeError: if ``context_spec`` is not the spec of one context, or the contexts of a
            ``Categorical`` spec are floating point.
        KeyError: when called, if an entry to join is missing.

    .. note:: A batch that has an entry at ``out_key`` already, as rollouts of an env with the
        same ``CatContext`` stored in a buffer do, has it replaced: in a buffer after
        :class:`~torchrl_sds.SDSTransform` the context was relabelled, so the joined entry must
        be rebuilt. The values of the contexts are checked on CPU tensors only; on an
        accelerator only their dtype is (:meth:`ContextEncoder.check`).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Categorical
        >>> join = CatContext(Categorical(3, dtype=torch.int64))
        >>> batch = TensorDict(
        ...     observation=torch.zeros(2, 2),
        ...     context=torch.tensor([2, 0]),
        ...     next=TensorDict(
        ...         observation=torch.ones(2, 2),
        ...         context=torch.tensor([2, 0]),
        ...         batch_size=[2],
        ...     ),
        ...     batch_size=[2],
        ... )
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
        check_keys(
            type(self).__name__,
            [
                *((f"in_keys[{i}]", key) for i, key in enumerate(observation_keys)),
                ("context_key", self.context_key),
                ("out_key", self.out_key),
            ],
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
            if key == self.context_key:
                self.encoder.check(value, key)
                value = self.encoder(value)
            parts.append(value)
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
        # The env's spec, before this transform's entry is added: an entry there is another's.
        if self.out_key in observation_spec.keys(True):
            raise ValueError(
                f"{type(self).__name__}: out_key {self.out_key!r} is an entry of the observation spec already, "
                "which the joined entry would overwrite; choose another out_key."
            )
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
