"""SDS + IQL (or CQL) on a PointMaze or AntMaze CGO task, from locally generated play data.

The learner sees unlabeled play transitions (recorded as a Minari dataset and loaded back)
and positive context-goal examples; no reward, no oracle. SDSTransform turns replay-buffer
samples into batches of the action-augmented MDP, TorchRL's stock IQLLoss or CQLLoss trains
on them, and the policy is evaluated in batched gymnasium-robotics mazes with the context in
the observation. Ends with success rates (with 95% intervals), a plot and a summary JSON;
losses and success go to a TorchRL logger (CSV files under the output dir by default).

The paper's baselines replace only the labelling (``labels=``), on the same networks and
loss: ``oracle`` (true goal-set reward), ``context_agnostic`` (the original task's reward,
networks blind to the context), ``rp``, ``uds_rp`` and ``pds`` (learned reward models), and
``goal_prediction`` (a goal generator plus goal-conditioned IQL with hindsight relabelling);
``sds_blind`` is SDS with networks blind to the context. See sds_paper.baselines.

    python paper/sds_maze.py                    # SDS + IQL, four_rooms on PointMaze_Medium
    python paper/sds_maze.py task=random_cells  # any task of torchrl_sds.tasks
    python paper/sds_maze.py loss=cql           # SDS + CQL
    python paper/sds_maze.py labels=pds         # a baseline on the same footing
    python paper/sds_maze.py robot=ant          # AntMaze (data recorded by the shipped controller)
    python paper/sds_maze.py preset=paper       # the paper's settings: a GPU machine's job
    python paper/sds_maze.py -m seed=0,1,2      # a multirun, one job per core (docs/sweeps.md)
    python paper/sds_maze.py -m sweep=quick     # a benchmark's grid, recorded under paper/records/
    python paper/sds_maze.py --help             # every setting
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig
from tensordict.nn import TensorDictSequential
from torchrl.record.loggers import get_logger
from tqdm import tqdm

from sds_paper.backbones import LOSS_TERMS, make_loss
from sds_paper.baselines import LABELLINGS, make_labelling
from sds_paper.cli import check_settings, register, settings
from sds_paper.networks import ACTORS, make_networks
from sds_paper.records import code_version, find_record, library_versions, write_record
from sds_paper.resume import TrainingCheckpoint
from sds_paper.training_plots import plot_training_run, plot_value_maps
from torchrl_sds import SDSLoss
from torchrl_sds.data.maze_data import SIZES, dataset_id, load_or_record
from torchrl_sds.data.play import KINDS
from torchrl_sds.files import (
    MANIFEST,
    manifest_digest,
    save_atomically,
    sole_writer,
    write_text_atomically,
)
from torchrl_sds.suite import load_task
from torchrl_sds.tasks.evaluation import Evaluator, WanderingPolicy, on_cpu
from torchrl_sds.tasks.maze import MAZE_LAYOUTS
from torchrl_sds.tasks.registry import TASK_NAMES
from torchrl_sds.transform import REWARD_SCHEMES


@dataclass
class Config:
    """The settings of one run; ``python paper/sds_maze.py --help`` lists them with these comments."""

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
    steps: int = 5_000  # gradient steps; a resumed run goes on to them (preset=quick and the sweeps set their own)
    batch_size: int = 256  # rows per critic batch
    lr: float = 3e-4  # Adam's learning rate
    hidden: int = 256  # width of every network's hidden layers
    depth: int = 2  # hidden layers per network (the paper: 3)
    # the actor's distribution: the IQL authors' Gaussian (a learned state-independent scale) or a TanhNormal
    actor: str = "gaussian"
    gamma: float = 0.99  # discount
    expectile: float = 0.9  # IQL's expectile of the value regression
    temperature: float = 10.0  # IQL's beta, the advantage weighting of the actor
    actor_grad_clip: float = 0.1  # the authors' bound on the norm of the actor's gradient (0: none)
    # the actor's learning rate: IQL's authors' cosine decay from lr to 0 over the steps, or lr throughout
    actor_lr_schedule: str = "cosine"
    tau: float = 0.005  # target networks' exponential moving average
    compile: bool = False  # torch.compile the loss (the same maths, faster steps: docs/performance.md)
    # torch's intra-op threads: 1 keeps a step's speed when other processes share the cores, where two
    # threads spin against each other (docs/performance.md); 0 leaves torch's own default
    threads: int = 1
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
    # settings and code returns at once; '' keeps it in output_dir (benchmark sweeps: paper/records/)
    record: str = ""

    def __post_init__(self):
        check_config(self)


# Settings that change how a run computes, not what it learns (compiled steps differ from eager
# ones by rounding, docs/performance.md), so one run may switch them.
HOW_IT_RUNS = {"device", "compile", "threads"}
# Settings that do not change what a finished run learned: how it computes, where it and its record
# are kept (a runs directory may move), which logger it writes to. A record is reused across them.
NOT_LEARNED = {"output_dir", "record", "logger", *HOW_IT_RUNS}
# Settings a resumed run may change besides: how long it goes on and how often it reports.
_FREE_ON_RESUME = {"steps", "eval_every", "eval_episodes", "checkpoint_every", "log_every", *NOT_LEARNED}
# What each setting may be; a Config with anything else is refused as it is made, before any work.
CHOICES = {
    "task": TASK_NAMES,
    "labels": tuple(LABELLINGS),
    "loss": tuple(LOSS_TERMS),
    "maze": tuple(MAZE_LAYOUTS),
    "robot": ("point", "ant"),
    "data_kind": KINDS,
    "data_size": tuple(SIZES),
    "goal_source": ("dataset", "oracle"),
    "reward_scheme": tuple(REWARD_SCHEMES),
    "actor_rows": ("separate", "relabelled", "all"),
    "actor": ACTORS,
    "actor_lr_schedule": ("cosine", "constant"),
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
        non_negative=["seed", "actor_grad_clip", "threads"],
        unit_interval=IN_UNIT_INTERVAL,
    )


def play_data_sha256(cfg: Config) -> str:
    """The digest of the run's play data (their manifest's), recording them first if they are not on disk:
    a dataset id names how data were made, the digest what they hold."""
    folder = Path(cfg.data_root) / dataset_id(cfg.maze, cfg.robot, cfg.data_kind, cfg.data_size)
    if not (folder / MANIFEST).exists():  # not recorded yet, or being recorded: load_or_record waits its turn
        load_or_record(
            cfg.maze, robot=cfg.robot, kind=cfg.data_kind, size=cfg.data_size, root=cfg.data_root, seed=cfg.seed
        )
    return manifest_digest(folder)


def make_learner(cfg: Config, conditioning, observation_dim: int, action_spec, action_space):
    """The networks of ``cfg`` on ``cfg.device`` (the Q network reading actions as the env does, through
    ``action_space``), its stock loss with the target updater, and Adam with the actor's parameters in
    the first group (whose learning rate the schedule sets): ``(actor, loss_module, target_updater,
    optimizer, actor_parameters)``."""
    actor, qvalue, value = (
        net.to(cfg.device)
        for net in make_networks(
            conditioning,
            observation_dim,
            action_spec,
            hidden=cfg.hidden,
            depth=cfg.depth,
            actor=cfg.actor,
            action_space=action_space,
        )
    )
    loss_module, target_updater = make_loss(
        cfg.loss,
        actor,
        qvalue,
        value,
        gamma=cfg.gamma,
        tau=cfg.tau,
        expectile=cfg.expectile,
        temperature=cfg.temperature,
    )
    actor_parameters = list(loss_module.actor_network_params.values(include_nested=True, leaves_only=True))
    in_actor = {id(p) for p in actor_parameters}
    critic_parameters = [p for p in loss_module.parameters() if id(p) not in in_actor]
    # fused: one kernel for all parameters (0.38 ms a step against 1.36 ms on one CPU thread, docs/performance.md)
    optimizer = torch.optim.Adam([{"params": actor_parameters}, {"params": critic_parameters}], lr=cfg.lr, fused=True)
    return actor, loss_module, target_updater, optimizer, actor_parameters


def make_update(losses_of, terms, optimizer, target_updater, actor_parameters, actor_grad_clip: float):
    """The gradient step of a batch, as a function of it: the sum of the loss's ``terms``, the actor's
    gradient norm clipped at ``actor_grad_clip`` (0: not clipped), Adam, the target networks' update.
    It returns the terms, for logging; ``benchmarks/training_step.py`` times it."""

    def update(batch):
        losses = losses_of(batch)
        losses = {key: losses[key] for key in terms}
        optimizer.zero_grad(set_to_none=True)
        sum(losses.values()).backward()
        if actor_grad_clip:  # advantage weights reach 100: the authors clip the actor's steps
            torch.nn.utils.clip_grad_norm_(actor_parameters, actor_grad_clip)
        optimizer.step()
        target_updater.step()
        return losses

    return update


def main(cfg: Config, dataset_sha256: str | None = None) -> dict:
    """Trains and evaluates the run of ``cfg``, resuming its checkpoint, the only process writing into its folder."""
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    dataset_sha256 = dataset_sha256 or play_data_sha256(cfg)
    with sole_writer(cfg.output_dir):  # a worker a killed multirun left running cannot write beside it
        return train(cfg, dataset_sha256)


def train(cfg: Config, dataset_sha256: str) -> dict:
    torch.manual_seed(cfg.seed)
    out = Path(cfg.output_dir)
    dataset = dataset_id(
        cfg.maze, cfg.robot, cfg.data_kind, cfg.data_size
    )  # AntMaze dataset ids carry the controller's hash
    # a checkpoint to resume from is read and checked before any work: a damaged or foreign one stops
    # here, one of older code or libraries is stale and the run starts over (as a rerun of a sweep
    # retrains its records), one past this run's steps is refused
    run = TrainingCheckpoint(
        out / "checkpoint.pt",
        dataclasses.asdict(cfg),
        may_change=_FREE_ON_RESUME,
        defaults=dataclasses.asdict(Config()),
        identity={"dataset": dataset, "dataset_sha256": dataset_sha256},
        version={"code": code_version(__file__, labelling=cfg.labels), "libraries": library_versions()},
        limit="steps",
        map_location=cfg.device,
    )
    state = run.load()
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
    task, play = loaded.task, loaded.play
    print(f"play data: {play.numel()} transitions; goal examples: {len(loaded.goal_data)}")

    # 2. The replay buffer, labelled by SDSTransform (or by a baseline's labelling).
    labelling = make_labelling(
        cfg.labels,
        loaded,
        batch_size=cfg.batch_size,
        reward_scheme=cfg.reward_scheme,
        fictitious_ratio=cfg.fictitious_ratio,
        separate_actor_batch=cfg.actor_rows == "separate",  # then each sample is the critic's batch and the actor's
        hidden=cfg.hidden,
        fit_steps=cfg.reward_model_steps,
        seed=cfg.seed,
    )
    print(f"labels: {labelling.description}")
    augmented = labelling.action_space is not None

    # 3. Networks on the observation and the context features, acting in the augmented action space,
    # and a stock TorchRL loss on them; SDSLoss keeps its actor off a+.
    actor, loss_module, target_updater, optimizer, actor_parameters = make_learner(
        cfg,
        labelling.conditioning,
        play["observation"].shape[-1],
        labelling.action_spec(loaded.action_spec),
        labelling.action_space,
    )
    policy = actor if labelling.goal_module is None else TensorDictSequential(labelling.goal_module, actor)
    losses_of = SDSLoss(loss_module) if augmented and cfg.actor_rows != "all" else loss_module
    # a fresh compile cache: in a process training run after run (a multirun's joblib worker) the old
    # runs' graphs would reach the recompile limit and fall back to eager
    if cfg.compile:
        torch.compiler.reset()
    losses_of = torch.compile(losses_of) if cfg.compile else losses_of
    update = make_update(
        losses_of, LOSS_TERMS[cfg.loss], optimizer, target_updater, actor_parameters, cfg.actor_grad_clip
    )

    # the mazes are built once: every evaluation meets the same episodes in them
    evaluator = Evaluator(
        task, cfg.maze, num_episodes=cfg.eval_episodes, seed=cfg.seed + 1, augmented_actions=augmented
    )

    def evaluate_policy(policy):
        return evaluator(on_cpu(policy))

    blind = evaluate_policy(WanderingPolicy(task, labelling.action_space, seed=cfg.seed))  # the context-blind reference
    logger = get_logger(cfg.logger, logger_name=str(out), experiment_name="logs")
    first_step, history, earlier_seconds = 1, [], 0.0
    if state is not None:  # resume exactly: weights, optimizer, RNG, curve so far; logs after it are logged again
        first_step = run.restore(state, loss_module, optimizer, scalars_dir=out / "logs" / "scalars") + 1
        history, earlier_seconds = state["history"], state.get("train_seconds", 0.0)
        print(f"resumed from {run.path} at step {first_step - 1}")

    # 5. The training loop: sample, minimize the backbone's terms, update the targets; log, evaluate, checkpoint.
    start = time.perf_counter()
    for step in tqdm(range(first_step, cfg.steps + 1), desc=f"{cfg.labels} + {cfg.loss}", mininterval=5):
        if cfg.actor_lr_schedule == "cosine":  # a function of the step alone, so a resumed run goes on with it
            optimizer.param_groups[0]["lr"] = cfg.lr * 0.5 * (1 + math.cos(math.pi * (step - 1) / cfg.steps))
        losses = update(labelling.buffer.sample().to(cfg.device))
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
            results = evaluate_policy(policy)
            history.append((step, {name: r["success"] for name, r in results.items()}))
            tqdm.write(f"step {step}: " + ", ".join(f"{n} {r['success']:.2f}" for n, r in results.items()))
            for name, r in results.items():
                if logger is not None:
                    logger.log_scalar(f"success/{name}", r["success"], step=step)
        if step % cfg.checkpoint_every == 0 or step == cfg.steps:  # evaluation leaves the RNG alone
            run.save(step, loss_module, optimizer, history, train_seconds=earlier_seconds + time.perf_counter() - start)
    if first_step > cfg.steps:  # a finished run, resumed: evaluate its final weights again
        results = evaluate_policy(policy)
    evaluator.close()
    train_seconds = earlier_seconds + time.perf_counter() - start

    # 6. The evaluation's summary, the weights and the plots (run() records the summary: that marks the run finished).
    summary = {
        "success": {name: r["success"] for name, r in results.items()},
        "ci95": {name: r["ci95"] for name, r in results.items()},
        "success_per_context": {name: r.get("success_per_context") for name, r in results.items()},
        "context_blind_success": {name: r["success"] for name, r in blind.items()},
        "history": history,
        "train_seconds": round(train_seconds, 1),
        # gradient steps a second of the training loop, its evaluations included: what a run costs
        "steps_per_second": round(cfg.steps / train_seconds, 2) if train_seconds > 0 else None,
        "dataset": dataset,
        "dataset_sha256": dataset_sha256,
        "libraries": library_versions(),
        "dataset_transitions": play.numel(),
        "goal_examples": len(loaded.goal_data),
        "config": dataclasses.asdict(cfg),
    }
    save_atomically(out / "loss_module.pt", loss_module.state_dict())  # actor, Q and V weights
    plots = [out / "sds_maze.png"]
    if hasattr(loss_module, "value_network"):  # CQL has no state-value network
        plots.append(out / "value_maps.png")
        plot_value_maps(plots[-1], task, on_cpu(loss_module), play["observation"], labelling.goal_module)
    plot_training_run(
        plots[0],
        task,
        results,
        history,
        blind,
        task_name=cfg.task,
        method=f"{cfg.labels} + {cfg.loss}",
        setting=f"{cfg.robot.capitalize()}Maze_{cfg.maze}, {cfg.data_kind} data",
    )
    # whole or not at all (a rename); the run's record, written from it by run(), marks the run finished
    write_text_atomically(out / "summary.json", json.dumps(summary, indent=2))
    for name, r in results.items():
        low, high = r["ci95"]
        print(
            f"{cfg.task}/{name}: success {r['success']:.2f} [{low:.2f}, {high:.2f}] over "
            f"{r['num_episodes']} episodes (context-blind {blind[name]['success']:.2f})"
        )
        for context, value in (r.get("success_per_context") or {}).items():
            print(f"    context {context}: {value:.2f}")
    print("plots: " + ", ".join(map(str, plots)))
    return summary


register(Config, "sds_maze", __doc__, choices=CHOICES)


@hydra.main(version_base=None, config_path="configs/sds_maze", config_name="config")
def run(config: DictConfig) -> dict:
    """The command line: the finished run's record at once if there is one, else ``main``'s summary, recorded."""
    cfg = settings(Config, config)
    record = Path(cfg.record or Path(cfg.output_dir) / "record.json")
    code = code_version(__file__, labelling=cfg.labels)
    dataset = dataset_id(cfg.maze, cfg.robot, cfg.data_kind, cfg.data_size)
    dataset_sha256 = play_data_sha256(cfg)
    done = find_record(
        record,
        dataclasses.asdict(cfg),
        ignore=NOT_LEARNED,
        code=code,
        dataset=dataset,
        dataset_sha256=dataset_sha256,
        libraries=library_versions(),
    )
    if done is not None:
        print(f"finished: {record} (success {done['success']}); delete it to train again")
        return done
    summary = main(cfg, dataset_sha256)
    # a one-job multirun repeats a sweep's job: its folder and record
    overrides = list(HydraConfig.get().overrides.task)
    multirun = ["-m"] if HydraConfig.get().mode == RunMode.MULTIRUN else []
    command = " ".join(["python paper/sds_maze.py", *multirun, *overrides])
    write_record(record, {**summary, "code": code, "command": command, "overrides": overrides})
    return summary


if __name__ == "__main__":
    run()
