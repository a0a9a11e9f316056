"""SDS + IQL on a contextual goal-oriented maze task, from unlabeled play data and goal examples.

The play data carry no reward. ``SDSReplayBuffer`` labels each sample as a batch of SDS's
action-augmented MDP: the goal examples enter as fictitious transitions taking ``a+`` (reward
at the goal, end of the episode), the play transitions with a sampled context and no reward.
TorchRL's stock ``IQLLoss``, wrapped by ``SDSLoss``, learns a context-conditioned policy on
those batches, which is then evaluated in the task's mazes, the context in the observation.

    python examples/sds_iql/sds_iql.py                                  # four_rooms on PointMaze_Medium
    python examples/sds_iql/sds_iql.py env.task=random_cells optim.steps=30000
"""

from __future__ import annotations

import hydra
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.record.loggers import get_logger
from tqdm import tqdm
from utils import make_loss, make_model, make_replay_buffer, make_task


@hydra.main(version_base=None, config_path="", config_name="config")
def main(cfg) -> dict:
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.env.seed)
    logger = None
    if cfg.logger.backend:
        logger = get_logger(cfg.logger.backend, logger_name=cfg.logger.output_dir, experiment_name="sds_iql")

    # Data: the task, its play transitions and goal examples; the buffer labels them as SDS batches.
    task = make_task(cfg)
    replay_buffer, sds = make_replay_buffer(cfg, task)
    print(f"{task.play.numel()} play transitions, {len(task.goal_data)} goal examples; {sds}")

    # Model, loss and optimizer.
    actor, qvalue, value = make_model(cfg, task, sds.action_space)
    loss_module, target_updater = make_loss(cfg, actor, qvalue, value)
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=cfg.optim.lr)
    actor_parameters = list(actor.parameters())

    def evaluate() -> dict:
        """Success on each test set of the task, over the same episodes at every evaluation."""
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            return {
                name: task.evaluate(actor, test_set=name, num_episodes=cfg.eval.episodes, seed=cfg.env.seed + 1)
                for name in task.task.test_sets
            }

    # Training loop.
    for step in tqdm(range(1, cfg.optim.steps + 1), desc="SDS + IQL", mininterval=5):
        losses = loss_module(replay_buffer.sample())
        loss = losses["loss_actor"] + losses["loss_qvalue"] + losses["loss_value"]
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(actor_parameters, cfg.optim.actor_grad_clip)
        optimizer.step()
        target_updater.step()

        if logger is not None and step % cfg.logger.log_every == 0:
            for key in ("loss_actor", "loss_qvalue", "loss_value"):
                logger.log_scalar(key, losses[key].item(), step=step)
        if step % cfg.eval.every == 0 or step == cfg.optim.steps:
            results = evaluate()
            tqdm.write(f"step {step}: " + ", ".join(f"{name} {r['success']:.2f}" for name, r in results.items()))
            if logger is not None:
                for name, r in results.items():
                    logger.log_scalar(f"success/{name}", r["success"], step=step)

    for name, r in results.items():
        (low, high), episodes = r["ci95"], r["num_episodes"]
        print(f"{cfg.env.task}/{name}: success {r['success']:.2f} [{low:.2f}, {high:.2f}] over {episodes} episodes")
        for context, success in r["success_per_context"].items():
            print(f"    context {context}: {success:.2f}")
    return {name: r["success"] for name, r in results.items()}


if __name__ == "__main__":
    main()
