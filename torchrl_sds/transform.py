"""SDSTransform: replay-buffer batches of the action-augmented MDP, and the base of such labellings."""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable
from typing import NamedTuple

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase, is_tensor_collection, unravel_key
from torchrl.data import TensorSpec
from torchrl.envs import EnvBase
from torchrl.envs.transforms import Transform

from torchrl_sds.actions import AugmentedActionSpace
from torchrl_sds.env import real_action_spec
from torchrl_sds.goals import ContextGoalDataset
from torchrl_sds.validation import check_keys, check_transitions

__all__ = ["SDSTransform", "REWARD_SCHEMES", "RewardScheme", "ReplayBufferTransform"]


class RewardScheme(NamedTuple):
    """The two rewards of a labelling.

    ``goal_reward`` is the reward of a transition that ends in the goal set of its context
    (for SDS, ``a+`` taken in a goal example: the fictitious rows; that transition is
    terminal); ``step_reward`` is the reward of every other transition.

    Examples:
        >>> from torchrl_sds import REWARD_SCHEMES
        >>> shifted = REWARD_SCHEMES["minus_one_zero"]
        >>> plain = REWARD_SCHEMES["zero_one"]
        >>> shifted
        RewardScheme(goal_reward=0.0, step_reward=-1.0)
        >>> shift = shifted.goal_reward - plain.goal_reward
        >>> shift == shifted.step_reward - plain.step_reward  # one shift for all
        True
    """

    goal_reward: float
    step_reward: float


#: ``reward_scheme`` -> its :class:`RewardScheme`. Both give the same optimal policy (the second
#: is the first minus one on every transition); ``"minus_one_zero"`` is the shifted scheme the
#: paper uses in practice.
REWARD_SCHEMES = {
    "zero_one": RewardScheme(goal_reward=1.0, step_reward=0.0),
    "minus_one_zero": RewardScheme(goal_reward=0.0, step_reward=-1.0),
}


def _under_next(key: NestedKey) -> tuple:
    key = unravel_key(key)
    return ("next", *key) if isinstance(key, tuple) else ("next", key)


class ReplayBufferTransform(Transform):
    """Base of the transforms that label replay-buffer samples with training contexts and rewards.

    A labelling gives each sampled transition a context, at ``context_key`` and
    ``("next", context_key)``, and, under ``"next"``, the reward of ``reward_scheme`` and done
    flags: the goal reward, done and terminated where the transition ends in the goal set of
    its context, the step reward and not done elsewhere; truncated is ``False``
    (:meth:`reward_and_flags`). The subclass decides which transitions those are and implements
    ``_label`` on flat samples; :meth:`forward` takes any batch shape. The base holds what the
    labellings share: the goal data and their per-device copies, the draw of training contexts
    (:meth:`draw_training_contexts`), the keys, and the errors.

    The reward and each flag take the per-row shape of the entry at their key in the sample
    (``[B, 1]``, ``[B]``, a multi-agent ``[B, A, 1]``...), and the reward its floating dtype;
    an entry the sample lacks takes the per-row shape of the first of them it holds (reward,
    done, terminated, truncated), or ``[B, 1]`` when it holds none.

    Appending a replay-buffer transform to an environment raises: it labels stored data.

    Args:
        goal_data (ContextGoalDataset): the positive context-goal examples; their contexts are
            the training contexts unless ``context_sampler`` draws them.

    The entries it reads and writes are set as TorchRL's losses set theirs: the accepted names
    and defaults are the fields of :class:`_AcceptedKeys` (a subclass extends it with those it
    reads), the current ones are at :attr:`tensor_keys`, and :meth:`set_keys` changes them,
    checked together: no two may be the same entry or lie one inside the other. The subclass
    says which of them it reads (:meth:`_read_keys`); the context, reward and flags are written.

    Keyword Args:
        reward_scheme (str, optional): a key of :data:`REWARD_SCHEMES`. Defaults to ``"zero_one"``.
        context_sampler (callable, optional): ``context_sampler(n) -> Tensor[n, *context_shape]``
            draws training contexts, e.g. from a continuous distribution, of the dtype of
            ``goal_data.contexts``. Defaults to a uniform draw over the rows of ``goal_data``.

    Raises:
        ValueError: at construction, if ``reward_scheme`` is unknown; in :meth:`set_keys`, if a
            name is not accepted, or if two of the keys name the same entry, one lies inside
            another, or one is or lies under ``"next"`` (:func:`~torchrl_sds.validation.check_keys`):
            writing one would overwrite the other.
        TypeError: at construction, if ``goal_data`` is not a
            :class:`~torchrl_sds.ContextGoalDataset`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> from torchrl_sds import ContextGoalDataset, SDSTransform
        >>> sds = SDSTransform(
        ...     ContextGoalDataset(torch.arange(2), torch.randn(2, 3)),
        ...     action_spec=Bounded(-1.0, 1.0, shape=(2,)),
        ... ).set_keys(reward=("agents", "reward"))
        >>> sds.tensor_keys.reward, sds.tensor_keys.done
        (('agents', 'reward'), 'done')
        >>> sample = TensorDict(
        ...     next=TensorDict(
        ...         agents=TensorDict(reward=torch.zeros(2, 4, 1), batch_size=[2, 4]),
        ...         batch_size=[2],
        ...     ),
        ...     batch_size=[2],
        ... )
        >>> labels = sds.reward_and_flags(sample, torch.tensor([True, False]))
        >>> reward = labels["next", "agents", "reward"]
        >>> reward.shape, reward[:, 0, 0]
        (torch.Size([2, 4, 1]), tensor([1., 0.]))
        >>> # "done", absent from the sample, gets the reward's per-row shape
        >>> labels["next", "done"].shape
        torch.Size([2, 4, 1])
        >>> TransformedEnv(GymEnv("Pendulum-v1"), sds)
        Traceback (most recent call last):
            ...
        RuntimeError: SDSTransform is a replay-buffer transform and cannot be used in
        an environment. Use ...
    """

    @dataclasses.dataclass(frozen=True)
    class _AcceptedKeys:
        """The entries a labelling writes; set them with :meth:`ReplayBufferTransform.set_keys`.

        Attributes:
            context (NestedKey): the training context, at the root and under ``"next"``.
                Defaults to ``"context"``.
            reward (NestedKey): the reward, under ``"next"``. Defaults to ``"reward"``.
            done (NestedKey): the done flag, under ``"next"``. Defaults to ``"done"``.
            terminated (NestedKey): the terminated flag, under ``"next"``. Defaults to
                ``"terminated"``.
            truncated (NestedKey): the truncated flag, under ``"next"``. Defaults to
                ``"truncated"``.
        """

        context: NestedKey = "context"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        truncated: NestedKey = "truncated"

    def __init__(
        self,
        goal_data: ContextGoalDataset,
        *,
        reward_scheme: str = "zero_one",
        context_sampler: Callable[[int], torch.Tensor] | None = None,
    ):
        if not isinstance(goal_data, ContextGoalDataset):
            raise TypeError(f"goal_data must be a ContextGoalDataset, got {type(goal_data).__name__}.")
        if reward_scheme not in REWARD_SCHEMES:
            raise ValueError(f"reward_scheme must be one of {sorted(REWARD_SCHEMES)}, got {reward_scheme!r}.")
        super().__init__(in_keys=[], out_keys=[])
        self.reward_scheme = reward_scheme
        self.context_sampler = context_sampler
        self._goal_data = goal_data
        self._goal_data_per_device = {}
        self._use_keys(self._AcceptedKeys())

    @property
    def goal_data(self) -> ContextGoalDataset:
        """The positive examples, on the device they were given on."""
        return self._goal_data

    def set_keys(self, **keys: NestedKey) -> ReplayBufferTransform:
        """Sets the entries the transform reads and writes, by their names in :class:`_AcceptedKeys`;
        returns the transform. The keys are checked together before any changes (see the class
        docstring), and the transform's ``in_keys`` and ``out_keys`` follow them.

        Examples:
            >>> import torch
            >>> from torchrl.data import Bounded
            >>> from torchrl_sds import ContextGoalDataset, SDSTransform
            >>> sds = SDSTransform(
            ...     ContextGoalDataset(torch.arange(2), torch.randn(2, 3)),
            ...     action_spec=Bounded(-1.0, 1.0, shape=(2,)),
            ... )
            >>> sds.set_keys(context=("task", "room")).in_keys
            ['observation', ('next', 'observation'), 'action']
            >>> sds.out_keys[-4:]
            [('next', 'reward'), ('next', 'done'),
             ('next', 'terminated'), ('next', 'truncated')]
            >>> sds.set_keys(rewrd="r")
            Traceback (most recent call last):
            ...
            ValueError: SDSTransform.set_keys: unknown name(s) ['rewrd']; it accepts
            ['action', 'actor_batch', ...
        """
        accepted = [field.name for field in dataclasses.fields(self._AcceptedKeys)]
        unknown = sorted(set(keys) - set(accepted))
        if unknown:
            raise ValueError(
                f"{type(self).__name__}.set_keys: unknown name(s) {unknown}; it accepts {sorted(accepted)}."
            )
        self._use_keys(dataclasses.replace(self.tensor_keys, **keys))
        return self

    #: The names of :class:`_AcceptedKeys` that hold a list of keys (a single key is a list of one).
    _KEY_LISTS = ()

    def _use_keys(self, tensor_keys) -> None:
        """Checks ``tensor_keys`` and makes them the transform's, with its ``in_keys`` and ``out_keys``."""
        values, named = {}, []
        for field in dataclasses.fields(tensor_keys):
            name, value = field.name, getattr(tensor_keys, field.name)
            if name in self._KEY_LISTS:
                value = tuple(map(unravel_key, [value] if isinstance(value, str) else value))
                if not value:
                    raise ValueError(f"{type(self).__name__}: {name} is empty.")
                named += [(f"{name}[{i}]", key) for i, key in enumerate(value)] if self._uses(name) else []
            else:
                value = unravel_key(value)
                named += [(name, value)] if self._uses(name) else []
            values[name] = value
        check_keys(type(self).__name__, named)
        self.tensor_keys = tensor_keys = dataclasses.replace(tensor_keys, **values)
        ends = [tensor_keys.context, tensor_keys.reward, *self._end_keys.values()]
        self.in_keys = self._read_keys()
        self.out_keys = [*self._written_keys(), tensor_keys.context, *map(_under_next, ends)]

    def _uses(self, name: str) -> bool:
        """Whether the transform reads or writes the entry of ``name`` (one of :class:`_AcceptedKeys`)."""
        return True

    def _read_keys(self) -> list:
        """The entries the labelling reads (its ``in_keys``), from :attr:`tensor_keys`."""
        return []

    def _written_keys(self) -> list:
        """The entries it writes besides the context, reward and flags (those it reads included)."""
        return []

    @property
    def _end_keys(self) -> dict:
        """The done flags' keys by name."""
        keys = self.tensor_keys
        return {"done": keys.done, "terminated": keys.terminated, "truncated": keys.truncated}

    @property
    def rewards(self) -> RewardScheme:
        """The goal and step rewards of :attr:`reward_scheme`."""
        return REWARD_SCHEMES[self.reward_scheme]

    def goal_data_on(self, device: torch.device) -> ContextGoalDataset:
        """The goal data on ``device``, copied there once."""
        goal_data = self._goal_data_per_device.get(device)
        if goal_data is None:
            goal_data = self._goal_data_per_device[device] = self._goal_data.to(device)
        return goal_data

    def draw_training_contexts(self, num: int, device: torch.device) -> torch.Tensor:
        """``num`` training contexts on ``device``: uniform over the rows of the goal data, or
        from ``context_sampler``, whose output is checked against the goal data's contexts."""
        contexts = self.goal_data_on(device).contexts
        if self.context_sampler is None:
            return contexts.index_select(0, torch.randint(len(contexts), (num,), device=device))
        sampled = torch.as_tensor(self.context_sampler(num), device=device)
        expected = torch.Size([num, *contexts.shape[1:]])
        if sampled.shape != expected or sampled.dtype != contexts.dtype:
            raise ValueError(
                f"context_sampler({num}) returned shape {tuple(sampled.shape)} and dtype "
                f"{sampled.dtype}; expected shape {tuple(expected)} and dtype "
                f"{contexts.dtype}, like goal_data.contexts."
            )
        return sampled

    def reward_and_flags(self, sample: TensorDictBase, reaches_goal: torch.Tensor) -> dict:
        """The next reward, done, terminated and truncated of transitions, by their nested key.

        Args:
            sample (TensorDictBase): the sampled transitions (or a storage of them): only the
                per-row shapes and dtypes of its entries at the four keys under ``"next"`` are
                read (see the class docstring).
            reaches_goal (torch.Tensor): ``BoolTensor[N]``, the transitions that end in the goal
                set of their context.

        Returns:
            A dict from the four keys under ``"next"`` to tensors of ``N`` rows.
        """
        num = reaches_goal.shape[0]
        next_sample = sample.get("next", None)
        keys = {"reward": self.tensor_keys.reward, **self._end_keys}
        stored = {name: None if next_sample is None else next_sample.get(key, None) for name, key in keys.items()}
        held = [value.shape[1:] for value in stored.values() if value is not None]
        default_row_shape = held[0] if held else torch.Size([1])

        def rows_like(name: str) -> torch.Size:
            value = stored[name]
            return torch.Size([num, *(default_row_shape if value is None else value.shape[1:])])

        def broadcast(mask: torch.Tensor, shape: torch.Size) -> torch.Tensor:
            return mask.reshape(num, *[1] * (len(shape) - 1)).expand(shape)

        stored_reward = stored["reward"]
        reward_dtype = (
            stored_reward.dtype
            if stored_reward is not None and stored_reward.is_floating_point()
            else torch.get_default_dtype()
        )
        shape = rows_like("reward")
        reward = torch.full(shape, self.rewards.step_reward, dtype=reward_dtype, device=reaches_goal.device)
        labels = {
            _under_next(self.tensor_keys.reward): reward.masked_fill_(
                broadcast(reaches_goal, shape), self.rewards.goal_reward
            )
        }
        for name, key in self._end_keys.items():
            shape = rows_like(name)
            labels[_under_next(key)] = (
                torch.zeros(shape, dtype=torch.bool, device=reaches_goal.device)
                if name == "truncated"
                else broadcast(reaches_goal, shape).clone()
            )
        return labels

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The labelled batch of a sample, of the sample's batch shape (any).

        A replay buffer calls it on each sample; the rows are labelled as the class docstring
        says, on the flattened batch.
        """
        if tensordict.batch_dims == 1:
            return self._label(tensordict)
        return self._label(tensordict.reshape(-1)).reshape(tensordict.batch_size)

    def _label(self, flat: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError

    def _get(self, tensordict: TensorDictBase, key: NestedKey, shown: NestedKey | None = None) -> torch.Tensor:
        value = tensordict.get(key, None)
        if value is None:
            raise KeyError(
                f"{type(self).__name__}: the sampled batch has no entry {shown or key!r}; it holds "
                f"{sorted(tensordict.keys(True, True), key=str)}."
            )
        return value

    def _env_error(self) -> RuntimeError:
        return RuntimeError(
            f"{type(self).__name__} is a replay-buffer transform and cannot be used in an environment. "
            "Use ContextTransform and AugmentedActionTransform to run a policy in an env."
        )

    def set_container(self, container) -> None:
        super().set_container(container)
        if self.parent is not None:
            raise self._env_error()

    # Reached when the transform sits in a Compose appended to an env afterwards.
    def transform_output_spec(self, output_spec):
        raise self._env_error()

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise self._env_error()

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        raise self._env_error()


class SDSTransform(ReplayBufferTransform):
    """Turns sampled dynamics transitions into a batch of the action-augmented MDP of SDS.

    SDS (Simple Data Sharing, a.k.a. CODA) solves a contextual goal-oriented (CGO) problem
    from unlabeled transitions ``(s, a, s')`` and positive examples ``(c, g)`` by adding one
    fictitious action ``a+``: taken in ``g`` under ``c`` it earns the goal reward and ends the
    episode. Stock offline-RL losses trained on batches of that MDP learn a
    context-conditioned policy with no reward model.

    Appended to a replay buffer holding the dynamics data, each sample of ``B`` transitions
    (any batch shape; ``B`` its number of elements) comes back with the same batch shape, and
    **exactly** ``round(fictitious_ratio * B)`` of its elements (Python's ``round``, the first
    ones of the flattened batch) are *fictitious*:

    - the observation keys hold a goal example drawn uniformly from ``goal_data``, the
      context is that example's context, the action is ``a+``, the next reward is the goal
      reward of ``reward_scheme`` (:data:`REWARD_SCHEMES`: ``1`` for ``"zero_one"``, ``0`` for
      ``"minus_one_zero"``), next done and terminated are ``True`` and next truncated
      ``False``. The next observation (the absorbing state ``s+``, which is never
      bootstrapped from because the row is terminal) is a copy of the goal observation,
      which keeps it finite and in the range networks have seen.

    The other elements are *relabelled*: the sampled observation, action and next observation
    are kept, the context is drawn from the training contexts (uniformly over the rows of
    ``goal_data`` by default, or from ``context_sampler``), the next reward is the step reward
    (``0`` for ``"zero_one"``, ``-1`` for ``"minus_one_zero"``) and next done, terminated and
    truncated are ``False``. Rewards and done flags stored with the dynamics data are
    discarded (root done flags, when present, are set to ``False``: only ``s+`` is terminal),
    but their shapes are kept: the next reward and flags take the per-row shape of the
    sample's entries at their keys (``[B, 1]``, ``[B]``, a multi-agent ``[B, A, 1]``...),
    and ``[B, 1]`` where the sample has none (see :class:`ReplayBufferTransform`).

    The context is written at ``"context"`` and ``("next", "context")``, and a boolean mask
    of the fictitious elements, of the batch's shape, at ``"is_fictitious"`` (the keys are
    set with :meth:`~ReplayBufferTransform.set_keys`). Actions are
    mapped into the augmented action space (see :class:`~torchrl_sds.AugmentedActionSpace`);
    build networks from :attr:`augmented_action_spec`. Nested TensorDicts of the sample keep
    their batch dimensions beyond the first (a multi-agent ``"agents"`` entry stays
    ``[B, A]``); the context, one per transition, must sit outside such a per-agent entry.

    With ``separate_actor_batch=True`` (the authors' layout), a sample of ``2B`` elements holds
    two batches of ``B``: the first ``B`` elements are the critic's batch, of which exactly
    ``round(fictitious_ratio * B)`` (the first ones) are fictitious; the last ``B`` are
    relabelled rows for the actor only, marked ``True`` at ``"is_actor_batch"``.

    .. warning:: The actor must not train on the fictitious rows: there the data action is
        ``a+``. A stock update that averages the actor term over every row of the batch
        (TorchRL's ``iql_offline.py`` as it is) trains an actor that emits ``a+``, and a
        policy that fails the task where the same runs through :class:`~torchrl_sds.SDSLoss`
        succeed (measured in ``docs/drop_in.md``). Wrap the loss in ``SDSLoss``, which
        reduces each term over its own rows.

    Args:
        goal_data (ContextGoalDataset): the positive context-goal examples.

    Keyword Args:
        action_spec (TensorSpec, optional): the spec of one real action of the dynamics data,
            without batch dimensions (e.g. ``base_env.action_spec_unbatched``).
        env (EnvBase, optional): instead of ``action_spec``, the env the policy will run in,
            with or without :class:`~torchrl_sds.AugmentedActionTransform`: the real action
            spec is read from it (:func:`~torchrl_sds.env.real_action_spec`). Pass exactly one
            of ``action_spec`` and ``env``.
        fictitious_ratio (float, optional): share of fictitious elements per batch, in
            ``[0, 1]``. Defaults to ``0.5`` (the paper's choice).
        reward_scheme (str, optional): a key of :data:`REWARD_SCHEMES`: ``"zero_one"``
            (default) or ``"minus_one_zero"``.
        context_sampler (callable, optional): ``context_sampler(n) -> Tensor[n, *context_shape]``
            draws training contexts for the relabelled elements, e.g. from a continuous
            distribution. It must return the dtype of ``goal_data.contexts``. Defaults to a
            uniform draw over ``goal_data``'s contexts.
        separate_actor_batch (bool, optional): lay each sample out as a critic batch and a
            separate actor batch of relabelled rows (see above); the sample's number of
            elements must be even. Defaults to ``False``.

    The entries it reads and writes are TorchRL's defaults, and ``"is_fictitious"`` and
    ``"is_actor_batch"`` for the masks; :meth:`~ReplayBufferTransform.set_keys` changes them by
    their names in :class:`SDSTransform._AcceptedKeys`, e.g.
    ``SDSTransform(...).set_keys(action="act", context=("agent", "task"))``.

    Raises:
        ValueError: at construction, if ``fictitious_ratio`` is outside ``[0, 1]`` or
            ``reward_scheme`` is unknown; in :meth:`~ReplayBufferTransform.set_keys`, if two of
            the keys it reads and writes (observation, action, context, masks, reward and flags)
            name the same entry, one lies inside another, or one is or lies under ``"next"``, or
            ``goal_data.goals`` lacks an observation key; when data enter a buffer
            (:meth:`validate`), if they hold no transition or an invalid row; when sampled, if
            a sample's shapes or dtypes do not match the goal examples or the action spec, or
            its size is odd with ``separate_actor_batch``.
        TypeError: at construction, if ``goal_data`` is not a
            :class:`~torchrl_sds.ContextGoalDataset` or the action spec is unsupported; when
            sampled, if the actions' dtype does not fit the action spec.
        KeyError: if the goal examples (at construction or in ``set_keys``) or a sample lack an
            entry the transform reads.

    .. warning:: A ``fictitious_ratio`` of 0 (no goal rows) or 1 (no relabelled rows in the
        critic's batch) is warned when set, and so is a sample too small for a ratio strictly
        between them to give a batch both kinds of rows (e.g. ``round(0.5 * 1) = 0`` goal
        rows); :class:`~torchrl_sds.SDSReplayBuffer` refuses such a ``batch_size``
        (:meth:`check_batch_size`).

    .. note:: Random draws use the global RNG of the batch's device, so results are
        reproducible under :func:`torch.manual_seed`. The transform keeps no copy of the
        dynamics data: its extra memory is the goal data (one copy per device it has been
        used on) and O(B) per batch. The sampled rows that become fictitious are drawn from
        storage and dropped.

    .. note:: Fictitious rows have no storage row. Entries the transform does not write are
        zero there, except that ``TensorDictReplayBuffer`` writes ``"index"`` after the
        transform, so fictitious rows carry the indices of the dropped samples. Mask anything
        fed back to the buffer, e.g. priorities, with ``~batch["is_fictitious"]``.

    .. note:: This is a replay-buffer transform; appending it to an environment raises. To
        evaluate a policy in an environment use :class:`~torchrl_sds.ContextTransform` and
        :class:`~torchrl_sds.AugmentedActionTransform`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded, LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl_sds import ContextGoalDataset, SDSTransform
        >>> _ = torch.manual_seed(0)
        >>> dynamics = TensorDict(
        ...     observation=torch.randn(100, 3),
        ...     action=torch.rand(100, 2) * 2 - 1,
        ...     next=TensorDict(observation=torch.randn(100, 3), batch_size=[100]),
        ...     batch_size=[100],
        ... )
        >>> goal_data = ContextGoalDataset(torch.tensor([0, 1, 1]), torch.randn(3, 3))
        >>> transform = SDSTransform(
        ...     goal_data, action_spec=Bounded(-1.0, 1.0, shape=(2,))
        ... )
        >>> rb = TensorDictReplayBuffer(
        ...     storage=LazyTensorStorage(100), transform=transform
        ... )
        >>> _ = rb.extend(dynamics)
        >>> batch = rb.sample(8)
        >>> batch["is_fictitious"]
        tensor([ True,  True,  True,  True, False, False, False, False])
        >>> batch["action"].shape, batch["next", "reward"].squeeze(-1)
        (torch.Size([8, 3]), tensor([1., 1., 1., 1., 0., 0., 0., 0.]))
        >>> batch["next", "terminated"].squeeze(-1)
        tensor([ True,  True,  True,  True, False, False, False, False])
    """

    @dataclasses.dataclass(frozen=True)
    class _AcceptedKeys(ReplayBufferTransform._AcceptedKeys):
        """The entries SDSTransform reads and writes; set them with
        :meth:`~ReplayBufferTransform.set_keys`.

        Attributes:
            observations (NestedKey or list of NestedKey): the entries of the state that the goal
                examples replace, at the root and under ``"next"``; ``goal_data.goals`` must
                hold each. Defaults to ``("observation",)``.
            action (NestedKey): the action, mapped into the augmented space. Defaults to
                ``"action"``.
            fictitious (NestedKey): the mask of fictitious elements. Defaults to
                ``"is_fictitious"``.
            actor_batch (NestedKey): the mask of the actor's batch, written with
                ``separate_actor_batch``. Defaults to ``"is_actor_batch"``.

        It has the fields of :class:`ReplayBufferTransform._AcceptedKeys` too: the context,
        the reward and the three done flags.
        """

        observations: NestedKey | tuple = ("observation",)
        action: NestedKey = "action"
        fictitious: NestedKey = "is_fictitious"
        actor_batch: NestedKey = "is_actor_batch"

    _KEY_LISTS = ("observations",)

    def __init__(
        self,
        goal_data: ContextGoalDataset,
        *,
        action_spec: TensorSpec | None = None,
        env: EnvBase | None = None,
        fictitious_ratio: float = 0.5,
        reward_scheme: str = "zero_one",
        context_sampler: Callable[[int], torch.Tensor] | None = None,
        separate_actor_batch: bool = False,
    ):
        if (action_spec is None) == (env is None):
            raise TypeError("Pass exactly one of action_spec (the real action spec) and env.")
        self._real_action_spec = real_action_spec(env) if env is not None else action_spec
        self.separate_actor_batch = bool(separate_actor_batch)
        super().__init__(goal_data, reward_scheme=reward_scheme, context_sampler=context_sampler)
        self.fictitious_ratio = fictitious_ratio

    def set_keys(self, **keys: NestedKey) -> SDSTransform:
        before = self.tensor_keys
        super().set_keys(**keys)
        try:
            self._check_goal_keys()
        except KeyError:  # refused whole, as a collision is
            self._use_keys(before)
            raise
        return self

    def _use_keys(self, tensor_keys) -> None:
        super()._use_keys(tensor_keys)
        self.action_space = AugmentedActionSpace(self._real_action_spec, action_key=self.tensor_keys.action)
        goal_keys = set(self.goal_data.goals.keys(True, True))
        # checked when the keys are set and when data enter or are labelled, not at construction,
        # where goal examples of other observation keys wait for set_keys
        self._missing_goal_keys = [key for key in self.tensor_keys.observations if key not in goal_keys]

    def _check_goal_keys(self) -> None:
        if self._missing_goal_keys:
            held = sorted(self.goal_data.goals.keys(True, True), key=str)
            raise KeyError(f"goal_data.goals lacks the observation key(s) {self._missing_goal_keys}; it holds {held}.")

    def _uses(self, name: str) -> bool:
        return name != "actor_batch" or self.separate_actor_batch

    def _read_keys(self) -> list:
        observations = self.tensor_keys.observations
        return [*observations, *map(_under_next, observations), self.tensor_keys.action]

    def _written_keys(self) -> list:
        keys = self.tensor_keys
        return [*([keys.actor_batch] if self.separate_actor_batch else []), *self._read_keys(), keys.fictitious]

    @property
    def augmented_action_spec(self) -> TensorSpec:
        """The action spec of the augmented MDP (build Q-networks and actors from it)."""
        return self.action_space.spec

    @property
    def fictitious_ratio(self) -> float:
        """The share of fictitious elements per batch (of the critic's batch, with a separate
        actor batch), in ``[0, 1]``; it may be set between samples."""
        return self._fictitious_ratio

    @fictitious_ratio.setter
    def fictitious_ratio(self, value: float) -> None:
        value = float(value)
        if not 0.0 <= value <= 1.0:  # also rejects NaN
            raise ValueError(f"fictitious_ratio must be in [0, 1], got {value}.")
        self._fictitious_ratio = value
        # Warned, not refused: the end points are legitimate in tests of the split and at the ends
        # of a sweep, and every batch is still well formed (SDSLoss counts at least one actor row).
        # stacklevel 3: the line that set it, past nn.Module.__setattr__.
        if value == 0.0:
            warnings.warn(
                "fictitious_ratio=0.0: no batch holds a goal row: no transition earns the goal reward, so "
                "nothing is learnt about reaching goals.",
                UserWarning,
                stacklevel=3,
            )
        elif value == 1.0:
            warnings.warn(
                "fictitious_ratio=1.0: every row of the critic's batch is fictitious: the critic never sees a "
                "dynamics transition."
                if self.separate_actor_batch
                else "fictitious_ratio=1.0: every row is fictitious: no batch holds a relabelled row, so the "
                "critic never sees a dynamics transition and an actor trained on the relabelled rows "
                "(SDSLoss) gets none: loss_actor = 0.",
                UserWarning,
                stacklevel=3,
            )

    def num_fictitious(self, batch_numel: int) -> int:
        """How many of ``batch_numel`` sampled elements become fictitious.

        Warns if that leaves no goal row or no relabelled row in a batch although
        :attr:`fictitious_ratio` is strictly between 0 and 1 (:meth:`check_batch_size`).
        """
        num, problem = self._split(batch_numel)
        if problem is not None:
            # Warned, not refused: a sample of any size is legitimate (to inspect a batch, or in
            # tests of the split, which stays exact); a buffer's batch size is refused where it is set.
            warnings.warn(problem, UserWarning, stacklevel=2)
        return num

    def check_batch_size(self, batch_numel: int) -> None:
        """Raises ``ValueError`` if samples of ``batch_numel`` elements cannot be split as
        :attr:`fictitious_ratio` asks: an odd size with ``separate_actor_batch``, or no goal row
        or no relabelled row per batch (``round(fictitious_ratio * B)`` is 0 or ``B``, for the
        critic's batch of ``B``) at a ratio strictly between 0 and 1.
        :class:`~torchrl_sds.SDSReplayBuffer` calls it on its ``batch_size``."""
        _, problem = self._split(batch_numel)
        if problem is not None:
            raise ValueError(problem)

    def _split(self, batch_numel: int) -> tuple[int, str | None]:
        """The number of fictitious elements of a sample of ``batch_numel``, and why its critic
        batch lacks goal or relabelled rows although the ratio asks for both (``None`` if not)."""
        ratio, critic_rows = self._fictitious_ratio, batch_numel
        if self.separate_actor_batch:
            if batch_numel % 2:
                raise ValueError(
                    f"With separate_actor_batch, a sample holds a critic batch and an actor batch of "
                    f"the same size: its number of elements must be even, got {batch_numel}."
                )
            critic_rows = batch_numel // 2
        num = round(ratio * critic_rows)
        if not 0.0 < ratio < 1.0 or 0 < num < critic_rows:
            return num, None
        size = f"batch_size={batch_numel}" + (
            f" with separate_actor_batch (a critic batch of {critic_rows})" if self.separate_actor_batch else ""
        )
        if num == 0:
            problem = (
                f"gives 0 goal rows per batch (round({ratio} * {critic_rows}) = 0): no transition earns the "
                "goal reward."
            )
        else:
            actor = "" if self.separate_actor_batch else ", and an actor trained on them (SDSLoss) gets loss_actor = 0"
            problem = (
                f"gives 0 relabelled rows per batch ({critic_rows} - round({ratio} * {critic_rows}) = 0): the "
                f"critic never sees a dynamics transition{actor}."
            )
        return num, f"{size} at fictitious_ratio={ratio} {problem} Sample larger batches."

    def validate(self, dynamics: TensorDictBase) -> None:
        """Raises ``ValueError`` unless every entry SDS reads of ``dynamics`` is valid.

        The observation keys (at the root and under ``"next"``) must be finite, and every action
        a real action of the action spec: finite and within its bounds, or an index below its
        ``n`` (index ``n`` would pass for ``a+``), or one-hot. The error names the entry, how
        many rows fail and the first ones (rows of the flattened batch); data of no transition
        are refused too. A replay buffer calls this on every ``extend`` and ``add`` (through
        :meth:`inv`), so bad data are refused before anything trains on them; sampling does not
        repeat the checks.
        """
        self._check_goal_keys()
        check_transitions(
            dynamics,
            self.action_space,
            observation_keys=self.tensor_keys.observations,
            action_key=self.tensor_keys.action,
        )

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.validate(tensordict)
        return tensordict

    def _label(self, flat: TensorDictBase) -> TensorDictBase:
        # The first rows become fictitious: the sampled rows there are dropped.
        num_fictitious = self.num_fictitious(flat.batch_size[0])
        return self.batch_from_sample(flat[num_fictitious:], num_fictitious)

    def batch_from_sample(self, relabelled: TensorDictBase, num_fictitious: int) -> TensorDictBase:
        """``num_fictitious`` goal-example rows followed by the rows of ``relabelled``, labelled.

        The batch has the semantics of the class docstring; entries SDS does not write are zero
        in the fictitious rows. :meth:`forward` calls it on the sampled rows it keeps.

        Args:
            relabelled (TensorDictBase): a flat batch of sampled dynamics transitions, all of
                them to be relabelled.
            num_fictitious (int): how many goal-example rows come first.
        """
        self._check_goal_keys()
        return self._labelled_batch(
            relabelled,
            num_fictitious,
            relabelled.batch_size[0],
            rows_of=lambda value: value,
            write_rows=lambda value, out: out.copy_(value),
        )

    def batch_from_storage(
        self, storage_rows: TensorDictBase, index: torch.Tensor, num_fictitious: int
    ) -> TensorDictBase:
        """``num_fictitious`` goal-example rows followed by the rows ``index`` of a storage, labelled.

        As :meth:`batch_from_sample` on ``storage_rows[index]``, but the rows are gathered
        straight into the batch, with no intermediate copy of them.
        :class:`~torchrl_sds.SDSReplayBuffer` calls it on its storage and the indices it drew.

        Args:
            storage_rows (TensorDictBase): a flat storage of dynamics transitions.
            index (torch.Tensor): 1-D indices of the rows to relabel.
            num_fictitious (int): how many goal-example rows come first.
        """
        index = index.to(self._get(storage_rows, self.tensor_keys.action).device)
        return self._labelled_batch(
            storage_rows,
            num_fictitious,
            index.numel(),
            rows_of=lambda value: value.index_select(0, index),
            # index_select is faster than advanced indexing on the CPU (docs/performance.md)
            write_rows=lambda value, out: torch.index_select(value, 0, index, out=out),
        )

    def _labelled_batch(
        self,
        source: TensorDictBase,
        num_fictitious: int,
        num_relabelled: int,
        rows_of: Callable[[torch.Tensor], torch.Tensor],
        write_rows: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    ) -> TensorDictBase:
        """The batch of the two public builders: ``rows_of(value)`` gives the relabelled rows of
        an entry of ``source``, ``write_rows(value, out)`` writes them into ``out``."""
        action = self._get(source, self.tensor_keys.action)
        device = action.device
        num = num_fictitious + num_relabelled
        goal_data = self.goal_data_on(device)
        goal_index = torch.randint(len(goal_data), (num_fictitious,), device=device)
        next_source = self._get(source, "next")
        labelled = {}  # full-batch entries, by nested key

        def full_batch_of(value: torch.Tensor) -> torch.Tensor:
            """Uninitialized rows for the whole batch, shaped and typed like ``value``'s rows."""
            return torch.empty((num, *value.shape[1:]), dtype=value.dtype, device=device)

        for key in self.tensor_keys.observations:
            goal = goal_data.goals.get(key)
            for part, where in ((source, key), (next_source, _under_next(key))):
                observation = self._get(part, key, where)
                if observation.shape[1:] != goal.shape[1:] or observation.dtype != goal.dtype:
                    raise ValueError(
                        f"Goal examples at {key!r} have shape {tuple(goal.shape[1:])} and dtype "
                        f"{goal.dtype}, but the sampled {where!r} has shape "
                        f"{tuple(observation.shape[1:])} and dtype {observation.dtype}."
                    )
                batch_observation = labelled[where] = full_batch_of(observation)
                torch.index_select(goal, 0, goal_index, out=batch_observation[:num_fictitious])
                write_rows(observation, batch_observation[num_fictitious:])

        self.action_space.check(action, self.tensor_keys.action)
        batch_action = labelled[self.tensor_keys.action] = torch.empty(
            (num, *self.action_space.spec.shape), dtype=self.action_space.spec.dtype, device=device
        )
        batch_action[:num_fictitious] = self.action_space.fictitious((), device)
        self.action_space.embed(rows_of(action), out=batch_action[num_fictitious:])
        training_contexts = self.draw_training_contexts(num_relabelled, device)
        context = torch.cat([goal_data.contexts.index_select(0, goal_index), training_contexts])
        labelled[self.tensor_keys.context] = labelled[_under_next(self.tensor_keys.context)] = context

        is_fictitious = torch.arange(num, device=device) < num_fictitious
        labelled[self.tensor_keys.fictitious] = is_fictitious
        if self.separate_actor_batch:
            labelled[self.tensor_keys.actor_batch] = torch.arange(num, device=device) >= num // 2
        labelled.update(self.reward_and_flags(source, is_fictitious))
        for key in self._end_keys.values():
            stale = source.get(key, None)  # only s+ is terminal: root flags are cleared
            if stale is not None:
                labelled[key] = torch.zeros((num, *stale.shape[1:]), dtype=torch.bool, device=device)

        for key, value in source.items(True, True):
            if key not in labelled:
                batch_value = labelled[key] = full_batch_of(value)
                batch_value[:num_fictitious] = 0
                write_rows(value, batch_value[num_fictitious:])
        return self._tensordict_of(labelled, source, num)

    def _tensordict_of(self, entries: dict, source: TensorDictBase, num: int) -> TensorDictBase:
        """The TensorDict of ``entries`` (by nested key, each of ``num`` rows); each nested
        TensorDict keeps the batch dimensions beyond the first of its counterpart in ``source``
        (e.g. the ``[B, A]`` of a multi-agent ``"agents"`` entry)."""
        tree = {}
        for key, value in entries.items():
            *parents, leaf = key if isinstance(key, tuple) else (key,)
            node = tree
            for parent in parents:
                node = node.setdefault(parent, {})
            node[leaf] = value

        def build(node: dict, path: tuple) -> TensorDictBase:
            counterpart = source.get(path, None) if path else source
            batch_size = torch.Size([num, *counterpart.batch_size[1:]]) if is_tensor_collection(counterpart) else (num,)
            fields = {
                name: build(value, (*path, name)) if isinstance(value, dict) else value for name, value in node.items()
            }
            for name, value in fields.items():
                if value.shape[: len(batch_size)] != batch_size:
                    raise ValueError(
                        f"SDSTransform writes {(*path, name)!r} of shape {tuple(value.shape)}, which does not "
                        f"begin with the batch shape {tuple(batch_size)} of the TensorDict that holds it."
                    )
            # Every entry was built with its rows on one device: TensorDict's per-entry validation
            # would only repeat that, at a cost docs/performance.md accounts for.
            return TensorDict._new_unsafe(fields, batch_size=torch.Size(batch_size), device=source.device)

        return build(tree, ())

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(num_goal_examples={len(self.goal_data)}, "
            f"fictitious_ratio={self.fictitious_ratio}, reward_scheme={self.reward_scheme!r}, "
            f"separate_actor_batch={self.separate_actor_batch}, "
            f"action_kind={self.action_space.kind!r}, context={self.tensor_keys.context!r})"
        )
