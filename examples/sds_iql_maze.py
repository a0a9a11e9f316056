"""SDS + IQL on a PointMaze CGO task, from locally generated play data.

The learner sees unlabeled play transitions (recorded as a Minari dataset and loaded back)
and positive context-goal examples; no reward, no oracle. SDSTransform turns replay-buffer
samples into batches of the action-augmented MDP, TorchRL's stock IQLLoss trains on them,
and the policy is evaluated in batched gymnasium-robotics mazes with the context in the
observation. Ends with success rates (with 95% intervals), a plot and a summary JSON.

    python examples/sds_iql_maze.py                      # four_rooms on PointMaze_Medium
    python examples/sds_iql_maze.py --task random_cells  # any task of torchrl_sds.tasks
    python examples/sds_iql_maze.py --help               # every setting
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torchrl.data import Bounded, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import IQLLoss, SoftUpdate
from tqdm import tqdm

from torchrl_sds import SDSTransform
from torchrl_sds.data.maze_data import build_goal_examples, load_or_record
from torchrl_sds.tasks.evaluation import WanderingPolicy, evaluate
from torchrl_sds.tasks.maze_tasks import make_task
from torchrl_sds.tasks.pictures import draw_maze, draw_value_maps

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


@dataclass
class Config:
    task: str = "four_rooms"  # original | four_rooms | random_cells
    maze: str = "Medium"
    data_kind: str = "diverse"  # play data: diverse | play
    data_size: str = "quick"  # quick (100k transitions) | full (1M) | tiny (2k, for tests)
    goal_source: str = "dataset"  # dataset states (the paper) | oracle (outside the data)
    data_root: str = "data/minari"
    seed: int = 0
    fictitious_ratio: float = 0.5  # share of goal examples per batch (paper: 0.5)
    reward_scheme: str = "minus_one_zero"  # -1 per step: the paper's practice
    actor_on_relabelled_only: bool = True  # the paper never trains the actor on a+
    steps: int = 5_000  # quick: ~3 min here; success was the same at 5k, 10k, 15k, 20k (README)
    batch_size: int = 256
    lr: float = 3e-4
    hidden: int = 256  # 2 hidden layers for every network
    gamma: float = 0.99
    expectile: float = 0.9
    temperature: float = 10.0  # IQL's beta
    tau: float = 0.005  # target-network EMA
    eval_every: int = 2500
    eval_episodes: int = 100
    checkpoint_every: int = 1000  # also at the last step; a rerun resumes from the last one
    output_dir: str = "outputs/maze"


# Settings a resumed run may change: how long it goes on, how it reports.
_FREE_ON_RESUME = {"steps", "eval_every", "eval_episodes", "checkpoint_every"}


def context_features(task):
    """Room ids become one-hot vectors; 2D targets are used as they are."""
    spec = task.context_spec
    if spec.dtype.is_floating_point:
        return TensorDictModule(lambda c: c, in_keys=["context"], out_keys=["context_features"]), spec.shape[-1]
    n = spec.space.n
    encode = lambda c: torch.nn.functional.one_hot(c.long(), n).float()  # noqa: E731
    return TensorDictModule(encode, in_keys=["context"], out_keys=["context_features"]), n


def make_networks(task, observation_dim, action_spec, hidden):
    encoder, context_dim = context_features(task)
    state_keys = ["observation", "context_features"]
    state_dim = observation_dim + context_dim
    action_dim = action_spec.shape[-1]

    def mlp(in_features, out_features):
        return MLP(in_features=in_features, out_features=out_features, num_cells=[hidden, hidden])

    actor = ProbabilisticActor(
        TensorDictSequential(
            encoder,
            TensorDictModule(mlp(state_dim, 2 * action_dim), in_keys=state_keys, out_keys=["params"]),
            TensorDictModule(NormalParamExtractor(), in_keys=["params"], out_keys=["loc", "scale"]),
        ),
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
    )
    qvalue = TensorDictSequential(
        encoder, ValueOperator(mlp(state_dim + action_dim, 1), in_keys=[*state_keys, "action"])
    )
    value = TensorDictSequential(encoder, ValueOperator(mlp(state_dim, 1), in_keys=state_keys))
    return actor, qvalue, value


def main(cfg: Config) -> dict:
    torch.manual_seed(cfg.seed)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    task = make_task(cfg.task, cfg.maze)

    # 1. Data: play transitions from a local Minari dataset, goal examples of the task.
    play = load_or_record(cfg.maze, kind=cfg.data_kind, size=cfg.data_size, root=cfg.data_root, seed=cfg.seed)
    goal_data = build_goal_examples(task, play["observation"], source=cfg.goal_source, seed=cfg.seed)
    print(f"play data: {play.numel()} transitions; goal examples: {len(goal_data)}")

    # 2. SDSTransform labels every sample of the replay buffer.
    sds = SDSTransform(
        goal_data,
        action_spec=Bounded(-1.0, 1.0, shape=(2,)),  # the point mass's force
        fictitious_ratio=cfg.fictitious_ratio,
        reward_scheme=cfg.reward_scheme,
    )
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(play.numel()), transform=sds, batch_size=cfg.batch_size
    )
    buffer.extend(play.exclude("episode", "step"))

    # 3. Stock IQL on the augmented action space.
    actor, qvalue, value = make_networks(task, play["observation"].shape[-1], sds.augmented_action_spec, cfg.hidden)
    loss_module = IQLLoss(
        actor, qvalue, value, expectile=cfg.expectile, temperature=cfg.temperature,
        reduction="none",  # per-row losses, so the actor can skip the fictitious rows
        scalar_output_mode="exclude",
    )
    loss_module.make_value_estimator(gamma=cfg.gamma)
    target_updater = SoftUpdate(loss_module, tau=cfg.tau)
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=cfg.lr)

    def evaluate_all(policy):
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return {name: evaluate(task, cfg.maze, policy, test_set=name, num_episodes=cfg.eval_episodes,
                                   num_envs=min(50, cfg.eval_episodes), seed=cfg.seed + 1)
                    for name in task.test_sets}

    blind = evaluate_all(WanderingPolicy(task, sds.action_space, seed=cfg.seed))
    checkpoint = out / "checkpoint.pt"
    first_step, history = 1, []
    if checkpoint.exists():  # resume exactly: weights, optimizer, RNG, curve so far
        state = torch.load(checkpoint, weights_only=False)
        resumable = lambda c: {k: v for k, v in c.items() if k not in _FREE_ON_RESUME}  # noqa: E731
        if resumable(state["config"]) != resumable(dataclasses.asdict(cfg)):
            raise RuntimeError(
                f"{checkpoint} comes from a run with another configuration; pass another "
                f"--output-dir or delete {out} to start over."
            )
        loss_module.load_state_dict(state["loss_module"])
        optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["rng"])
        first_step, history = state["step"] + 1, state["history"]
        print(f"resumed from {checkpoint} at step {state['step']}")
    start = time.perf_counter()
    for step in tqdm(range(first_step, cfg.steps + 1), desc="SDS + IQL", mininterval=5):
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
            results = evaluate_all(actor)
            history.append((step, {name: r["success"] for name, r in results.items()}))
            tqdm.write(f"step {step}: " + ", ".join(f"{n} {r['success']:.2f}" for n, r in results.items()))
        if step % cfg.checkpoint_every == 0 or step == cfg.steps:  # evaluation leaves the RNG alone
            save_atomically(checkpoint, {
                "step": step, "loss_module": loss_module.state_dict(), "optimizer": optimizer.state_dict(),
                "rng": torch.get_rng_state(), "history": history, "config": dataclasses.asdict(cfg),
            })
    if first_step > cfg.steps:  # a finished run, resumed: evaluate its final weights again
        results = evaluate_all(actor)
    train_seconds = time.perf_counter() - start

    summary = {
        "success": {name: r["success"] for name, r in results.items()},
        "ci95": {name: r["ci95"] for name, r in results.items()},
        "success_per_context": {name: r.get("success_per_context") for name, r in results.items()},
        "context_blind_success": {name: r["success"] for name, r in blind.items()},
        "history": history,
        "train_seconds": round(train_seconds, 1),
        "dataset_transitions": play.numel(),
        "goal_examples": len(goal_data),
        "config": dataclasses.asdict(cfg),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    torch.save(loss_module.state_dict(), out / "loss_module.pt")  # actor, Q and V weights
    plot_value_maps(out / "value_maps.png", task, loss_module, play["observation"].shape[-1])
    plot_results(out / "sds_iql_maze.png", task, results, history, blind, cfg)
    for name, r in results.items():
        low, high = r["ci95"]
        print(f"{cfg.task}/{name}: success {r['success']:.2f} [{low:.2f}, {high:.2f}] over "
              f"{r['num_episodes']} episodes (context-blind {blind[name]['success']:.2f})")
        for context, value in (r.get("success_per_context") or {}).items():
            print(f"    context {context}: {value:.2f}")
    print(f"plots: {out / 'sds_iql_maze.png'}, {out / 'value_maps.png'}")
    return summary


def save_atomically(path: Path, state: dict) -> None:
    """A write killed half-way never replaces the last good checkpoint."""
    partial = path.with_name(path.name + ".partial")
    torch.save(state, partial)
    os.replace(partial, path)


def plot_results(path, task, results, history, blind, cfg):
    """Left: evaluation episodes on the maze, by context. Right: success over training."""
    fig, (ax_map, ax_curve) = plt.subplots(1, 2, figsize=(12, 5))
    draw_maze(ax_map, task)
    first = next(iter(results.values()))
    contexts = first["episode_context"]
    keys = contexts.tolist() if not contexts.is_floating_point() else [0] * len(contexts)
    colors = {key: plt.cm.tab10(k) for k, key in enumerate(sorted(set(keys)))}
    for key, xy, success in list(zip(keys, first["episode_xy"], first["episode_success"]))[:40]:
        ax_map.plot(xy[:, 0], xy[:, 1], color=colors[key], lw=1, alpha=0.8, ls="-" if success else ":")
    ax_map.set_title(f"{cfg.task}: 40 evaluation episodes (colour: context, dotted: failed)", fontsize=9)
    steps = [s for s, _ in history]
    for k, name in enumerate(blind):
        color = plt.cm.tab10(k)
        ax_curve.plot(steps, [h[name] for _, h in history], marker="o", color=color, label=f"SDS + IQL ({name})")
        ax_curve.axhline(blind[name]["success"], color=color, ls="--", label=f"context-blind ({name})")
    ax_curve.set(xlabel="gradient steps", ylabel="success rate", ylim=(0, 1.02),
                 title=f"PointMaze_{cfg.maze}, {cfg.data_kind} data")
    ax_curve.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_value_maps(path, task, loss_module, observation_dim):
    """V(s, c) over the maze at zero velocity, for a few test contexts."""
    contexts = next(iter(task.test_sets.values()))(512, torch.Generator().manual_seed(0))
    contexts = contexts[:4] if contexts.is_floating_point() else contexts.unique()[:4]

    def value_fn(xy, context):
        observation = torch.cat([xy, xy.new_zeros(len(xy), observation_dim - 2)], -1)
        td = TensorDict(observation=observation, context=context.expand(len(xy), *context.shape),
                        batch_size=[len(xy)])
        with loss_module.value_network_params.to_module(loss_module.value_network):
            return loss_module.value_network(td)["state_value"].squeeze(-1)

    draw_value_maps(task, value_fn, contexts, path)


def parse_args() -> Config:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in dataclasses.fields(Config):
        kind = (lambda s: s.lower() in ("1", "true", "yes")) if f.type in ("bool", bool) else type(f.default)
        parser.add_argument(f"--{f.name.replace('_', '-')}", type=kind, default=f.default)
    return Config(**vars(parser.parse_args()))


if __name__ == "__main__":
    main(parse_args())
