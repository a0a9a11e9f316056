"""A goal-reaching controller for the AntMaze ant, trained online with TorchRL's SAC.

D4RL made its antmaze data with a goal-reaching ant policy that followed a maze planner's
waypoints; this trains that low-level skill here. The robot is gymnasium-robotics' AntMaze
ant (its 27-dim observation, contact forces left out), in an open 7 x 7-cell arena (28 m
across). Each episode starts near the arena's centre with a goal drawn 2-4 m from the ant;
reaching it (within 0.5 m) draws the next one. The policy observes the ant's state and the
goal relative to the ant (world frame, clipped to 5 m so that far waypoints look like near
ones); the reward is the speed toward the goal (m/s, capped at 1 m/s, faster costs) plus an
alive bonus, minus a control cost; an episode ends when the ant falls over or tilts past 60
degrees, or after 500 steps (25 s). With ``training_maze=Large`` (or UMaze, Medium) the episodes run in that maze
instead, the goal leading along the planner's path to a target in another cell: the turns
and walls of waypoint following, which the open arena lacks. The task and the policy
network are in torchrl_sds.tasks.ant, whose AntWaypointController then follows the maze
planner's waypoints with the trained policy to record AntMaze play data.

Training checkpoints everything it needs to go on (networks, optimizers, the replay buffer on
disk, the frame count and RNG), so a rerun of the same command resumes; it can run in the
background for as long as it takes (docs/mazes.md has its pace and the shipped run's history). At the end it
measures the policy on 100 open-space goals and on 100 traversals of AntMaze_Medium through
the planner's waypoints (the ``original`` task's start to its target), and writes the weights with a record of
both (``ant_controller.pt``, ``ant_controller.json``); copied into ``torchrl_sds/tasks/``
they are the controller the package ships (``torchrl_sds.tasks.ant.load_ant_controller``).

    python paper/ant_controller.py                      # trains (resumes), then the evaluations
    python paper/ant_controller.py frames=0             # only the evaluations
    python paper/ant_controller.py training_maze=Large  # go on in AntMaze_Large
    python paper/ant_controller.py device=cuda          # the networks on a GPU
    python paper/ant_controller.py --help               # every setting
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shlex
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig
from torchrl.collectors import Collector
from torchrl.data import LazyMemmapStorage, ReplayBuffer, Unbounded
from torchrl.envs import Compose, DoubleToFloat, GymWrapper, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.libs.gym import default_info_dict_reader
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate
from torchrl.record.loggers import get_logger
from tqdm import tqdm

from sds_paper.cli import check_settings, register, settings
from sds_paper.resume import TrainingCheckpoint
from torchrl_sds.files import save_atomically, write_text_atomically
from torchrl_sds.tasks.ant import AntWaypointController, GoalReaching, make_ant_actor
from torchrl_sds.tasks.evaluation import OraclePolicy, evaluate, on_cpu
from torchrl_sds.tasks.maze import MAZE_LAYOUTS
from torchrl_sds.tasks.registry import make_task


@dataclass
class Config:
    """The settings of one run; ``python paper/ant_controller.py --help`` lists them with these comments."""

    # total environment steps of training; a resumed run goes on to them (0 on a checkpoint: only the evaluations)
    frames: int = 3_000_000
    init_random_frames: int = 10_000  # first environment steps, of uniformly random actions; updates start after them
    frames_per_batch: int = 1000  # environment steps collected between rounds of updates
    updates_per_frame: float = 1.0  # SAC updates per collected environment step
    batch_size: int = 256  # transitions per SAC update
    buffer_size: int = 1_000_000  # transitions the replay buffer keeps (memory-mapped; checkpoints copy it)
    lr: float = 3e-4  # Adam's learning rate (actor, Q-networks and SAC's entropy coefficient)
    hidden: int = 256  # width of the two hidden layers of every network; a resumed run keeps it
    gamma: float = 0.99  # discount
    tau: float = 0.005  # target Q-networks' exponential moving average
    episode_steps: int = 500  # a training episode's step limit (25 s)
    training_maze: str = "open"  # where training episodes run: the open arena, or UMaze/Medium/Large along waypoints
    alive_bonus: float = 0.5  # reward per step for staying up
    ctrl_cost: float = 0.05  # reward cost per step of the squared norm of the torques
    # m/s: the speed reward's cap (when the shipped run set this and the next two: docs/mazes.md)
    max_speed: float = 1.0
    overspeed_cost: float = 1.0  # reward cost per m/s above max_speed
    max_tilt: float = 60.0  # degrees from upright that end an episode
    eval_every: int = 50_000  # environment steps between evaluations of the policy on open-space goals
    eval_trials: int = 20  # open-space trials of each evaluation during training (the final one runs final_trials)
    final_trials: int = 100  # open-space trials, and maze traversals, of the final evaluation
    trial_steps: int = 400  # an open-space trial's step limit: 20 s to reach a goal 2-4 m away
    traversal_maze: str = "Medium"  # the maze the final evaluation traverses: the original task's start to target
    traversal_steps_per_cell: int = 200  # the traversals' time limit: 1.5 x this per cell of the path
    checkpoint_every: int = 20_000  # environment steps between checkpoints (also at the end); a rerun resumes there
    seed: int = 0  # seeds initialisation, the simulator, batches and evaluation
    compile: bool = True  # torch.compile the loss (the same maths, faster updates: docs/mazes.md)
    device: str = "cpu"  # where the networks learn ("cuda" on a GPU); the simulator always runs on the CPU
    logger: str = "csv"  # TorchRL logger of losses and success, files under output_dir/logs ('' for none)
    # the run's folder: checkpoint, replay buffer, logs, weights, summary and hydra's copy of the settings (.hydra/)
    output_dir: str = "outputs/ant_controller"

    def __post_init__(self):
        check_settings(
            self, choices=CHOICES, positive=POSITIVE, non_negative=NON_NEGATIVE, unit_interval=("gamma", "tau")
        )


def make_env(cfg: Config, *, training: bool = True, num_envs: int = 1) -> TransformedEnv:
    def one():
        maze = cfg.training_maze if training and cfg.training_maze != "open" else None  # trials: the open arena
        env = GymWrapper(
            GoalReaching(
                maze=maze,
                alive_bonus=cfg.alive_bonus,
                ctrl_cost=cfg.ctrl_cost,
                max_speed=cfg.max_speed,
                overspeed_cost=cfg.overspeed_cost,
                max_tilt=cfg.max_tilt,
                new_goal_on_success=training,
            )
        )
        return env.set_info_dict_reader(
            default_info_dict_reader(["success"], spec=[Unbounded(shape=(), dtype=torch.bool)])
        )

    base = one() if num_envs == 1 else SerialEnv(num_envs, one)
    steps = cfg.episode_steps if training else cfg.trial_steps
    return TransformedEnv(base, Compose(DoubleToFloat(), StepCounter(max_steps=steps)))


def make_networks(cfg: Config, env):
    action_spec = env.action_spec_unbatched
    observation_dim, action_dim = env.observation_spec["observation"].shape[-1], action_spec.shape[-1]
    qvalue = ValueOperator(
        MLP(in_features=observation_dim + action_dim, out_features=1, num_cells=[cfg.hidden] * 2),
        in_keys=["observation", "action"],
    )
    return make_ant_actor(action_spec, cfg.hidden), qvalue


@torch.no_grad()
def evaluate_open_space(cfg: Config, actor, trials: int, seed: int) -> dict:
    """Success rate over ``trials`` episodes, each one goal 2-4 m away and ``trial_steps`` steps."""
    num_envs = min(10, trials)
    env = make_env(cfg, training=False, num_envs=num_envs)
    env.set_seed(seed)
    successes, steps = [], []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(math.ceil(trials / num_envs)):
            rollout = env.rollout(cfg.trial_steps, actor, break_when_any_done=False)
            done = rollout["next", "done"].squeeze(-1)
            first = done.float().argmax(-1)  # the first episode of each env
            rows = torch.arange(num_envs)
            successes.append(rollout["next", "success"].squeeze(-1)[rows, first])
            steps.append(first + 1)
    env.close()
    success, steps = torch.cat(successes)[:trials], torch.cat(steps)[:trials]
    return {
        "success": success.float().mean().item(),
        "trials": len(success),
        "mean_steps_when_reached": steps[success].float().mean().item() if success.any() else None,
    }


@torch.no_grad()
def evaluate_traversal(cfg: Config, actor, trials: int, seed: int) -> dict:
    """Success of ``trials`` traversals of the maze from the ``original`` task's start to its target.

    The policy follows the planner's waypoints (:class:`AntWaypointController`, no noise); a
    traversal succeeds within the task's radius of the target, within the time limit of
    ``traversal_steps_per_cell``. Also returns the median steps per cell of the successes:
    the pace behind the ant's time limits in the CGO tasks.
    """
    # timed by the pace under test, not by the environment's default episode length
    task = dataclasses.replace(
        make_task("original", cfg.traversal_maze, robot="ant"),
        steps_per_cell=cfg.traversal_steps_per_cell,
        episode_length=None,
    )
    policy = OraclePolicy(task, controller=AntWaypointController(task.maze, actor))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        result = evaluate(
            task,
            cfg.traversal_maze,
            policy,
            num_episodes=trials,
            num_envs=min(25, trials),
            seed=seed,
            augmented_actions=False,
        )
    cells = int(task.maze.path_length(task.start_cell, task.maze.xy_to_cell(task.target)))
    steps = result["episode_length"][result["episode_success"]]
    return {
        "success": result["success"],
        "trials": result["num_episodes"],
        "maze": cfg.traversal_maze,
        "path_cells": cells,
        "time_limit": int(task.time_limit(task.target[None])[0]),
        "longest_episode": int(result["episode_length"].max()),
        "steps_per_cell": steps.float().median().item() / cells if len(steps) else None,
    }


# What each setting may be; a Config with anything else is refused as it is made, before any work.
CHOICES = {
    "training_maze": ("open", *MAZE_LAYOUTS),
    "traversal_maze": tuple(MAZE_LAYOUTS),
    "logger": ("csv", "tensorboard", "wandb", ""),
}
POSITIVE = (
    "frames_per_batch",
    "updates_per_frame",
    "batch_size",
    "buffer_size",
    "lr",
    "hidden",
    "episode_steps",
    "max_speed",
    "max_tilt",
    "eval_every",
    "eval_trials",
    "final_trials",
    "trial_steps",
    "traversal_steps_per_cell",
    "checkpoint_every",
)
NON_NEGATIVE = ("frames", "init_random_frames", "alive_bonus", "ctrl_cost", "overspeed_cost", "seed")


def main(cfg: Config) -> dict:
    out = Path(cfg.output_dir)
    # read and checked before any work; a resumed run may change any setting but the networks' width (the
    # shipped controller's reward was reshaped along the way: Config's comments say when)
    run = TrainingCheckpoint(
        out / "checkpoint.pt",
        dataclasses.asdict(cfg),
        may_change={f.name for f in dataclasses.fields(Config)} - {"hidden"},
        counter="frames",
        map_location=cfg.device,
    )
    state = run.load()
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    env = make_env(cfg)
    env.set_seed(cfg.seed)
    actor, qvalue = (net.to(cfg.device) for net in make_networks(cfg, env))
    loss_module = SACLoss(actor, qvalue, num_qvalue_nets=2, action_spec=env.action_spec_unbatched)
    loss_module.make_value_estimator(gamma=cfg.gamma)
    target_updater = SoftUpdate(loss_module, tau=cfg.tau)
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=cfg.lr)
    losses_of = torch.compile(loss_module) if cfg.compile else loss_module
    # the live buffer is memory-mapped in a temporary folder; checkpoints copy it to out/buffer
    buffer = ReplayBuffer(storage=LazyMemmapStorage(cfg.buffer_size), batch_size=cfg.batch_size)
    frames, history = 0, []
    logger = get_logger(cfg.logger, logger_name=str(out), experiment_name="logs") if cfg.logger else None

    if state is not None:  # weights, optimizer, RNG, curve and buffer as they were; logs after it are logged again
        frames = run.restore(state, loss_module, optimizer, scalars_dir=out / "logs" / "scalars")
        history = state["history"]
        buffer.loads(out / "buffer")
        print(f"resumed at {frames:,} frames, {len(buffer):,} transitions in the buffer")

    if frames < cfg.frames:
        collector = Collector(
            env,
            actor,
            frames_per_batch=cfg.frames_per_batch,
            total_frames=cfg.frames - frames,
            init_random_frames=max(0, cfg.init_random_frames - frames),
            env_device="cpu",
            policy_device=cfg.device,
            storing_device="cpu",
        )
        progress = tqdm(total=cfg.frames, initial=frames, desc="SAC ant", unit="frame", mininterval=10)
        start = time.perf_counter()
        for batch in collector:
            buffer.extend(batch.reshape(-1))
            frames += batch.numel()
            progress.update(batch.numel())
            goals_reached = int(batch["next", "success"].sum())
            if frames >= cfg.init_random_frames:
                for _ in range(int(cfg.updates_per_frame * batch.numel())):
                    losses = losses_of(buffer.sample().to(cfg.device))
                    loss = losses["loss_actor"] + losses["loss_qvalue"] + losses["loss_alpha"]
                    optimizer.zero_grad()
                    loss.backward()
                    optimizer.step()
                    target_updater.step()
                if logger is not None:
                    for key in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"):
                        logger.log_scalar(key, losses[key].item(), step=frames)
            if logger is not None:
                logger.log_scalar("goals_reached_per_1000_frames", 1000 * goals_reached / batch.numel(), step=frames)
            if frames % cfg.eval_every < cfg.frames_per_batch:
                result = evaluate_open_space(cfg, on_cpu(actor), cfg.eval_trials, seed=cfg.seed + frames)
                history.append((frames, result["success"]))
                tqdm.write(
                    f"{frames:,} frames: success {result['success']:.2f} over {result['trials']} trials "
                    f"({(time.perf_counter() - start) / 3600:.2f} h this run)"
                )
                if logger is not None:
                    logger.log_scalar("eval_success", result["success"], step=frames)
            if frames % cfg.checkpoint_every < cfg.frames_per_batch or frames >= cfg.frames:
                # the buffer first: a checkpoint never points at an older buffer than its own
                shutil.rmtree(out / "buffer.partial", ignore_errors=True)
                buffer.dumps(out / "buffer.partial")
                shutil.rmtree(out / "buffer", ignore_errors=True)
                os.replace(out / "buffer.partial", out / "buffer")
                run.save(frames, loss_module, optimizer, history)
        collector.shutdown()
        progress.close()

    actor = on_cpu(actor)
    save_atomically(out / "ant_controller.pt", actor.state_dict())
    final = evaluate_open_space(cfg, actor, cfg.final_trials, seed=10**6 + cfg.seed)
    traversal = evaluate_traversal(cfg, actor, cfg.final_trials, seed=10**6 + cfg.seed)
    summary = {
        "frames": frames,
        "final": final,
        "traversal": traversal,
        "history": history,
        "command": command_line(dataclasses.replace(cfg, frames=frames)),
        "config": dataclasses.asdict(cfg),
    }
    write_text_atomically(out / "summary.json", json.dumps(summary, indent=2))
    shipped = {k: v for k, v in summary.items() if k != "config"}
    write_text_atomically(out / "ant_controller.json", json.dumps(shipped, indent=2))
    print(
        f"goals 2-4 m away reached in {final['success']:.0%} of {final['trials']} trials; "
        f"AntMaze_{cfg.traversal_maze} traversed ({traversal['path_cells']} cells) in {traversal['success']:.0%} "
        f"of {traversal['trials']}; after {frames:,} frames. Weights: {out / 'ant_controller.pt'}"
    )
    return summary


def command_line(cfg: Config) -> str:
    """The command that runs ``cfg``: this script with the settings that differ from the defaults, as ``key=value``."""
    changed = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(Config) if getattr(cfg, f.name) != f.default}
    return " ".join(["python paper/ant_controller.py", *(shlex.quote(f"{k}={v}") for k, v in changed.items())])


register(Config, "ant_controller", __doc__, choices=CHOICES, config_groups=False)


@hydra.main(version_base=None, config_path="configs/ant_controller", config_name="config")
def run(config: DictConfig) -> dict:
    """The command line: ``main`` on the composed settings."""
    return main(settings(Config, config))


if __name__ == "__main__":
    run()
