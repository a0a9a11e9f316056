"""Kill-and-resume and determinism of ``paper/sds_maze.py``: SIGKILLs at random moments.

Trains a small run (PointMaze_UMaze, the tiny dataset, checkpoints every 20 steps) once
uninterrupted, and once more from scratch with the same seed (determinism). Then, per trial,
starts the same run in a fresh folder, kills it with SIGKILL after a random delay, and starts
it again, until a start gets through to its summary. Prints, per trial, the kills and whether
the final weights equal the uninterrupted run's bit for bit, and whether the CSV logs hold
each step once.

    python paper/kill_resume.py [--trials 5] [--steps 300] [--seed 0]
"""

from __future__ import annotations

import argparse
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from torchrl_sds.validation import non_negative_int, positive_int

ROOT = Path(__file__).resolve().parents[1]


def command(output_dir: Path, data_root: Path, steps: int) -> list[str]:
    settings = dict(
        maze="UMaze",
        data_size="tiny",
        goal_source="oracle",
        data_root=data_root,
        steps=steps,
        batch_size=64,
        hidden=64,
        eval_every=steps,
        eval_episodes=2,
        checkpoint_every=20,
        log_every=10,
        logger="csv",
        output_dir=output_dir,
    )
    return [sys.executable, str(ROOT / "paper" / "sds_maze.py"), *(f"{k}={v}" for k, v in settings.items())]


def run(output_dir: Path, data_root: Path, steps: int, kill_after: float | None = None) -> bool:
    """One start of the run; True if it finished (it was not killed first)."""
    process = subprocess.Popen(
        command(output_dir, data_root, steps), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        process.wait(timeout=kill_after)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        return False
    if process.returncode != 0:
        raise RuntimeError(f"the run in {output_dir} failed (exit {process.returncode}): {' '.join(process.args)}")
    return True


def weights(output_dir: Path) -> dict:
    return torch.load(output_dir / "loss_module.pt", weights_only=True)


def identical(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def logs_hold_each_step_once(output_dir: Path) -> bool:
    for path in (output_dir / "logs" / "scalars").glob("*.csv"):
        steps = [row.split(",")[0] for row in path.read_text().splitlines()]
        if len(steps) != len(set(steps)):
            return False
    return True


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=positive_int, default=5)
    parser.add_argument("--steps", type=positive_int, default=300)
    parser.add_argument("--seed", type=non_negative_int, default=0, help="seeds the kill delays")
    args = parser.parse_args(argv)
    delays = random.Random(args.seed)
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        data_root = scratch / "minari"
        start = time.perf_counter()
        run(scratch / "reference", data_root, args.steps)  # records the tiny dataset too
        run(scratch / "again", data_root, args.steps)
        duration = time.perf_counter() - start
        reference = weights(scratch / "reference")
        print(
            f"determinism: a second run from scratch gives identical weights: "
            f"{identical(reference, weights(scratch / 'again'))}"
        )
        print("| trial | kills | weights identical to the uninterrupted run | logs hold each step once |")
        print("|---|---|---|---|")
        total_kills = 0
        for trial in range(args.trials):
            output_dir = scratch / f"trial{trial}"
            kills = 0
            # each start is killed after a random share of one run's time, until one gets through
            while not run(output_dir, data_root, args.steps, kill_after=delays.uniform(1.0, duration / 2)):
                kills += 1
                if kills >= 6:  # then let it finish
                    run(output_dir, data_root, args.steps)
                    break
            total_kills += kills
            print(
                f"| {trial} | {kills} | {identical(reference, weights(output_dir))} | "
                f"{logs_hold_each_step_once(output_dir)} |",
                flush=True,
            )
        print(f"{total_kills} SIGKILLs in {args.trials} trials")


if __name__ == "__main__":
    main()
