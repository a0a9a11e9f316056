"""The table of docs/drop_in.md: does SDS's actor need ``SDSLoss``, and does the actor's distribution matter?

Each arm is a run of ``paper/sds_maze.py`` on ``four_rooms`` at the quick sweep's settings (60,000 steps),
one thing changed: the update (``SDSLoss``, the actor's terms over the relabelled rows of a separate batch,
or the stock update, the actor over every row of the critic's batch, ``a+`` included) and the actor (the
IQL authors' Gaussian or TorchRL's TanhNormal). The runs are the quick and ablations sweeps' (their records
under ``paper/records/``); ``COMMANDS`` trains them. Per arm this prints the per-seed final success, the
mean and the interquartile mean (IQM) over seeds with 95% stratified-bootstrap intervals, the same mean over
the last third of training (where a curve that has flattened agrees with its final value), and the
probability that a seed of the arm it is compared with (``ARMS``) beats a seed of it (rliable,
``seed_stats``). Seeds are the unit:
episodes are never pooled across seeds.

    python paper/drop_in.py
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from results import maze_script
from seed_stats import REPS, improvement, interval, late_success, mean_and_iqm

from sds_paper.records import read_record

RECORDS = Path(__file__).resolve().parent / "records"
TEST_SET = "other_rooms"
SEEDS = (0, 1, 2)
#: arm: (its sweep, its record's name for a seed, the arm it is compared with: the same actor with
#: SDSLoss, or the default)
ARMS = {
    "SDSLoss, Gaussian (the default)": ("quick", "labels=sds,seed={seed},task=four_rooms", None),
    "SDSLoss, Gaussian, shared batch": (
        "ablations",
        "ablation=actor_rows_relabelled,seed={seed}",
        "SDSLoss, Gaussian (the default)",
    ),
    "stock, Gaussian": ("ablations", "ablation=actor_rows_all,seed={seed}", "SDSLoss, Gaussian (the default)"),
    "SDSLoss, TanhNormal": (
        "ablations",
        "ablation=actor_tanh_normal,seed={seed}",
        "SDSLoss, Gaussian (the default)",
    ),
    "stock, TanhNormal": ("ablations", "ablation=actor_rows_all_tanh_normal,seed={seed}", "SDSLoss, TanhNormal"),
}
#: what trains the arms' runs (docs/sweeps.md), one process per core
COMMANDS = (
    "python paper/sds_maze.py -m sweep=quick labels=sds task=four_rooms seed=0,1,2",
    "python paper/sds_maze.py -m sweep=ablations "
    "ablation=actor_rows_relabelled,actor_rows_all,actor_tanh_normal,actor_rows_all_tanh_normal",
)
#: the settings an arm may change; every other setting is the first arm's, but for those that do not change
#: what a run learns (the driver's ``NOT_LEARNED``)
ARM_SETTINGS = {"actor_rows", "actor"}


def load(records: Path = RECORDS) -> dict[str, list[dict]]:
    """``{arm: [record of each seed]}``; a missing run is named with the commands that train it, and an arm
    whose settings differ from the first arm's in more than :data:`ARM_SETTINGS` (and the driver's
    ``NOT_LEARNED``) is refused."""
    runs, missing = {}, []
    for arm, (sweep, name, _) in ARMS.items():
        paths = [records / sweep / f"{name.format(seed=seed)}.json" for seed in SEEDS]
        missing += [str(path) for path in paths if not path.exists()]
        runs[arm] = [read_record(path) for path in paths if path.exists()]
    if missing:
        raise SystemExit("no record of " + ", ".join(missing) + "; train them with:\n" + "\n".join(COMMANDS))
    reference = runs[next(iter(ARMS))][0]["config"]
    for arm, arm_records in runs.items():
        for record in arm_records:
            changed = {
                key
                for key in reference.keys() | record["config"].keys()
                if key not in {"seed", *ARM_SETTINGS, *maze_script().NOT_LEARNED}
            }
            changed = {key for key in changed if reference.get(key) != record["config"].get(key)}
            if changed:
                raise ValueError(f"{arm}'s seed {record['config']['seed']} differs in {sorted(changed)} too")
    return runs


def table(runs: dict[str, list[dict]], reps: int = REPS, seed: int = 0) -> str:
    """A markdown table, a row per arm (the module's docstring says what each column holds)."""
    final = {arm: np.array([[r["success"][TEST_SET]] for r in records]) for arm, records in runs.items()}
    late = {arm: np.array([[late_success(r)[TEST_SET]] for r in records]) for arm, records in runs.items()}
    estimates, late_estimates = mean_and_iqm(final, reps=reps, seed=seed), mean_and_iqm(late, reps=reps, seed=seed)
    pairs = {arm: (final[reference], final[arm]) for arm, (_, _, reference) in ARMS.items() if reference}
    better = improvement(pairs, reps=reps, seed=seed)
    lines = [
        "| update, actor | per seed | mean [95% CI] | IQM [95% CI] | last third, mean | compared with | "
        "P(that > this) |",
        "|---|---|---|---|---|---|---|",
    ]
    for arm, scores in final.items():
        e, late_e = estimates[arm], late_estimates[arm]
        per_seed = ", ".join(f"{value:.2f}" for value in scores[:, 0])
        reference = ARMS[arm][2]
        compared = f"{reference} | {interval(*better[arm])}" if reference else " | "
        lines.append(
            f"| {arm} | {per_seed} | {interval(e['mean'], e['mean_ci'])} | {interval(e['iqm'], e['iqm_ci'])} | "
            f"{interval(late_e['mean'], late_e['mean_ci'])} | {compared} |"
        )
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--records", type=Path, default=RECORDS, help="where the sweeps' records are")
    args = parser.parse_args(argv)
    print(table(load(args.records)))


if __name__ == "__main__":
    main()
