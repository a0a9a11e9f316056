"""SDS + DiscreteIQLLoss (or DiscreteCQLLoss) on a four-rooms gridworld: the discrete-action CGO task.

The play data are random walks with no reward; the goal examples are play states in each
room, labelled with the room id. SDSTransform adds the fictitious action as a fifth one-hot
entry, TorchRL's stock discrete losses train on its batches, and the greedy policy is
evaluated from the top-left room toward each of the other three, with the context in the
observation. Its run time is in ``docs/examples.md``.

    python paper/sds_gridworld.py              # SDS + DiscreteIQLLoss
    python paper/sds_gridworld.py loss=cql     # SDS + DiscreteCQLLoss
    python paper/sds_gridworld.py -m seed=0,1  # a multirun, one job after the other
    python paper/sds_gridworld.py --help       # every setting
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import LazyTensorStorage, OneHot, TensorDictReplayBuffer
from torchrl.envs import Compose
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, OneHotCategorical, ProbabilisticActor, QValueActor, ValueOperator
from torchrl.objectives import DiscreteCQLLoss, DiscreteIQLLoss, SoftUpdate
from tqdm import tqdm

from sds_paper.cli import check_settings, register, settings
from torchrl_sds import REWARD_SCHEMES, CatContext, SDSLoss, SDSTransform
from torchrl_sds.files import write_text_atomically
from torchrl_sds.tasks.evaluation import evaluate
from torchrl_sds.tasks.gridworld import GridFourRoomsTask, random_walks
from torchrl_sds.tasks.pictures import _pyplot, _save


@dataclass
class Config:
    """The settings of one run; ``python paper/sds_gridworld.py --help`` lists them with these comments."""

    loss: str = "iql"  # TorchRL's discrete offline-RL loss: DiscreteIQLLoss or DiscreteCQLLoss
    play_transitions: int = 20_000  # random-walk transitions of the play data
    seed: int = 0  # seeds the play data, goal examples, initialisation, batches and evaluation
    fictitious_ratio: float = 0.5  # share of each batch that is goal examples with the fictitious action a+
    reward_scheme: str = "minus_one_zero"  # rewards of the relabelled rows: -1 per step and 0 at a goal, or 0/1
    # IQL's actor trains on "relabelled" rows, on a "separate" batch of them, or on "all" rows (a+ too: it collapses)
    actor_rows: str = "relabelled"
    steps: int = 5000  # gradient steps
    batch_size: int = 256  # rows per critic batch
    lr: float = 1e-3  # Adam's learning rate
    hidden: int = 128  # width of the two hidden layers of every network
    gamma: float = 0.95  # discount
    expectile: float = 0.9  # IQL's expectile of the value regression
    temperature: float = 10.0  # IQL's beta, the advantage weighting of the actor
    tau: float = 0.005  # target networks' exponential moving average
    # CQL's alpha, the weight of loss_cql: TorchRL's 1 flattens the gaps between the actions' values until
    # near-ties flip, 0 leaves a+ no negatives, so it wins everywhere (docs/findings.md, discrete CQL)
    cql_weight: float = 0.3
    # where CQL's TD target comes from: the "online" network (what TorchRL's DiscreteCQLLoss computes, its
    # target parameters unread: docs/upstream.md), or its "target" network (the workaround; slower here)
    cql_value_target: str = "online"
    eval_episodes: int = 100  # evaluation episodes, from the top-left room toward the three others
    # the run's folder: summary, value-map plot and hydra's copy of the settings (.hydra/); in a multirun (-m),
    # the sweep's folder, in which each job has its own, named by its overrides
    output_dir: str = "outputs/gridworld"

    def __post_init__(self):
        check_settings(
            self,
            choices=CHOICES,
            positive=POSITIVE,
            non_negative=["seed", "cql_weight"],
            unit_interval=["fictitious_ratio", "gamma", "expectile", "tau"],
        )


LOSS_TERMS = {"iql": ("loss_actor", "loss_qvalue", "loss_value"), "cql": ("loss_qvalue", "loss_cql")}
# What each setting may be; a Config with anything else is refused as it is made, before any work.
CHOICES = {
    "loss": tuple(LOSS_TERMS),
    "reward_scheme": tuple(REWARD_SCHEMES),
    "actor_rows": ("relabelled", "separate", "all"),
    "cql_value_target": ("online", "target"),
}
POSITIVE = ("play_transitions", "steps", "batch_size", "lr", "hidden", "temperature", "eval_episodes")


def make_loss(cfg, task, action_spec, join):
    """The stock discrete loss on one-input networks reading ``join``'s output, and the policy to deploy."""
    state_keys = [join.out_key]
    state_dim = task.env.observation_spec["observation"].shape[-1] + join.encoder.out_features
    num_actions = action_spec.space.n

    def mlp(out_features):
        return MLP(in_features=state_dim, out_features=out_features, num_cells=[cfg.hidden, cfg.hidden])

    if cfg.loss == "iql":
        actor = ProbabilisticActor(
            TensorDictModule(mlp(num_actions), in_keys=state_keys, out_keys=["logits"]),
            in_keys=["logits"],
            spec=action_spec,
            distribution_class=OneHotCategorical,
        )
        qvalue = TensorDictModule(mlp(num_actions), in_keys=state_keys, out_keys=["state_action_value"])
        value = ValueOperator(mlp(1), in_keys=state_keys)
        loss_module = DiscreteIQLLoss(
            actor, qvalue, value, action_space=action_spec, expectile=cfg.expectile, temperature=cfg.temperature
        )
        return loss_module, actor
    if cfg.loss == "cql":
        q_values = mlp(num_actions)
        q_net = QValueActor(q_values, in_keys=state_keys, spec=action_spec)
        # Deployed greedily over the real actions only: a+ occurs in the data only in goal
        # states, so its Q-value elsewhere is an extrapolation (often as high as at the
        # goals), and an argmax that includes it can stop the agent anywhere.
        real_actions = torch.arange(num_actions) < num_actions - 1
        mask = TensorDictModule(
            lambda o: real_actions.expand(*o.shape[:-1], num_actions), in_keys=["observation"], out_keys=["action_mask"]
        )
        greedy = TensorDictSequential(
            mask, QValueActor(q_values, in_keys=state_keys, spec=action_spec, action_mask_key="action_mask")
        )
        return DiscreteCQLLoss(q_net, action_space=action_spec), greedy
    raise ValueError(f"unknown loss {cfg.loss!r}")


def read_target_network(loss_module: DiscreteCQLLoss) -> None:
    """Makes ``loss_module``'s TD target come from its target network, as ``delay_value`` promises.

    TorchRL's ``DiscreteCQLLoss.value_loss`` hands its target parameters to the TD(0) estimator
    as ``params=``, which the estimator does not read: the target comes from the online network
    (docs/upstream.md). This forwards them as ``target_params=``, which it reads. Call it after
    ``make_value_estimator``; ``tests/test_losses.py`` fails once TorchRL reads them itself.
    """
    estimate = loss_module.value_estimator.value_estimate

    def value_estimate(tensordict, params=None, target_params=None, **kwargs):
        return estimate(tensordict, target_params=params if target_params is None else target_params, **kwargs)

    loss_module.value_estimator.value_estimate = value_estimate


def main(cfg: Config) -> dict:
    torch.manual_seed(cfg.seed)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    task = GridFourRoomsTask()

    # 1. Data: random-walk play transitions, and the play states in each room as goal examples.
    play = random_walks(cfg.play_transitions, seed=cfg.seed)
    goal_data = task.goal_examples(play["observation"], generator=torch.Generator().manual_seed(cfg.seed))
    print(f"play data: {play.numel()} transitions; goal examples: {len(goal_data)}")

    # 2. SDSTransform: the fictitious action is a fifth one-hot entry. CatContext then joins the
    # observation and the one-hot room id under one key, for one-input networks.
    separate = cfg.actor_rows == "separate"  # each sample: the critic's batch, then the actor's
    sds = SDSTransform(
        goal_data,
        action_spec=OneHot(4, dtype=torch.long),
        fictitious_ratio=cfg.fictitious_ratio,
        reward_scheme=cfg.reward_scheme,
        separate_actor_batch=separate,
    )
    join = CatContext(task.context_spec)
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(play.numel()),
        transform=Compose(sds, join),
        batch_size=cfg.batch_size * (1 + separate),
    )
    buffer.extend(play.exclude("episode"))

    # 3. A stock discrete loss; SDSLoss keeps IQL's actor off the fictitious rows.
    loss_module, policy = make_loss(cfg, task, sds.augmented_action_spec, join)
    loss_module.make_value_estimator(gamma=cfg.gamma)
    if cfg.loss == "cql" and cfg.cql_value_target == "target":
        read_target_network(loss_module)
    target_updater = SoftUpdate(loss_module, tau=cfg.tau)
    weights = {"loss_cql": cfg.cql_weight}  # each term's weight in the update: 1 unless set
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=cfg.lr)
    losses_of = loss_module if cfg.actor_rows == "all" else SDSLoss(loss_module)
    for _ in tqdm(range(cfg.steps), desc=f"SDS + discrete {cfg.loss}", mininterval=5):
        losses = losses_of(buffer.sample())
        optimizer.zero_grad()
        sum(weights.get(key, 1.0) * losses[key] for key in LOSS_TERMS[cfg.loss]).backward()
        optimizer.step()
        target_updater.step()

    # 4. Greedy policy from the top-left room toward each other room.
    def success(policy_module, augmented=True):
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return evaluate(
                task,
                None,
                policy_module,
                base_env=task.base_env,
                num_episodes=cfg.eval_episodes,
                num_envs=min(50, cfg.eval_episodes),
                seed=cfg.seed + 1,
                augmented_actions=augmented,
                transforms=[join],
            )

    result = success(policy)
    random_moves = TensorDictModule(
        lambda o: OneHot(4, dtype=torch.long).rand(o.shape[:-1]), in_keys=["observation"], out_keys=["action"]
    )
    walk = success(random_moves, augmented=False)
    summary = {
        "success": result["success"],
        "ci95": result["ci95"],
        "success_per_context": result["success_per_context"],
        "random_walk_success": walk["success"],
        "dataset_transitions": play.numel(),
        "goal_examples": len(goal_data),
        "config": dataclasses.asdict(cfg),
    }
    write_text_atomically(out / "summary.json", json.dumps(summary, indent=2))
    plot_values(out / "values.png", task, loss_module, join, cfg)
    low, high = result["ci95"]
    print(
        f"SDS + discrete {cfg.loss}: success {result['success']:.2f} [{low:.2f}, {high:.2f}] over "
        f"{result['num_episodes']} episodes (random walk {walk['success']:.2f}); per room "
        + ", ".join(f"{c}: {v:.2f}" for c, v in result["success_per_context"].items())
    )
    print(f"plot: {out / 'values.png'}")
    return summary


@torch.no_grad()
def plot_values(path, task, loss_module, join, cfg):
    """max over real actions of Q(s, c, a) on every free cell, one panel per room context."""
    cells = task.env.free_cells
    plt = _pyplot()
    fig, axes = plt.subplots(1, 4, figsize=(13, 3.4))
    for context, ax in enumerate(axes):
        td = join(
            TensorDict(
                observation=task.env.observe(cells), context=torch.full((len(cells),), context), batch_size=[len(cells)]
            )
        )
        if cfg.loss == "iql":  # the first of IQL's twin Q-networks
            network, params, key = (
                loss_module.qvalue_network,
                loss_module.qvalue_network_params[0],
                "state_action_value",
            )
        else:
            network, params, key = loss_module.value_network, loss_module.value_network_params, "action_value"
        with params.to_module(network):
            q = network(td)[key]
        grid = torch.full(task.env.free.shape, float("nan"))
        grid[cells[:, 0], cells[:, 1]] = q[:, :4].max(-1).values
        image = ax.imshow(grid, cmap="viridis")
        ax.set_title(f"context: room {context}", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        fig.colorbar(image, ax=ax, shrink=0.8)
    fig.suptitle(f"SDS + discrete {cfg.loss}: max over real actions of Q(s, c, a)", fontsize=10)
    _save(fig, path)


register(Config, "sds_gridworld", __doc__, choices=CHOICES, config_groups=False)


@hydra.main(version_base=None, config_path="configs/sds_gridworld", config_name="config")
def run(config: DictConfig) -> dict:
    """The command line: ``main`` on the composed settings."""
    return main(settings(Config, config))


if __name__ == "__main__":
    run()
