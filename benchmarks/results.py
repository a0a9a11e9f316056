"""SDS against the paper's baselines on the maze CGO tasks: writes docs/results.md and its plots.

Every run is ``examples/sds_maze.py`` with one ``--labels`` setting, on the same data,
networks, IQL loss and evaluation; only the labelling of the replay buffer differs. Runs
are kept under ``--runs-dir`` (each one checkpoints and resumes), so an interrupted benchmark
continues where it stopped when run again. Several copies of the same command can share the
work (each claims runs with a lock file); start one per free core, with
``OMP_NUM_THREADS=1``. Each finished run's summary is also recorded under ``docs/records/``,
beside the pages: a runs directory does not outlive its machine, committed records do, and a
run with a record is reused without its directory.

    python benchmarks/results.py              # quick: ~1.5 h on 2 CPU cores
    python benchmarks/results.py --mode full  # 10 seeds, 3 tasks, 1M transitions: a bigger machine
    python benchmarks/results.py --mode full --device cuda  # ... with the networks on a GPU
    python benchmarks/results.py --mode ablations  # fictitious ratio, reward scheme, actor rows, CQL
    python benchmarks/results.py --mode language   # instructions as contexts (the language extra)
    python benchmarks/results.py --mode antmaze    # AntMaze_Medium, data recorded by the shipped ant controller
    python benchmarks/results.py --mode antmaze_full  # 10 seeds, 3 tasks, every baseline, 1M transitions: a GPU's job
    python benchmarks/results.py --mode antmaze --finished-only  # the pages from the runs finished so far

The table reports, per method and test set, the mean success over seeds with a 95%
t-interval over seeds (the seeds vary goal-example subsampling, initialisation and
batches, not the play data); the JSON beside it also has each seed's success and the
success pooled over all evaluation episodes with its Wilson interval.
"""

from __future__ import annotations

import argparse
import dataclasses
import fcntl
import importlib.util
import json
import math
import os
import re
import shutil
import sys
import time
from pathlib import Path

import matplotlib
from scipy import stats

from torchrl_sds.checkpoint import write_text_atomically
from torchrl_sds.data.maze_data import dataset_id
from torchrl_sds.tasks.evaluation import wilson_interval
from torchrl_sds.tasks.registry import LANGUAGE_TASK_NAMES, TASKS
from torchrl_sds.validation import positive_int

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
METHODS = ["sds", "oracle", "context_agnostic", "rp", "uds_rp", "pds", "goal_prediction"]
MODES = {
    # steps: 5k is where the main job's success settles (README)
    "quick": dict(
        tasks=["four_rooms", "random_cells"],
        methods=METHODS,
        seeds=3,
        config=dict(steps=5000, eval_every=2500, eval_episodes=100, data_size="quick"),
    ),
    "full": dict(
        tasks=["original", "four_rooms", "random_cells"],
        methods=METHODS,
        seeds=10,
        config=dict(steps=100_000, eval_every=10_000, eval_episodes=100, data_size="full", batch_size=1024, lr=1e-4),
    ),
}
# SDS with instructions for contexts (torchrl_sds.tasks.language_tasks) next to the same tasks
# with room ids / 2D points, in quick mode's settings and runs
MODES["language"] = dict(
    tasks=["four_rooms_language", "four_rooms", "random_cells_language", "random_cells"],
    methods=["sds"],
    seeds=3,
    config=MODES["quick"]["config"],
    runs="quick",
    title="Results: SDS with instructions for contexts (language mode)",
    intro="Each `*_language` task is the task below it with its contexts replaced by "
    "encoded instructions (all-MiniLM-L6-v2 embeddings standardized on the training "
    "sentences; docs/language.md). `seen`: the training instructions; "
    "`unseen_paraphrases`: held-out sentence frames around the training wordings of "
    "each place; `unseen_wordings`: the training frames around held-out wordings. "
    "The rows without `_language` are the same runs as the quick results (room ids, "
    "2D points).\n\n",
)
# The paper's own domain, on AntMaze data recorded here (docs/mazes.md), next to its numbers
ANTMAZE_INTRO = (
    "The paper's domain, but not its data: D4RL's antmaze datasets cannot be downloaded here, so the "
    "play data are recorded here the way D4RL made them, by a goal-reaching ant policy (trained with "
    "SAC, `examples/ant_controller.py`) following the maze planner's waypoints (docs/mazes.md). "
    "They {size}, start anywhere rather than in one corner, and the evaluation starts at the maze's "
    "central junction. The paper's numbers (arXiv 2408.07753; success %, mean over 6 original and 4 "
    "four-rooms D4RL datasets, 2M IQL steps): original SDS 70.8, PDS 50.5, GP 31.2, oracle 66.6; "
    "four rooms SDS 75.0, PDS 30.6, GP 52.4, oracle 75.5.\n\n"
)
# steps: SDS's learned ant leaves its start only after ~50k updates (docs/mazes.md). compile: a
# run is then 23-39 min on one core of two (evaluations included; ~56 updates/s eager), longer
# when other work shares the cores, and the 24 runs span sessions (they resume)
MODES["antmaze"] = dict(
    tasks=["original", "four_rooms"],
    methods=["sds", "oracle", "pds", "goal_prediction"],
    seeds=3,
    config=dict(robot="ant", steps=100_000, eval_every=25_000, eval_episodes=100, data_size="quick", compile=True),
    title="Results: SDS against the paper's baselines on AntMaze (antmaze mode)",
    intro=ANTMAZE_INTRO.format(size="are 10x smaller than D4RL's (100k transitions)"),
)
MODES["antmaze_full"] = dict(
    tasks=["original", "four_rooms", "random_cells"],
    methods=METHODS,
    seeds=10,
    config=dict(MODES["full"]["config"], robot="ant"),
    title="Results: SDS against the paper's baselines on AntMaze (antmaze_full mode)",
    intro=ANTMAZE_INTRO.format(size="are as large as D4RL's (1M transitions)"),
)
# sections of docs/results.md copied from other modes' pages: (header, mode)
APPENDED = [("## Instructions as contexts", "language"), ("## AntMaze", "antmaze")]
# (name, settings): each is SDS + IQL on four_rooms with one change from the defaults
ABLATIONS = [
    ("default", {}),
    *((f"fictitious_ratio={r}", {"fictitious_ratio": r}) for r in (0.1, 0.3, 0.7, 0.9)),
    ("reward_scheme=zero_one", {"reward_scheme": "zero_one"}),
    ("actor on the critic batch's relabelled rows", {"actor_rows": "relabelled"}),
    ("actor on all rows", {"actor_rows": "all"}),
    ("loss=cql", {"loss": "cql"}),
]


def load_example():
    spec = importlib.util.spec_from_file_location("sds_maze", ROOT / "examples" / "sds_maze.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def read_summary(path: Path) -> dict:
    """A run's summary or record, or a ``ValueError`` naming the file when it is truncated or not a summary."""
    try:
        summary = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is truncated or corrupt ({error}); delete it to train the run again.") from error
    if not isinstance(summary, dict) or not isinstance(summary.get("config"), dict):
        raise ValueError(f"{path} is not a run's summary (it has no config); delete it to train the run again.")
    return summary


def finished(example, output_dir: Path, settings: dict, record: Path | None = None) -> dict | None:
    """The summary of a finished run of this configuration, if there is one: the run's own
    ``summary.json``, else its ``record`` (the copy kept with the pages)."""
    config = dataclasses.asdict(example.Config(output_dir=str(output_dir), logger="", **settings))
    for summary_path in (output_dir / "summary.json", record):
        if summary_path is None or not summary_path.exists():
            continue
        summary = read_summary(summary_path)
        # a setting added to Config after the run was recorded must be at its default
        defaults = dataclasses.asdict(example.Config())
        recorded = {**{k: defaults[k] for k in config if k not in summary["config"]}, **summary["config"]}
        # the ant's dataset ids carry the controller's hash: a run on data of older weights is redone
        dataset = dataset_id(config["maze"], config["robot"], config["data_kind"], config["data_size"])
        learned = lambda c: {k: v for k, v in c.items() if k not in example.NOT_LEARNED}  # noqa: E731
        if learned(recorded) == learned(config) and summary.get("dataset", dataset) == dataset:
            return summary
    return None


def record_paths(runs: dict, runs_dir: str, docs: Path) -> dict:
    """``{key: path}``: each run's record, at its place under ``runs_dir`` mirrored in ``docs/records``."""
    return {
        key: (docs / "records" / directory.relative_to(runs_dir)).with_suffix(".json")
        for key, (directory, _) in runs.items()
    }


def keep_record(summary: dict, record: Path) -> None:
    """Write a run's ``summary`` to its ``record``, unless the record already holds it."""
    text = json.dumps(summary, indent=1)
    if not record.exists() or record.read_text() != text:
        record.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomically(record, text)


def claim(output_dir: Path):
    """Take a run for this process: the open ``.running`` file under an exclusive lock, or ``None``
    if another process holds it. Close the file to let the run go.

    The kernel drops a ``flock`` when its holder exits, however it exits, so no lock goes stale;
    the file itself stays (removing it would let a process lock a file nobody else sees).
    """
    output_dir.mkdir(parents=True, exist_ok=True)
    lock = open(output_dir / ".running", "a")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        lock.close()
        return None
    return lock


def run_all(example, runs: dict, records: dict, poll_seconds: float = 30.0) -> dict:
    """``{key: summary}`` for ``runs = {key: (output_dir, settings)}``, reusing a run's record in
    ``records = {key: path}`` when its directory has no summary, and writing it as the run finishes.

    Several processes may share the same runs directory: each trains the runs nobody has
    claimed, then waits for the others' to finish.
    """
    summaries = {}
    while len(summaries) < len(runs):
        waiting = False
        for key, (directory, settings) in runs.items():
            if key in summaries:
                continue
            summary = finished(example, directory, settings, records[key])
            if summary is None and (lock := claim(directory)) is not None:
                with lock:
                    summary = finished(
                        example, directory, settings, records[key]
                    )  # its trainer may have just let it go
                    if summary is None:
                        print(f"== {' / '.join(map(str, key))}", flush=True)
                        summary = example.main(example.Config(output_dir=str(directory), logger="", **settings))
            if summary is None:
                waiting = True
            else:
                summaries[key] = summary
                keep_record(summary, records[key])
        if waiting and len(summaries) < len(runs):
            time.sleep(poll_seconds)
    return {key: summaries[key] for key in runs}  # in the runs' order, not the order they finished


def collect(example, runs: dict, records: dict, finished_only: bool, command: str) -> dict:
    """The runs' summaries: every run's, training those not finished, or only the finished ones;
    each also written to its record."""
    if not finished_only:
        return run_all(example, runs, records)
    summaries = {
        key: summary
        for key, (directory, settings) in runs.items()
        if (summary := finished(example, directory, settings, records[key])) is not None
    }
    if not summaries:
        where = os.path.commonpath([directory for directory, _ in runs.values()])
        raise SystemExit(f"no run of `{command}` has finished yet under {where} or in its records")
    for key, summary in summaries.items():
        keep_record(summary, records[key])
    return summaries


def runs_done(summaries: dict, runs: dict) -> str:
    """``"N runs"``, or for a partial report ``"N runs of M (...)"``."""
    if len(summaries) == len(runs):
        return counted(len(runs), "run")
    return (
        f"{counted(len(summaries), 'run')} of {len(runs)} (a report of the runs finished so far, "
        f"`--finished-only`; the same command without it trains the others)"
    )


def training_time(summaries: dict) -> str:
    """How long the runs' training loops (evaluations included) took, summed over runs, and where."""
    minutes = sum(s["train_seconds"] for s in summaries.values()) / 60
    devices = sorted({s["config"].get("device", "cpu") for s in summaries.values()})  # older runs: cpu
    if devices == ["cpu"]:
        return f"{minutes:.0f} CPU-core minutes (one process per core, `OMP_NUM_THREADS=1`)"
    return f"{minutes:.0f} minutes (networks on " + ", ".join(f"`{d}`" for d in devices) + ")"


def seed_interval(values: list[float]) -> tuple[float, float, float]:
    """Mean and 95% Student-t interval over seeds."""
    n = len(values)
    mean = sum(values) / n
    if n < 2:
        return mean, float("nan"), float("nan")
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = stats.t.ppf(0.975, n - 1) * sd / math.sqrt(n)
    return mean, max(0.0, mean - half), min(1.0, mean + half)


def aggregate(summaries: dict) -> dict:
    """``{(task, test_set): {method: row}}`` from ``{(task, method, seed): summary}``."""
    table = {}
    for (task, method, _), summary in summaries.items():
        for test_set in summary["success"]:
            table.setdefault((task, test_set), {}).setdefault(method, []).append(summary)
    rows = {}
    for key, methods in table.items():
        _, test_set = key
        rows[key] = {}
        # the same play behaviour under every method: pooled over all of the row's runs
        every_run = [s for runs in methods.values() for s in runs]
        blind = sum(s["context_blind_success"][test_set] for s in every_run) / len(every_run)
        for method, runs in methods.items():
            values = [s["success"][test_set] for s in runs]
            episodes = sum(s["config"]["eval_episodes"] for s in runs)
            mean, low, high = seed_interval(values)
            successes = round(sum(s["success"][test_set] * s["config"]["eval_episodes"] for s in runs))
            rows[key][method] = dict(
                mean=mean,
                low=low,
                high=high,
                seeds=len(runs),
                values=values,
                pooled_episodes=episodes,
                pooled_ci95=wilson_interval(successes, episodes),
                blind=blind,
                history=[s["history"] for s in runs],
            )
    return rows


def panels(count: int, height: float):
    """A figure with ``count`` panels, at most four per row, and its axes in reading order."""
    columns = min(count, 4)
    fig, axes = plt.subplots(
        math.ceil(count / columns), columns, figsize=(4.2 * columns, height * math.ceil(count / columns)), squeeze=False
    )
    for ax in axes.flat[count:]:
        ax.set_visible(False)
    return fig, axes.flat


def plot_bars(rows: dict, methods: list[str], path: Path) -> None:
    fig, axes = panels(len(rows), 3.8)
    for ax, ((task, test_set), by_method) in zip(axes, rows.items()):
        names = [m for m in methods if m in by_method]
        means = [by_method[m]["mean"] for m in names]
        errors = [
            [by_method[m]["mean"] - by_method[m]["low"] for m in names],
            [by_method[m]["high"] - by_method[m]["mean"] for m in names],
        ]
        ax.bar(range(len(names)), means, yerr=errors, capsize=3, color=[plt.cm.tab10(methods.index(m)) for m in names])
        blind = next(iter(by_method.values()))["blind"]
        ax.axhline(blind, color="grey", ls="--", lw=1, label="context-blind play behaviour")
        ax.set_xticks(range(len(names)), names, rotation=35, ha="right", fontsize=8)
        ax.set(ylim=(0, 1.02), ylabel="success rate")
        ax.set_title(f"{task} / {test_set}", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def mean_curve(histories: list, test_set: str) -> tuple[list, list]:
    """The evaluation steps every seed's history has, and the mean success over seeds at each.

    A run resumed with another ``eval_every`` has evaluations at steps the others lack.
    """
    by_step = [dict(history) for history in histories]
    steps = sorted(set.intersection(*(set(h) for h in by_step)))
    return steps, [sum(h[step][test_set] for h in by_step) / len(by_step) for step in steps]


def plot_curves(rows: dict, methods: list[str], path: Path) -> None:
    fig, axes = panels(len(rows), 3.5)
    for ax, ((task, test_set), by_method) in zip(axes, rows.items()):
        for method in methods:
            if method not in by_method:
                continue
            steps, mean = mean_curve(by_method[method]["history"], test_set)
            ax.plot(steps, mean, marker="o", color=plt.cm.tab10(methods.index(method)), label=method)
        ax.set(ylim=(0, 1.02), xlabel="gradient steps", ylabel="mean success")
        ax.set_title(f"{task} / {test_set}", fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def counted(count: int, noun: str) -> str:
    return f"{count} {noun}" + ("s" if count != 1 else "")


def markdown_table(rows: dict, methods: list[str], seeds: int) -> str:
    """Mean [t-interval over seeds] per method; a cell with fewer than ``seeds`` seeds says how many."""
    lines = ["| task / test set | " + " | ".join(methods) + " | context-blind |", "|---|" + "---|" * (len(methods) + 1)]
    for (task, test_set), by_method in rows.items():
        best = max(by_method[m]["mean"] for m in methods if m in by_method)
        cells = []
        for m in methods:
            r = by_method.get(m)
            if r is None:
                cells.append("-")
                continue
            text = f"{r['mean']:.2f}" + ("" if r["seeds"] < 2 else f" [{r['low']:.2f}, {r['high']:.2f}]")
            if r["seeds"] < seeds:
                text += f" ({counted(r['seeds'], 'seed')})"
            # A row where every method scored 0 has no best.
            cells.append(f"**{text}**" if r["mean"] == best > 0 else text)
        blind = next(iter(by_method.values()))["blind"]
        lines.append(f"| {task} / {test_set} | " + " | ".join(cells) + f" | {blind:.2f} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mode", choices=[*MODES, "ablations"], default="quick")
    parser.add_argument("--seeds", type=positive_int, help="number of seeds (default: the mode's)")
    parser.add_argument("--methods", nargs="+", choices=METHODS, help="a subset of the mode's methods")
    parser.add_argument(
        "--tasks", nargs="+", choices=[*TASKS, *LANGUAGE_TASK_NAMES], help="a subset of the mode's tasks"
    )
    parser.add_argument(
        "--finished-only",
        action="store_true",
        help="write the pages from the runs finished so far, training none (a long benchmark's progress)",
    )
    parser.add_argument("--device", default="cpu", help="where the networks learn, e.g. cuda")
    parser.add_argument("--runs-dir", default=str(ROOT / "outputs" / "results"))
    parser.add_argument("--docs-dir", default=str(ROOT / "docs"))
    args = parser.parse_args(argv)
    example = load_example()
    docs = Path(args.docs_dir)
    command = "python benchmarks/results.py" + ("" if args.mode == "quick" else f" --mode {args.mode}")
    for flag in ("seeds", "tasks", "methods", "device"):  # those that change what the page reports
        value = getattr(args, flag)
        if value and value != parser.get_default(flag):
            command += f" --{flag} " + (" ".join(value) if isinstance(value, list) else str(value))

    if args.mode == "ablations":
        base = MODES["quick"]["config"]
        seeds = args.seeds or 2
        runs = {
            ("four_rooms", name, seed): (
                Path(args.runs_dir) / "ablations" / name.replace(" ", "_") / f"seed{seed}",
                {**base, "task": "four_rooms", "seed": seed, "device": args.device, **change},
            )
            for name, change in ABLATIONS
            for seed in range(seeds)
        }
        summaries = collect(example, runs, record_paths(runs, args.runs_dir, docs), args.finished_only, command)
        rows = aggregate(summaries)
        text = (
            f"# Ablations: SDS + IQL on four_rooms\n\n`{command}`: {runs_done(summaries, runs)}, "
            f"{counted(seeds, 'seed')}, "
            f"{base['steps']} steps, {base['eval_episodes']} evaluation episodes each, "
            f"{training_time(summaries)}. Success pooled over all seeds' "
            f"episodes [95% Wilson interval], and per seed in seed order; each row changes one setting of "
            f"the default.\n\n"
        )
        text += "| setting | success | per seed |\n|---|---|---|\n"
        (by_name,) = rows.values()
        for name in by_name:
            r = by_name[name]
            low, high = r["pooled_ci95"]
            per_seed = ", ".join(f"{v:.2f}" for v in r["values"])
            text += f"| {name} | {r['mean']:.2f} [{low:.2f}, {high:.2f}] | {per_seed} |\n"
        (docs / "ablations.md").write_text(text)
        print(text)
        return

    mode = MODES[args.mode]
    seeds = args.seeds or mode["seeds"]
    tasks, methods = args.tasks or mode["tasks"], args.methods or mode["methods"]
    # seed-major: a cut-short benchmark still covers every method
    runs = {
        (task, method, seed): (
            Path(args.runs_dir) / mode.get("runs", args.mode) / task / method / f"seed{seed}",
            {**mode["config"], "task": task, "labels": method, "seed": seed, "device": args.device},
        )
        for seed in range(seeds)
        for task in tasks
        for method in methods
    }
    summaries = collect(example, runs, record_paths(runs, args.runs_dir, docs), args.finished_only, command)
    rows = aggregate(summaries)
    name = "results" if args.mode == "quick" else f"results_{args.mode}"
    bars, curves = docs / f"{name}.png", docs / f"{name}_curves.png"
    plot_bars(rows, methods, bars)
    plot_curves(rows, methods, curves)
    (docs / f"{name}.json").write_text(
        json.dumps(
            {
                f"{task}/{test_set}": {
                    m: {
                        k: None if isinstance(v, float) and math.isnan(v) else v for k, v in r.items() if k != "history"
                    }
                    for m, r in by_method.items()
                }
                for (task, test_set), by_method in rows.items()
            },
            indent=1,
        )
    )
    value_maps = ""
    for task in tasks:  # seed 0's SDS values: the picture of value spreading from the goals
        key, picture = (task, "sds", 0), docs / f"{name}_values_{task}.png"
        if key in summaries and (runs[key][0] / "value_maps.png").exists():
            shutil.copy(runs[key][0] / "value_maps.png", picture)
        if key in summaries and picture.exists():  # copied before, when the run came from its record
            value_maps += f"\n![SDS value maps, {task}]({picture.name})\n"
    first = next(iter(summaries.values()))
    if value_maps:
        posture = (
            "at zero velocity" if first["config"].get("robot", "point") == "point" else "in the data's mean posture"
        )
        value_maps = (
            f"\nV(s, c) learned by SDS + IQL (seed 0) over the maze {posture}, one "
            "panel per context; the star is the start. Value spreads out from each "
            "context's goal examples.\n" + value_maps
        )
    cfg = first["config"]
    title = mode.get("title", f"Results: SDS against the paper's baselines ({args.mode} mode)")
    text = (
        f"# {title}\n\n"
        + mode.get("intro", "")
        + f"Produced by `{command}`: {runs_done(summaries, runs)}, whose training and evaluation loops took "
        f"{training_time(summaries)} in all; data loading and reward-model fitting not counted. "
        f"{cfg.get('robot', 'point').capitalize()}Maze_{cfg['maze']}, "
        f"{first['dataset_transitions']:,} {cfg['data_kind']} play transitions recorded here, IQL "
        f"(2x{cfg['hidden']} networks, batch {cfg['batch_size']}, {cfg['steps']:,} steps), "
        f"{counted(seeds, 'seed')}"
        + ("" if len(summaries) == len(runs) else " planned (a cell with fewer finished says how many)")
        + f", {cfg['eval_episodes']} evaluation episodes per seed and test set. "
        f"Each cell: mean success over seeds [95% t-interval over seeds, given from 2 seeds]; the best "
        f"mean in bold (none in a row of zeros). "
        f"The same networks, loss and evaluation for every method; only the replay buffer's "
        f"labelling differs (`examples/sds_maze.py --labels`).\n\n"
        + markdown_table(rows, methods, seeds)
        + f"\n\n![success per method]({bars.name})\n\n![learning curves]({curves.name})\n"
        + value_maps
    )
    (docs / f"{name}.md").write_text(text)
    append_sections(docs)
    print(text)


def append_sections(docs: Path) -> None:
    """End docs/results.md with the tables of the other modes' pages, whichever ran last."""
    quick = docs / "results.md"
    if not quick.exists():
        return
    text = quick.read_text()
    for header, _ in APPENDED:  # keep what precedes the first appended section
        text = text.split(f"\n{header}\n")[0]
    text = text.rstrip("\n")
    for header, mode in APPENDED:
        page = docs / f"results_{mode}.md"
        if page.exists():
            page_text = page.read_text()
            table = "\n".join(line for line in page_text.splitlines() if line.startswith("|"))
            done = re.search(r"Produced by `[^`]*`: (\d+ runs?(?: of \d+)?)", page_text).group(1)
            text += (
                f"\n\n{header}\n\n`python benchmarks/results.py --mode {mode}`, {done}; details and plots in "
                f"[{page.name}]({page.name}).\n\n{table}"
            )
    quick.write_text(text + "\n")


if __name__ == "__main__":
    main()
