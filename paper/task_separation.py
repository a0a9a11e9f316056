"""Do the maze CGO tasks separate methods? The scripted oracle vs the context-blind play behaviour.

Prints a markdown table of success rates (95% Wilson intervals) for every task and test-context
set on PointMaze Medium and Large. The oracle (planner + PD toward a point of the goal set) shows
the tasks are solvable within their time limits; the context-blind policy (the planner + PD
wanderer that made the play data, ignoring the context) shows what an agent that learned nothing
about contexts scores.

    python paper/task_separation.py [--episodes 100] [--mazes Medium Large]
"""

from __future__ import annotations

import argparse

from torchrl.data import Bounded

from torchrl_sds import AugmentedActionSpace
from torchrl_sds.tasks.evaluation import OraclePolicy, WanderingPolicy, evaluate
from torchrl_sds.tasks.registry import TASKS, make_task
from torchrl_sds.validation import non_negative_int, positive_int


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=positive_int, default=100)
    parser.add_argument("--mazes", nargs="+", default=["Medium", "Large"])
    parser.add_argument("--seed", type=non_negative_int, default=1)
    args = parser.parse_args()
    space = AugmentedActionSpace(Bounded(-1.0, 1.0, shape=(2,)))

    def cell(result):
        low, high = result["ci95"]
        return f"{result['success']:.2f} [{low:.2f}, {high:.2f}]"

    print(
        "| maze | task | test contexts | oracle (planner + PD) | context-blind (play behaviour) "
        "| context-blind per room |"
    )
    print("|---|---|---|---|---|---|")
    for maze in args.mazes:
        for name in TASKS:
            task = make_task(name, maze)
            for test_set in task.test_sets:
                runs = {
                    label: evaluate(
                        task, maze, policy, test_set=test_set, num_episodes=args.episodes, num_envs=50, seed=args.seed
                    )
                    for label, policy in (
                        ("oracle", OraclePolicy(task, space)),
                        ("blind", WanderingPolicy(task, space)),
                    )
                }
                per_room = runs["blind"].get("success_per_context") or {}
                rooms = ", ".join(f"{room}: {value:.2f}" for room, value in per_room.items())
                print(
                    f"| {maze} | {name} | {test_set} | {cell(runs['oracle'])} | {cell(runs['blind'])} | {rooms} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
