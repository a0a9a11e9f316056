"""Environment-side transforms: run a policy of the augmented MDP in a real TorchRL env."""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import NestedKey, TensorDictBase, unravel_key
from torchrl.data import Composite, TensorSpec, Unbounded
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.transforms import Compose, Transform

from torchrl_sds.actions import AugmentedActionSpace
from torchrl_sds.validation import check_rows

__all__ = ["ContextTransform", "AugmentedActionTransform", "real_action_spec"]


class ContextTransform(Transform):
    """Puts the episode's context in the observation at ``context_key``.

    The context is chosen at reset and held for the whole episode. On each reset, in order
    of precedence:

    1. a context given in the reset TensorDict (``env.reset(TensorDict(context=c))``) is
       kept (set by the user);
    2. otherwise ``sampler(batch_shape)`` draws one per episode, or the fixed ``context`` is
       used.

    On partial resets of batched envs (a ``"_reset"`` mask) only the resetting elements get a
    new context from the sampler or the fixed value; the others keep theirs. Without a sampler
    or a fixed context, every reset must be given the context (so a rollout that resets
    itself, ``break_when_any_done=False``, needs a sampler).

    It is an env transform: called on a TensorDict outside an env (in a replay buffer, or as
    a module) it raises.

    Args:
        context (torch.Tensor, optional): a fixed context, ``[*context_shape]``.

    Keyword Args:
        sampler (callable, optional): ``sampler(batch_shape) -> Tensor[*batch_shape, *context_shape]``.
        context_spec (TensorSpec, optional): spec of one context (no batch dimensions).
            Defaults to an :class:`~torchrl.data.Unbounded` spec shaped like ``context``;
            required with ``sampler`` or when the user sets every context.
        context_key (NestedKey, optional): defaults to ``"context"``.

    Examples:
        >>> import torch
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> from torchrl_sds import ContextTransform
        >>> env = TransformedEnv(
        ...     GymEnv("Pendulum-v1"), ContextTransform(torch.tensor([1.0, -1.0]))
        ... )
        >>> env.reset()["context"]
        tensor([ 1., -1.])
        >>> env.rollout(3)["next", "context"].shape
        torch.Size([3, 2])
    """

    def __init__(
        self,
        context: torch.Tensor | None = None,
        *,
        sampler: Callable[[torch.Size], torch.Tensor] | None = None,
        context_spec: TensorSpec | None = None,
        context_key: NestedKey = "context",
    ):
        if context is not None and sampler is not None:
            raise ValueError("Pass either a fixed context or a sampler, not both.")
        if context_spec is None:
            if context is None:
                raise ValueError(
                    "context_spec is required unless a fixed context is given (its shape and "
                    "dtype cannot be inferred from a sampler)."
                )
            context_spec = Unbounded(shape=context.shape, dtype=context.dtype)
        self.context_key = unravel_key(context_key)
        super().__init__(in_keys=[], out_keys=[self.context_key])
        self.context = context
        self.sampler = sampler
        self.context_spec = context_spec

    def _new_context(self, batch_shape: torch.Size, device) -> torch.Tensor | None:
        if self.sampler is not None:
            context = self.sampler(batch_shape)
        elif self.context is not None:
            context = self.context.expand(*batch_shape, *self.context.shape)
        else:
            return None
        expected = torch.Size([*batch_shape, *self.context_spec.shape])
        if context.shape != expected:
            raise ValueError(
                f"The context for a batch of shape {tuple(batch_shape)} has shape "
                f"{tuple(context.shape)}; expected {tuple(expected)}."
            )
        if context.is_floating_point() and not self.context_spec.dtype.is_floating_point:
            # the cast below would truncate 0.7 to id 0 unseen
            fractional = (context != context.round()).reshape(batch_shape.numel(), -1).any(-1)
            needs = f"are not whole numbers, as the {self.context_spec.dtype} spec needs"
            check_rows(fractional, "The sampled contexts", needs)
        return context.to(device=device, dtype=self.context_spec.dtype)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        batch_shape = tensordict_reset.batch_size
        device = tensordict_reset.device
        previous = None if tensordict is None else tensordict.get(self.context_key, None)
        reset_mask = None if tensordict is None else tensordict.get("_reset", None)
        # the sampler only runs when a context is missing: a user-set batch leaves its RNG alone
        new = None if previous is not None and reset_mask is None else self._new_context(batch_shape, device)
        if previous is not None and (reset_mask is None or new is None):
            context = previous  # set by the user (with or without a "_reset" mask)
        elif new is None:
            raise KeyError(
                f"ContextTransform has no sampler and no fixed context: pass the context at "
                f"{self.context_key!r} in the reset TensorDict."
            )
        elif previous is not None:  # a manual partial reset that carries contexts and "_reset"
            keep = ~reset_mask.reshape(*batch_shape, -1).any(-1)
            keep = keep.reshape(*batch_shape, *([1] * len(self.context_spec.shape)))
            context = torch.where(keep, previous.to(new.device), new)
        else:
            context = new
        tensordict_reset.set(self.context_key, context)
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set(self.context_key, tensordict.get(self.context_key))
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Raises: the context is chosen at an env's reset, so outside an env (a replay buffer's
        samples, a module's input) there is nothing to hold; in a buffer, SDSTransform writes it."""
        raise RuntimeError(
            "ContextTransform chooses the context at each reset of the env it is appended to and "
            "cannot run outside an env; in a replay buffer, SDSTransform writes the context."
        )

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        spec = self.context_spec.expand(*observation_spec.shape, *self.context_spec.shape)
        observation_spec[self.context_key] = spec.to(observation_spec.device)
        return observation_spec

    # The context is also a state entry, as for TensorDictPrimer: that is what lets a reset
    # TensorDict carry a user-set context into ``_reset``.
    def transform_input_spec(self, input_spec: Composite) -> Composite:
        if input_spec["full_state_spec"] is None:
            input_spec["full_state_spec"] = Composite(shape=input_spec.shape, device=input_spec.device)
        input_spec["full_state_spec"] = self.transform_observation_spec(input_spec["full_state_spec"])
        return input_spec


class AugmentedActionTransform(Transform):
    """Exposes the augmented action space of SDS and maps its actions back to the env's.

    With it, the env's action spec is the augmented one (see
    :class:`~torchrl_sds.AugmentedActionSpace`), so a policy trained on
    :class:`~torchrl_sds.SDSTransform` batches runs unchanged, and ``a+`` never reaches the
    base env: before each step the action is mapped back to a real one.

    What ``a+`` means at deployment: the policy declares that the current state is in the
    goal set of its context. The base env then receives the placeholder action (the zero
    action clamped into the bounds for continuous actions, action ``0`` for discrete ones);
    the episode goes on, and success is judged by the task. A policy whose actor was trained
    on relabelled rows only never puts mass on ``a+``.

    Keyword Args:
        action_key (NestedKey, optional): defaults to ``"action"``.

    Examples:
        >>> import torch
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> from torchrl_sds import AugmentedActionTransform
        >>> env = TransformedEnv(GymEnv("Pendulum-v1"), AugmentedActionTransform())
        >>> env.action_spec.shape
        torch.Size([2])
        >>> env.rollout(3)["action"].shape
        torch.Size([3, 2])
    """

    def __init__(self, *, action_key: NestedKey = "action"):
        self.action_key = unravel_key(action_key)
        super().__init__(in_keys_inv=[self.action_key], out_keys_inv=[self.action_key])
        self._action_space = None

    @property
    def action_space(self) -> AugmentedActionSpace:
        """The augmented action space, built from the parent env's action spec."""
        if self._action_space is None:
            if self.parent is None:
                raise RuntimeError(
                    "AugmentedActionTransform reads its action spec from the env it is "
                    "appended to; append it to a TransformedEnv first."
                )
            self._action_space = AugmentedActionSpace(self.parent.full_action_spec, action_key=self.action_key)
        return self._action_space

    def _inv_apply_transform(self, action: torch.Tensor) -> torch.Tensor:
        real, _ = self.action_space.split(action)
        return real

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    def transform_action_spec(self, action_spec: Composite) -> Composite:
        self._action_space = AugmentedActionSpace(action_spec, action_key=self.action_key)
        action_spec[self.action_key] = self._action_space.spec
        return action_spec


def real_action_spec(env: EnvBase, *, action_key: NestedKey = "action") -> TensorSpec:
    """The spec of one real action of ``env``, without batch dimensions.

    For an env with an :class:`AugmentedActionTransform` (at any depth of nested
    :class:`~torchrl.envs.TransformedEnv` and :class:`~torchrl.envs.transforms.Compose`), the
    spec the env had before the transform augmented it; for any other env, its own action
    spec. So :class:`~torchrl_sds.SDSTransform` can be built from the env a policy runs in.

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> env = TransformedEnv(GymEnv("Pendulum-v1"), AugmentedActionTransform())
        >>> env.action_spec_unbatched.shape, real_action_spec(env).shape
        (torch.Size([2]), torch.Size([1]))
    """
    if not isinstance(env, EnvBase):
        raise TypeError(f"env must be a torchrl EnvBase, got {type(env).__name__}.")
    current = env
    while isinstance(current, TransformedEnv):
        transform = current.transform
        transforms = list(transform) if isinstance(transform, Compose) else [transform]
        for candidate in transforms:
            if isinstance(candidate, AugmentedActionTransform):
                # the env up to, and without, the augmenting transform
                return candidate.parent.full_action_spec_unbatched[unravel_key(action_key)]
        current = current.base_env
    return env.full_action_spec_unbatched[unravel_key(action_key)]
