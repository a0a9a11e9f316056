"""SDS + IQL on a 2D point-navigation CGO task, on the CPU in about two minutes.

The learner sees unlabeled random-walk transitions and positive (target, state) examples;
no reward, no goal oracle. SDSTransform turns replay-buffer samples into batches of the
action-augmented MDP, TorchRL's stock IQLLoss trains on them, and the policy is evaluated
in a TorchRL env with the context in its observation. Ends with a success rate, a plot and
a summary JSON.

    python examples/sds_iql_point_nav.py            # the quick run
    python examples/sds_iql_point_nav.py --help     # every setting
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer, Unbounded
from torchrl.envs import Compose, StepCounter, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import IQLLoss, SoftUpdate
from tqdm import tqdm

from torchrl_sds import AugmentedActionTransform, ContextTransform, SDSTransform
from torchrl_sds.tasks import PointNavEnv, PointNavTask

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


@dataclass
class Config:
    seed: int = 0
    num_trajectories: int = 200  # play data: random walks ...
    trajectory_length: int = 100  # ... of this many steps (20k transitions)
    max_goal_examples: int = 500  # per context
    fictitious_ratio: float = 0.5  # share of goal examples in each batch (paper: 0.5)
    # -1 per step makes IQL's advantages about 1 per step instead of about (1 - gamma),
    # which AWR's temperature needs: 93.5% vs 27.0% success at 4000 steps (README).
    reward_scheme: str = "minus_one_zero"
    actor_on_relabelled_only: bool = True  # the paper never trains the actor on a+
    steps: int = 4000  # gradient steps
    batch_size: int = 256
    lr: float = 3e-4
    hidden: int = 256  # 2 hidden layers for every network
    gamma: float = 0.99
    expectile: float = 0.9
    temperature: float = 10.0  # IQL's beta
    tau: float = 0.005  # target-network EMA
    eval_every: int = 1000
    eval_episodes: int = 200
    horizon: int = 60  # steps per evaluation episode
    output_dir: str = "outputs/point_nav"


def make_networks(action_spec, hidden: int):
    state_keys = ["observation", "context"]
    state_dim = 2 + 2  # position and 2D target
    action_dim = action_spec.shape[-1]

    def mlp(in_features, out_features):
        return MLP(in_features=in_features, out_features=out_features, num_cells=[hidden, hidden])

    actor = ProbabilisticActor(
        TensorDictSequential(
            TensorDictModule(mlp(state_dim, 2 * action_dim), in_keys=state_keys, out_keys=["params"]),
            TensorDictModule(NormalParamExtractor(), in_keys=["params"], out_keys=["loc", "scale"]),
        ),
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
    )
    qvalue = ValueOperator(mlp(state_dim + action_dim, 1), in_keys=[*state_keys, "action"])
    value = ValueOperator(mlp(state_dim, 1), in_keys=state_keys)
    return actor, qvalue, value


def make_eval_env(task: PointNavTask, cfg: Config) -> TransformedEnv:
    return TransformedEnv(
        PointNavEnv(batch_size=[cfg.eval_episodes]),
        Compose(
            ContextTransform(sampler=task.sample_contexts, context_spec=Unbounded(shape=(2,))),
            AugmentedActionTransform(),
            StepCounter(max_steps=cfg.horizon),
        ),
    )


@torch.no_grad()
def evaluate(env: TransformedEnv, policy, task: PointNavTask, seed: int) -> dict:
    """Success = the goal disc of the episode's context is reached within the horizon."""
    env.set_seed(seed)
    torch.manual_seed(seed)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(env.transform[-1].max_steps, policy, break_when_any_done=False)
    context = rollout["context"][:, 0]
    reached = task.success(rollout["next", "observation"], rollout["context"]).any(-1)
    per_context = {
        str(target.tolist()): reached[(context == target).all(-1)].float().mean().item()
        for target in task.targets
    }
    return {"success": reached.float().mean().item(), "per_context": per_context, "rollout": rollout}


def plot(path: Path, play, goal_data, task, rollout, history, random_success):
    fig, (ax_map, ax_curve) = plt.subplots(1, 2, figsize=(11, 5))
    obs = play["observation"]
    ax_map.scatter(obs[::5, 0], obs[::5, 1], s=1, c="lightgray", label="play data")
    colors = plt.cm.tab10.colors
    for k, target in enumerate(task.targets):
        goals = goal_data.goals["observation"][(goal_data.contexts == target).all(-1)]
        ax_map.scatter(goals[:, 0], goals[:, 1], s=3, color=colors[k], alpha=0.4)
        ax_map.add_patch(plt.Circle(target.tolist(), task.radius, fill=False, color=colors[k]))
        episodes = ((rollout["context"][:, 0] == target).all(-1)).nonzero().flatten()[:5]
        for e in episodes:
            path_xy = torch.cat([rollout["observation"][e, :1], rollout["next", "observation"][e]])
            ax_map.plot(path_xy[:, 0], path_xy[:, 1], color=colors[k], lw=1)
    ax_map.set(xlim=(-1, 1), ylim=(-1, 1), aspect="equal",
               title="goal examples (dots), goal sets (circles), SDS+IQL episodes (lines)")
    ax_map.title.set_fontsize(9)
    steps, success = zip(*history)
    ax_curve.plot(steps, success, marker="o", label="SDS + IQL")
    ax_curve.axhline(random_success, color="gray", ls="--", label="random policy")
    ax_curve.set(xlabel="gradient steps", ylabel="success rate", ylim=(0, 1.02), title="evaluation")
    ax_curve.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(cfg: Config) -> dict:
    torch.manual_seed(cfg.seed)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    task = PointNavTask()

    # 1. Data: unlabeled play transitions and positive context-goal examples.
    play = task.play_data(cfg.num_trajectories, cfg.trajectory_length, seed=cfg.seed)
    goal_data = task.goal_examples(play, cfg.max_goal_examples)
    print(f"play data: {play.numel()} transitions; goal examples: {len(goal_data)}")

    # 2. The replay buffer holds the dynamics data; SDSTransform labels every sample.
    sds = SDSTransform(
        goal_data,
        action_spec=PointNavEnv().action_spec,
        fictitious_ratio=cfg.fictitious_ratio,
        reward_scheme=cfg.reward_scheme,
    )
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(play.numel()), transform=sds, batch_size=cfg.batch_size
    )
    buffer.extend(play)

    # 3. Stock IQL on the augmented action space.
    actor, qvalue, value = make_networks(sds.augmented_action_spec, cfg.hidden)
    loss_module = IQLLoss(
        actor, qvalue, value, expectile=cfg.expectile, temperature=cfg.temperature,
        reduction="none",  # per-row losses, so the actor can skip the fictitious rows
        scalar_output_mode="exclude",
    )
    loss_module.make_value_estimator(gamma=cfg.gamma)
    target_updater = SoftUpdate(loss_module, tau=cfg.tau)
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=cfg.lr)

    eval_env = make_eval_env(task, cfg)
    random_success = evaluate(eval_env, None, task, cfg.seed)["success"]
    history, start = [], time.perf_counter()
    for step in tqdm(range(1, cfg.steps + 1), desc="SDS + IQL", mininterval=2):
        batch = buffer.sample()
        losses = loss_module(batch)
        actor_rows = ~batch["is_fictitious"] if cfg.actor_on_relabelled_only else slice(None)
        loss = (
            losses["loss_actor"][actor_rows].mean()
            + losses["loss_qvalue"].mean()
            + losses["loss_value"].mean()
        )
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        target_updater.step()
        if step % cfg.eval_every == 0 or step == cfg.steps:
            result = evaluate(eval_env, actor, task, cfg.seed + 1)
            history.append((step, result["success"]))
            tqdm.write(f"step {step}: success {result['success']:.3f}")
    train_seconds = time.perf_counter() - start

    plot(out / "point_nav.png", play, goal_data, task, result["rollout"], history, random_success)
    summary = {
        "success": result["success"],
        "success_per_context": result["per_context"],
        "random_policy_success": random_success,
        "history": history,
        "train_seconds": round(train_seconds, 1),
        "config": dataclasses.asdict(cfg),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"success rate {result['success']:.3f} over {cfg.eval_episodes} episodes "
          f"(random policy {random_success:.3f}); plot: {out / 'point_nav.png'}")
    return summary


def parse_args() -> Config:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in dataclasses.fields(Config):
        kind = (lambda s: s.lower() in ("1", "true", "yes")) if f.type in ("bool", bool) else type(f.default)
        parser.add_argument(f"--{f.name.replace('_', '-')}", type=kind, default=f.default)
    return Config(**vars(parser.parse_args()))


if __name__ == "__main__":
    main(parse_args())
