"""A conditional goal generator ``p(g | c)`` fitted to the positive examples (goal prediction)."""

from __future__ import annotations

import torch
from torch import nn
from torchrl.modules import MLP

from torchrl_sds.context import ContextEncoder

__all__ = ["GoalGenerator", "fit_goal_generator"]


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
        >>> centres = torch.stack([contexts * 4.0, torch.zeros(400)], -1)
        >>> goals = centres + 0.1 * torch.randn(400, 2)
        >>> generator = GoalGenerator(
        ...     ContextEncoder(Categorical(2, dtype=torch.int64)), goal_dim=2, hidden=32
        ... )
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
            activation_class=nn.ReLU,  # as every network of the benchmark (TorchRL's MLP defaults to Tanh)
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
