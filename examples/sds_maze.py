"""SDS + IQL (or CQL) on a PointMaze or AntMaze CGO task, from locally generated play data.

The learner sees unlabeled play transitions (recorded as a Minari dataset and loaded back)
and positive context-goal examples; no reward, no oracle. SDSTransform turns replay-buffer
samples into batches of the action-augmented MDP, TorchRL's stock IQLLoss or CQLLoss trains
on them, and the policy is evaluated in batched gymnasium-robotics mazes with the context in
the observation. Ends with success rates (with 95% intervals), a plot and a summary JSON;
losses and success go to a TorchRL logger (CSV files under the output dir by default).

The paper's baselines replace only the labelling (``labels=``), on the same networks and
loss: ``oracle`` (true goal-set reward), ``context_agnostic`` (SDS, networks blind to the
context), ``rp``, ``uds_rp`` and ``pds`` (learned reward models), and ``goal_prediction``
(a goal generator plus goal-conditioned IQL with hindsight relabelling); torchrl_sds.baselines.

    python examples/sds_maze.py                    # SDS + IQL, four_rooms on PointMaze_Medium
    python examples/sds_maze.py task=random_cells  # any task of torchrl_sds.tasks
    python examples/sds_maze.py loss=cql           # SDS + CQL
    python examples/sds_maze.py labels=pds         # a baseline on the same footing
    python examples/sds_maze.py robot=ant          # AntMaze (data recorded by the shipped controller)
    python examples/sds_maze.py preset=paper       # the paper's settings: a GPU machine's job
    python examples/sds_maze.py -m seed=0,1,2      # a multirun, one job per core (docs/sweeps.md)
    python examples/sds_maze.py -m sweep=quick     # a benchmark's grid, recorded under docs/records/
    python examples/sds_maze.py --help             # every setting
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import hydra
import matplotlib
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torchrl.data import HERReplayBuffer, LazyTensorStorage, TensorDictReplayBuffer, Unbounded
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import CQLLoss, IQLLoss, SoftUpdate
from torchrl.record.loggers import get_logger
from tqdm import tqdm

from torchrl_sds import ContextEncoder, SDSLoss, SDSTransform
from torchrl_sds.baselines import (
    GoalGenerator,
    GoalReachedReward,
    PredictedGoalSet,
    RewardLabelTransform,
    RewardModel,
    fit_goal_generator,
    fit_reward_model,
    hindsight_transitions,
)
from torchrl_sds.checkpoint import (
    cuda_rng_state,
    drop_logged_after,
    load_checkpoint,
    save_atomically,
    set_cuda_rng_state,
    write_text_atomically,
)
from torchrl_sds.cli import register, settings
from torchrl_sds.data.maze_data import SIZES, dataset_id
from torchrl_sds.data.play import KINDS
from torchrl_sds.records import code_version, find_record, write_record
from torchrl_sds.suite import load_task
from torchrl_sds.tasks.evaluation import WanderingPolicy, evaluate, on_cpu
from torchrl_sds.tasks.maze import MAZE_LAYOUTS
from torchrl_sds.tasks.maze_tasks import LANGUAGE_TASK_NAMES, TASKS
from torchrl_sds.tasks.pictures import draw_maze, draw_value_maps
from torchrl_sds.transform import REWARD_SCHEMES
from torchrl_sds.validation import check_settings

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


@dataclass
class Config:
    """The settings of one run; ``python examples/sds_maze.py --help`` lists them with these comments."""

    task: str = "four_rooms"  # the CGO task: its contexts, goal sets and test sets (torchrl_sds.tasks)
    # how the replay buffer is labelled: SDS, or one of the paper's baselines (docs/baselines.md)
    labels: str = "sds"
    loss: str = "iql"  # TorchRL's offline-RL loss the networks learn with
    maze: str = "Medium"  # the maze layout of gymnasium-robotics
    robot: str = "point"  # PointMaze's point mass, or AntMaze's ant (data recorded by the shipped controller)
    data_kind: str = "diverse"  # how the play data move: D4RL's diverse (random targets) or play (chosen cells)
    data_size: str = "quick"  # how many play transitions: quick (100k), full (1M, D4RL's), tiny (2k, for tests)
    # where goal examples come from: states of the play data (the paper) or the oracle (outside the data)
    goal_source: str = "dataset"
    data_root: str = "data/minari"  # where the local Minari datasets are kept (made there when missing)
    seed: int = 0  # seeds goal-example subsampling, initialisation, batches and evaluation
    fictitious_ratio: float = 0.5  # share of each batch that is goal examples with the fictitious action a+
    reward_scheme: str = "minus_one_zero"  # rewards of the relabelled rows: -1 per step and 0 at a goal, or 0/1
    # which rows the actor trains on: a separate batch of batch_size relabelled rows (the authors' code),
    # the relabelled rows of the critic's batch, or all rows, a+ included (a stock update: it collapses)
    actor_rows: str = "separate"
    steps: int = 5_000  # gradient steps; a resumed run goes on to them (the quick budget: docs/results.md)
    batch_size: int = 256  # rows per critic batch
    lr: float = 3e-4  # Adam's learning rate
    hidden: int = 256  # width of every network's hidden layers
    depth: int = 2  # hidden layers per network (the paper: 3)
    gamma: float = 0.99  # discount
    expectile: float = 0.9  # IQL's expectile of the value regression
    temperature: float = 10.0  # IQL's beta, the advantage weighting of the actor
    tau: float = 0.005  # target networks' exponential moving average
    compile: bool = False  # torch.compile the loss (the same maths, faster steps: docs/performance.md)
    device: str = "cpu"  # where the networks learn (cuda on a GPU); buffer and simulators stay on the CPU
    reward_model_steps: int = 2000  # steps fitting the model(s) of rp, uds_rp, pds and goal_prediction
    eval_every: int = 2500  # steps between evaluations (also at the last step)
    eval_episodes: int = 100  # evaluation episodes per test set
    checkpoint_every: int = 1000  # steps between checkpoints (also at the last step); a rerun resumes there
    log_every: int = 100  # steps between logged losses
    logger: str = "csv"  # TorchRL logger of losses and success, files under output_dir/logs ('' for none)
    # the run's folder: checkpoint, logs, plots and hydra's copy of the settings (.hydra/); in a multirun
    # (-m), the sweep's folder, in which each job has its own, named by its overrides
    output_dir: str = "outputs/maze"
    # the finished run's record (results, history, settings, code version), which a rerun of the same
    # settings and code returns at once; '' keeps it in output_dir (benchmark sweeps: docs/records/)
    record: str = ""

    def __post_init__(self):
        check_config(self)


# Settings that change how a run computes, not what it learns (compiled steps differ from eager
# ones by rounding, docs/performance.md), so one run may switch them.
HOW_IT_RUNS = {"device", "compile"}
# Settings that do not change what a finished run learned: how it computes, where it and its record
# are kept (a runs directory may move), which logger it writes to. A record is reused across them.
NOT_LEARNED = {"output_dir", "record", "logger", *HOW_IT_RUNS}
# Settings a resumed run may change besides: how long it goes on and how often it reports.
_FREE_ON_RESUME = {"steps", "eval_every", "eval_episodes", "checkpoint_every", "log_every", *NOT_LEARNED}
# The terms a step minimizes (CQLLoss also returns loss_actor_bc, for an optional BC warm-up).
LOSS_TERMS = {
    "iql": ("loss_actor", "loss_qvalue", "loss_value"),
    "cql": ("loss_actor", "loss_qvalue", "loss_cql", "loss_alpha"),
}
# Goal tests of the reward-model baselines: (ensemble size, pessimism k, percentile), as in arXiv 2408.07753
REWARD_MODELS = {"rp": (1, 0.0, 5.0), "uds_rp": (1, 0.0, 5.0), "pds": (10, 15.0, 15.0)}
# What each setting may be; a Config with anything else is refused as it is made, before any work.
CHOICES = {
    "task": (*TASKS, *LANGUAGE_TASK_NAMES),
    "labels": ("sds", "oracle", "context_agnostic", *REWARD_MODELS, "goal_prediction"),
    "loss": ("iql", "cql"),
    "maze": tuple(MAZE_LAYOUTS),
    "robot": ("point", "ant"),
    "data_kind": KINDS,
    "data_size": tuple(SIZES),
    "goal_source": ("dataset", "oracle"),
    "reward_scheme": tuple(REWARD_SCHEMES),
    "actor_rows": ("separate", "relabelled", "all"),
    "logger": ("csv", "tensorboard", "wandb", ""),
}
POSITIVE = (
    "steps",
    "batch_size",
    "lr",
    "hidden",
    "depth",
    "temperature",
    "reward_model_steps",
    "eval_every",
    "eval_episodes",
    "checkpoint_every",
    "log_every",
)
IN_UNIT_INTERVAL = ("fictitious_ratio", "gamma", "expectile", "tau")  # [0, 1]


def check_config(cfg: Config) -> None:
    """Raises ``ValueError`` naming the first setting of ``cfg`` that is out of its range or choices."""
    check_settings(
        cfg,
        choices=CHOICES,
        positive=POSITIVE,
        non_negative=["seed"],
        unit_interval=IN_UNIT_INTERVAL,
        flags=False,
    )


def make_buffer(cfg, task, play, goal_data, real_action_spec):
    """The replay buffer, labelled by SDS or by a baseline, and what the networks condition on.

    Returns the buffer; SDS's augmented action space (``None`` where actions stay real); a
    module writing the networks' ``"context_features"``; and, for goal prediction, the module
    that writes its predicted goal from the context (``None`` otherwise).
    """
    storage = LazyTensorStorage(play.numel())
    context = TensorDictModule(
        ContextEncoder(task.context_spec, blind=cfg.labels == "context_agnostic"),
        in_keys=["context"],
        out_keys=["context_features"],
    )
    if cfg.labels in ("sds", "context_agnostic"):
        separate = cfg.actor_rows == "separate"  # then each sample is the critic's batch and the actor's
        sds = SDSTransform(
            goal_data,
            action_spec=real_action_spec,
            fictitious_ratio=cfg.fictitious_ratio,
            reward_scheme=cfg.reward_scheme,
            separate_actor_batch=separate,
        )
        buffer = TensorDictReplayBuffer(storage=storage, transform=sds, batch_size=cfg.batch_size * (1 + separate))
        buffer.extend(play.exclude("episode", "step"))
        return buffer, sds.action_space, context, None
    if cfg.labels == "goal_prediction":  # goals are positions; "reached" is within half a cell
        position = lambda observation: observation[..., :2]  # noqa: E731
        generator = GoalGenerator(ContextEncoder(task.context_spec), goal_dim=2, hidden=cfg.hidden)
        fit_goal_generator(
            generator,
            goal_data.contexts,
            position(goal_data.goals["observation"]),
            steps=cfg.reward_model_steps,
            seed=cfg.seed,
        )
        reward = GoalReachedReward(0.5 * task.maze.scaling, reward_scheme=cfg.reward_scheme)
        buffer = HERReplayBuffer(reward, her_ratio=1.0, strategy="future", storage=storage, batch_size=cfg.batch_size)
        buffer.extend(hindsight_transitions(play, position).exclude("episode", "step"))
        goal = TensorDictModule(generator, in_keys=["context"], out_keys=["desired_goal"])
        goal_features = ContextEncoder(Unbounded(shape=(2,)))  # the goal as it is
        return (
            buffer,
            None,
            TensorDictModule(goal_features, in_keys=["desired_goal"], out_keys=["context_features"]),
            goal,
        )
    if cfg.labels == "oracle":

        def is_goal(observation, context):
            return task.success(observation[:, :2], context)
    elif cfg.labels in REWARD_MODELS:
        members, pessimism, percentile = REWARD_MODELS[cfg.labels]
        model = RewardModel(
            play["observation"].shape[-1], ContextEncoder(task.context_spec), ensemble_size=members, hidden=cfg.hidden
        )
        negatives = None if cfg.labels == "rp" else play["next", "observation"]
        fit_reward_model(model, goal_data, negatives=negatives, steps=cfg.reward_model_steps, seed=cfg.seed)
        is_goal = PredictedGoalSet(model, goal_data, percentile=percentile, pessimism=pessimism)
        share = is_goal(play["next", "observation"], goal_data.contexts[torch.randint(len(goal_data), (play.numel(),))])
        print(f"{is_goal}: labels {share.float().mean():.1%} of relabelled play transitions as goals")
    else:
        raise ValueError(f"unknown --labels {cfg.labels!r}")
    labels = RewardLabelTransform(goal_data, is_goal, reward_scheme=cfg.reward_scheme)
    buffer = TensorDictReplayBuffer(storage=storage, transform=labels, batch_size=cfg.batch_size)
    buffer.extend(play.exclude("episode", "step"))
    return buffer, None, context, None


def make_networks(conditioning, observation_dim, action_spec, hidden, depth):
    """Actor, Q and V, each reading the observation and ``conditioning``'s features."""
    state_keys = ["observation", "context_features"]
    state_dim = observation_dim + conditioning.module.out_features
    action_dim = action_spec.shape[-1]

    def mlp(in_features, out_features):
        return MLP(in_features=in_features, out_features=out_features, num_cells=[hidden] * depth)

    actor = ProbabilisticActor(
        TensorDictSequential(
            conditioning,
            TensorDictModule(mlp(state_dim, 2 * action_dim), in_keys=state_keys, out_keys=["params"]),
            TensorDictModule(NormalParamExtractor(), in_keys=["params"], out_keys=["loc", "scale"]),
        ),
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
    )
    qvalue = TensorDictSequential(
        conditioning, ValueOperator(mlp(state_dim + action_dim, 1), in_keys=[*state_keys, "action"])
    )
    value = TensorDictSequential(conditioning, ValueOperator(mlp(state_dim, 1), in_keys=state_keys))
    return actor, qvalue, value


def main(cfg: Config) -> dict:
    check_config(cfg)
    torch.manual_seed(cfg.seed)
    out = Path(cfg.output_dir)
    checkpoint = out / "checkpoint.pt"
    dataset = dataset_id(cfg.maze, cfg.robot, cfg.data_kind, cfg.data_size)  # the ant's carry the controller's hash
    # a checkpoint to resume from is read and checked before any work: a damaged or foreign one stops here
    state = resumable_state(checkpoint, cfg, dataset) if checkpoint.exists() else None
    out.mkdir(parents=True, exist_ok=True)

    # 1. Data: the task, its play transitions (a local Minari dataset) and its goal examples.
    loaded = load_task(
        cfg.task,
        cfg.maze,
        cfg.robot,
        data_kind=cfg.data_kind,
        data_size=cfg.data_size,
        goal_source=cfg.goal_source,
        data_root=cfg.data_root,
        seed=cfg.seed,
    )
    task, play, goal_data = loaded.task, loaded.play, loaded.goal_data
    print(f"play data: {play.numel()} transitions; goal examples: {len(goal_data)}")

    # 2. SDSTransform (or a baseline's labelling) labels every sample of the replay buffer.
    buffer, action_space, conditioning, goal_module = make_buffer(cfg, task, play, goal_data, loaded.action_spec)
    augmented = action_space is not None
    action_spec = action_space.spec if augmented else loaded.action_spec

    # 3. A stock TorchRL loss on the augmented action space; SDSLoss keeps its actor off a+.
    actor, qvalue, value = (
        net.to(cfg.device)
        for net in make_networks(conditioning, play["observation"].shape[-1], action_spec, cfg.hidden, cfg.depth)
    )
    policy = actor if goal_module is None else TensorDictSequential(goal_module, actor)
    if cfg.loss == "iql":
        loss_module = IQLLoss(actor, qvalue, value, expectile=cfg.expectile, temperature=cfg.temperature)
    elif cfg.loss == "cql":  # no state-value network; torchrl's defaults otherwise
        loss_module = CQLLoss(actor, qvalue)
    else:
        raise ValueError(f"unknown --loss {cfg.loss!r}")
    loss_module.make_value_estimator(gamma=cfg.gamma)
    target_updater = SoftUpdate(loss_module, tau=cfg.tau)
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=cfg.lr)
    losses_of = SDSLoss(loss_module) if augmented and cfg.actor_rows != "all" else loss_module
    if cfg.compile:  # a fresh cache: in a process training run after run (benchmarks/results.py),
        torch.compiler.reset()  # the old runs' graphs would reach the recompile limit and fall back to eager
    losses_of = torch.compile(losses_of) if cfg.compile else losses_of

    def evaluate_all(policy):
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return {
                name: evaluate(
                    task,
                    cfg.maze,
                    on_cpu(policy),
                    test_set=name,
                    num_episodes=cfg.eval_episodes,
                    num_envs=min(50, cfg.eval_episodes),
                    seed=cfg.seed + 1,
                    augmented_actions=augmented,
                )
                for name in task.test_sets
            }

    blind = evaluate_all(WanderingPolicy(task, action_space, seed=cfg.seed))
    logger = get_logger(cfg.logger, logger_name=str(out), experiment_name="logs")
    first_step, history, earlier_seconds = 1, [], 0.0
    if state is not None:  # resume exactly: weights, optimizer, RNG, curve so far
        loss_module.load_state_dict(state["loss_module"])
        optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["rng"].cpu())
        set_cuda_rng_state(state.get("cuda_rng"))
        first_step, history = state["step"] + 1, state["history"]
        drop_logged_after(out / "logs" / "scalars", state["step"])  # they are logged again from here
        earlier_seconds = state.get("train_seconds", 0.0)  # the loop's time before this resume
        print(f"resumed from {checkpoint} at step {state['step']}")
    start = time.perf_counter()
    for step in tqdm(range(first_step, cfg.steps + 1), desc=f"{cfg.labels} + {cfg.loss}", mininterval=5):
        batch = buffer.sample().to(cfg.device)
        losses = losses_of(batch).select(*LOSS_TERMS[cfg.loss]).to_dict()
        optimizer.zero_grad()
        sum(losses.values()).backward()
        optimizer.step()
        target_updater.step()
        if step % cfg.log_every == 0 or step == cfg.steps:  # one host sync per log_every steps
            values = {key: value.item() for key, value in losses.items()}
            if not all(math.isfinite(value) for value in values.values()):
                raise FloatingPointError(
                    f"non-finite losses at step {step}: {values}; the run stops, unfinished "
                    f"(its last checkpoint is kept in {out})."
                )
            for key, value in values.items():
                if logger is not None:
                    logger.log_scalar(key, value, step=step)
        if step % cfg.eval_every == 0 or step == cfg.steps:
            results = evaluate_all(policy)
            history.append((step, {name: r["success"] for name, r in results.items()}))
            tqdm.write(f"step {step}: " + ", ".join(f"{n} {r['success']:.2f}" for n, r in results.items()))
            for name, r in results.items():
                if logger is not None:
                    logger.log_scalar(f"success/{name}", r["success"], step=step)
        if step % cfg.checkpoint_every == 0 or step == cfg.steps:  # evaluation leaves the RNG alone
            save_atomically(
                checkpoint,
                {
                    "step": step,
                    "loss_module": loss_module.state_dict(),
                    "optimizer": optimizer.state_dict(),
                    "rng": torch.get_rng_state(),
                    "cuda_rng": cuda_rng_state(),
                    "history": history,
                    "config": dataclasses.asdict(cfg),
                    "dataset": dataset,
                    "train_seconds": earlier_seconds + time.perf_counter() - start,
                },
            )
    if first_step > cfg.steps:  # a finished run, resumed: evaluate its final weights again
        results = evaluate_all(policy)
    train_seconds = earlier_seconds + time.perf_counter() - start

    summary = {
        "success": {name: r["success"] for name, r in results.items()},
        "ci95": {name: r["ci95"] for name, r in results.items()},
        "success_per_context": {name: r.get("success_per_context") for name, r in results.items()},
        "context_blind_success": {name: r["success"] for name, r in blind.items()},
        "history": history,
        "train_seconds": round(train_seconds, 1),
        "dataset": dataset,
        "dataset_transitions": play.numel(),
        "goal_examples": len(goal_data),
        "config": dataclasses.asdict(cfg),
    }
    torch.save(loss_module.state_dict(), out / "loss_module.pt")  # actor, Q and V weights
    if cfg.loss == "iql":  # CQL has no state-value network
        plot_value_maps(out / "value_maps.png", task, on_cpu(loss_module), play["observation"], goal_module)
    plot_results(out / "sds_maze.png", task, results, history, blind, cfg)
    # last and whole (a rename): a summary is what marks a run finished for benchmarks/results.py
    write_text_atomically(out / "summary.json", json.dumps(summary, indent=2))
    for name, r in results.items():
        low, high = r["ci95"]
        print(
            f"{cfg.task}/{name}: success {r['success']:.2f} [{low:.2f}, {high:.2f}] over "
            f"{r['num_episodes']} episodes (context-blind {blind[name]['success']:.2f})"
        )
        for context, value in (r.get("success_per_context") or {}).items():
            print(f"    context {context}: {value:.2f}")
    print(f"plots: {out / 'sds_maze.png'}" + (f", {out / 'value_maps.png'}" if cfg.loss == "iql" else ""))
    return summary


def resumable_state(checkpoint: Path, cfg: Config, dataset: str) -> dict:
    """The checkpoint's state, if it is whole and was written by a run of this configuration and dataset."""
    state = load_checkpoint(
        checkpoint, map_location=cfg.device, required=("step", "loss_module", "optimizer", "rng", "history", "config")
    )
    # a setting added to Config after the checkpoint was written must be at its default
    recorded = {**dataclasses.asdict(Config()), **state["config"]}
    resumable = lambda c: {k: v for k, v in c.items() if k not in _FREE_ON_RESUME}  # noqa: E731
    start_over = f"pass another --output-dir or delete {checkpoint.parent} to start over."
    if resumable(recorded) != resumable(dataclasses.asdict(cfg)):
        raise RuntimeError(f"{checkpoint} comes from a run with another configuration; {start_over}")
    if state.get("dataset", dataset) != dataset:
        raise RuntimeError(f"{checkpoint} was trained on {state['dataset']}, not {dataset}; {start_over}")
    return state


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
        ax_curve.plot(
            steps, [h[name] for _, h in history], marker="o", color=color, label=f"{cfg.labels} + {cfg.loss} ({name})"
        )
        ax_curve.axhline(blind[name]["success"], color=color, ls="--", label=f"context-blind ({name})")
    ax_curve.set(
        xlabel="gradient steps",
        ylabel="success rate",
        ylim=(0, 1.02),
        title=f"{cfg.robot.capitalize()}Maze_{cfg.maze}, {cfg.data_kind} data",
    )
    ax_curve.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_value_maps(path, task, loss_module, states, goal_module=None):
    """V(s, c) over the maze, for a few test contexts (GP: V(s, its goal for c)).

    Positions vary; the rest of the state is fixed: the point at rest, the ant in the data's
    mean posture.
    """
    contexts = next(iter(task.test_sets.values()))(512, torch.Generator().manual_seed(0))
    contexts = contexts[:4] if contexts.is_floating_point() else contexts.unique()[:4]
    rest = states.new_zeros(states.shape[-1] - 2) if task.robot == "point" else states[:, 2:].mean(0)

    def value_fn(xy, context):
        observation = torch.cat([xy, rest.expand(len(xy), -1)], -1)
        td = TensorDict(observation=observation, context=context.expand(len(xy), *context.shape), batch_size=[len(xy)])
        if goal_module is not None:
            td = goal_module(td)
        with loss_module.value_network_params.to_module(loss_module.value_network):
            return loss_module.value_network(td)["state_value"].squeeze(-1)

    draw_value_maps(task, value_fn, contexts, path)


register(Config, "sds_maze", __doc__, choices=CHOICES)


@hydra.main(version_base=None, config_path="configs/sds_maze", config_name="config")
def run(config: DictConfig) -> dict:
    """The command line: the finished run's record at once if there is one, else ``main``'s summary, recorded."""
    cfg = settings(Config, config)
    if HydraConfig.get().mode == RunMode.MULTIRUN:
        torch.set_num_threads(1)  # one job per core (the joblib launcher's n_jobs)
    record = Path(cfg.record or Path(cfg.output_dir) / "record.json")
    code = code_version(__file__)
    dataset = dataset_id(cfg.maze, cfg.robot, cfg.data_kind, cfg.data_size)
    done = find_record(record, dataclasses.asdict(cfg), ignore=NOT_LEARNED, code=code, dataset=dataset)
    if done is not None:
        print(f"finished: {record} (success {done['success']}); delete it to train again")
        return done
    summary = main(cfg)
    # a one-job multirun repeats a sweep's job: its folder and record
    overrides = list(HydraConfig.get().overrides.task)
    multirun = ["-m"] if HydraConfig.get().mode == RunMode.MULTIRUN else []
    command = " ".join(["python examples/sds_maze.py", *multirun, *overrides])
    write_record(record, {**summary, "code": code, "command": command, "overrides": overrides})
    return summary


if __name__ == "__main__":
    run()
