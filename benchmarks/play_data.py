"""What the recorded play data hold: coverage of the routes to the rooms, and how bang-bang the actions are.

Prints, for the ``four_rooms`` task's maze, the dataset's transitions, the share of action
components at the box's bounds (the waypoint controller saturates), and per test room the
transitions whose state lies in each cell of the shortest route from the start cell to the
room's nearest cell. It reads the dataset the example trains on (recorded first if missing).

    python benchmarks/play_data.py [--maze Medium] [--size quick]
"""

from __future__ import annotations

import argparse

import torch

from torchrl_sds.data.maze_data import SIZES, load_or_record
from torchrl_sds.tasks.registry import make_task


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


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--maze", default="Medium")
    parser.add_argument("--size", default="quick", choices=list(SIZES))
    parser.add_argument("--root", default="data/minari")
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


if __name__ == "__main__":
    main()
