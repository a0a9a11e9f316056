"""Pictures of maze CGO tasks: walls, dataset coverage, goal examples per context, test contexts."""

from __future__ import annotations

from pathlib import Path

import torch

from torchrl_sds._extras import missing_extra
from torchrl_sds.files import save_figure_atomically
from torchrl_sds.goals import ContextGoalDataset
from torchrl_sds.tasks.maze_tasks import MazeTask

__all__ = ["draw_maze", "draw_task", "draw_value_maps"]


def draw_maze(ax, task: MazeTask) -> None:
    """Walls in grey, a rooms task's rooms outlined and numbered by their context, the start cell
    marked, axes in simulator units.

    Examples:
        >>> import matplotlib
        >>> matplotlib.use("Agg")
        >>> import matplotlib.pyplot as plt
        >>> from torchrl_sds.tasks.registry import make_task
        >>> fig, ax = plt.subplots()
        >>> draw_maze(ax, make_task("four_rooms", "Medium"))
        >>> [text.get_text() for text in ax.texts]
        ['room 0', 'room 1', 'room 2', 'room 3']
    """
    patches = _matplotlib().patches
    maze = task.maze
    for r in range(maze.rows):
        for c in range(maze.cols):
            if maze.layout[r][c] == 1:
                x, y = maze.cell_to_xy(torch.tensor([r, c])).tolist()
                half = maze.scaling / 2
                ax.add_patch(patches.Rectangle((x - half, y - half), maze.scaling, maze.scaling, color="0.35"))
    for room, (low, high) in enumerate(getattr(task, "rooms", torch.empty(0, 2, 2)).tolist()):
        width, height = high[0] - low[0], high[1] - low[1]
        ax.add_patch(patches.Rectangle(low, width, height, fill=False, ls="--", lw=1, ec="black"))
        ax.text(low[0] + width / 2, low[1] + height / 2, f"room {room}", ha="center", va="center", fontsize=8)
    start = task.start_xy().tolist()
    ax.plot(*start, marker="*", color="black", markersize=14, label="start")
    extent = maze.half_extent.tolist()
    ax.set(xlim=(-extent[0], extent[0]), ylim=(-extent[1], extent[1]), aspect="equal")


def draw_task(
    task: MazeTask,
    states: torch.Tensor,
    goal_data: ContextGoalDataset,
    path: str | Path,
    num_test_contexts: int = 200,
    seed: int = 0,
) -> Path:
    """Draws ``task`` as a PNG at ``path``: coverage of ``states``, goals, test contexts."""
    plt = _pyplot()
    fig, (ax_data, ax_goals) = plt.subplots(1, 2, figsize=(12, 6))
    extent = task.maze.half_extent.tolist()
    xy = states[:, :2]
    ax_data.hist2d(
        xy[:, 0].numpy(),
        xy[:, 1].numpy(),
        bins=80,
        cmap="Blues",
        range=[[-extent[0], extent[0]], [-extent[1], extent[1]]],
    )
    draw_maze(ax_data, task)
    ax_data.set_title(f"dataset coverage ({len(states)} states)")

    draw_maze(ax_goals, task)
    goals_xy = goal_data.goals["observation"][:, :2]
    contexts = goal_data.contexts
    if contexts.is_floating_point():
        subset = torch.randperm(len(contexts), generator=torch.Generator().manual_seed(seed))[:3000]
        ax_goals.scatter(*goals_xy[subset].T.numpy(), s=2, c="tab:blue", alpha=0.4, label="goal examples")
        ax_goals.scatter(*contexts[subset].T.numpy(), s=2, c="tab:cyan", alpha=0.2, label="their contexts")
    else:
        for c in contexts.unique().tolist():
            mine = goals_xy[contexts == c]
            ax_goals.scatter(*mine[:3000].T.numpy(), s=2, alpha=0.4, label=f"goal examples, context {c}")
    generator = torch.Generator().manual_seed(seed)
    markers = iter(["x", "+", "1", "2"])
    for name, sampler in task.test_sets.items():
        test = sampler(num_test_contexts, generator)
        if test.is_floating_point():
            ax_goals.scatter(
                *task.oracle_target(test).T.numpy(),
                marker=next(markers),
                s=25,
                color="tab:red" if name == "shifted" else "tab:orange",
                label=f"test contexts: {name}",
            )
        else:
            targets = task.oracle_target(test.unique())
            ax_goals.scatter(
                *targets.T.numpy(),
                marker=next(markers),
                s=80,
                color="tab:red",
                label=f"test rooms ({name}): oracle targets",
            )
    ax_goals.legend(loc="upper right", fontsize=7, markerscale=2)
    ax_goals.set_title(f"{task.name}: {len(goal_data)} goal examples")
    return _save(fig, path)


def draw_value_maps(
    task: MazeTask, value_fn, contexts: torch.Tensor, path: str | Path, resolution: int = 60, titles=None
) -> Path:
    """Heat maps of a learned state value over the maze, one panel per context.

    ``value_fn(xy, context) -> Tensor[n]`` evaluates the value at positions ``xy`` ``[n, 2]``
    (the caller fills in the other state dimensions, e.g. zero velocity) for one context.
    Walls are masked, so the picture shows how value spreads out from the goal examples.
    """
    plt = _pyplot()
    half = task.maze.half_extent
    xs = torch.linspace(-half[0], half[0], resolution)
    ys = torch.linspace(-half[1], half[1], resolution)
    grid = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), -1).reshape(-1, 2)
    free = task.maze.is_free(grid)
    fig, axes = plt.subplots(1, len(contexts), figsize=(4 * len(contexts), 4), squeeze=False)
    for k, (ax, context) in enumerate(zip(axes[0], contexts)):
        with torch.no_grad():
            value = value_fn(grid, context).float()
        value[~free] = float("nan")
        image = ax.imshow(
            value.reshape(resolution, resolution).numpy(),
            origin="lower",
            cmap="viridis",
            extent=(-half[0], half[0], -half[1], half[1]),
        )
        draw_maze(ax, task)
        # continuous contexts (goal coordinates) to two decimals, discrete ones as they are
        values = ", ".join(f"{v:.2f}" if isinstance(v, float) else str(v) for v in context.reshape(-1).tolist())
        ax.set_title(titles[k] if titles else f"context ({values})", fontsize=9)
        fig.colorbar(image, ax=ax, fraction=0.046)
    return _save(fig, path)


def _matplotlib():
    try:
        import matplotlib
        import matplotlib.patches
    except ImportError as error:
        raise missing_extra(__name__, "examples", error) from error
    return matplotlib


def _pyplot():
    _matplotlib().use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | Path) -> Path:
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure_atomically(fig, path, dpi=110)
    _pyplot().close(fig)
    return path
