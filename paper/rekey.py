"""Re-keys the records of an older revision's code to this tree's, where the two learn the same bits.

A record is keyed by the version of the code that made it (``sds_paper.records.code_version``):
moving code between files changes that version even where nothing learned changed, and the
record goes stale. This script checks, for each labelling, that this tree's driver learns bit
for bit what the driver at revision ``REV`` learned: one short run of each on the same tiny
play data, their final weights compared tensor by tensor and their evaluation histories
compared. The records that ``REV``'s code made (their ``code`` is ``REV``'s version of their
labelling) then take this tree's version, with the old one kept under ``"rekeyed_from"``; a
labelling whose bits differ keeps its records as they are, and the table says so. Records of
any other code are left alone.

    python paper/rekey.py 52ea3e7             # check every labelling, re-key what REV's code made
    python paper/rekey.py 52ea3e7 --dry-run   # check and count, write nothing
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import torch
from results import RECORDS, ROOT

from sds_paper.baselines import LABELLINGS
from sds_paper.records import read_record, write_record

#: The short run both trees train: every labelling's code path, in seconds.
SHORT_RUN = (
    "data_size=tiny",
    "steps=60",
    "batch_size=32",
    "hidden=32",
    "eval_every=60",
    "eval_episodes=2",
    "checkpoint_every=60",
    "reward_model_steps=20",
    "logger=",
)
#: What a tree reports of itself: its driver's version of a labelling (the records' ``code``).
VERSION = """
import json, sys
from pathlib import Path
root, driver = Path(sys.argv[1]), sys.argv[2]
if (root / "paper" / "sds_paper").exists():
    from sds_paper.records import code_version
else:
    from torchrl_sds.records import code_version
print(json.dumps({label: code_version(root / driver, labelling=label) for label in sys.argv[3:]}))
"""


def driver(root: Path) -> str:
    """The maze driver of the tree at ``root``: where it is before and after the package split."""
    return next(path for path in ("paper/sds_maze.py", "examples/sds_maze.py") if (root / path).exists())


def environment(root: Path) -> dict:
    """The environment in which ``root``'s own packages are imported, not this tree's installed ones."""
    paths = [root, root / "paper"] if (root / "paper" / "sds_paper").exists() else [root]
    return {**os.environ, "PYTHONPATH": os.pathsep.join(map(str, paths)), "OMP_NUM_THREADS": "1"}


def versions(root: Path, labels: list[str]) -> dict[str, str]:
    done = subprocess.run(
        [sys.executable, "-c", VERSION, str(root), driver(root), *labels],
        capture_output=True, text=True, check=True, cwd=root, env=environment(root),
    )  # fmt: skip
    return json.loads(done.stdout.splitlines()[-1])


def short_run(root: Path, label: str, folder: Path, data_root: Path) -> tuple[dict, list]:
    """``root``'s driver trained for :data:`SHORT_RUN` on ``label``: its final weights and its history."""
    out = folder / f"{label}-{root.name}"
    command = [sys.executable, str(root / driver(root)), *SHORT_RUN, f"labels={label}", f"output_dir={out}"]
    done = subprocess.run(
        [*command, f"data_root={data_root}"], capture_output=True, text=True, cwd=root, env=environment(root)
    )
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed in {root}:\n{done.stderr[-2000:]}")
    weights = torch.load(out / "loss_module.pt", weights_only=True)
    return weights, json.loads((out / "summary.json").read_text())["history"]


def same_bits(a: tuple[dict, list], b: tuple[dict, list]) -> bool:
    (weights_a, history_a), (weights_b, history_b) = a, b
    same_weights = weights_a.keys() == weights_b.keys() and all(
        torch.equal(weights_a[key], weights_b[key]) for key in weights_a
    )
    return same_weights and history_a == history_b


def rekey_records(records: Path, before: dict, after: dict, same: dict, write: bool = True) -> dict[str, int]:
    """Gives each record under ``records`` that ``before``'s code made for a labelling whose bits
    are the ``same`` the version ``after`` has for it (the old one kept at ``"rekeyed_from"``);
    returns how many per labelling (counted, not written, unless ``write``). Other records, and
    files that are not a run's record, are left as they are."""
    rekeyed = dict.fromkeys(same, 0)
    for path in sorted(records.rglob("*.json")):
        try:
            record = read_record(path)
        except ValueError:  # not a run's record (a page's summary of runs): nothing to re-key
            continue
        label = record["config"].get("labels")
        if same.get(label) and record.get("code") == before[label] != after[label]:
            rekeyed[label] += 1
            if write:
                write_record(path, {**record, "code": after[label], "rekeyed_from": before[label]})
    return rekeyed


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("revision", help="the git revision whose code made the records to re-key")
    parser.add_argument("--labels", nargs="+", default=list(LABELLINGS), choices=list(LABELLINGS))
    parser.add_argument("--records", type=Path, default=RECORDS)
    parser.add_argument("--dry-run", action="store_true", help="check and count; write no record")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        old = scratch / "old"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(old), args.revision], cwd=ROOT, check=True)
        try:
            before, after = versions(old, args.labels), versions(ROOT, args.labels)
            same = {
                label: same_bits(
                    short_run(old, label, scratch, scratch / "minari"),
                    short_run(ROOT, label, scratch, scratch / "minari"),
                )
                for label in args.labels
            }
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old)], cwd=ROOT, check=True)
    rekeyed = rekey_records(args.records, before, after, same, write=not args.dry_run)
    print(f"| labelling | {args.revision} | this tree | same bits | records re-keyed |\n|---|---|---|---|---|")
    for label in args.labels:
        print(f"| {label} | {before[label]} | {after[label]} | {'yes' if same[label] else 'NO'} | {rekeyed[label]} |")


if __name__ == "__main__":
    main()
