"""SDSTransform: replay-buffer batches of the action-augmented MDP."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase, unravel_key
from torchrl.data import TensorSpec
from torchrl.envs import EnvBase
from torchrl.envs.transforms import Transform

from torchrl_sds.actions import AugmentedActionSpace
from torchrl_sds.env import real_action_spec
from torchrl_sds.goals import ContextGoalDataset
from torchrl_sds.validation import check_transitions

__all__ = ["SDSTransform", "REWARD_SCHEMES", "ReplayBufferTransform", "draw_training_contexts"]

#: ``reward_scheme`` -> (reward of a fictitious row, reward of a relabelled row). Both give the
#: same optimal policy; ``"minus_one_zero"`` is the shifted scheme the paper uses in practice.
REWARD_SCHEMES = {"zero_one": (1.0, 0.0), "minus_one_zero": (0.0, -1.0)}


def _under_next(key: NestedKey) -> tuple:
    key = unravel_key(key)
    return ("next", *key) if isinstance(key, tuple) else ("next", key)


def draw_training_contexts(contexts: torch.Tensor, num: int, device, context_sampler=None) -> torch.Tensor:
    """``num`` training contexts: uniform over the rows of ``contexts``, or from ``context_sampler``."""
    if context_sampler is None:
        return contexts.index_select(0, torch.randint(len(contexts), (num,), device=device))
    sampled = torch.as_tensor(context_sampler(num), device=device)
    expected = torch.Size([num, *contexts.shape[1:]])
    if sampled.shape != expected or sampled.dtype != contexts.dtype:
        raise ValueError(
            f"context_sampler({num}) returned shape {tuple(sampled.shape)} and dtype "
            f"{sampled.dtype}; expected shape {tuple(expected)} and dtype "
            f"{contexts.dtype}, like goal_data.contexts."
        )
    return sampled


class ReplayBufferTransform(Transform):
    """Base of the transforms that label replay-buffer samples: appending one to an env raises."""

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
    fictitious action ``a+``: taken in ``g`` under ``c`` it earns reward 1 and ends the
    episode. Stock offline-RL losses trained on batches of that MDP learn a
    context-conditioned policy with no reward model.

    Appended to a replay buffer holding the dynamics data, each sample of ``B`` transitions
    (any batch shape; ``B`` its number of elements) comes back with the same batch shape, and
    **exactly** ``round(fictitious_ratio * B)`` of its elements (Python's ``round``, the first
    ones of the flattened batch) are *fictitious*:

    - the observation keys hold a goal example drawn uniformly from ``goal_data``, the
      context is that example's context, the action is ``a+``, the next reward is ``1``
      (``"zero_one"``) or ``0`` (``"minus_one_zero"``), next done and terminated are ``True``
      and next truncated ``False``. The next observation (the absorbing state ``s+``, which
      is never bootstrapped from because the row is terminal) is a copy of the goal
      observation, which keeps it finite and in the range networks have seen.

    The other elements are *relabelled*: the sampled observation, action and next observation
    are kept, the context is drawn from the training contexts (uniformly over the rows of
    ``goal_data`` by default, or from ``context_sampler``), the next reward is ``0`` or ``-1``
    and next done, terminated and truncated are ``False``. Rewards and done flags stored with
    the dynamics data are discarded (root done flags, when present, are set to ``False``: only
    ``s+`` is terminal).

    The context is written at ``context_key`` and ``("next", context_key)``, and a boolean
    mask of the fictitious elements, of the batch's shape, at ``fictitious_key``. Actions are
    mapped into the augmented action space (see :class:`~torchrl_sds.AugmentedActionSpace`);
    build networks from :attr:`augmented_action_spec`.

    With ``separate_actor_batch=True`` (the authors' layout), a sample of ``2B`` elements holds
    two batches of ``B``: the first ``B`` elements are the critic's batch, of which exactly
    ``round(fictitious_ratio * B)`` (the first ones) are fictitious; the last ``B`` are
    relabelled rows for the actor only, marked ``True`` at ``actor_batch_key``.

    .. warning:: The actor must not train on the fictitious rows: there the data action is
        ``a+``. A stock update that averages the actor term over every row of the batch
        (TorchRL's ``iql_offline.py`` as it is) trains an actor that emits ``a+``, and a
        policy that scored 0.00 success on ``four_rooms`` in every seed tried, where the
        same runs through :class:`~torchrl_sds.SDSLoss` did well (``docs/drop_in.md``).
        Wrap the loss in ``SDSLoss``, which reduces each term over its own rows.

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
        reward_scheme (str, optional): ``"zero_one"`` (default) or ``"minus_one_zero"``.
        context_key (NestedKey, optional): where the context is written. Defaults to
            ``"context"``.
        observation_keys (list of NestedKey, optional): the keys of the state that the goal
            examples replace; ``goal_data.goals`` must hold each of them. Defaults to
            ``("observation",)``.
        action_key (NestedKey, optional): the action key. Defaults to ``"action"``.
        reward_key, done_key, terminated_key, truncated_key (NestedKey, optional): written
            under ``"next"``. Default to TorchRL's ``"reward"``, ``"done"``, ``"terminated"``,
            ``"truncated"``.
        fictitious_key (NestedKey, optional): where the mask of fictitious elements is
            written. Defaults to ``"is_fictitious"``.
        context_sampler (callable, optional): ``context_sampler(n) -> Tensor[n, *context_shape]``
            draws training contexts for the relabelled elements, e.g. from a continuous
            distribution. It must return the dtype of ``goal_data.contexts``. Defaults to a
            uniform draw over ``goal_data``'s contexts.
        separate_actor_batch (bool, optional): lay each sample out as a critic batch and a
            separate actor batch of relabelled rows (see above); the sample's number of
            elements must be even. Defaults to ``False``.
        actor_batch_key (NestedKey, optional): where the mask of the actor's batch is written
            when ``separate_actor_batch``. Defaults to ``"is_actor_batch"``.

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
        >>> transform = SDSTransform(goal_data, action_spec=Bounded(-1.0, 1.0, shape=(2,)))
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), transform=transform)
        >>> _ = rb.extend(dynamics)
        >>> batch = rb.sample(8)
        >>> batch["is_fictitious"]
        tensor([ True,  True,  True,  True, False, False, False, False])
        >>> batch["action"].shape, batch["next", "reward"].squeeze(-1)
        (torch.Size([8, 3]), tensor([1., 1., 1., 1., 0., 0., 0., 0.]))
        >>> batch["next", "terminated"].squeeze(-1)
        tensor([ True,  True,  True,  True, False, False, False, False])
    """

    def __init__(
        self,
        goal_data: ContextGoalDataset,
        *,
        action_spec: TensorSpec | None = None,
        env: EnvBase | None = None,
        fictitious_ratio: float = 0.5,
        reward_scheme: str = "zero_one",
        context_key: NestedKey = "context",
        observation_keys: Sequence[NestedKey] = ("observation",),
        action_key: NestedKey = "action",
        reward_key: NestedKey = "reward",
        done_key: NestedKey = "done",
        terminated_key: NestedKey = "terminated",
        truncated_key: NestedKey = "truncated",
        fictitious_key: NestedKey = "is_fictitious",
        context_sampler: Callable[[int], torch.Tensor] | None = None,
        separate_actor_batch: bool = False,
        actor_batch_key: NestedKey = "is_actor_batch",
    ):
        if not isinstance(goal_data, ContextGoalDataset):
            raise TypeError(f"goal_data must be a ContextGoalDataset, got {type(goal_data).__name__}.")
        if (action_spec is None) == (env is None):
            raise TypeError("Pass exactly one of action_spec (the real action spec) and env.")
        if env is not None:
            action_spec = real_action_spec(env)
        if reward_scheme not in REWARD_SCHEMES:
            raise ValueError(f"reward_scheme must be one of {sorted(REWARD_SCHEMES)}, got {reward_scheme!r}.")
        if isinstance(observation_keys, str):
            observation_keys = [observation_keys]
        observation_keys = [unravel_key(key) for key in observation_keys]
        if not observation_keys:
            raise ValueError("observation_keys is empty.")
        goal_keys = set(goal_data.goals.keys(True, True))
        missing = [key for key in observation_keys if key not in goal_keys]
        if missing:
            raise KeyError(
                f"goal_data.goals lacks the observation key(s) {missing}; it holds {sorted(goal_keys, key=str)}."
            )
        self.action_space = AugmentedActionSpace(action_spec, action_key=action_key)
        self.observation_keys = observation_keys
        self.action_key = unravel_key(action_key)
        self.context_key = unravel_key(context_key)
        self.fictitious_key = unravel_key(fictitious_key)
        self.reward_key = unravel_key(reward_key)
        self.end_keys = {
            name: unravel_key(key)
            for name, key in (
                ("done", done_key),
                ("terminated", terminated_key),
                ("truncated", truncated_key),
            )
        }
        self.separate_actor_batch = bool(separate_actor_batch)
        self.actor_batch_key = unravel_key(actor_batch_key)
        in_keys = [*observation_keys, *map(_under_next, observation_keys), self.action_key]
        out_keys = [
            *([self.actor_batch_key] if self.separate_actor_batch else []),
            *in_keys,
            self.context_key,
            _under_next(self.context_key),
            self.fictitious_key,
            _under_next(self.reward_key),
            *(_under_next(key) for key in self.end_keys.values()),
        ]
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        self.fictitious_ratio = fictitious_ratio
        self.reward_scheme = reward_scheme
        self.context_sampler = context_sampler
        self._goal_data = goal_data
        self._goal_tensors = {}

    @property
    def goal_data(self) -> ContextGoalDataset:
        """The positive examples, on the device they were given on."""
        return self._goal_data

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

    def num_fictitious(self, batch_numel: int) -> int:
        """How many of ``batch_numel`` sampled elements become fictitious."""
        if not self.separate_actor_batch:
            return round(self._fictitious_ratio * batch_numel)
        if batch_numel % 2:
            raise ValueError(
                f"With separate_actor_batch, a sample holds a critic batch and an actor batch of "
                f"the same size: its number of elements must be even, got {batch_numel}."
            )
        return round(self._fictitious_ratio * (batch_numel // 2))

    def _goal_tensors_on(self, device: torch.device) -> tuple[torch.Tensor, dict]:
        """``(contexts, {observation key: goals})`` on ``device``, cached per device."""
        cached = self._goal_tensors.get(device)
        if cached is None:
            goal_data = self.goal_data.to(device)
            goals = {key: goal_data.goals.get(key) for key in self.observation_keys}
            cached = self._goal_tensors[device] = (goal_data.contexts, goals)
        return cached

    def validate(self, dynamics: TensorDictBase) -> None:
        """Raises ``ValueError`` unless every entry SDS reads of ``dynamics`` is valid.

        The observation keys (at the root and under ``"next"``) must be finite, and every action
        a real action of the action spec: finite and within its bounds, or an index below its
        ``n`` (index ``n`` would pass for ``a+``), or one-hot. The error names the entry, how
        many rows fail and the first ones (rows of the flattened batch). A replay buffer calls
        this on every ``extend`` and ``add`` (through :meth:`inv`), so bad data are refused
        before anything trains on them; sampling does not repeat the checks.
        """
        check_transitions(
            dynamics, self.action_space, observation_keys=self.observation_keys, action_key=self.action_key
        )

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.validate(tensordict)
        return tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The SDS batch of a sample of dynamics transitions, of the sample's batch shape.

        A replay buffer calls it on each sample. Its first ``num_fictitious(B)`` elements (of
        the flattened batch) become fictitious and the others are relabelled, as the class
        docstring says; the sampled rows that become fictitious are dropped.
        """
        batch_shape = tensordict.batch_size
        flat = tensordict.reshape(-1) if tensordict.batch_dims != 1 else tensordict
        num_fictitious = self.num_fictitious(flat.batch_size[0])
        batch = self.assemble(flat[num_fictitious:], num_fictitious)
        return batch if tensordict.batch_dims == 1 else batch.reshape(batch_shape)

    def assemble(
        self, relabelled: TensorDictBase, num_fictitious: int, index: torch.Tensor | None = None
    ) -> TensorDictBase:
        """``num_fictitious`` goal-example rows followed by the relabelled rows, labelled.

        The result has ``num_fictitious`` + (number of relabelled rows) rows with the semantics
        of the class docstring. Entries that SDS does not write are zero in the fictitious rows.
        :meth:`forward` calls it on the sampled rows it keeps;
        :class:`~torchrl_sds.SDSReplayBuffer` calls it on a storage and the indices it drew.

        Args:
            relabelled (TensorDictBase): a flat batch of sampled dynamics transitions, all of
                them relabelled; or, with ``index``, a flat storage of dynamics transitions.
            num_fictitious (int): how many goal-example rows come first.
            index (torch.Tensor, optional): 1-D indices of the rows of ``relabelled`` to
                relabel, gathered straight into the batch (no intermediate copy of the rows).
        """
        action = self._get(relabelled, self.action_key)
        device = action.device
        if index is None:
            num_relabelled = relabelled.batch_size[0]

            def take(value, out):
                return out.copy_(value)
        else:
            index = index.to(device)
            num_relabelled = index.numel()

            def take(value, out):
                return torch.index_select(value, 0, index, out=out)

        num = num_fictitious + num_relabelled
        contexts, goals = self._goal_tensors_on(device)
        goal_index = torch.randint(len(contexts), (num_fictitious,), device=device)
        next_relabelled = self._get(relabelled, "next")
        labelled = {}  # full-batch entries, by nested key

        def full_batch_of(value: torch.Tensor) -> torch.Tensor:
            """Uninitialized rows for the whole batch, shaped and typed like ``value``'s rows."""
            return torch.empty((num, *value.shape[1:]), dtype=value.dtype, device=device)

        for key in self.observation_keys:
            goal = goals[key]
            for source, where in ((relabelled, key), (next_relabelled, _under_next(key))):
                observation = self._get(source, key, where)
                if observation.shape[1:] != goal.shape[1:] or observation.dtype != goal.dtype:
                    raise ValueError(
                        f"Goal examples at {key!r} have shape {tuple(goal.shape[1:])} and dtype "
                        f"{goal.dtype}, but the sampled {where!r} has shape "
                        f"{tuple(observation.shape[1:])} and dtype {observation.dtype}."
                    )
                batch_observation = labelled[where] = full_batch_of(observation)
                # index_select is several times faster than advanced indexing on the CPU
                torch.index_select(goal, 0, goal_index, out=batch_observation[:num_fictitious])
                take(observation, batch_observation[num_fictitious:])

        self.action_space.check(action, self.action_key)
        batch_action = labelled[self.action_key] = torch.empty(
            (num, *self.action_space.spec.shape), dtype=self.action_space.spec.dtype, device=device
        )
        batch_action[:num_fictitious] = self.action_space.fictitious((), device)
        real_action = action if index is None else action.index_select(0, index)
        self.action_space.embed(real_action, out=batch_action[num_fictitious:])
        training_contexts = draw_training_contexts(contexts, num_relabelled, device, self.context_sampler)
        context = torch.cat([contexts.index_select(0, goal_index), training_contexts])
        labelled[self.context_key] = labelled[_under_next(self.context_key)] = context

        is_fictitious = torch.arange(num, device=device) < num_fictitious
        labelled[self.fictitious_key] = is_fictitious
        if self.separate_actor_batch:
            labelled[self.actor_batch_key] = torch.arange(num, device=device) >= num // 2
        goal_reward, step_reward = REWARD_SCHEMES[self.reward_scheme]
        reward = torch.full((num, 1), step_reward, device=device)
        reward[:num_fictitious] = goal_reward
        labelled[_under_next(self.reward_key)] = reward
        terminal = is_fictitious.unsqueeze(-1)
        next_flags = {"done": terminal, "terminated": terminal, "truncated": torch.zeros_like(terminal)}
        for name, key in self.end_keys.items():
            labelled[_under_next(key)] = next_flags[name]
            stale = relabelled.get(key, None)  # only s+ is terminal: root flags are cleared
            if stale is not None:
                labelled[key] = torch.zeros((num, *stale.shape[1:]), dtype=torch.bool, device=device)

        for key, value in relabelled.items(True, True):
            if key not in labelled:
                batch_value = labelled[key] = full_batch_of(value)
                batch_value[:num_fictitious] = 0
                take(value, batch_value[num_fictitious:])
        tree = {}
        for key, value in labelled.items():
            *parents, leaf = key if isinstance(key, tuple) else (key,)
            node = tree
            for parent in parents:
                node = node.setdefault(parent, {})
            node[leaf] = value
        # Every entry was built above with ``num`` rows on ``device``: TensorDict's per-entry
        # validation would only repeat that, at about a third of this method's time.
        return TensorDict._new_unsafe(tree, batch_size=torch.Size([num]), device=relabelled.device)

    @staticmethod
    def _get(tensordict: TensorDictBase, key: NestedKey, shown: NestedKey | None = None):
        value = tensordict.get(key, None)
        if value is None:
            raise KeyError(
                f"SDSTransform: the sampled batch has no entry {shown or key!r}; it holds "
                f"{sorted(tensordict.keys(True, True), key=str)}."
            )
        return value

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(num_goal_examples={len(self.goal_data)}, "
            f"fictitious_ratio={self.fictitious_ratio}, reward_scheme={self.reward_scheme!r}, "
            f"separate_actor_batch={self.separate_actor_batch}, "
            f"action_kind={self.action_space.kind!r}, context_key={self.context_key!r})"
        )
