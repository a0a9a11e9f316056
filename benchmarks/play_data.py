"""What the recorded play data hold: coverage of the routes to the rooms, how bang-bang the actions
are, and how often the oracle labels reward a sampled row.

Prints, for the ``four_rooms`` task's maze, the dataset's transitions, the share of action
components at the box's bounds (the waypoint controller saturates), and per test room the
transitions whose state lies in each cell of the shortest route from the start cell to the
room's nearest cell. Then, per task, the share of sampled rows that the oracle labels reward:
a play transition paired with a training context drawn as the labellings draw it (uniform over
the goal examples' contexts), rewarded where its next position lies in that context's goal set.
SDS's batches instead hold ``fictitious_ratio`` (0.5) of rewarded goal examples, whatever the
task. It reads the dataset the example trains on (recorded first if missing).

    python benchmarks/play_data.py [--maze Medium] [--size quick]
"""

from __future__ import annotations

import argparse

import torch

from torchrl_sds.data.maze_data import SIZES, load_or_record
from torchrl_sds.suite import load_task
from torchrl_sds.tasks.registry import make_task
from torchrl_sds.validation import positive_int

#: The tasks of the quick sweep, whose oracle labels' reward share is printed.
TASKS = ("original", "four_rooms", "random_cells")


def route_to_room(task, room: int) -> list[tuple[int, int]]:
    """The cells of the shortest path from the start cell to the room's nearest free cell, both included."""
    maze = task.maze
    low, high = task.rooms[room]
    centres = maze.cell_to_xy(maze.free_cells)
    inside = ((centres >= low) & (centres <= high)).all(-1).nonzero().squeeze(-1)
    here = int(maze.cell_index(task.start_cell))
    target = int(inside[maze.distance[here, inside].argmin()])
    cells = [here]
    while here != target:
        here = int(maze.next_hop[here, target])
        cells.append(here)
    return [tuple(maze.free_cells[i].tolist()) for i in cells]


def oracle_reward_share(task, next_xy: torch.Tensor, contexts: torch.Tensor, pairs: int, generator) -> float:
    """The share of ``pairs`` random (transition, training context) pairs whose next position the oracle
    puts in the context's goal set: the expected share of rewarded rows in an oracle-labelled batch."""
    rows = torch.randint(len(next_xy), (pairs,), generator=generator)
    drawn = torch.randint(len(contexts), (pairs,), generator=generator)
    return task.success(next_xy[rows], contexts[drawn]).float().mean().item()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--maze", default="Medium")
    parser.add_argument("--size", default="quick", choices=list(SIZES))
    parser.add_argument("--root", default="data/minari")
    parser.add_argument(
        "--pairs", type=positive_int, default=1_000_000, help="pairs drawn per task for the oracle's share"
    )
    args = parser.parse_args(argv)

    data = load_or_record(args.maze, size=args.size, root=args.root)
    task = make_task("four_rooms", args.maze)
    maze = task.maze
    action = data["action"]
    saturated = (action.abs() >= 1 - 1e-6).float().mean()
    print(f"{args.maze}, {args.size}: {len(data):,} transitions")
    print(f"action components at -1 or 1: {saturated:.1%}")
    counts = torch.zeros(maze.rows, maze.cols, dtype=torch.long)
    cells = maze.xy_to_cell(data["observation"][:, :2])
    counts.index_put_((cells[:, 0], cells[:, 1]), torch.ones(len(cells), dtype=torch.long), accumulate=True)
    for room in task.test_rooms.tolist():
        path = route_to_room(task, room)
        per_cell = ", ".join(f"{cell}: {int(counts[cell])}" for cell in path)
        print(f"room {room}, {len(path) - 1} cells from the start: transitions per route cell {per_cell}")
    generator = torch.Generator().manual_seed(0)
    for name in TASKS:
        loaded = load_task(name, args.maze, data_size=args.size, data_root=args.root, progress=False)
        next_xy = loaded.play["next", "observation"][:, :2]
        share = oracle_reward_share(loaded.task, next_xy, loaded.goal_data.contexts, args.pairs, generator)
        print(f"{name}: the oracle labels reward {share:.3%} of sampled rows ({share * 256:.2f} per batch of 256)")


if __name__ == "__main__":
    main()
