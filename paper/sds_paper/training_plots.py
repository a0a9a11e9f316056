"""Plots of a training run on a maze CGO task: its evaluation episodes and success curve, and its value maps."""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.objectives import LossModule

from torchrl_sds.files import save_figure_atomically
from torchrl_sds.tasks.maze_tasks import MazeTask
from torchrl_sds.tasks.pictures import _pyplot, draw_maze, draw_value_maps

__all__ = ["plot_training_run", "plot_value_maps"]


def plot_training_run(
    path: str | Path,
    task: MazeTask,
    results: dict,
    history: list,
    blind: dict,
    *,
    task_name: str,
    method: str,
    setting: str,
) -> None:
    """Left: 40 evaluation episodes on the maze, coloured by context. Right: success over training.

    Args:
        path: the PNG file.
        task (MazeTask): the task the run was evaluated on.
        results (dict): ``{test set: result}`` of the last evaluation
            (:func:`~torchrl_sds.tasks.evaluation.evaluate`); the first set's episodes are drawn.
        history (list): ``[(step, {test set: success}), ...]``, the curve.
        blind (dict): ``{test set: result}`` of a context-blind policy, drawn as dashed lines.

    Keyword Args:
        task_name (str): the task's name, in the map's title.
        method (str): the curve's label, e.g. ``"sds + iql"``.
        setting (str): the curve's title, e.g. ``"PointMaze_Medium, diverse data"``.
    """
    plt = _pyplot()
    fig, (ax_map, ax_curve) = plt.subplots(1, 2, figsize=(12, 5))
    draw_maze(ax_map, task)
    first = next(iter(results.values()))
    contexts = first["episode_context"]
    keys = contexts.tolist() if not contexts.is_floating_point() else [0] * len(contexts)
    colors = {key: plt.cm.tab10(k) for k, key in enumerate(sorted(set(keys)))}
    for key, xy, success in list(zip(keys, first["episode_xy"], first["episode_success"]))[:40]:
        ax_map.plot(xy[:, 0], xy[:, 1], color=colors[key], lw=1, alpha=0.8, ls="-" if success else ":")
    ax_map.set_title(f"{task_name}: 40 evaluation episodes (colour: context, dotted: failed)", fontsize=9)
    steps = [s for s, _ in history]
    for k, name in enumerate(blind):
        color = plt.cm.tab10(k)
        ax_curve.plot(steps, [h[name] for _, h in history], marker="o", color=color, label=f"{method} ({name})")
        ax_curve.axhline(blind[name]["success"], color=color, ls="--", label=f"context-blind ({name})")
    ax_curve.set(xlabel="gradient steps", ylabel="success rate", ylim=(0, 1.02), title=setting)
    ax_curve.legend(fontsize=8)
    fig.tight_layout()
    save_figure_atomically(fig, path, dpi=120)
    plt.close(fig)


def plot_value_maps(
    path: str | Path,
    task: MazeTask,
    loss_module: LossModule,
    states: torch.Tensor,
    goal_module: TensorDictModuleBase | None = None,
) -> None:
    """``V(s, c)`` of a loss module's state-value network over the maze, for a few test contexts.

    Positions vary; the rest of the state is fixed: the point at rest, the ant in the mean
    posture of ``states`` (the play data's observations). With ``goal_module`` (goal
    prediction) each context is first turned into its goal: ``V(s, goal(c))``.

    Args:
        path: the PNG file.
        task (MazeTask): its first test set gives the contexts.
        loss_module (LossModule): a loss with a state-value network (``IQLLoss``), on the CPU.
        states (Tensor): the play data's observations ``[N, observation_dim]``.
        goal_module (TensorDictModuleBase, optional): writes the goal from the context.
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
