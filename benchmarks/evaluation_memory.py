"""The memory of a process that evaluates a policy again and again, as a training run does: with
new mazes at every evaluation (``evaluate_test_sets``) and with one ``Evaluator``'s mazes.

Each way evaluates the context-blind wandering policy ``--evaluations`` times on every test set
of the task (``--episodes`` episodes each, 50 mazes side by side) and prints the process's
resident memory after each evaluation. Each way runs in a process of its own, on one thread.

    python benchmarks/evaluation_memory.py [--task random_cells] [--maze Medium] [--episodes 100] [--evaluations 6]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import torch

from torchrl_sds.tasks.evaluation import Evaluator, WanderingPolicy, evaluate_test_sets
from torchrl_sds.tasks.registry import make_task
from torchrl_sds.validation import positive_int


def resident_mb() -> float:
    """This process's resident memory in MB (Linux)."""
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def measure(way: str, task_name: str, maze: str, episodes: int, evaluations: int) -> None:
    task = make_task(task_name, maze)
    print(f"{way}: before {resident_mb():,.0f} MB", flush=True)
    evaluator = Evaluator(task, maze, num_episodes=episodes, augmented_actions=False) if way == "evaluator" else None
    for k in range(1, evaluations + 1):
        policy = WanderingPolicy(task, seed=k)
        if evaluator is None:
            evaluate_test_sets(task, maze, policy, num_episodes=episodes, augmented_actions=False)
        else:
            evaluator(policy)
        print(f"{way}: after evaluation {k}: {resident_mb():,.0f} MB", flush=True)
    if evaluator is not None:
        evaluator.close()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="random_cells")
    parser.add_argument("--maze", default="Medium")
    parser.add_argument("--episodes", type=positive_int, default=100)
    parser.add_argument("--evaluations", type=positive_int, default=6)
    parser.add_argument("--way", choices=("new_mazes", "evaluator"), help=argparse.SUPPRESS)  # one way's process
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.way:
        measure(args.way, args.task, args.maze, args.episodes, args.evaluations)
        return
    for way in ("new_mazes", "evaluator"):  # a fresh process each: what one leaves behind is not the other's
        subprocess.run([sys.executable, __file__, *(argv or sys.argv[1:]), "--way", way], check=True)


if __name__ == "__main__":
    main()
