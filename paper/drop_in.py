"""Seed statistics of the drop-in runs (docs/drop_in.md): which rows SDS's actor should train on.

Reads the run records under ``paper/records/drop_in/<arm>/seed<k>.json`` (each holds the run's
final success on ``four_rooms``) and prints, per arm, the per-seed values, the mean and the
interquartile mean (IQM) with 95% stratified-bootstrap intervals over seeds, and the
probability of improvement of each arm over the first one (``seed_stats``: rliable). Seeds
are the unit: evaluation episodes are never pooled across seeds.

The records come from ``record`` (example runs, their ``summary.json``) or ``record-log`` (the
last ``success X over N episodes`` line another script printed, with the command that ran it);
each holds at least ``{"success": float, "command": str}``.

    python paper/drop_in.py                      # the table of docs/drop_in.md
    python paper/drop_in.py record RUN_DIR ARM   # copy a finished example run's record in
    python paper/drop_in.py record-log LOG ARM SEED --command "..."
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np
from seed_stats import REPS, improvement, interval, mean_and_iqm

from torchrl_sds.files import write_text_atomically

RECORDS = Path(__file__).resolve().parent / "records" / "drop_in"
# the arms in the order the table shows them; improvements are measured over the first
ARMS = ["relabelled", "separate", "all", "torchrl_iql_sds_loss", "torchrl_iql_stock", "torchrl_cql_sds_loss"]
TEST_SET = "other_rooms"


def load(records: Path = RECORDS) -> dict[str, dict[int, float]]:
    """``{arm: {seed: success}}`` of every record there."""
    runs = {}
    for path in sorted(records.glob("*/seed*.json")):
        seed = int(path.stem.removeprefix("seed"))
        runs.setdefault(path.parent.name, {})[seed] = json.loads(path.read_text())["success"]
    return dict(sorted(runs.items(), key=lambda item: ARMS.index(item[0]) if item[0] in ARMS else len(ARMS)))


def record(run_dir: Path, arm: str, records: Path = RECORDS) -> Path:
    """Writes a finished example run's record: its final success, curve, settings and time."""
    summary = json.loads((run_dir / "summary.json").read_text())
    config = summary["config"]
    out = records / arm / f"seed{config['seed']}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomically(
        out,
        json.dumps(
            {
                "success": summary["success"][TEST_SET],
                "success_per_context": summary["success_per_context"][TEST_SET],
                "history": summary["history"],
                "context_blind_success": summary["context_blind_success"][TEST_SET],
                "train_seconds": summary["train_seconds"],
                "command": f"python paper/sds_maze.py actor_rows={config['actor_rows']} seed={config['seed']}",
                "config": config,
            },
            indent=2,
        ),
    )
    return out


def record_log(log: Path, arm: str, seed: int, command: str, records: Path = RECORDS) -> Path:
    """Writes the record of a run of another script from the success line it printed last."""
    found = re.findall(r"^success ([0-9.]+) over (\d+) episodes$", log.read_text(), flags=re.MULTILINE)
    if not found:
        raise ValueError(f"{log} has no line 'success X over N episodes': the run did not finish.")
    success, episodes = found[-1]
    out = records / arm / f"seed{seed}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomically(
        out, json.dumps({"success": float(success), "num_episodes": int(episodes), "command": command}, indent=2)
    )
    return out


def table(runs: dict[str, dict[int, float]], reps: int = REPS, seed: int = 0) -> str:
    """A markdown table: per-seed values, mean and IQM [95% stratified-bootstrap CI]."""
    scores = {arm: np.array([[value] for _, value in sorted(by_seed.items())]) for arm, by_seed in runs.items()}
    estimates = mean_and_iqm(scores, reps=reps, seed=seed)
    first = next(iter(scores))
    better = improvement({arm: (scores[arm], scores[first]) for arm in scores if arm != first}, reps=reps, seed=None)
    lines = [
        f"| arm | seeds | per seed | mean [95% CI] | IQM [95% CI] | P(arm > {first}) [95% CI] |",
        "|---|---|---|---|---|---|",
    ]
    for arm, by_seed in runs.items():
        e = estimates[arm]
        per_seed = ", ".join(f"{value:.2f}" for _, value in sorted(by_seed.items()))
        p = "" if arm == first else interval(*better[arm])
        lines.append(
            f"| {arm} | {len(by_seed)} | {per_seed} | {interval(e['mean'], e['mean_ci'])} | "
            f"{interval(e['iqm'], e['iqm_ci'])} | {p} |"
        )
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command")
    add = sub.add_parser("record", help="copy a finished example run's record in")
    add.add_argument("run_dir", type=Path)
    add.add_argument("arm")
    from_log = sub.add_parser("record-log", help="record a run of another script from its log")
    from_log.add_argument("log", type=Path)
    from_log.add_argument("arm")
    from_log.add_argument("seed", type=int)
    from_log.add_argument("--command", dest="command_line", required=True, help="the command that made the log")
    parser.add_argument("--records", type=Path, default=RECORDS)
    args = parser.parse_args(argv)
    if args.command == "record":
        print(record(args.run_dir, args.arm, args.records))
        return
    if args.command == "record-log":
        print(record_log(args.log, args.arm, args.seed, args.command_line, args.records))
        return
    runs = load(args.records)
    if not runs:
        raise SystemExit(f"no records under {args.records}")
    print(table(runs))


if __name__ == "__main__":
    main()
