"""Builds the benchmark's pages from run records: docs/results*.md and docs/ablations.md, with
their JSON and plots. It trains nothing.

A benchmark is a sweep of ``paper/sds_maze.py`` (``paper/configs/sds_maze/sweep/``):
``python paper/sds_maze.py -m sweep=NAME`` trains its grid, one job per core (or on a
SLURM cluster, docs/sweeps.md), and each finished job writes its record under
``paper/records/NAME/``. This script reads, for each job of the sweep's grid, the record that job
writes (``record_path``), and reports per method and test set the mean and the IQM over seeds
with 95% stratified-bootstrap intervals (``seed_stats``, rliable). Each page says how many of the
grid's runs it holds and which code made them. A record is what it says or the page is refused,
naming the file: any other file in the records folder, a record of other settings than the
sweep plans (all of them, not only the swept ones), of code other than the current one (unless
``--accept-code`` names its version), or of other library versions or play data than the
page's other records.

The statistics are ``seed_stats.py``'s, the tables ``result_tables.py``'s and the plots
``result_plots.py``'s; the pages' prose is in ``paper/templates/`` (``page.md`` and the
paragraphs it holds, ``intro/NAME.md`` for each page's intro), filled in by :func:`render`.

    python paper/results.py            # docs/results.md (and the README's table) from paper/records/quick
    python paper/results.py ablations  # docs/ablations.md
    python paper/results.py language   # docs/results_language.md (with the quick sweep's SDS runs)
    python paper/results.py held_out   # docs/results_held_out.md
    python paper/results.py antmaze    # docs/results_antmaze.md; also full, antmaze_full
    python paper/results.py pilot --accept-code 8533d1b4545d  # from records of that older code
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import functools
import importlib.util
import itertools
import json
import re
import string
import sys
from pathlib import Path

import matplotlib
from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig, OmegaConf
from result_plots import plot_bars, plot_curves
from result_tables import (
    PAPER,
    ablation_table,
    counted,
    improvement_table,
    markdown_table,
    method_table,
    overall_table,
    paper_table,
)
from seed_stats import (
    PLATEAU,
    REPS,
    cell_statistics,
    drifts,
    histories_of,
    interval,
    last_third,
    late_success,
    mean_and_iqm,
    pairwise,
    row_of,
    seed_curves,
    statistics,
    table_rows,
)

from sds_paper.records import code_version, read_record
from torchrl_sds.files import write_bytes_atomically, write_text_atomically
from torchrl_sds.validation import positive_int

matplotlib.use("Agg")

BENCHMARK = Path(__file__).resolve().parent
ROOT = BENCHMARK.parent
SCRIPT = BENCHMARK / "sds_maze.py"
DOCS = ROOT / "docs"
RECORDS = BENCHMARK / "records"
CONFIGS = BENCHMARK / "configs" / "sds_maze"
SWEEPS = CONFIGS / "sweep"
#: The version ``--accept-code`` gives the code of records made before records carried one.
UNVERSIONED = "none"
METHODS = [
    *("sds", "oracle", "context_agnostic", "sds_blind", "rp", "uds_rp", "pds"),
    *("goal_prediction", "goal_prediction_state"),
]
#: Where the pages' prose is: ``page.md`` and the paragraphs it holds, ``intro/<name>.md`` for a page's intro.
TEMPLATES = BENCHMARK / "templates"
# How each sweep's page reads; "intro": its intro's template (intro/NAME.md); "with_runs" adds runs of
# another sweep: (its name, {setting: the values its runs may have}, {setting: value} they stand for on
# this page); "readme": its table is the README's too; "archived": a pilot's page, which the docs list in their
# Archive (its front matter says so)
PAGES = {
    "quick": dict(
        page="results",
        title="SDS against the paper's baselines (quick sweep)",
        intro="quick",
        readme=True,
        with_runs=("quick_ten_seeds", {}, {}),
    ),
    "quick_ten_seeds": dict(records="quick"),  # no page of its own: its runs are the quick page's
    "full": dict(page="results_full", title="SDS against the paper's baselines (full sweep)"),
    "language": dict(
        page="results_language",
        title="SDS with instructions for contexts (language sweep)",
        intro="language",
        with_runs=("quick", {"labels": ("sds",)}, {}),
    ),
    "held_out": dict(
        page="results_held_out",
        title="SDS on an area held out of training (held_out sweep)",
        intro="held_out",
    ),
    "antmaze": dict(page="results_antmaze", title="SDS against the paper's baselines on AntMaze", intro="antmaze"),
    "antmaze_full": dict(
        page="results_antmaze_full", title="SDS against the paper's baselines on AntMaze (full)", intro="antmaze"
    ),
    "ablations": dict(
        page="ablations",
        title="Ablations: SDS + IQL on four_rooms, one setting changed per row",
        intro="ablations",
        with_runs=(
            "quick",
            {"labels": ("sds",), "task": ("four_rooms",), "seed": ("0", "1", "2")},
            {"ablation": "default"},
        ),
    ),
    "pilot": dict(
        page="results_pilot", archived=True, title="Budget pilot: SDS and the oracle labels on four_rooms at 30k steps"
    ),
    "pilot_long": dict(
        page="results_pilot_long", archived=True, title="Budget pilot, longer: the oracle labels at 60k steps"
    ),
    "pilot_original": dict(
        page="results_pilot_original",
        title="Budget pilot on original: SDS and the oracle labels at 120k steps",
        intro="pilot_original",
        archived=True,
    ),
}
#: Seeds each side needs before a claim is judged (the issue's minimum for the main table).
MIN_SEEDS = 5
#: The paper's baselines, which it claims SDS beats (GP in two readings: docs/baselines.md); the oracle labels
#: are its reference, sds_blind is ours.
BASELINES = ("context_agnostic", "rp", "uds_rp", "pds", "goal_prediction", "goal_prediction_state")
#: The front matter of a page the docs list in their Archive (pilots, superseded runs).
ARCHIVED = "---\narchived: true\n---\n"
# sections of docs/results.md copied from other sweeps' pages: (header, sweep)
APPENDED = [
    ("## Instructions as contexts", "language"),
    ("## An area held out of training", "held_out"),
    ("## AntMaze", "antmaze"),
]


def render(template: str, **fields) -> str:
    """The text of ``paper/templates/TEMPLATE.md`` (its last newline aside) with ``fields`` put in its
    ``${name}`` places; a field it names and is not given raises ``KeyError``."""
    text = (TEMPLATES / f"{template}.md").read_text()
    return string.Template(text.removesuffix("\n")).substitute(fields)


def grid(sweep: str) -> list[dict]:
    """The settings of each job of a sweep (``{key: value as text}``), from its ``hydra.sweeper.params``."""
    params = OmegaConf.load(SWEEPS / f"{sweep}.yaml").hydra.sweeper.params
    parser = OverridesParser.create()
    axes = {}
    for key, value in params.items():
        (override,) = parser.parse_overrides([f"{key}={value}"])
        axes[key] = list(override.sweep_string_iterator()) if override.is_sweep_override() else [str(value)]
    return [dict(zip(axes, values)) for values in itertools.product(*axes.values())]


def record_path(sweep: str, job: dict, records: Path = RECORDS) -> Path:
    """Where the job's record goes, as its sweep's yaml names it: the sweep's folder under ``records``, the
    file named by the job's overrides, sorted (hydra's ``job.override_dirname``)."""
    name = ",".join(sorted(f"{k}={v}" for k, v in job.items()))
    return records / PAGES[sweep].get("records", sweep) / f"{name}.json"


def check_folder(records: Path, folder: str) -> None:
    """Refuses (``ValueError``, naming them) the ``.json`` files under ``records / folder`` that no job of the
    sweeps recording there writes: a stray, a copy in a subfolder, a duplicate under another name. A page
    reads each job's own record; any other file there would be taken for one, or hide one."""
    writers = [name for name in PAGES if PAGES[name].get("records", name) == folder]
    planned = {record_path(name, job, records) for name in writers for job in grid(name)}
    strays = sorted(path for path in (records / folder).rglob("*.json") if path not in planned)
    if strays:
        raise ValueError(
            f"{records / folder} holds {counted(len(strays), 'file')} that no job of the "
            f"{listed(writers)} sweep{'s' if len(writers) > 1 else ''} writes: {named_files(strays)}. A page reads "
            f"each job's own record, {records / folder}/<its overrides, sorted>.json: move these out of "
            f"{records / folder} (an older run's records: into a folder of their own under {records}) or delete them."
        )


def named_files(paths: list[Path], most: int = 5) -> str:
    """The files, the first ``most`` named and the rest counted."""
    shown = ", ".join(map(str, paths[:most]))
    return shown + (f" and {len(paths) - most} more" if len(paths) > most else "")


@functools.cache
def maze_script():
    """paper/sds_maze.py as a module (loaded once): its ``Config``, which loading it registers as the
    schema of its hydra config, and its ``NOT_LEARNED``."""
    loaded = sys.modules.get(SCRIPT.stem)
    if loaded is not None and Path(getattr(loaded, "__file__", "")).resolve() == SCRIPT:
        return loaded
    spec = importlib.util.spec_from_file_location(SCRIPT.stem, SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # where dataclasses look their module up
    spec.loader.exec_module(module)
    return module


@functools.cache
def composed(sweep: str, groups: tuple = ()) -> DictConfig:
    """paper/sds_maze.py's config as hydra composes it for a job of ``sweep`` with the config groups'
    options ``groups`` (``((group, option), ...)``, e.g. an ablation)."""
    maze_script()
    with initialize_config_dir(str(CONFIGS), version_base=None):
        return compose("config", overrides=[f"sweep={sweep}", *(f"{k}={v}" for k, v in groups)])


def planned_config(sweep: str, job: dict) -> dict:
    """The settings that ``sweep`` plans for ``job`` (``{key: value as text}``, of its grid), as a record's
    ``config`` holds them, but for those that do not change what a run learned (paper/sds_maze.py's
    ``NOT_LEARNED``): the sweep's config composed with the job's overrides."""
    script = maze_script()
    fields = {field.name for field in dataclasses.fields(script.Config)}
    config = copy.deepcopy(composed(sweep, tuple((k, v) for k, v in job.items() if k not in fields)))
    for key, value in job.items():
        if key in fields:
            OmegaConf.update(config, key, value)  # typed by the schema, as hydra types an override
    return {key: config[key] for key in config if key not in script.NOT_LEARNED}


def differing(record: dict, planned: dict) -> list[str]:
    """The record's settings that are not ``planned`` (:func:`planned_config`), as ``name: value, planned value``;
    those that do not change what a run learned are left out."""
    recorded = {k: v for k, v in record["config"].items() if k not in maze_script().NOT_LEARNED}
    keys = [*planned, *sorted(set(recorded) - set(planned))]
    return [
        f"{key}: {recorded.get(key, 'not recorded')}, planned {planned.get(key, 'no such setting')}"
        for key in keys
        if key not in recorded or key not in planned or recorded[key] != planned[key]
    ]


def code_of(record: dict) -> str:
    """The version of the code that made ``record``; :data:`UNVERSIONED` where it carries none."""
    return record.get("code", UNVERSIONED)


def check_code(path: Path, record: dict, sweep: str, accepted=()) -> None:
    """Refuses (``ValueError``) the record at ``path`` unless the current code of its labelling or a version in
    ``accepted`` made it: a page plans the current code's runs, and says which older code it accepted."""
    labelling = record["config"].get("labels")
    code, current = code_of(record), current_code(labelling)
    if code == current or code in accepted:
        return
    made_by = f"code `{code}`" if code != UNVERSIONED else "code from before records carried a version"
    raise ValueError(
        f"{path} was made by {made_by}, not by the current code of the {labelling} labelling, `{current}` "
        f"(sds_paper.records.code_version): rerun the sweep to retrain it (`python paper/sds_maze.py -m "
        f"sweep={sweep}`, docs/sweeps.md), or pass `--accept-code {code}` to build the page from records of "
        "that code version."
    )


def check_settings(path: Path, record: dict, sweep: str, job: dict) -> None:
    """Refuses (``ValueError``, naming the settings) the record at ``path`` if its settings are not those
    ``sweep`` plans for ``job`` (:func:`planned_config`), the swept ones or any other."""
    wrong = differing(record, planned_config(sweep, job))
    if wrong:
        raise ValueError(
            f"{path} holds a run of other settings than the {sweep} sweep plans for its job: {'; '.join(wrong)}. "
            f"A page holds only runs of its planned settings: delete it (the sweep trains the job again) or move it "
            f"out of {path.parent}."
        )


def check_provenance(records: dict[Path, dict]) -> None:
    """Refuses (``ValueError``, naming the files and versions) the records of one page, ``{path: record}``,
    where those that carry their library versions (``libraries``) do not all carry the same, or those of
    one dataset id carry different digests of its manifest (``dataset_sha256``). Records made before
    records carried them are left to :func:`code_note` to count."""

    def disagreement(values: dict[Path, object]) -> str:  # each value, with the files that have it
        by_value = {}
        for path, value in values.items():
            by_value.setdefault(value, []).append(path)
        return " against ".join(f"{value} ({named_files(paths)})" for value, paths in by_value.items())

    carrying = {path: record["libraries"] for path, record in records.items() if "libraries" in record}
    if len({json.dumps(libraries, sort_keys=True) for libraries in carrying.values()}) > 1:
        names = sorted({name for libraries in carrying.values() for name in libraries})
        shown = lambda libraries, name: libraries.get(name, "not recorded")  # noqa: E731
        lines = [
            f"{name} {disagreement({p: shown(libraries, name) for p, libraries in carrying.items()})}"
            for name in names
            if len({shown(libraries, name) for libraries in carrying.values()}) > 1
        ]
        raise ValueError(
            f"The page's records were made with different library versions: {'; '.join(lines)}. A page compares "
            "runs of the same libraries: rerun the jobs of the other versions (delete their records, then run the "
            "sweep) or move their records out of the sweep's records folder."
        )
    digests = {}
    for path, record in records.items():
        if "dataset_sha256" in record:
            digests.setdefault(record.get("dataset"), {})[path] = record["dataset_sha256"]
    for dataset, by_path in digests.items():
        if len(set(by_path.values())) > 1:
            raise ValueError(
                f"The page's records of the dataset {dataset} were made from different data, its manifest's sha256 "
                f"{disagreement(by_path)}. A page compares runs of the same data: rerun the jobs of the other data "
                "(delete their records, then run the sweep) or move their records out of the sweep's records folder."
            )


def load(records: Path, sweep: str, jobs: list[dict], accepted=()) -> dict[tuple, tuple[Path, dict]]:
    """``{job: (path, record)}`` for the ``jobs`` (``tuple(job.items())``) of ``sweep`` recorded under ``records``,
    each read from its own file (:func:`record_path`); refused (``ValueError`` naming the file) where the file
    is not a record (``read_record``), neither the current code nor ``accepted`` code made it, or its settings
    are not the planned ones."""
    found = {}
    paths = {record_path(sweep, job, records): job for job in jobs}
    for path, job in sorted(paths.items(), key=lambda item: item[0]):  # a page's rows in its files' order
        if not path.exists():
            continue
        record = read_record(path)
        check_code(path, record, sweep, accepted)
        check_settings(path, record, sweep, job)
        found[tuple(job.items())] = path, record
    return found


def collect(sweep: str, records_dir: Path, accept_code=()) -> tuple[dict, int]:
    """The page's records, ``{job: record}``, and how many jobs its grid (and the runs it adds) plan.

    Each folder the page reads is checked first (:func:`check_folder`), and its records as they are read
    (:func:`load`, with ``accept_code``, the older code versions accepted) and together
    (:func:`check_provenance`). No records when the sweep itself has none: the runs a page adds only stand
    beside the sweep's own.
    """
    jobs, standing = {sweep: grid(sweep)}, {}
    extra = PAGES[sweep].get("with_runs")
    if extra is not None:
        other, values, standing = extra
        jobs[other] = [job for job in grid(other) if all(job.get(k) in v for k, v in values.items())]
    for folder in dict.fromkeys(PAGES[name].get("records", name) for name in jobs):
        check_folder(records_dir, folder)
    keys = list(jobs[sweep][0])
    planned_count = sum(map(len, jobs.values()))
    records, read = {}, {}
    for name, planned in jobs.items():
        found = load(records_dir, name, planned, accept_code)
        if name == sweep and not found:
            return {}, planned_count
        read.update(found.values())
        found = {job: record for job, (_, record) in found.items()}
        if name != sweep:  # named as this page's jobs: its swept settings, with the values the runs stand for
            found = {
                tuple((k, v) for k, v in {**dict(job), **standing}.items() if k in keys): r for job, r in found.items()
            }
        records.update(found)
    check_provenance(read)
    return records, planned_count


@functools.cache
def current_code(labelling: str | None) -> str:
    """The current code's version for runs of ``labelling`` (``sds_paper.records.code_version``)."""
    return code_version(SCRIPT, labelling=labelling)


def code_note(records: dict) -> str:
    """Which code made the records: all the current code (a version per labelling), or how many records each
    accepted older version made; and how many records carry no library versions or dataset digest."""
    labels_of = {job: record["config"].get("labels") for job, record in records.items()}
    older = [code_of(r) for job, r in records.items() if r.get("code") != current_code(labels_of[job])]
    if not older:
        versions = ", ".join(f"{name} `{current_code(name)}`" for name in dict.fromkeys(labels_of.values()))
        note = f"All made by the current code (`sds_paper.records.code_version`, per labelling: {versions})."
    else:
        made = {v: older.count(v) for v in sorted(set(older), key=lambda v: (v == UNVERSIONED, v))}
        which = ", ".join(
            f"{count} by " + (f"`{v}`" if v != UNVERSIONED else "code from before records carried a version")
            for v, count in made.items()
        )
        note = (
            f"{len(older)} of {len(records)} made by older code, accepted by `--accept-code` ({which}): "
            "their numbers are that code's; rerunning the sweep retrains them."
        )
    lacking = sum(not {"libraries", "dataset_sha256"} <= set(r) for r in records.values())
    if lacking:
        note += (
            f" {lacking} of {counted(len(records), 'record')} do not record their library versions or dataset "
            "digest (made before records carried them)."
        )
    return note


def training_time(records: dict) -> str:
    """How long the runs' training loops (evaluations included) took, summed over runs, and where."""
    minutes = sum(r["train_seconds"] for r in records.values()) / 60
    devices = sorted({r["config"].get("device", "cpu") for r in records.values()})
    if devices == ["cpu"]:
        return f"{minutes:.0f} CPU-core minutes"
    return f"{minutes:.0f} minutes (networks on " + ", ".join(f"`{d}`" for d in devices) + ")"


def improvement_text(c: str, better: dict, seeds: dict) -> str:
    """``P(sds > c)`` with its interval and the seeds on each side."""
    p, (low, high) = better[c]
    return f"P(sds > {c}) = {p:.2f} [{low:.2f}, {high:.2f}], {seeds['sds']} and {seeds[c]} seeds"


def listed(items: list[str]) -> str:
    """``a``, ``a and b``, ``a, b and c``."""
    return " and ".join(filter(None, [", ".join(items[:-1]), items[-1]]))


def side(interval: tuple[float, float], level: float = 0.5) -> str:
    """Where an interval lies from ``level``: ``"above"``, ``"below"``, or ``"tied"`` where it holds it.
    By an interval of P(sds > it), where SDS stands against it."""
    low, high = interval
    return "above" if low > level else "below" if high < level else "tied"


def judged_places(cells: dict, better: dict, stats: dict, columns: list[str]) -> list[tuple[str, dict, dict]]:
    """``[(where, {column: (P(sds > it), [low, high])}, {column: seeds})]`` from the per-cell ``better`` of
    :func:`pairwise` and ``stats`` of :func:`statistics`: the aggregate over the cells every method has
    (where there are two or more), then each cell."""
    places = [
        (f"on {' / '.join(key)}", by_column, {c: len(cells[key][c]) for c in ["sds", *by_column]})
        for key, by_column in better.items()
    ]
    if len(stats["overall_cells"]) > 1 and columns[0] == "sds":
        overall = stats["overall_better"]
        seeds = {c: len(stats["overall_scores"][c]) for c in ["sds", *overall]}
        places.insert(0, (f"over the {len(stats['overall_cells'])} cells every method has", overall, seeds))
    return places


#: How a comparison's side of 0.5 (:func:`side`) reads in a sentence about the method.
WORDS = {"above": "above it", "tied": "tied with it", "below": "below it"}


def late_check(final: list[tuple[str, dict, dict]], late: list[tuple[str, dict, dict]]) -> str:
    """Whether judging the claims on the last-third averages instead of the final evaluation moves any of
    them: each place and baseline (or the oracle labels) judged both ways (5 seeds a side) whose side of 0.5
    differs."""
    late_by_place = {where: (better, seeds) for where, better, seeds in late}
    judged, moved = 0, []
    for where, better, seeds in final:
        late_better, late_seeds = late_by_place.get(where, ({}, {}))
        for c in (c for c in better if c in (*BASELINES, "oracle")):
            if c not in late_better or min(seeds["sds"], seeds[c], late_seeds["sds"], late_seeds[c]) < MIN_SEEDS:
                continue
            judged += 1
            before, after = side(better[c][1]), side(late_better[c][1])
            if before != after:
                moved.append(
                    f"{where}, against {c}: SDS {WORDS[before]} at the final evaluation, {WORDS[after]} on the "
                    f"late averages ({improvement_text(c, late_better, late_seeds)})"
                )
    if not judged:
        return ""
    if not moved:
        outcome = f"all {judged} stand as judged on the final evaluation."
    else:
        outcome = f"{len(moved)} of {judged} move:\n\n" + "\n".join(f"- {line}." for line in moved)
    return "\n\n" + render("late_check", outcome=outcome)


def verdicts(judged_where: list[tuple[str, dict, dict]]) -> str:
    """One sentence per claim of the paper and place (a cell, or the aggregate over cells): whether the
    intervals support it, and which decides it. ``judged_where`` holds ``(where, {column: (P(sds > it),
    [low, high])}, {column: seeds})`` per place."""
    lines, unjudged = [], []
    for where, better, seeds in judged_where:
        probability = functools.partial(improvement_text, better=better, seeds=seeds)
        # a bootstrap over fewer seeds is too coarse to decide anything
        judged = [c for c in better if min(seeds["sds"], seeds[c]) >= MIN_SEEDS]
        too_few = [c for c in better if c not in judged]
        if too_few:
            unjudged.append(f"{where}, " + ", ".join(too_few))
        present = [c for c in BASELINES if c in judged]
        if present:
            above, tied, below = ([c for c in present if side(better[c][1]) == s] for s in ("above", "tied", "below"))
            groups = [("supported against", above), ("undecided against", tied), ("contradicted by", below)]
            parts = [
                f"{verdict} " + listed([f"{c} ({probability(c)})" for c in group]) for verdict, group in groups if group
            ]
            lines.append(f"- **SDS above each baseline**, {where}: " + "; ".join(parts) + ".")
        if "oracle" in judged:
            found = side(better["oracle"][1])
            verdict = (
                "consistent with it: the interval holds 0.5 (a tie), which does not show them equal"
                if found == "tied"
                else f"contradicted: SDS is {found} the oracle labels"
            )
            lines.append(f"- **SDS level with the oracle labels**, {where}: {verdict} ({probability('oracle')}).")
    if unjudged:
        lines.append(f"- Not judged, fewer than {MIN_SEEDS} seeds on a side: " + "; ".join(unjudged) + ".")
    return "\n".join(lines)


def plateau_note(records: dict, cells: dict, column: str, columns: list[str], reps: int) -> str:
    """Two tables over the evaluations of the last third of training: how far each mean curve moves
    (max - min), and how far it drifts (:func:`drifts`, mean over seeds with its interval)."""
    moves, drift = {}, {}
    for row, test_set in cells:
        for c in columns:
            histories = histories_of(records, column, c, row)
            if histories:
                steps, values = seed_curves(histories, test_set)
                last = values.mean(0)[last_third(steps)]
                moves[(row, test_set, c)] = (max(last) - min(last), len(steps))
                if len(last) > 1:  # a line needs two evaluations
                    drift[(row, test_set, c)] = mean_and_iqm({c: drifts(steps, values)[:, None]}, reps=reps)[c]
    if not moves:
        return ""
    flat = [key for key, (move, _) in moves.items() if move < PLATEAU]

    def printed(value: float) -> float:
        return round(value, 2) + 0.0  # + 0.0 turns -0.0 into 0.0: no "-0.00"

    def heading(d: dict) -> str:
        """``"above"`` (rising) or ``"below"`` (falling) where the interval, as printed, lies off 0 and the drift
        is at least the plateau's size; ``"tied"`` (level) otherwise."""
        if d["mean_ci"] is None or abs(printed(d["mean"])) < PLATEAU:
            return "tied"
        return side([printed(bound) for bound in d["mean_ci"]], level=0.0)

    drifting = {way: [key for key, d in drift.items() if heading(d) == way] for way in ("above", "below")}
    points = min(n for _, n in moves.values())

    def drift_of(key: tuple) -> str:
        if key not in drift:
            return "-"
        mean, ci = drift[key]["mean"], drift[key]["mean_ci"]
        return interval(printed(mean), ci and [printed(bound) for bound in ci])

    def table(value_of) -> str:
        kind = "ablation" if column == "ablation" else "method"
        return method_table(
            list(cells), columns, lambda key, c: value_of((*key, c)) if (*key, c) in moves else "-", kind
        )

    def named(keys: list) -> str:
        curves = [f"{c} on {row} / {test_set} ({drift_of((row, test_set, c))})" for row, test_set, c in keys]
        return listed(curves) if curves else "none"

    return "\n\n" + render(
        "plateau",
        points=points,
        flat=len(flat),
        curves=len(moves),
        plateau=PLATEAU,
        moves_table=table(lambda key: f"{moves[key][0]:.2f}"),
        drifting=sum(map(len, drifting.values())),
        drifts=len(drift),
        rising=named(drifting["above"]),
        falling=named(drifting["below"]),
        drift_table=table(drift_of),
    )


def speed_note(records: dict) -> str:
    """Gradient steps per second of each run's loop, its evaluations included, and the CPU-hours in all."""
    rates = sorted(r["config"]["steps"] / r["train_seconds"] for r in records.values() if r["train_seconds"])
    hours = sum(r["train_seconds"] for r in records.values()) / 3600
    if not rates:
        return ""
    return " " + render("speed", slowest=f"{rates[0]:.0f}", fastest=f"{rates[-1]:.0f}", hours=f"{hours:.1f}")


def context_blind(records: dict, column: str) -> dict:
    """``{(row, test_set): success}`` of the play behaviour, pooled over the row's runs (it is one behaviour)."""
    pooled = {}
    for job, record in records.items():
        for test_set, success in record["context_blind_success"].items():
            pooled.setdefault((row_of(job, record, column), test_set), []).append(success)
    return {key: sum(values) / len(values) for key, values in pooled.items()}


def build(
    sweep: str,
    records_dir: Path,
    docs: Path,
    reps: int = REPS,
    readme: Path | None = None,
    accept_code: tuple[str, ...] = (),
) -> str:
    """Writes the sweep's page, its JSON and plots under ``docs``, and its table into ``readme`` if
    the page is the README's; returns the page's text.

    The page holds the records of its planned runs alone (:func:`collect`): each job's own file, of the
    settings the sweep plans, made by the current code or by an older version in ``accept_code``; any
    other is refused (``ValueError`` naming the file) before anything is written."""
    page = PAGES[sweep]
    readme = readme if page.get("readme") else None
    if readme is not None:
        readme_with_table(readme, "")  # a README without its table lines is refused before anything is written
    records, planned = collect(sweep, records_dir, tuple(accept_code))
    if not records:
        raise SystemExit(f"no record of the {sweep} sweep under {records_dir}: run it first (docs/sweeps.md)")
    jobs = grid(sweep)
    column = "labels" if "labels" in jobs[0] else "ablation"
    columns = list(dict.fromkeys(v for job in (*jobs, *map(dict, records)) for k, v in job.items() if k == column))
    if column == "labels":
        columns.sort(key=lambda m: METHODS.index(m) if m in METHODS else len(METHODS))
    seeds = len({job["seed"] for job in jobs})
    cells, late = table_rows(records, column), table_rows(records, column, late_success)
    # the aggregate covers the sweep's own rows: rows added from another sweep stand beside them
    own_rows = {row_of(job, r, column) for job, r in records.items() if dict(job) in jobs}
    added_rows = sorted({key[0] for key in cells} - own_rows)
    stats = statistics(cells, columns, reps, rows=own_rows)
    judging = column == "labels" and "sds" in columns and len(columns) > 1  # a page of SDS alone ranks nothing
    if judging:  # the claims, judged on the final evaluation and, as a check, on the late averages
        late_stats = statistics(late, columns, reps, rows=own_rows)
        better = pairwise(cells, columns, reps)
        places = judged_places(cells, better, stats, columns)
        late_places = judged_places(late, pairwise(late, columns, reps), late_stats, columns)
    else:
        late_stats = {"cells": cell_statistics(late, columns, reps)}
    name, command = page["page"], f"python paper/sds_maze.py -m sweep={sweep}"
    bars, curves = docs / f"{name}.png", docs / f"{name}_curves.png"
    blind = context_blind(records, column)
    plot_bars(cells, stats, columns, blind, bars)
    plot_curves(records, cells, column, columns, curves)

    def by_cell(cells: dict, stats: dict) -> dict:
        return {
            " / ".join(key): {
                c: {"per_seed": by_column[c], **stats["cells"][key][c]} for c in columns if c in by_column
            }
            for key, by_column in cells.items()
        }

    write_text_atomically(
        docs / f"{name}.json",
        json.dumps(
            by_cell(cells, stats)
            | {"overall": stats["overall"], "overall_cells": [" / ".join(key) for key in stats["overall_cells"]]}
            | {"late_average": by_cell(late, late_stats)},
            indent=1,
        ),
    )
    first = next(iter(records.values()))
    cfg = first["config"]
    done = counted(len(records), "run") + ("" if len(records) == planned else f" of {planned} planned")

    def table_of(cells: dict, stats: dict) -> str:
        return (
            markdown_table(cells, stats, columns, seeds)
            if column == "labels"
            else ablation_table(cells, stats, columns)
        )

    table = table_of(cells, stats)
    overall = ""
    if column == "labels" and len(stats["overall_cells"]) > 1:
        added = (
            f"; not the rows added from the {page['with_runs'][0]} sweep, {listed(added_rows)}" if added_rows else ""
        )
        versus = f", and the probability that {columns[0]} beats each" if len(stats["overall"]) > 1 else ""
        overall = "\n\n" + render(
            "overall",
            cells=", ".join(" / ".join(key) for key in stats["overall_cells"]),
            added=added,
            versus=versus,
            table=overall_table(stats, columns),
        )
    text = render(
        "page",
        front_matter=ARCHIVED + "\n" if page.get("archived") else "",
        title=page["title"],
        intro=render(f"intro/{page['intro']}") + "\n\n" if "intro" in page else "",
        command=command,
        sweep=sweep,
        done=done,
        training_time=training_time(records),
        code_note=code_note(records),
        setting=f"{cfg.get('robot', 'point').capitalize()}Maze_{cfg['maze']}",
        transitions=f"{first['dataset_transitions']:,}",
        data_kind=cfg["data_kind"],
        loss=cfg["loss"].upper(),
        depth=cfg.get("depth", 2),
        hidden=cfg["hidden"],
        batch_size=cfg["batch_size"],
        steps=f"{cfg['steps']:,}",
        seeds=counted(seeds, "seed"),
        eval_episodes=cfg["eval_episodes"],
        best=", the best mean in bold" if len(columns) > 1 else "",
        table=table,
        overall=overall,
        claims=claims_section(cells, better, places, columns) if judging else "",
        ratio=ratio_claim(cells, columns, reps) if column == "ablation" else "",
        blind=", ".join(f"{' / '.join(key)} {value:.2f}" for key, value in blind.items()),
        speed=speed_note(records),
        plateau=plateau_note(records, cells, column, columns, reps),
        late_table=table_of(late, late_stats),
        late_check=late_check(places, late_places) if judging else "",
        bars=bars.name,
        curves=curves.name,
        value_maps=value_maps(records, docs, name),
    )
    write_text_atomically(docs / f"{name}.md", text)
    append_sections(docs)
    if readme is not None:
        write_text_atomically(readme, readme_with_table(readme, table))
    return text


#: The lines around the README's copy of the quick sweep's table.
README_TABLE = (
    "<!-- the quick sweep's table, written by python paper/results.py -->",
    "<!-- end of the quick sweep's table -->",
)


def readme_with_table(readme: Path, table: str) -> str:
    """The README's text with ``table`` between its two table lines; refused if it lacks them."""
    start, end = README_TABLE
    text = readme.read_text()
    if text.count(start) != 1 or text.count(end) != 1 or text.index(start) > text.index(end):
        raise SystemExit(f"{readme} needs the line {start!r}, then {end!r}, once each, around its results table")
    head, rest = text.split(start)
    return f"{head}{start}\n{table}\n{end}{rest.split(end)[1]}"


#: The paper's ratio ablation (success %, original AntMaze): the share of fictitious rows per batch.
PAPER_RATIOS = {0.1: 69.5, 0.3: 68.9, 0.5: 70.8, 0.7: 64.9, 0.9: 62.1}


def ratio_claim(cells: dict, columns: list[str], reps: int) -> str:
    """The ratio ablation's shape (flat from 0.1 to 0.5, lower at 0.7 and 0.9), judged against the default 0.5."""
    ratios = [c for c in columns if c.startswith("fictitious_ratio_")]
    better = pairwise(cells, ["default", *ratios], reps, reference="default")
    lines = []
    for key, by_column in better.items():
        judged = []
        for c in ratios:
            if c not in by_column:
                continue
            p, (low, high) = by_column[c]
            lower = float(c.rsplit("_", 1)[1]) > 0.5  # the paper's shape: lower above 0.5, level below
            expected = "below 0.5's" if lower else "level with 0.5's"
            # side() is where the default stands against this ratio; the ratio stands on the other side
            found, fits = {
                "above": ("below", lower),
                "below": ("above", False),
                "tied": ("not separated from", not lower),
            }[side((low, high))]
            judged.append(
                f"{c.rsplit('_', 1)[1]} is {found} 0.5 (P(0.5 > it) = {p:.2f} [{low:.2f}, {high:.2f}]; "
                f"the paper: {expected}, {'as here' if fits else 'not as here'})"
            )
        if judged:
            lines.append(f"- **The ratio ablation's shape**, {' / '.join(key)}: " + "; ".join(judged) + ".")
    if not lines:
        return ""
    paper = ", ".join(f"{ratio}: {value}" for ratio, value in PAPER_RATIOS.items())
    return "\n\n" + render("ratio", paper=paper, lines="\n".join(lines))


def claims_section(cells: dict, better: dict, judged_where: list[tuple[str, dict, dict]], columns: list[str]) -> str:
    """The probability that SDS beats each method per cell (``better``, of :func:`pairwise`), the paper's
    claims judged by it at each of :func:`judged_places`, the paper's numbers."""
    text = ""
    if better:
        text += "\n\n" + render("improvement", table=improvement_table(better, columns))
        text += "\n\n" + render("claims", verdicts=verdicts(judged_where))
    if any(key in PAPER for key in cells):
        text += "\n\n" + render("paper_numbers", table=paper_table(cells, columns))
    return text


def value_maps(records: dict, docs: Path, name: str) -> str:
    """Seed 0's SDS value maps (copied from its run's folder where that is here) as page lines."""
    lines = ""
    for job, record in records.items():
        settings = dict(job)
        if settings.get("labels") != "sds" or settings.get("seed") != "0":
            continue
        task = record["config"]["task"]
        picture, made = docs / f"{name}_values_{task}.png", Path(record["config"]["output_dir"]) / "value_maps.png"
        if made.exists():
            write_bytes_atomically(picture, made.read_bytes())
        if picture.exists():
            lines += f"\n![SDS value maps, {task}]({picture.name})\n"
    if not lines:
        return ""
    return "\n" + render("value_maps", lines=lines)


def append_sections(docs: Path) -> None:
    """End docs/results.md with the tables of the other sweeps' pages, whichever was built last."""
    quick = docs / "results.md"
    if not quick.exists():
        return
    text = quick.read_text()
    for header, _ in APPENDED:  # keep what precedes the first appended section
        text = text.split(f"\n{header}\n")[0]
    text = text.rstrip("\n")
    for header, sweep in APPENDED:
        page = docs / f"{PAGES[sweep]['page']}.md"
        page_text = page.read_text() if page.exists() else ""
        # an archived page (superseded runs, which the docs keep in their Archive) is not a current result
        if page_text and not page_text.startswith(ARCHIVED):
            table = page_text.split("\n\n|", 1)[1].split("\n\n", 1)[0] if "\n\n|" in page_text else ""
            done = re.search(r"`: (\d+ runs?(?: of \d+ planned)?)", page_text)
            # a page kept as older task definitions made it says so first; its copied table says so too
            kept = re.search(r"\n\n(\*\*Made before [^\n]*(?:\n[^\n]+)*)", page_text)
            text += (
                f"\n\n{header}\n\n`python paper/sds_maze.py -m sweep={sweep}`"
                + (f", {done.group(1)}" if done else "")
                + f"; details and plots in [{page.name}]({page.name}).\n\n"
                + (f"{kept.group(1)}\n\n" if kept else "")
                + f"|{table}"
            )
    write_text_atomically(quick, text + "\n")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sweep", nargs="?", default="quick", choices=[name for name in PAGES if "page" in PAGES[name]])
    parser.add_argument("--records", type=Path, default=RECORDS, help="where the sweeps' records are")
    parser.add_argument("--docs", type=Path, default=DOCS, help="where the pages are written")
    parser.add_argument(
        "--readme",
        type=Path,
        help="the README that shows the quick sweep's table (default: the repository's, with --docs's default)",
    )
    parser.add_argument("--reps", type=positive_int, default=REPS, help="bootstrap resamples per interval")
    parser.add_argument(
        "--accept-code",
        action="append",
        default=[],
        metavar="VERSION[,VERSION]",
        help="build the page from records of these older code versions too (sds_paper.records.code_version; "
        f"{UNVERSIONED!r}: records from before records carried one), which its code note counts; repeatable",
    )
    args = parser.parse_args(argv)
    readme = args.readme or (ROOT / "README.md" if args.docs.resolve() == DOCS else None)  # other docs: --readme
    accepted = tuple(v.strip() for values in args.accept_code for v in values.split(",") if v.strip())
    print(build(args.sweep, args.records, args.docs, args.reps, readme=readme, accept_code=accepted))


if __name__ == "__main__":
    main()
