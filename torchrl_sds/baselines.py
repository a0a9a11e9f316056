"""The paper's baselines, on the same footing as SDS: labellings of the same replay buffer.

Every baseline keeps the real action space and labels each sampled transition ``(s, a, s')``
with a training context ``c`` and a reward that says whether ``s'`` is in the goal set of
``c`` (then the transition is terminal). Only the goal test differs:

- oracle reward: the true goal-set membership (:class:`RewardLabelTransform` with the task's
  oracle), the reference ceiling;
- RP: a reward model fitted to the positive examples only, thresholded at the 5th percentile
  of its scores on them (:func:`fit_reward_model`, :class:`PredictedGoalSet`);
- UDS+RP: the same model fitted with as many random (dynamics state, training context) pairs
  as negatives;
- PDS: an ensemble of 10 such models scored pessimistically, mean minus 15 standard
  deviations, thresholded at the 15th percentile;
- goal prediction (GP): a conditional goal generator fitted to the examples
  (:class:`GoalGenerator`) and a goal-conditioned policy learned from the dynamics data with
  hindsight relabelling (TorchRL's ``HERReplayBuffer`` on :func:`hindsight_transitions`,
  rewarded by :class:`GoalReachedReward`).

The context-agnostic baseline needs no labelling of its own: it is SDS with networks that
never see the context (:class:`ContextEncoder` with ``blind=True``).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase, unravel_key
from torch import nn
from torchrl.modules import MLP

from torchrl_sds.context import ContextEncoder
from torchrl_sds.goals import ContextGoalDataset
from torchrl_sds.transform import REWARD_SCHEMES, ReplayBufferTransform, _under_next

__all__ = [
    "GoalGenerator",
    "GoalReachedReward",
    "PredictedGoalSet",
    "RewardLabelTransform",
    "RewardModel",
    "fit_goal_generator",
    "fit_reward_model",
    "hindsight_transitions",
]


class RewardLabelTransform(ReplayBufferTransform):
    """Labels sampled transitions with a training context and the reward of a goal test.

    Each sampled transition keeps its observation, action and next observation. It gets a
    training context ``c`` (uniform over the rows of ``goal_data``, or from
    ``context_sampler``), at ``context_key`` and ``("next", context_key)``. Its next reward
    is the goal reward of ``reward_scheme`` when ``is_goal(next_observation, c)`` and the step
    reward otherwise, and next done and terminated are ``is_goal(...)`` (the episode ends in
    the goal set), next truncated ``False``; the reward and flags take their shapes from the
    sample (:class:`~torchrl_sds.transform.ReplayBufferTransform`). Nothing is written in
    place: the sample may be a view of the storage.

    Args:
        goal_data (ContextGoalDataset): its contexts are the training contexts.
        is_goal (callable): ``is_goal(next_observation, context) -> BoolTensor[N]`` on flat
            batches: the task's oracle, or a :class:`PredictedGoalSet`.

    Keyword Args:
        reward_scheme (str, optional): as in :class:`~torchrl_sds.SDSTransform`. Defaults to
            ``"zero_one"``.
        context_key, observation_key, reward_key, done_key, terminated_key, truncated_key
            (NestedKey, optional): TorchRL's usual keys by default.
        context_sampler (callable, optional): as in :class:`~torchrl_sds.SDSTransform`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl_sds import ContextGoalDataset
        >>> _ = torch.manual_seed(0)
        >>> dynamics = TensorDict(
        ...     observation=torch.randn(100, 2), action=torch.zeros(100, 2),
        ...     next=TensorDict(observation=torch.randn(100, 2), batch_size=[100]), batch_size=[100])
        >>> goal_data = ContextGoalDataset(torch.tensor([0, 1]), torch.randn(2, 2))
        >>> right_half = lambda observation, context: (observation[:, 0] > 0) == context.bool()
        >>> labels = RewardLabelTransform(goal_data, right_half)
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), transform=labels, batch_size=6)
        >>> _ = rb.extend(dynamics)
        >>> batch = rb.sample()
        >>> reached = (batch["next", "observation"][:, 0] > 0) == batch["context"].bool()
        >>> bool((batch["next", "reward"].squeeze(-1) == reached.float()).all())
        True
        >>> bool((batch["next", "terminated"].squeeze(-1) == reached).all())
        True
    """

    def __init__(
        self,
        goal_data: ContextGoalDataset,
        is_goal: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        *,
        reward_scheme: str = "zero_one",
        context_key: NestedKey = "context",
        observation_key: NestedKey = "observation",
        reward_key: NestedKey = "reward",
        done_key: NestedKey = "done",
        terminated_key: NestedKey = "terminated",
        truncated_key: NestedKey = "truncated",
        context_sampler: Callable[[int], torch.Tensor] | None = None,
    ):
        if not callable(is_goal):
            raise TypeError("is_goal must be callable: is_goal(next_observation, context) -> BoolTensor.")
        self.observation_key = unravel_key(observation_key)
        super().__init__(
            goal_data,
            in_keys=[_under_next(self.observation_key)],
            reward_scheme=reward_scheme,
            context_key=context_key,
            reward_key=reward_key,
            done_key=done_key,
            terminated_key=terminated_key,
            truncated_key=truncated_key,
            context_sampler=context_sampler,
        )
        self.is_goal = is_goal

    def _label(self, flat: TensorDictBase) -> TensorDictBase:
        next_observation = self._get(flat, _under_next(self.observation_key))
        device = next_observation.device
        num = flat.batch_size[0]
        context = self.draw_training_contexts(num, device)
        reached = torch.as_tensor(self.is_goal(next_observation, context), device=device)
        if reached.shape != (num,) or reached.dtype != torch.bool:
            raise ValueError(
                f"is_goal must return a bool tensor of shape ({num},), got {reached.dtype} of "
                f"shape {tuple(reached.shape)}."
            )
        out = flat.clone(recurse=False)  # new TensorDicts, nested ones too; the tensors shared
        out.set(self.context_key, context)
        out.set(_under_next(self.context_key), context)
        for key, label in self.reward_and_flags(flat, reached).items():
            out.set(key, label)
        return out

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(is_goal={self.is_goal!r}, reward_scheme={self.reward_scheme!r}, "
            f"context_key={self.context_key!r})"
        )


class RewardModel(nn.Module):
    """An ensemble of MLP classifiers of goal-set membership: the logit of ``p(s in G_c)`` per member.

    Args:
        observation_dim (int): size of the flat observation.
        context_encoder (ContextEncoder): how contexts enter the networks.

    Keyword Args:
        ensemble_size (int, optional): number of members (PDS: 10). Defaults to 1.
        hidden (int, optional): width of the 2 hidden layers. Defaults to 256.
    """

    def __init__(
        self, observation_dim: int, context_encoder: ContextEncoder, *, ensemble_size: int = 1, hidden: int = 256
    ):
        super().__init__()
        self.context_encoder = context_encoder
        in_features = observation_dim + context_encoder.out_features
        self.members = nn.ModuleList(
            MLP(in_features=in_features, out_features=1, num_cells=[hidden, hidden]) for _ in range(ensemble_size)
        )

    def logits(self, observation: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """``[ensemble_size, N]`` logits; each member may get its own rows (a leading ensemble dim)."""
        features = torch.cat([observation, self.context_encoder(context)], -1)
        if features.ndim == 2:
            features = features.expand(len(self.members), *features.shape)
        return torch.stack([member(x).squeeze(-1) for member, x in zip(self.members, features)])

    @torch.no_grad()
    def score(
        self, observation: torch.Tensor, context: torch.Tensor, pessimism: float = 0.0, chunk: int = 65536
    ) -> torch.Tensor:
        """Mean logit minus ``pessimism`` times its std over the members.

        In logits rather than probabilities: states that every member confidently calls
        negative (probability ~0, spread ~0) then score far below the positives, whereas in
        probabilities they would score ~0 and pass any pessimistic threshold below zero.
        """
        scores = []
        for start in range(0, len(observation), chunk):
            logits = self.logits(observation[start : start + chunk], context[start : start + chunk])
            spread = logits.std(0, unbiased=False) if len(self.members) > 1 else torch.zeros_like(logits[0])
            scores.append(logits.mean(0) - pessimism * spread)
        return torch.cat(scores)


def fit_reward_model(
    model: RewardModel,
    goal_data: ContextGoalDataset,
    *,
    negatives: torch.Tensor | None = None,
    observation_key: NestedKey = "observation",
    steps: int = 2000,
    batch_size: int = 256,
    lr: float = 1e-3,
    seed: int = 0,
) -> RewardModel:
    """Fits ``model`` to the positive examples, and to ``negatives`` when given.

    Positives are the ``(goal, context)`` pairs of ``goal_data``, label 1. Without negatives
    (RP) that is all the model sees. With them (UDS+RP, PDS), each step adds as many pairs of a
    random row of ``negatives`` (dynamics states) and a random training context, label 0.
    Each ensemble member draws its own batches. Returns ``model``, in eval mode.

    Examples:
        >>> import torch
        >>> from torchrl.data import Categorical
        >>> from torchrl_sds import ContextGoalDataset
        >>> _ = torch.manual_seed(0)
        >>> goals = torch.rand(200, 2) + torch.tensor([[2.0, 0.0]])   # context 0's goals: x in [2, 3]
        >>> goal_data = ContextGoalDataset(torch.zeros(200, dtype=torch.int64), goals)
        >>> encoder = ContextEncoder(Categorical(1, dtype=torch.int64))
        >>> model = fit_reward_model(RewardModel(2, encoder, hidden=32), goal_data,
        ...                          negatives=torch.rand(200, 2) * 3, steps=300, batch_size=64)
        >>> scores = model.score(torch.tensor([[2.5, 0.5], [0.5, 0.5]]), torch.zeros(2, dtype=torch.int64))
        >>> bool(scores[0] > 0 > scores[1])  # logits
        True
    """
    generator = torch.Generator().manual_seed(seed)
    goal_observations = goal_data.goals.get(observation_key)
    contexts = goal_data.contexts
    members = len(model.members)
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    model.train()
    for _ in range(steps):
        index = torch.randint(len(goal_data), (members, batch_size), generator=generator)
        observation, context = goal_observations[index], contexts[index]
        label = torch.ones(members, batch_size)
        if negatives is not None:
            negative = negatives[torch.randint(len(negatives), (members, batch_size), generator=generator)]
            negative_context = contexts[torch.randint(len(contexts), (members, batch_size), generator=generator)]
            observation = torch.cat([observation, negative], 1)
            context = torch.cat([context, negative_context], 1)
            label = torch.cat([label, torch.zeros(members, batch_size)], 1)
        loss = nn.functional.binary_cross_entropy_with_logits(model.logits(observation, context), label)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return model.eval()


class PredictedGoalSet:
    """A goal test from a reward model: its score is at least a percentile of the positives' scores.

    Args:
        model (RewardModel): a fitted model.
        goal_data (ContextGoalDataset): the positives that set the threshold.

    Keyword Args:
        percentile (float, optional): in ``[0, 100]``; RP and UDS+RP use 5, PDS 15. Defaults to 5.
        pessimism (float, optional): ``k`` of the score ``mean - k * std``; PDS uses 15.
            Defaults to 0.
        observation_key (NestedKey, optional): the goal examples' observation. Defaults to
            ``"observation"``.
    """

    def __init__(
        self,
        model: RewardModel,
        goal_data: ContextGoalDataset,
        *,
        percentile: float = 5.0,
        pessimism: float = 0.0,
        observation_key: NestedKey = "observation",
    ):
        if not 0.0 <= percentile <= 100.0:
            raise ValueError(f"percentile must be in [0, 100], got {percentile}.")
        self.model = model
        self.pessimism = pessimism
        self.percentile = percentile
        scores = model.score(goal_data.goals.get(observation_key), goal_data.contexts, pessimism)
        self.threshold = torch.quantile(scores, percentile / 100.0).item()

    def __call__(self, observation: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        return self.model.score(observation, context, self.pessimism) >= self.threshold

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(members={len(self.model.members)}, percentile={self.percentile}, "
            f"pessimism={self.pessimism}, threshold={self.threshold:.4f})"
        )


class GoalGenerator(nn.Module):
    """A conditional goal generator ``p(g | c)``: a mixture of diagonal Gaussians read from the context.

    An MLP maps the context features to the weights, means and scales of
    ``num_components`` Gaussians over the goal vector (a mixture density network). The paper
    uses a diffusion model; a mixture fits the maze tasks' goal sets (rooms, discs) with far
    less compute. Called on contexts it returns the mean of each context's heaviest
    component, a deterministic goal for a goal-conditioned policy.

    Examples:
        >>> import torch
        >>> from torchrl.data import Categorical
        >>> _ = torch.manual_seed(0)
        >>> contexts = torch.arange(2).repeat(200)
        >>> goals = torch.stack([contexts * 4.0, torch.zeros(400)], -1) + 0.1 * torch.randn(400, 2)
        >>> generator = GoalGenerator(ContextEncoder(Categorical(2, dtype=torch.int64)), goal_dim=2, hidden=32)
        >>> generator = fit_goal_generator(generator, contexts, goals, steps=300)
        >>> goal = generator(torch.tensor([0, 1]))
        >>> torch.allclose(goal, torch.tensor([[0.0, 0.0], [4.0, 0.0]]), atol=0.3)
        True
    """

    def __init__(self, context_encoder: ContextEncoder, goal_dim: int, *, num_components: int = 5, hidden: int = 256):
        super().__init__()
        self.context_encoder = context_encoder
        self.goal_dim, self.num_components = goal_dim, num_components
        self.net = MLP(
            in_features=context_encoder.out_features,
            out_features=num_components * (1 + 2 * goal_dim),
            num_cells=[hidden, hidden],
        )

    def distribution(self, context: torch.Tensor) -> torch.distributions.MixtureSameFamily:
        out = self.net(self.context_encoder(context))
        logits, loc, log_scale = out.split([self.num_components, *(2 * [self.num_components * self.goal_dim])], -1)
        shape = (*out.shape[:-1], self.num_components, self.goal_dim)
        components = torch.distributions.Independent(
            torch.distributions.Normal(loc.reshape(shape), log_scale.reshape(shape).clamp(-7, 2).exp()), 1
        )
        return torch.distributions.MixtureSameFamily(torch.distributions.Categorical(logits=logits), components)

    def forward(self, context: torch.Tensor) -> torch.Tensor:
        distribution = self.distribution(context)
        heaviest = distribution.mixture_distribution.probs.argmax(-1, keepdim=True)
        means = distribution.component_distribution.mean
        return means.gather(-2, heaviest.unsqueeze(-1).expand(*heaviest.shape, self.goal_dim)).squeeze(-2)


def fit_goal_generator(
    model: GoalGenerator,
    contexts: torch.Tensor,
    goals: torch.Tensor,
    *,
    steps: int = 2000,
    batch_size: int = 256,
    lr: float = 1e-3,
    seed: int = 0,
) -> GoalGenerator:
    """Maximum likelihood of ``goals`` given ``contexts`` (paired rows). Returns ``model``, in eval mode."""
    generator = torch.Generator().manual_seed(seed)
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    model.train()
    for _ in range(steps):
        index = torch.randint(len(goals), (batch_size,), generator=generator)
        loss = -model.distribution(contexts[index]).log_prob(goals[index]).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return model.eval()


def hindsight_transitions(
    dynamics: TensorDictBase,
    achieved_goal: Callable[[torch.Tensor], torch.Tensor],
    *,
    episode_key: NestedKey = "episode",
    observation_key: NestedKey = "observation",
    goal_key: NestedKey = "desired_goal",
    achieved_goal_key: NestedKey = "achieved_goal",
) -> TensorDict:
    """Dynamics transitions laid out for TorchRL's ``HERReplayBuffer``.

    ``dynamics`` is a flat batch of transitions in trajectory order with an episode id at
    ``episode_key``. The result adds the achieved goal ``achieved_goal(observation)`` at
    ``achieved_goal_key`` (and under ``"next"``), a zero placeholder desired goal at
    ``goal_key`` and a zero ``("next", "reward")`` for the buffer to relabel, and the episode
    ends at ``("next", "done")`` (and ``"truncated"``), which bound the buffer's goal sampling.
    ``("next", "terminated")`` is ``False``: an episode end is a cut in the data, not a
    terminal state.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> play = TensorDict(observation=torch.arange(5.0).unsqueeze(-1), episode=torch.tensor([0, 0, 0, 1, 1]),
        ...                   next=TensorDict(observation=torch.arange(1.0, 6.0).unsqueeze(-1), batch_size=[5]),
        ...                   batch_size=[5])
        >>> her = hindsight_transitions(play, lambda observation: 2 * observation)
        >>> her["next", "done"].squeeze(-1)
        tensor([False, False,  True, False,  True])
        >>> her["next", "achieved_goal"].squeeze(-1)
        tensor([ 2.,  4.,  6.,  8., 10.])
    """
    if dynamics.batch_dims != 1:
        raise ValueError(f"dynamics must be a flat batch of transitions, got batch size {dynamics.batch_size}.")
    episode = dynamics.get(episode_key)
    ends = torch.ones_like(episode, dtype=torch.bool)
    ends[:-1] = episode[1:] != episode[:-1]
    ends = ends.reshape(-1, 1)
    out = dynamics.clone(recurse=False)
    next_td = dynamics.get("next").clone(recurse=False)
    achieved = achieved_goal(dynamics.get(observation_key))
    out.set(achieved_goal_key, achieved)
    out.set(goal_key, torch.zeros_like(achieved))
    next_td.set(achieved_goal_key, achieved_goal(next_td.get(observation_key)))
    next_td.set(goal_key, torch.zeros_like(achieved))
    next_td.set("reward", torch.zeros(ends.shape, dtype=achieved.dtype, device=achieved.device))
    next_td.set("done", ends)
    next_td.set("truncated", ends.clone())
    next_td.set("terminated", torch.zeros_like(ends))
    out.set("next", next_td)
    return out


class GoalReachedReward:
    """The ``reward_fn`` of ``HERReplayBuffer``: has the next achieved goal come within ``radius`` of the goal.

    Returns the goal reward of ``reward_scheme`` where it has and the step reward elsewhere,
    of shape ``(*batch, 1)``. Reaching a goal does not end the episode: staying there keeps
    earning the goal reward, so values still rank paths by their length.
    """

    def __init__(
        self,
        radius: float,
        *,
        reward_scheme: str = "zero_one",
        goal_key: NestedKey = "desired_goal",
        achieved_goal_key: NestedKey = "achieved_goal",
    ):
        if reward_scheme not in REWARD_SCHEMES:
            raise ValueError(f"reward_scheme must be one of {sorted(REWARD_SCHEMES)}, got {reward_scheme!r}.")
        self.radius = radius
        self.reward_scheme = reward_scheme
        self.goal_key, self.achieved_goal_key = unravel_key(goal_key), unravel_key(achieved_goal_key)

    def __call__(self, tensordict: TensorDictBase) -> torch.Tensor:
        achieved = tensordict.get(_under_next(self.achieved_goal_key))
        reached = (achieved - tensordict.get(self.goal_key)).norm(dim=-1, keepdim=True) <= self.radius
        goal_reward, step_reward = REWARD_SCHEMES[self.reward_scheme]
        return torch.where(reached, goal_reward, step_reward).to(achieved.dtype)
