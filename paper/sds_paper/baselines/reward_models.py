"""Learned goal tests: classifiers of goal-set membership fitted to the positive examples.

RP fits one to the positives only, UDS+RP adds dynamics states as negatives, PDS scores an
ensemble pessimistically (:mod:`~sds_paper.baselines.rp`, :mod:`~sds_paper.baselines.uds_rp`,
:mod:`~sds_paper.baselines.pds`); :func:`label_with_reward_model` is the labelling they share.
"""

from __future__ import annotations

import torch
from tensordict import NestedKey
from torch import nn
from torchrl.modules import MLP

from sds_paper.baselines.labelling import Labelling, LabellingSettings, label_with_goal_test
from torchrl_sds.context import ContextEncoder
from torchrl_sds.goals import ContextGoalDataset
from torchrl_sds.suite import LoadedTask

__all__ = ["PredictedGoalSet", "RewardModel", "fit_reward_model", "label_with_reward_model"]


class RewardModel(nn.Module):
    """An ensemble of MLP classifiers of goal-set membership: the logit of ``p(s in G_c)`` per member.

    Args:
        observation_dim (int): size of the flat observation.
        context_encoder (ContextEncoder): how contexts enter the networks.

    Keyword Args:
        ensemble_size (int, optional): number of members (PDS: 10). Defaults to 1.
        hidden (int, optional): width of the 2 hidden layers. Defaults to 256.

    Examples:
        >>> import torch
        >>> from torchrl.data import Categorical
        >>> from torchrl_sds.context import ContextEncoder
        >>> _ = torch.manual_seed(0)
        >>> model = RewardModel(
        ...     4,
        ...     ContextEncoder(Categorical(3, dtype=torch.int64)),
        ...     ensemble_size=10,
        ...     hidden=32,
        ... )
        >>> observation, context = torch.zeros(5, 4), torch.tensor([0, 1, 2, 0, 1])
        >>> model.logits(observation, context).shape  # one logit per member and row
        torch.Size([10, 5])
        >>> pessimistic = model.score(observation, context, pessimism=1.0)
        >>> bool((pessimistic <= model.score(observation, context)).all())
        True
    """

    def __init__(
        self, observation_dim: int, context_encoder: ContextEncoder, *, ensemble_size: int = 1, hidden: int = 256
    ):
        super().__init__()
        self.context_encoder = context_encoder
        in_features = observation_dim + context_encoder.out_features
        self.members = nn.ModuleList(
            # ReLU, as every network of the benchmark (TorchRL's MLP defaults to Tanh)
            MLP(in_features=in_features, out_features=1, num_cells=[hidden, hidden], activation_class=nn.ReLU)
            for _ in range(ensemble_size)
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
        >>> # context 0's goals: x in [2, 3]
        >>> goals = torch.rand(200, 2) + torch.tensor([[2.0, 0.0]])
        >>> goal_data = ContextGoalDataset(torch.zeros(200, dtype=torch.int64), goals)
        >>> encoder = ContextEncoder(Categorical(1, dtype=torch.int64))
        >>> model = fit_reward_model(
        ...     RewardModel(2, encoder, hidden=32),
        ...     goal_data,
        ...     negatives=torch.rand(200, 2) * 3,
        ...     steps=300,
        ...     batch_size=64,
        ... )
        >>> scores = model.score(
        ...     torch.tensor([[2.5, 0.5], [0.5, 0.5]]),
        ...     torch.zeros(2, dtype=torch.int64),
        ... )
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

    Examples:
        >>> import torch
        >>> from torchrl.data import Categorical
        >>> from torchrl_sds import ContextGoalDataset
        >>> _ = torch.manual_seed(0)
        >>> contexts = torch.arange(2).repeat(100)
        >>> centres = torch.stack([2.0 * contexts - 1, torch.zeros(200)], -1)
        >>> goals = centres + 0.1 * torch.randn(200, 2)
        >>> # context 0's goals near (-1, 0), context 1's near (1, 0)
        >>> goal_data = ContextGoalDataset(contexts, goals)
        >>> model = RewardModel(
        ...     2, ContextEncoder(Categorical(2, dtype=torch.int64)), hidden=32
        ... )
        >>> model = fit_reward_model(
        ...     model,
        ...     goal_data,
        ...     negatives=torch.rand(400, 2) * 4 - 2,
        ...     steps=300,
        ...     batch_size=64,
        ... )
        >>> is_goal = PredictedGoalSet(model, goal_data, percentile=5.0)
        >>> is_goal(torch.tensor([[-1.0, 0.0], [1.0, 0.0]]), torch.tensor([0, 0]))
        tensor([ True, False])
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


def label_with_reward_model(
    loaded: LoadedTask,
    settings: LabellingSettings,
    *,
    ensemble_size: int,
    pessimism: float,
    percentile: float,
    negatives: bool,
) -> Labelling:
    """The reward-model baselines' labelling: a fitted :class:`PredictedGoalSet` is the goal test.

    The model (``ensemble_size`` members) is fitted to the goal examples, with the play data's
    next states as negatives when ``negatives``; a state is a goal where its score (mean minus
    ``pessimism`` standard deviations) reaches the ``percentile`` of the positives' scores.
    The description says what share of the play transitions, each with a random training
    context, it labels as goals.
    """
    play, goal_data = loaded.play, loaded.goal_data
    model = RewardModel(
        play["observation"].shape[-1],
        ContextEncoder(loaded.context_spec),
        ensemble_size=ensemble_size,
        hidden=settings.hidden,
    )
    fit_reward_model(
        model,
        goal_data,
        negatives=play["next", "observation"] if negatives else None,
        steps=settings.fit_steps,
        seed=settings.seed,
    )
    is_goal = PredictedGoalSet(model, goal_data, percentile=percentile, pessimism=pessimism)
    draw = torch.Generator().manual_seed(settings.seed)  # the reported share leaves the training RNG alone
    contexts = goal_data.contexts[torch.randint(len(goal_data), (play.numel(),), generator=draw)]
    share = is_goal(play["next", "observation"], contexts).float().mean()
    description = f"{is_goal}: labels {share:.1%} of relabelled play transitions as goals"
    return label_with_goal_test(loaded, is_goal, settings, description)
