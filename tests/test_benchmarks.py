"""Sweeps of paper/sds_maze.py (hydra multiruns) and paper/results.py, which builds the
pages from the runs' records."""

from __future__ import annotations

import functools
import importlib
import itertools
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import load_script

from sds_paper.records import code_version, write_record

ROOT = Path(__file__).parents[1]
TINY = dict(
    maze="UMaze",
    data_size="tiny",
    goal_source="oracle",
    steps=10,
    batch_size=32,
    hidden=32,
    eval_every=5,
    eval_episodes=2,
    checkpoint_every=10,
    reward_model_steps=5,
    compile=False,  # the sweep compiles its long runs; ten steps do not pay for it
)


@functools.cache
def results_script():
    """paper/results.py, loaded once: the fixtures, lanes and :func:`record` share it."""
    return load_script("paper/results.py")


@pytest.fixture(scope="module")
def results():
    return results_script()


@pytest.fixture(scope="module")
def result_tables():
    results_script()  # puts paper/ on the path
    return importlib.import_module("result_tables")


@pytest.fixture(scope="module")
def result_plots():
    results_script()
    return importlib.import_module("result_plots")


@pytest.fixture(scope="module")
def seed_stats():
    results_script()
    return importlib.import_module("seed_stats")


@pytest.fixture(scope="module")
def rekey():
    results_script()  # the module rekey imports
    return load_script("paper/rekey.py")


@pytest.fixture(scope="module")
def lanes():
    results_script()  # the module lanes imports
    return load_script("paper/lanes.py")


def multirun(tmp_path: Path, *overrides: str) -> subprocess.CompletedProcess:
    """A multirun of the quick sweep on the tiny data, two jobs at a time, recorded under tmp_path/records."""
    settings = [f"{key}={value}" for key, value in TINY.items()]
    where = [
        f"data_root={tmp_path / 'minari'}",
        f"output_dir={tmp_path / 'runs'}",
        f"record={tmp_path / 'records' / 'quick'}/${{hydra:job.override_dirname}}.json",
        "hydra.launcher.n_jobs=2",
    ]
    command = [sys.executable, str(ROOT / "paper" / "sds_maze.py"), "-m", "sweep=quick", *settings, *where]
    done = subprocess.run([*command, *overrides], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    return done


def test_a_multirun_records_each_job_returns_at_once_when_rerun_and_its_page_is_built(
    results, lanes, tmp_path, monkeypatch
):
    multirun(tmp_path, "seed=0,1", "task=four_rooms", "labels=sds,oracle")
    records = sorted((tmp_path / "records" / "quick").glob("*.json"))
    assert len(records) == 4
    for path in records:
        record = json.loads(path.read_text())
        assert record["code"] == code_version(ROOT / "paper" / "sds_maze.py", labelling=record["config"]["labels"])
        assert record["command"].startswith("python paper/sds_maze.py -m ") and "sweep=quick" in record["command"]
        assert record["config"]["steps"] == 10 and 0.0 <= record["success"]["other_rooms"] <= 1.0
        # each job has its own folder, named by its overrides (how it runs and where are left out)
        run = tmp_path / "runs" / path.stem
        assert (run / "summary.json").exists() and (run / ".hydra" / "overrides.yaml").exists()
        assert "data_root" not in path.stem and f"seed={record['config']['seed']}" in path.stem
        # named as paper/lanes.py finds it: by the settings that change what is learned
        job = {key: str(record["config"][key]) for key in ("seed", "task", "labels", *TINY) if key != "compile"}
        assert lanes.record_path("quick", job, tmp_path / "records") == path and lanes.recorded(path)
    # a rerun, as after an interruption: every job finds its record and trains nothing
    again = multirun(tmp_path, "seed=0,1", "task=four_rooms", "labels=sds,oracle")
    assert again.stdout.count("finished: ") == 4 and "sds + iql" not in again.stderr
    assert sorted((tmp_path / "records" / "quick").glob("*.json")) == records

    # the page reads each job's own record, of the settings the quick sweep plans: its yaml sets the others, so
    # its records are named by the swept settings alone. Here the page plans this multirun's tiny settings and
    # reads its records under those names.
    planned, tiny = results.planned_config, {**TINY, "data_root": str(tmp_path / "minari")}
    tiny = {key: value for key, value in tiny.items() if key != "compile"}
    monkeypatch.setattr(results, "planned_config", lambda sweep, job: {**planned(sweep, job), **tiny})
    for path in records:
        config = json.loads(path.read_text())["config"]
        job = {key: str(config[key]) for key in ("seed", "task", "labels")}
        results.record_path("quick", job, tmp_path / "page_records").parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(path, results.record_path("quick", job, tmp_path / "page_records"))
    with pytest.raises(ValueError, match="that no job of the quick and quick_ten_seeds sweeps writes"):
        results.build("quick", tmp_path / "records", tmp_path)  # named by other settings: not the quick grid's
    results.main(["quick", "--records", str(tmp_path / "page_records"), "--docs", str(tmp_path), "--reps", "200"])
    text = by_cell((tmp_path / "results.md").read_text())
    assert "4 runs of 180 planned" in text and "All made by the current code" in text  # quick's 135, with 45 seeds more
    row = results_row(text, "four_rooms / other_rooms")
    cells = [cell.strip() for cell in row.split("|")[2:-1]]
    assert cells[0].strip("*").endswith("(2 seeds)") and cells[0].count("[") == 1  # sds: interval over 2 seeds
    assert cells[2:] == ["-"] * 7  # the methods not run
    page = json.loads((tmp_path / "results.json").read_text())
    assert sorted(page["four_rooms / other_rooms"]["sds"]["per_seed"]) == ["0", "1"]
    for picture in ("results.png", "results_curves.png"):
        assert (tmp_path / picture).stat().st_size > 10_000


def by_cell(text: str) -> str:
    """A page with each of its tables of a row per method (or ablation) written as a row per task / test
    set, the way these tests read a cell's values: ``| cell | first method's | second's | ... |``."""
    lines, out = text.splitlines(), []
    i = 0
    while i < len(lines):
        header = [cell.strip() for cell in lines[i].strip("|").split("|")]
        if header[0] in ("method", "ablation") and len(header) > 1 and all(" / " in cell for cell in header[1:]):
            j = i + 2
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            rows = [[cell.strip() for cell in line.strip("|").split("|")] for line in lines[i + 2 : j]]
            out += ["| task / test set | " + " | ".join(row[0] for row in rows) + " |", "|---|" + "---|" * len(rows)]
            out += [f"| {cell} | " + " | ".join(row[k] for row in rows) + " |" for k, cell in enumerate(header[1:], 1)]
            i = j
            continue
        out.append(lines[i])
        i += 1
    return "\n".join(out)


def results_row(text: str, cell: str) -> str:
    """The cell's row of a page's results table (the first table; the paper's numbers come later)."""
    return next(line for line in text.splitlines() if line.startswith(f"| {cell} |"))


#: What a run's record says of the libraries it ran with (``sds_paper.records.library_versions``).
LIBRARIES = {"torch": "2.6.0", "torchrl": "0.7.0", "numpy": "2.2.0"}
CURRENT = "the current code"  # record()'s default code: the current version of the record's labelling


def record(
    folder: Path,
    *,
    labels="sds",
    seed=0,
    task="four_rooms",
    ablation=None,
    success=0.5,
    code=CURRENT,
    libraries=LIBRARIES,
    dataset_sha256="d" * 64,
    **changed,
) -> Path:
    """A run's record as paper/sds_maze.py writes it, for the job of the sweep named by ``folder`` (the
    ablations sweep's by its ``ablation``), where the job writes it; its settings those the sweep plans but for
    ``changed``. ``code``: the version that made it (None: from before records carried one); ``libraries`` and
    ``dataset_sha256`` None: from before records carried them. Returns its path."""
    results = results_script()
    sweep = folder.name
    job = dict(ablation=ablation, seed=str(seed)) if ablation else dict(seed=str(seed), task=task, labels=labels)
    where = dict(output_dir="gone", record="", logger="csv", device="cpu", compile=True)  # not what a run learned
    config = {**results.planned_config(sweep, job), **where, **changed}
    entries = dict(
        code=results.current_code(config["labels"]) if code == CURRENT else code,
        libraries=libraries,
        dataset_sha256=dataset_sha256,
    )
    path = results.record_path(sweep, job, folder.parent)
    write_record(
        path,
        {
            "success": {"other_rooms": success},
            "ci95": {"other_rooms": [max(0.0, success - 0.1), min(1.0, success + 0.1)]},
            "success_per_context": {"other_rooms": None},
            "context_blind_success": {"other_rooms": 0.3},
            "history": [[5, {"other_rooms": success / 2}], [10, {"other_rooms": success}]],
            "train_seconds": 60.0,
            "dataset": f"sds/pointmaze-{config['maze'].lower()}-{config['data_kind']}-{config['data_size']}-v0",
            "dataset_transitions": 2000,
            "goal_examples": 100,
            "config": config,
            **{name: value for name, value in entries.items() if value is not None},
            "command": "python paper/sds_maze.py -m " + " ".join(f"{k}={v}" for k, v in job.items()),
            "overrides": [f"{k}={v}" for k, v in job.items()],
        },
    )
    return path


@pytest.mark.parametrize(
    "sweep, jobs",
    [
        ("quick", 135),
        ("pilot", 10),
        ("pilot_long", 2),
        ("pilot_original", 4),
        ("full", 270),
        ("language", 6),
        ("ablations", 33),
        ("held_out", 12),
        ("quick_ten_seeds", 45),
    ],
)
def test_a_sweeps_grid_is_its_hydra_sweeper_params(results, sweep, jobs):
    grid = results.grid(sweep)
    assert len(grid) == jobs and len({tuple(job.items()) for job in grid}) == jobs


@pytest.mark.parametrize("columns", [9, 11, 20])  # the quick page's labellings, the ablations' rows, a bound
def test_every_column_of_a_plot_looks_different(results, columns, result_plots):
    looks = [result_plots.column_style(k) for k in range(columns)]
    assert len({(tuple(look["color"]), look["ls"]) for look in looks}) == columns
    assert len({(tuple(look["color"]), look["hatch"]) for look in looks}) == columns


@pytest.mark.parametrize("columns", [4, 9, 11])  # the held_out page's labellings, the quick page's, the ablations'
def test_the_bar_legend_sits_above_bars_and_intervals_that_reach_one(results, columns, result_plots):
    names = [f"column_{k}" for k in range(columns)]
    estimates = {name: {"mean": 0.95, "mean_ci": [0.9, 1.0]} for name in names}
    fig, axes = result_plots.panels(4, 3.8)  # a page's row of four cells
    result_plots.bar_panel(axes[0], estimates, names, blind=0.5)
    fig.tight_layout()
    fig.canvas.draw()
    legend = axes[0].get_legend().get_window_extent()
    legend_bottom = axes[0].transData.inverted().transform((legend.x0, legend.y0))[1]
    result_plots.plt.close(fig)
    assert legend_bottom > 1.0


QUICK_LABELS = "sds,oracle,context_agnostic,sds_blind,rp,uds_rp,pds,goal_prediction,goal_prediction_state"


@pytest.mark.parametrize(
    "sweep, axes",
    [
        ("quick", dict(seed="0,1,2,3,4", task="four_rooms,random_cells,original", labels=QUICK_LABELS)),
        ("language", dict(seed="0,1,2", task="four_rooms_language,random_cells_language", labels="sds")),
    ],
)
def test_a_grid_is_every_combination_of_its_swept_values(results, sweep, axes):
    expected = [dict(zip(axes, values)) for values in itertools.product(*(v.split(",") for v in axes.values()))]
    grid = results.grid(sweep)
    assert {frozenset(job.items()) for job in grid} == {frozenset(job.items()) for job in expected}


def test_the_lanes_queue_is_the_grids_in_order_leaving_out_what_the_current_code_made(results, lanes, tmp_path):
    script = ROOT / "paper" / "sds_maze.py"
    record(tmp_path / "quick", labels="sds", code=code_version(script, labelling="sds"))
    record(tmp_path / "quick", labels="oracle", code="older")  # stale: to be trained again
    planned = [(sweep, job) for sweep in ("quick", "ablations") for job in results.grid(sweep)]
    planned.remove(("quick", dict(seed="0", task="four_rooms", labels="sds")))
    pending = lanes.pending_jobs(["quick", "ablations"], tmp_path)
    assert pending == planned and pending[0] == ("quick", dict(seed="0", task="four_rooms", labels="oracle"))


def test_a_claim_takes_the_first_job_no_running_process_holds(results, lanes, tmp_path):
    queue = tmp_path / "lanes"
    first, second, third, fourth = (("quick", job) for job in results.grid("quick")[:4])
    finished = subprocess.Popen([sys.executable, "-c", "pass"])
    finished.wait()
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        for (sweep, job), pid in ((first, finished.pid), (second, holder.pid)):
            lanes.claim_path(sweep, job, queue).parent.mkdir(parents=True, exist_ok=True)
            lanes.claim_path(sweep, job, queue).write_text(str(pid))
        skip = {("quick", lanes.claim_path(*third, queue).stem)}  # failed in this lane before
        records = tmp_path / "records"
        # the dead process's claim is free again; this process's own claim, the other's and the skipped are not
        assert lanes.claim(["quick"], queue, skip, records) == first
        assert lanes.claim_path(*first, queue).read_text() == str(os.getpid())
        assert lanes.claim(["quick"], queue, skip, records) == fourth
        everything = {("quick", lanes.claim_path("quick", job, queue).stem) for job in results.grid("quick")}
        assert lanes.claim(["quick"], queue, everything, records) is None
    finally:
        holder.kill()
        holder.wait()


@pytest.mark.parametrize("content", [b"12ab", b"", b"  \n", b"\x00\xff\xfe\x80", b"0", b"-1", b"99999999999999999999"])
def test_a_broken_claim_is_warned_about_and_taken_over(results, lanes, tmp_path, content):
    first = ("quick", results.grid("quick")[0])
    path = lanes.claim_path(*first, tmp_path / "lanes")
    path.parent.mkdir(parents=True)
    path.write_bytes(content)
    with pytest.warns(UserWarning, match=f"{re.escape(str(path))} holds .*, not a lane's process id: a broken claim"):
        assert lanes.claim(["quick"], tmp_path / "lanes", records=tmp_path / "records") == first
    assert path.read_text() == str(os.getpid())


@pytest.mark.parametrize("broken", ["truncated", "other settings"])
def test_a_lane_counts_a_broken_or_unplanned_record_as_not_recorded(results, lanes, tmp_path, broken):
    path = record(tmp_path / "records" / "quick", steps=200)
    record(tmp_path / "records" / "quick", seed=1)  # as planned: recorded
    if broken == "truncated":
        path.write_text(path.read_text()[:50])
        with pytest.warns(UserWarning, match=f"{re.escape(str(path))} is truncated or corrupt"):
            pending = lanes.pending_jobs(["quick"], tmp_path / "records")
    else:
        pending = lanes.pending_jobs(["quick"], tmp_path / "records")
    jobs = [job for _, job in pending]
    assert (
        jobs[0] == dict(seed="0", task="four_rooms", labels="sds")
        and dict(seed="1", task="four_rooms", labels="sds") not in jobs
    )
    assert lanes.record_path is results.record_path  # one function names a job's record, for the page and the lanes


def test_two_lanes_claiming_at_once_never_take_the_same_job(results, lanes, tmp_path):
    # each claims five jobs, then holds them (stays running) until the test has read both
    claimer = (
        f"import sys; sys.path.insert(0, {str(ROOT / 'paper')!r}); from pathlib import Path; import json, lanes; "
        f"queue, records = Path({str(tmp_path)!r}), Path({str(tmp_path / 'records')!r}); "
        "print(json.dumps([lanes.claim(['quick'], queue, records=records)[1] for _ in range(5)]), flush=True); "
        "sys.stdin.read()"
    )
    claimers = [
        subprocess.Popen([sys.executable, "-c", claimer], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    claimed = [json.loads(claimer.stdout.readline()) for claimer in claimers]
    for claimer in claimers:
        claimer.communicate("", timeout=60)
    taken = [frozenset(job.items()) for jobs in claimed for job in jobs]
    assert sorted(taken, key=str) == sorted((frozenset(job.items()) for job in results.grid("quick")[:10]), key=str)


def test_a_lane_runs_and_commits_claimed_jobs_until_none_is_left_and_tries_a_failed_one_once(
    lanes, tmp_path, monkeypatch, capsys
):
    good, broken = dict(seed="4", task="original", labels="pds"), dict(seed="4", task="original", labels="rp")
    done, ran, committed = [], [], []
    monkeypatch.setattr(lanes, "LANES", tmp_path)
    monkeypatch.setattr(
        lanes, "pending_jobs", lambda sweeps, records=None: [("quick", j) for j in (good, broken) if j not in done]
    )
    monkeypatch.setattr(
        lanes, "recorded", lambda path, *planned: any(path == lanes.record_path("quick", j) for j in done)
    )

    def run_job(command, log):
        job = good if "labels=pds" in command else broken
        ran.append(job)  # held by this lane while it runs
        assert lanes.claim_path("quick", job, tmp_path).read_text() == str(os.getpid())
        if job is good:
            done.append(job)
            return 0
        log.write_bytes(b"Traceback: the broken job\n\xff\xfe not UTF-8\n")  # a log is whatever the job wrote
        return 1

    monkeypatch.setattr(lanes, "run_job", run_job)
    monkeypatch.setattr(lanes, "commit", lambda path, message: committed.append((path, message)))
    lanes.main(["quick", "--lane", "0", "--commit"])
    assert ran == [good, broken]
    assert committed == [(lanes.record_path("quick", good), "Record: quick sweep, seed=4, task=original, labels=pds")]
    assert not list((tmp_path / "claims").rglob("*.pid"))  # every claim released
    out = capsys.readouterr().out
    assert "Traceback: the broken job" in out and out.rstrip().endswith("no job left to claim")
    (tmp_path / "stop").touch()
    lanes.main(["quick", "--lane", "0"])
    assert ran == [good, broken] and capsys.readouterr().out.rstrip().endswith("stopping")


def test_a_lane_commits_a_record_once_and_leaves_it_when_already_committed(lanes, tmp_path, monkeypatch):
    monkeypatch.setattr(lanes, "LANES", tmp_path)
    for who in ("AUTHOR", "COMMITTER"):
        monkeypatch.setenv(f"GIT_{who}_NAME", "lane")
        monkeypatch.setenv(f"GIT_{who}_EMAIL", "lane@example.org")
    repo = tmp_path / "repo"
    git = ["git", "-C", str(repo)]
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    subprocess.run([*git, "commit", "-q", "--allow-empty", "-m", "start"], check=True)
    path = repo / "record.json"
    path.write_text("{}")
    for _ in range(2):  # the second call finds nothing to commit
        lanes.commit(path, "Record: one", root=repo)
    log = subprocess.run([*git, "log", "--format=%s"], check=True, capture_output=True, text=True).stdout.split("\n")
    assert log[:2] == ["Record: one", "start"]


def alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, dead but not yet reaped, does not)."""
    status = Path(f"/proc/{pid}/status")
    try:
        return "\tZ" not in next(line for line in status.read_text().splitlines() if line.startswith("State:"))
    except FileNotFoundError:
        return False


def test_a_stopped_lane_ends_its_jobs_workers_too(tmp_path):  # SIGINT goes to the same handler
    # the grace is far longer than the lane is given to end: it ends as soon as its job has
    # the job starts a worker of its own and waits on it, as a hydra job does its joblib worker
    worker = tmp_path / "worker.pid"
    job = (
        "import subprocess, sys; w = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(120)']); "
        f"open({str(worker)!r}, 'w').write(str(w.pid)); w.wait()"
    )
    lane = subprocess.Popen(
        [
            sys.executable,
            "-c",
            f"import sys; sys.path.insert(0, {str(ROOT / 'paper')!r}); from pathlib import Path; import lanes; "
            f"lanes.run_job([sys.executable, '-c', {job!r}], Path({str(tmp_path / 'job.log')!r}), grace_seconds=600)",
        ]
    )
    for _ in range(600):  # the lane imports the benchmark's modules first
        if worker.exists() and worker.read_text():
            break
        time.sleep(0.1)
    worker_pid = int(worker.read_text())
    assert alive(worker_pid)
    lane.send_signal(signal.SIGTERM)
    assert lane.wait(timeout=60) == 128 + signal.SIGTERM
    for _ in range(100):
        if not alive(worker_pid):
            break
        time.sleep(0.1)
    assert not alive(worker_pid)


def test_the_quick_page_reads_the_ten_seed_runs_and_says_which_cells_have_them(results, lanes, tmp_path):
    quick = tmp_path / "records" / "quick"
    for seed in range(10):
        record(quick, seed=seed, success=0.5 + seed / 100)
        if seed < 5:
            record(quick, labels="rp", seed=seed, success=0.2)
    text = by_cell(results.build("quick", tmp_path / "records", tmp_path, reps=100))
    assert "15 runs of 180 planned" in text
    sds, rp = (cell.strip() for cell in results_row(text, "four_rooms / other_rooms").split("|")[2:7:4])
    assert sds.startswith("**0.55 [") and sds.endswith(" (10 seeds)**") and rp.startswith("0.20 [") and "seed" not in rp
    # the lanes run them as jobs of their own sweep, recorded beside the quick sweep's
    job = {"seed": "7", "task": "four_rooms", "labels": "sds"}
    assert job in results.grid("quick_ten_seeds") and job not in results.grid("quick")
    assert lanes.record_path("quick_ten_seeds", job) == lanes.record_path("quick", job)


def test_the_page_keeps_the_grids_records_and_says_which_accepted_code_made_them(results, tmp_path):
    quick = tmp_path / "records" / "quick"
    record(quick, seed=0, success=0.6, code=code_version(ROOT / "paper" / "sds_maze.py", labelling="sds"))
    record(quick, seed=1, success=0.4, code="older")
    record(quick, seed=2, success=0.5, code=None)
    record(quick, labels="oracle", seed=0, success=0.2, libraries=None, dataset_sha256=None)
    text = by_cell(
        results.build("quick", tmp_path / "records", tmp_path, reps=100, accept_code=("older", "none", "unused"))
    )
    assert "4 runs of 180 planned" in text
    assert (
        "2 of 4 made by older code, accepted by `--accept-code` (1 by `older`, 1 by code from before records "
        "carried a version): their numbers are that code's" in text
    )
    assert "1 of 4 records do not record their library versions or dataset digest" in text
    row = results_row(text, "four_rooms / other_rooms")
    sds, oracle = (cell.strip() for cell in row.split("|")[2:4])
    assert sds.startswith("**0.50 [") and sds.endswith("**") and oracle == "0.20 (1 seed)"


def first_table(text: str) -> str:
    """A page's results table: its first block of lines that start with a pipe."""
    return "|" + text.split("\n\n|", 1)[1].split("\n\n", 1)[0]


@pytest.mark.parametrize("sweep, rewritten", [("quick", True), ("ablations", False)])
def test_the_readme_shows_the_quick_pages_table_and_keeps_the_rest(results, tmp_path, sweep, rewritten):
    start, end = results.README_TABLE
    readme = tmp_path / "README.md"
    before = f"# title\n\nintro\n\n{start}\n| an old | table |\n{end}\n\nafter\n"
    readme.write_text(before)
    ablation_record(tmp_path / "records", "loss_cql" if sweep == "ablations" else "default", 0, 0.6)
    for success in (0.9, 0.2):  # a second build replaces the first's table
        record(tmp_path / "records" / "quick", labels="oracle", success=success)
        text = results.build(sweep, tmp_path / "records", tmp_path, reps=100, readme=readme)
    if not rewritten:
        assert readme.read_text() == before
        return
    shown = readme.read_text()
    assert shown.split(start)[0] == "# title\n\nintro\n\n" and shown.split(end)[1] == "\n\nafter\n"
    assert shown.split(start)[1].split(end)[0].strip("\n") == first_table(text)
    assert "0.20 (1 seed)" in shown and "0.90" not in shown and "an old" not in shown


@pytest.mark.parametrize("lines", [[], ["start"], ["end", "start"], ["start", "start", "end"]])
def test_a_readme_without_its_table_lines_once_each_is_refused(results, tmp_path, lines):
    readme = tmp_path / "README.md"
    marks = dict(zip(("start", "end"), results.README_TABLE))
    readme.write_text("\n".join(["# title", *(marks[line] for line in lines), "text"]))
    before = readme.read_text()
    record(tmp_path / "records" / "quick")
    with pytest.raises(SystemExit, match="once each, around its results table"):
        results.build("quick", tmp_path / "records", tmp_path, reps=100, readme=readme)
    assert readme.read_text() == before and not (tmp_path / "results.md").exists()  # refused before any write


@pytest.mark.parametrize("made_by", ["oracle", "sds"])
def test_each_record_is_checked_against_its_own_labellings_code_version(results, tmp_path, made_by):
    script = ROOT / "paper" / "sds_maze.py"
    record(tmp_path / "records" / "quick", labels="sds", code=code_version(script, labelling="sds"))
    record(tmp_path / "records" / "quick", labels="oracle", code=code_version(script, labelling=made_by))
    if made_by == "oracle":
        text = by_cell(results.build("quick", tmp_path / "records", tmp_path, reps=100))
        assert "All made by the current code" in text and "older code" not in text
        return
    with pytest.raises(ValueError, match=r"labels=oracle,seed=0,task=four_rooms\.json was made by code `\w+`, not by "
                       "the current code of the oracle labelling"):  # fmt: skip
        results.build("quick", tmp_path / "records", tmp_path, reps=100)
    sds_code = code_version(script, labelling="sds")
    text = by_cell(results.build("quick", tmp_path / "records", tmp_path, reps=100, accept_code=(sds_code,)))
    assert f"1 of 2 made by older code, accepted by `--accept-code` (1 by `{sds_code}`)" in text


@pytest.mark.parametrize(
    "stray",
    [
        "old/labels=sds,seed=0,task=four_rooms.json",  # a stale copy in a subfolder
        "labels=sds,seed=0,task=four_rooms (copy).json",  # a duplicate under another name
        "seed=0,task=four_rooms,labels=sds.json",  # the job's record, named in another order
        "labels=sds,seed=12,task=four_rooms.json",  # a job no sweep recording there plans
    ],
)
def test_a_file_that_no_planned_job_writes_is_refused_naming_it(results, tmp_path, stray):
    quick = tmp_path / "records" / "quick"
    path = record(quick, success=1.0)
    (quick / stray).parent.mkdir(parents=True, exist_ok=True)
    (quick / stray).write_text(path.read_text().replace('"other_rooms": 1.0', '"other_rooms": 0.56'))
    with pytest.raises(
        ValueError, match=re.escape(f"that no job of the quick and quick_ten_seeds sweeps writes: {quick / stray}")
    ):
        results.build("quick", tmp_path / "records", tmp_path, reps=100)
    assert not (tmp_path / "results.md").exists()
    with pytest.raises(ValueError, match=f"move these out of {re.escape(str(quick))}.* or delete them"):
        results.build("language", tmp_path / "records", tmp_path, reps=100)  # the folder of the runs it adds too


def test_a_folder_that_sweeps_share_holds_each_ones_records(results, tmp_path):
    record(tmp_path / "records" / "language", task="four_rooms_language")
    record(tmp_path / "records" / "quick", seed=7)  # a quick_ten_seeds job: not the language page's, not a stray
    text = by_cell(results.build("language", tmp_path / "records", tmp_path, reps=100))
    assert "1 run of 21 planned" in text


@pytest.mark.parametrize(
    "sweep, changed, named",
    [
        ("quick", dict(steps=200), "steps: 200, planned 60000"),
        (
            "quick",
            dict(data_size="tiny", eval_episodes=2),
            "data_size: tiny, planned quick; eval_episodes: 2, planned 100",
        ),
        ("held_out", dict(lr=1e-4), "lr: 0.0001, planned 0.0003"),
        ("ablations", dict(loss="iql"), "loss: iql, planned cql"),  # the ablation loss_cql's, of its config group
        ("quick", dict(gpu_count=1), "gpu_count: 1, planned no such setting"),
    ],
)
def test_a_record_of_other_settings_than_the_page_plans_is_refused_naming_them(
    results, tmp_path, sweep, changed, named
):
    jobs = dict(held_out=dict(task="random_cells_held_out"), ablations=dict(ablation="loss_cql"))
    path = record(tmp_path / "records" / sweep, **jobs.get(sweep, {}), **changed)
    with pytest.raises(
        ValueError,
        match=re.escape(f"{path} holds a run of other settings than the {sweep} sweep plans for its job: {named}."),
    ):
        results.build(sweep, tmp_path / "records", tmp_path, reps=100)


def test_settings_that_do_not_change_what_a_run_learned_may_differ(results, tmp_path):
    record(tmp_path / "records" / "quick", device="cuda", compile=False, output_dir="/elsewhere", logger="")
    assert "1 run of 180 planned" in results.build("quick", tmp_path / "records", tmp_path, reps=100)


@pytest.mark.parametrize(
    "code, argv",
    [
        ("older", ["--accept-code", "older"]),
        ("older", ["--accept-code", "0123456789ab,older"]),
        (None, ["--accept-code", "0123456789ab", "--accept-code", "none"]),
    ],
)
def test_a_record_of_older_code_is_refused_unless_its_version_is_accepted(results, tmp_path, capsys, code, argv):
    path = record(tmp_path / "records" / "quick", code=code)
    record(tmp_path / "records" / "quick", labels="oracle")
    made_by = "code `older`" if code else "code from before records carried a version"
    version = code or "none"
    with pytest.raises(
        ValueError, match=re.escape(f"{path} was made by {made_by}, not by the current code of the sds labelling")
    ) as refused:
        results.main(["quick", "--records", str(tmp_path / "records"), "--docs", str(tmp_path), "--reps", "100"])
    message = str(refused.value)
    assert "rerun the sweep to retrain it" in message and f"pass `--accept-code {version}`" in message
    results.main(["quick", "--records", str(tmp_path / "records"), "--docs", str(tmp_path), "--reps", "100", *argv])
    by = f"`{code}`" if code else "code from before records carried a version"
    assert (
        f"1 of 2 made by older code, accepted by `--accept-code` (1 by {by})" in (tmp_path / "results.md").read_text()
    )


@pytest.mark.parametrize(
    "damage",
    [
        lambda data: data.pop("success"),
        lambda data: data.update(history=[]),
        lambda data: data.update(success={"other_rooms": "0.9"}),
        lambda data: data.update(success={"other_rooms": math.nan}),
        lambda data: data.update(success={"other_rooms": 7.5}),
    ],
    ids=["no success", "empty history", "string success", "NaN success", "success 7.5"],
)
def test_a_malformed_record_is_refused_by_read_record_naming_the_file(results, tmp_path, damage):
    record(tmp_path / "records" / "quick", seed=1)
    path = record(tmp_path / "records" / "quick")
    data = json.loads(path.read_text())
    damage(data)
    write_record(path, data)
    with pytest.raises(ValueError, match=re.escape(f"{path} is not a run's record (")):
        results.build("quick", tmp_path / "records", tmp_path, reps=100)


@pytest.mark.parametrize(
    "other, named",
    [
        (dict(libraries={**LIBRARIES, "torch": "2.5.1"}), "torch 2.6.0 ({a}) against 2.5.1 ({b})"),
        (dict(libraries={"torch": "2.6.0", "torchrl": "0.7.0"}), "numpy 2.2.0 ({a}) against not recorded ({b})"),
        (dict(dataset_sha256="e" * 64), "sds/pointmaze-medium-diverse-quick-v0 were made from different data"),
    ],
)
def test_records_of_other_library_versions_or_play_data_are_refused_naming_them(results, tmp_path, other, named):
    a = record(tmp_path / "records" / "quick", seed=0)
    b = record(tmp_path / "records" / "quick", seed=1, **other)
    with pytest.raises(ValueError, match=re.escape(named.format(a=a, b=b))):
        results.build("quick", tmp_path / "records", tmp_path, reps=100)


def test_records_from_before_records_carried_their_provenance_are_counted_not_refused(results, tmp_path):
    record(tmp_path / "records" / "quick", seed=0)
    record(tmp_path / "records" / "quick", seed=1, libraries=None, dataset_sha256=None)
    record(tmp_path / "records" / "quick", seed=2, libraries={"torch": "2.0.0"}, dataset_sha256=None)
    with pytest.raises(ValueError, match="different library versions: numpy"):  # those that carry them must agree
        results.build("quick", tmp_path / "records", tmp_path, reps=100)
    record(tmp_path / "records" / "quick", seed=2, libraries=None, dataset_sha256=None)
    text = by_cell(results.build("quick", tmp_path / "records", tmp_path, reps=100))
    assert "All made by the current code" in text
    assert "2 of 3 records do not record their library versions or dataset digest" in text


def test_the_language_page_adds_the_quick_sweeps_sds_runs(results, tmp_path):
    record(tmp_path / "records" / "language", task="four_rooms_language", success=0.7)
    record(tmp_path / "records" / "quick", task="four_rooms", success=0.6)
    record(tmp_path / "records" / "quick", task="four_rooms", labels="pds", success=0.1)  # not on that page
    text = by_cell(results.build("language", tmp_path / "records", tmp_path, reps=100))
    assert "2 runs of 21 planned" in text  # 6 language jobs and the quick sweep's 15 SDS jobs
    table = first_table(text)  # the results table, before the paper's
    rows = [line.split("|")[1].strip() for line in table.splitlines() if line.startswith("| four_rooms")]
    assert rows == ["four_rooms_language / other_rooms", "four_rooms / other_rooms"] and "pds" not in text


def tables(text: str) -> list[list[str]]:
    """Each table of a page, as its lines."""
    return [block.splitlines() for block in text.split("\n\n") if block.startswith("|")]


@pytest.mark.parametrize(
    ("sweep", "tasks", "methods"),
    [
        ("language", ("four_rooms_language", "random_cells_language"), ("sds",)),
        ("held_out", ("random_cells_held_out",), ("sds", "oracle")),
    ],
)
def test_a_page_compares_methods_only_where_it_has_two_and_each_table_is_whole(
    results, tmp_path, sweep, tasks, methods
):
    for labels, seed, task in itertools.product(methods, range(2), tasks):
        record(tmp_path / "records" / sweep, labels=labels, seed=seed, task=task, success=0.5 + 0.1 * seed)
    record(tmp_path / "records" / "quick", task="four_rooms", success=0.6)  # the language page adds it
    text = by_cell(results.build(sweep, tmp_path / "records", tmp_path, reps=100))
    compared = len(methods) > 1
    for sentence in ("Per cell, the probability", "The paper's claims"):
        assert (sentence in text) == compared, sentence
    if not compared:  # nothing in bold, and its aggregate over cells has no P(sds > it) either
        assert "**" not in first_table(text) and "in bold" not in text
        assert "Over the task / test-set cells" in text and "beats each" not in text and "> it)" not in text
    for table in tables(text):
        assert len({line.count("|") for line in table}) == 1, table


def test_a_pages_aggregate_covers_its_own_tasks_not_the_rows_it_adds(results, tmp_path):
    for seed, task in itertools.product(range(2), ("four_rooms_language", "random_cells_language")):
        record(tmp_path / "records" / "language", seed=seed, task=task, success=0.8)
    for seed in range(2):  # the quick sweep's SDS runs, shown on the language page
        record(tmp_path / "records" / "quick", seed=seed, task="four_rooms", success=0.2)
    text = by_cell(results.build("language", tmp_path / "records", tmp_path, reps=100))
    aggregate = json.loads((tmp_path / "results_language.json").read_text())
    assert aggregate["overall_cells"] == ["four_rooms_language / other_rooms", "random_cells_language / other_rooms"]
    assert aggregate["overall"]["sds"]["mean"] == pytest.approx(0.8)
    assert "| four_rooms / other_rooms | 0.20" in first_table(text)  # still in the table
    assert "not the rows added from the quick sweep, four_rooms)" in text


@pytest.mark.parametrize(
    ("rp", "pds", "oracle", "claims"),
    [
        (
            [0.1, 0.2, 0.15, 0.1, 0.2],
            [0.8, 0.9, 0.85, 0.95, 0.88],
            [0.85, 0.8, 0.9, 0.95, 0.88],
            [
                "supported against rp (P(sds > rp) = 1.00 [1.00, 1.00], 5 and 5 seeds); undecided against pds",
                "consistent",
            ],
        ),
        (
            [0.95, 0.97, 0.99, 0.98, 0.99],
            [0.5, 0.6, 0.55, 0.5, 0.6],
            [0.1, 0.2, 0.15, 0.1, 0.2],
            ["supported against pds", "contradicted by rp", "above"],
        ),
        # one verdict for several baselines: one sentence that lists them
        (
            [0.1, 0.2, 0.15, 0.1, 0.2],
            [0.3, 0.2, 0.25, 0.3, 0.2],
            [0.85, 0.8, 0.9, 0.95, 0.88],
            [
                "supported against rp (P(sds > rp) = 1.00 [1.00, 1.00], 5 and 5 seeds) "
                "and pds (P(sds > pds) = 1.00 [1.00, 1.00], 5 and 5 seeds).",
            ],
        ),
        # too few seeds of a baseline to judge it: said so, and the others still judged
        (
            [0.1, 0.2],
            [0.5, 0.6, 0.55, 0.5, 0.6],
            [0.1, 0.2, 0.15, 0.1, 0.2],
            ["Not judged, fewer than 5 seeds on a side: on four_rooms / other_rooms, rp."],
        ),
    ],
)
def test_the_papers_claims_are_judged_by_the_probability_of_improvement_over_seeds(
    results, tmp_path, rp, pds, oracle, claims
):
    quick = tmp_path / "records" / "quick"
    for seed, success in enumerate([0.9, 0.8, 0.85, 0.95, 0.88]):
        record(quick, seed=seed, success=success)
    for labels, values in [("rp", rp), ("pds", pds), ("oracle", oracle)]:
        for seed, success in enumerate(values):
            record(quick, labels=labels, seed=seed, success=success)
    text = by_cell(results.build("quick", tmp_path / "records", tmp_path, reps=200))
    (improvements,) = [line for line in text.splitlines() if line.startswith("| four_rooms / other_rooms | ")][1:2]
    assert improvements.count("[") == 3  # oracle, rp, pds: P(sds > it) with its interval
    judged = "\n".join(line for line in text.splitlines() if line.startswith("- "))
    assert all(claim in judged for claim in claims), judged
    assert judged.count("**SDS above each baseline**") == 1 and judged.count("**SDS level with the oracle") == 1
    # the paper's row for the cell, its methods in the page's order
    assert "| four_rooms / other_rooms | 0.75 | 0.76 | 0.31 | 0.52 |" in text


def test_the_aggregate_over_cells_decides_what_no_single_cell_does(results, tmp_path):
    # the same five seeds on three cells: a cell's interval holds 0.5, the aggregate's lies above it
    quick = tmp_path / "records" / "quick"
    for task in ("four_rooms", "random_cells", "original"):
        for labels, values in [("sds", [0.6, 0.5, 0.7, 0.55, 0.65]), ("pds", [0.5, 0.52, 0.6, 0.45, 0.58])]:
            for seed, success in enumerate(values):
                record(quick, labels=labels, seed=seed, task=task, success=success)
    text = by_cell(results.build("quick", tmp_path / "records", tmp_path, reps=1000))
    judged = [line for line in text.splitlines() if line.startswith("- **SDS above each baseline**")]
    assert len(judged) == 4 and judged[0].startswith("- **SDS above each baseline**, over the 3 cells every method")
    assert "supported against pds (P(sds > pds) = 0.76 [" in judged[0] and "5 and 5 seeds" in judged[0]
    assert all("undecided against pds (P(sds > pds) = 0.76 [" in line for line in judged[1:])
    # the sentence's interval is the aggregate table's
    (row,) = [line for line in text.splitlines() if line.startswith("| pds | ")]
    assert row.split("|")[5].strip() in judged[0]


def ablation_record(records: Path, ablation: str, seed: int, success: float) -> Path:
    """An ablation sweep's record, named and overridden by its ablation; the default's runs are the quick sweep's."""
    if ablation == "default":
        return record(records / "quick", seed=seed, success=success)
    return record(records / "ablations", ablation=ablation, seed=seed, success=success)


def test_ablations_are_one_row_each_with_every_seed(results, tmp_path):
    for ablation, seed, success in [("default", 0, 0.6), ("default", 1, 0.4), ("loss_cql", 0, 0.1)]:
        ablation_record(tmp_path / "records", ablation, seed, success)
    text = by_cell(results.build("ablations", tmp_path / "records", tmp_path, reps=100))
    assert "| default | four_rooms / other_rooms | 2 | 0.60, 0.40 | 0.50 [" in text
    assert "| loss_cql | four_rooms / other_rooms | 1 | 0.10 | 0.10 | 0.10 |" in text


@pytest.mark.parametrize("sweep", ["antmaze", "language"])
def test_no_record_is_refused_naming_the_sweep(results, tmp_path, sweep):
    record(tmp_path / "quick", task="four_rooms", success=0.6)  # the language page adds these, never alone
    with pytest.raises(SystemExit, match=f"no record of the {sweep} sweep"):
        results.build(sweep, tmp_path, tmp_path)
    assert not list(tmp_path.glob("*.md"))  # a page kept from earlier runs is not overwritten


@pytest.mark.parametrize(
    "methods, cells, rows",
    [
        (["sds", "oracle", "pds"], 2, ["sds", "oracle", "pds"]),  # a row per method
        (["sds"], 3, ["a / 0", "a / 1", "a / 2"]),  # more cells than methods: a row per cell
        (["sds", "oracle"], 2, ["sds", "oracle"]),
    ],
)
def test_the_longer_list_of_a_table_runs_down_the_page(result_tables, methods, cells, rows):
    keys = [("a", str(i)) for i in range(cells)]
    header, rule, *lines = result_tables.method_table(keys, methods, lambda key, m: f"{m}@{key[1]}").splitlines()
    assert [line.split(" | ")[0].removeprefix("| ") for line in lines] == rows
    columns = header.strip("|").split(" | ")[1:]
    assert len(columns) == rule.count("---") - 1 == (cells if rows == methods else len(methods))
    # each value sits at its method and cell, whichever way round
    first = lines[0].strip(" |").split(" | ")[1:]
    assert first == ([f"{methods[0]}@{i}" for i in range(cells)] if rows == methods else [f"{m}@0" for m in methods])


@pytest.mark.parametrize(
    "means, bold", [((0.4, 0.6), [False, True]), ((0.5, 0.5), [True, True]), ((0.0, 0.0), [False, False])]
)
def test_table_bolds_the_best_mean_and_names_missing_seeds(results, means, bold, result_tables):
    key = ("four_rooms", "other_rooms")
    cells = {key: {"sds": {0: 0.1, 1: 0.2, 2: 0.3}, "oracle": {0: 0.5}}}
    stats = {
        "cells": {
            key: {
                "sds": dict(mean=means[0], mean_ci=[means[0] - 0.1, means[0] + 0.1]),
                "oracle": dict(mean=means[1], mean_ci=None),
            }
        }
    }
    header, _, *rows = result_tables.markdown_table(cells, stats, ["sds", "oracle", "pds"], seeds=3).splitlines()
    assert header == "| method | four_rooms / other_rooms |"  # a row per method, a column per cell
    assert [row.split(" | ")[0] for row in rows] == ["| sds", "| oracle", "| pds"]
    sds, oracle, pds = [row.split("|")[2].strip() for row in rows]
    assert [cell.startswith("**") for cell in (sds, oracle)] == bold
    assert f"{means[0]:.2f} [{means[0] - 0.1:.2f}, {means[0] + 0.1:.2f}]" in sds
    assert oracle.strip("*") == f"{means[1]:.2f} (1 seed)" and pds == "-"


@pytest.mark.parametrize(
    "oracle_random_cells, shared, sds_mean, oracle_mean",
    [
        (None, [("four_rooms", "other_rooms")], 0.9, 0.5),  # a cell the oracle lacks counts for no method
        ({0: 0.2, 1: 0.2}, [("four_rooms", "other_rooms"), ("random_cells", "same")], 0.5, 0.35),
        ({0: 0.2}, [("four_rooms", "other_rooms"), ("random_cells", "same")], 0.5, 0.4),  # its seeds in both
    ],
)
def test_the_aggregate_covers_the_cells_every_method_has(
    results, oracle_random_cells, shared, sds_mean, oracle_mean, seed_stats
):
    cells = {
        ("four_rooms", "other_rooms"): {"sds": {0: 1.0, 1: 0.8}, "oracle": {0: 0.6, 1: 0.4}},
        ("random_cells", "same"): {"sds": {0: 0.0, 1: 0.2}},
    }
    if oracle_random_cells is not None:
        cells["random_cells", "same"]["oracle"] = oracle_random_cells
    stats = seed_stats.statistics(cells, ["sds", "oracle", "pds"], reps=100)  # pds: no record at all
    assert stats["overall_cells"] == shared and set(stats["overall"]) == {"sds", "oracle"}
    assert stats["overall"]["sds"]["mean"] == pytest.approx(sds_mean)
    assert stats["overall"]["oracle"]["mean"] == pytest.approx(oracle_mean)


@pytest.mark.parametrize("seeds, intervals", [(1, 0), (2, 3)])
def test_the_aggregate_has_intervals_only_over_two_seeds_or_more(results, seeds, intervals, result_tables, seed_stats):
    cells = {
        ("four_rooms", "other_rooms"): {"sds": {0: 1.0, 1: 0.9}, "oracle": {0: 0.6, 1: 0.5}},
        ("random_cells", "same"): {"sds": {0: 0.4, 1: 0.3}, "oracle": {0: 0.4, 1: 0.3}},
    }
    cells = {key: {c: dict(list(by_seed.items())[:seeds]) for c, by_seed in row.items()} for key, row in cells.items()}
    stats = seed_stats.statistics(cells, ["sds", "oracle"], reps=100)
    table = result_tables.overall_table(stats, ["sds", "oracle"])
    (oracle,) = [line for line in table.splitlines() if line.startswith("| oracle |")]
    assert oracle.split(" | ")[1] == str(seeds)
    assert oracle.split(" | ")[4].startswith("0.75")  # a win in one cell and a tie in the other: (1 + 0.5) / 2
    assert oracle.count("[") == intervals  # IQM, mean and P(sds > it)


def test_the_aggregate_compares_columns_a_seed_apart(results, seed_stats):
    cells = {
        ("four_rooms", "other_rooms"): {"sds": {0: 1.0, 1: 0.9, 2: 0.8}, "oracle": {0: 0.6, 1: 0.5}},
        ("random_cells", "same"): {"sds": {0: 0.4, 1: 0.3, 2: 0.2}, "oracle": {0: 0.4, 1: 0.3}},
    }
    stats = seed_stats.statistics(cells, ["sds", "oracle"], reps=100)
    p, (low, high) = stats["overall_better"]["oracle"]
    # a win in one cell; in the other, 2 of the 6 seed pairs (a tie counting half)
    assert p == pytest.approx((1 + 2 / 6) / 2) and low <= p <= high


def test_seed_curves_keep_the_steps_every_seed_evaluated(results, seed_stats):
    histories = [
        [(5, {"a": 0.0}), (10, {"a": 0.2}), (20, {"a": 0.4})],  # resumed with another eval_every
        [(10, {"a": 0.4}), (20, {"a": 0.8})],
    ]
    steps, values = seed_stats.seed_curves(histories, "a")
    assert steps == [10, 20] and values.tolist() == [[0.2, 0.4], [0.4, 0.8]]
    assert values.mean(0) == pytest.approx([0.3, 0.6])


@pytest.mark.parametrize("pages", [["language"], ["antmaze"], ["language", "antmaze"]])
def test_results_page_ends_with_the_other_sweeps_tables_once(results, tmp_path, pages):
    (tmp_path / "results.md").write_text("# Results\n\n| a | b |\n|---|---|\n| x | 1 |\n")
    for sweep in pages:
        (tmp_path / f"results_{sweep}.md").write_text(
            f"# {sweep}\n\nTrained by `x`: 3 runs of 8 planned, so far\n\n| task | sds |\n|---|---|\n"
            f"| {sweep}-row | 0.5 |\n\nMore.\n"
        )
    for _ in range(2):  # rewriting replaces the sections instead of adding them again
        results.append_sections(tmp_path)
    text = by_cell((tmp_path / "results.md").read_text())
    assert text.startswith("# Results\n\n| a | b |") and text.count("| x | 1 |") == 1
    headers = {"language": "## Instructions as contexts", "antmaze": "## AntMaze"}
    for sweep, header in headers.items():
        assert text.count(header) == (sweep in pages) and text.count(f"| {sweep}-row | 0.5 |") == (sweep in pages)
        assert text.count(f"sweep={sweep}`, 3 runs of 8 planned;") == (sweep in pages)  # a partial page says so
    if len(pages) == 2:
        assert text.index("## Instructions as contexts") < text.index("## AntMaze")


def test_an_archived_page_is_not_appended_to_the_results_page(results, tmp_path):
    (tmp_path / "results.md").write_text("# Results\n\n| a | b |\n|---|---|\n| x | 1 |\n")
    for sweep, front in [("language", ""), ("antmaze", results.ARCHIVED + "\n")]:
        (tmp_path / f"results_{sweep}.md").write_text(
            f"{front}# {sweep}\n\nTrained by `x`: 3 runs\n\n| task | sds |\n|---|---|\n| {sweep}-row | 0.5 |\n"
        )
    results.append_sections(tmp_path)
    text = (tmp_path / "results.md").read_text()
    assert "## Instructions as contexts" in text and "language-row" in text
    assert "## AntMaze" not in text and "antmaze-row" not in text


@pytest.mark.parametrize(
    "script, argv",
    [
        ("benchmarks/sampling", ["--repeats", "0"]),
        ("benchmarks/training_step", ["--batch-size", "0"]),
        ("benchmarks/memory", ["--batches", "-1"]),
        ("paper/kill_resume", ["--trials", "0"]),
        ("paper/results", ["--reps", "0"]),
        ("benchmarks/evaluation_speed", ["--episodes", "0"]),
        ("benchmarks/play_data", ["--pairs", "0"]),
        ("benchmarks/update_flops", ["--batch-size", "0"]),
    ],
)
def test_benchmark_scripts_refuse_counts_below_one(script, argv):
    path = ROOT / f"{script}.py"
    done = subprocess.run([sys.executable, str(path), *argv], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "must be at least 1" in done.stderr


def test_both_ways_of_stepping_the_mazes_evaluate_the_oracle_alike(capsys):
    load_script("benchmarks/evaluation_speed.py").main(["--task", "original", "--maze", "UMaze", "--episodes", "4"])
    rows = [line.split("|")[1:-1] for line in capsys.readouterr().out.splitlines()[2:]]
    assert [(base.strip(), policy.strip()) for base, policy, _, _ in rows][::2] == [
        ("one vector env", "oracle"),
        ("SerialEnv of GymWrappers", "oracle"),
    ]
    assert [float(success) for _, policy, _, success in rows if policy.strip() == "oracle"] == [1.0, 1.0]


def test_the_ratio_ablations_shape_is_judged_against_the_default_ratio(results, tmp_path):
    runs = {
        "default": [0.8, 0.85, 0.9],
        "fictitious_ratio_0.1": [0.8, 0.9, 0.85],
        "fictitious_ratio_0.9": [0.1, 0.2, 0.15],
    }
    for ablation, values in runs.items():
        for seed, success in enumerate(values):
            ablation_record(tmp_path / "records", ablation, seed, success)
    text = by_cell(results.build("ablations", tmp_path / "records", tmp_path, reps=200))
    (claim,) = [line for line in text.splitlines() if line.startswith("- **The ratio ablation's shape**")]
    assert "0.1 is not separated from 0.5" in claim and "0.9 is below 0.5 (P(0.5 > it) = 1.00" in claim
    assert claim.count("as here") == 2 and "not as here" not in claim


@pytest.mark.parametrize(("late", "moved", "flat"), [((0.9, 1.0), "0.10", 0), ((0.98, 1.0), "0.02", 1)])
def test_the_page_says_how_far_each_mean_curve_moves_over_the_last_third(results, tmp_path, late, moved, flat):
    quick = tmp_path / "records" / "quick"
    for seed in range(2):
        record(quick, seed=seed, success=late[1])
        path = quick / f"labels=sds,seed={seed},task=four_rooms.json"
        data = json.loads(path.read_text())
        data["history"] = [[step, {"other_rooms": value}] for step, value in zip((10, 20, 30, 40), (0.2, 0.5, *late))]
        write_record(path, data)  # the last third: steps 30 and 40
    text = by_cell(results.build("quick", tmp_path / "records", tmp_path, reps=100))
    assert f"| four_rooms / other_rooms | {moved} | - |" in text and "at least 4 evaluations" in text
    assert f"{flat} of 1 curves move by less than 0.05" in text


@pytest.mark.parametrize(
    ("late", "drift"),
    [
        ((0.5, 0.6, 0.7, 0.8), 0.3),
        ((0.8, 0.7, 0.6, 0.5), -0.3),
        ((0.9, 1.0, 1.0, 0.9), 0.0),  # a swing of 0.1 around a level
        ((0.5, 0.9, 0.1, 0.5), -0.24),  # level from first to last, the line falls
    ],
)
def test_the_drift_is_the_change_of_each_seeds_least_squares_line_over_the_last_third(results, late, drift, seed_stats):
    steps = [0, 10, 20, 30, 40, 50, 60, 70, 80, 90]  # the last third: steps 60 to 90
    values = np.array([[0.0, 0.1, 0.2, 0.3, 0.3, 0.3, *late], [0.0] * 6 + [0.5] * 4])
    assert seed_stats.drifts(steps, values) == pytest.approx([drift, 0.0])


@pytest.mark.parametrize(
    ("sds_late", "moved", "check"),
    [
        ((0.5, 0.6, 0.7), "0.20", "1 of 2 do. Still rising: sds on four_rooms / other_rooms (0.20 [0.20, 0.20]); "
         "still falling: none."),
        ((0.7, 0.6, 0.5), "0.20", "1 of 2 do. Still rising: none; still falling: sds on four_rooms / other_rooms "
         "(-0.20 [-0.20, -0.20])."),
        ((0.58, 0.6, 0.62), "0.04", "0 of 2 do. Still rising: none; still falling: none."),  # steady, by under 0.05
        # seeds that disagree: a mean drift of 0.08 whose interval holds 0
        ([(0.5, 0.6, 0.7)] * 3 + [(0.7, 0.6, 0.5), (0.6, 0.6, 0.6)], "0.08", "0 of 2 do. Still rising: none;"),
    ],
)  # fmt: skip
def test_the_page_names_each_curve_that_drifts_and_not_one_that_only_swings(results, tmp_path, sds_late, moved, check):
    quick = tmp_path / "records" / "quick"
    for seed in range(5):
        sds_seed = sds_late[seed] if isinstance(sds_late, list) else sds_late
        for labels, late in [("sds", sds_seed), ("oracle", (0.8, 1.0, 0.8))]:  # the oracle swings by 0.2, level
            record(quick, labels=labels, seed=seed, success=late[-1])
            path = quick / f"labels={labels},seed={seed},task=four_rooms.json"
            data = json.loads(path.read_text())
            # steps 0-60: the last third is steps 40-60
            data["history"] = [[s, {"other_rooms": v}] for s, v in zip(range(0, 70, 10), (0, 0, 0, 0, *late))]
            write_record(path, data)
    text = by_cell(results.build("quick", tmp_path / "records", tmp_path, reps=100))
    assert check in text and f"| four_rooms / other_rooms | {moved} | 0.20 |" in text


def test_the_late_average_is_each_runs_mean_over_its_last_third_then_over_seeds(results, tmp_path):
    quick = tmp_path / "records" / "quick"
    for seed, late in enumerate([(0.2, 0.6, 1.0), (0.4, 0.4, 0.4)]):  # run means 0.6 and 0.4 over steps 40-60
        record(quick, seed=seed, success=late[-1])
        path = quick / f"labels=sds,seed={seed},task=four_rooms.json"
        data = json.loads(path.read_text())
        data["history"] = [[step, {"other_rooms": value}] for step, value in zip((20, 30, 40, 50, 60), (0, 0, *late))]
        write_record(path, data)
    text = by_cell(results.build("quick", tmp_path / "records", tmp_path, reps=100))
    final = results_row(text, "four_rooms / other_rooms")
    late = results_row(text.split("averaged over its evaluations in the last third")[1], "four_rooms / other_rooms")
    assert final.startswith("| four_rooms / other_rooms | 0.70 [")  # the final evaluations, 1.0 and 0.4
    assert late.startswith("| four_rooms / other_rooms | 0.50 [")
    saved = json.loads((tmp_path / "results.json").read_text())["late_average"]["four_rooms / other_rooms"]["sds"]
    assert saved["per_seed"] == {"0": pytest.approx(0.6), "1": pytest.approx(0.4)}


@pytest.mark.parametrize(
    "sds_late_dip, check",
    [
        (False, "judged on these late averages instead: all 1 stand as judged on the final evaluation."),
        (
            True,
            "judged on these late averages instead: 1 of 1 move:\n\n- on four_rooms / other_rooms, against rp: SDS "
            "above it at the final evaluation, below it on the late averages (P(sds > rp) = 0.00 [0.00, 0.00], 5 and 5 "
            "seeds).",
        ),
    ],
)
def test_the_claims_are_checked_on_the_late_averages_naming_each_comparison_that_moves(
    results, tmp_path, sds_late_dip, check
):
    quick = tmp_path / "records" / "quick"
    for seed, (sds, rp) in enumerate(zip([0.9, 0.8, 0.85, 0.95, 0.88], [0.5, 0.6, 0.55, 0.5, 0.6])):
        record(quick, seed=seed, success=sds)
        record(quick, labels="rp", seed=seed, success=rp)
        record(quick, labels="sds_blind", seed=seed, success=rp)  # a variant of SDS, not a claim's baseline
        if sds_late_dip:  # SDS at 0 one evaluation before its last: its late average falls below rp's
            path = quick / f"labels=sds,seed={seed},task=four_rooms.json"
            data = json.loads(path.read_text())
            data["history"].insert(1, [8, {"other_rooms": 0.0}])
            write_record(path, data)
    text = by_cell(results.build("quick", tmp_path / "records", tmp_path, reps=200))
    assert "- **SDS above each baseline**, on four_rooms / other_rooms: supported against rp" in text
    assert check in text


@pytest.mark.parametrize("positive_share", [0.0, 0.25, 1.0])
@pytest.mark.parametrize("contexts", [[0, 0, 0, 0], [1, 1, 1, 0], [1, 1, 1, 1]])
def test_the_oracle_reward_share_is_the_share_of_rows_in_the_drawn_contexts_goal_set(positive_share, contexts):
    class RightHalf:  # context 1: the goal set is x > 0; context 0: x <= 0
        def success(self, xy, contexts):
            return (xy[:, 0] > 0) == contexts.bool()

    positives = int(positive_share * 1000)
    next_xy = torch.cat([torch.ones(positives, 2), -torch.ones(1000 - positives, 2)])
    share = load_script("benchmarks/play_data.py").oracle_reward_share(
        RightHalf(), next_xy, torch.tensor(contexts), 100_000, torch.Generator().manual_seed(0)
    )
    right = sum(contexts) / len(contexts)  # the contexts are drawn uniformly, so each half as often as it is listed
    expected = right * positive_share + (1 - right) * (1 - positive_share)
    assert share == pytest.approx(expected, abs=0.01)


@pytest.mark.parametrize("room", [1, 2, 3])
def test_the_play_data_route_is_a_shortest_path_from_the_start_into_the_room(room):
    from torchrl_sds.tasks.registry import make_task

    task = make_task("four_rooms", "Medium")
    path = torch.tensor(load_script("benchmarks/play_data.py").route_to_room(task, room))
    maze = task.maze
    assert path[0].tolist() == task.start_cell.tolist()
    assert ((path[1:] - path[:-1]).abs().sum(-1) == 1).all() and (maze.cell_index(path) >= 0).all()
    low, high = task.rooms[room]
    assert ((maze.cell_to_xy(path[-1]) >= low) & (maze.cell_to_xy(path[-1]) <= high)).all()
    assert not any(((maze.cell_to_xy(cell) >= low) & (maze.cell_to_xy(cell) <= high)).all() for cell in path[:-1])
    assert len(path) - 1 == maze.distance[maze.cell_index(task.start_cell), maze.cell_index(path[-1])]


def test_an_sds_update_with_a_separate_actor_batch_costs_the_flops_of_a_plain_update_on_its_rows(capsys):
    update_flops = load_script("benchmarks/update_flops.py")
    update_flops.main(["--batch-size", "16", "--hidden", "16", "--depth", "1"])
    rows = [line.split("|") for line in capsys.readouterr().out.splitlines() if line.startswith(("| iql", "| cql"))]
    assert {row[1].strip(): float(row[4]) for row in rows} == {"iql": 1.0, "cql": 1.0}


@pytest.mark.parametrize("batch_size, hidden, depth", [(8, 16, 1), (32, 16, 2)])
@pytest.mark.parametrize("seed", [0, 1])
def test_the_hand_written_iql_computes_the_example_terms_on_the_same_weights(batch_size, hidden, depth, seed):
    training_step = load_script("benchmarks/training_step.py")
    torch.manual_seed(seed)
    buffer = training_step.make_buffer(batch_size, 200, torch.Generator().manual_seed(seed))
    loss_module, *_ = training_step.make_example("iql", buffer.sds, hidden, depth)
    losses_of = training_step.SDSLoss(loss_module)
    with torch.no_grad():  # targets unlike the online Q networks, so that reading the wrong ones shows
        for target in loss_module.target_qvalue_network_params.values(True, True):
            target.add_(0.1 * torch.randn_like(target))
        scale = loss_module.actor_network_params.flatten_keys(".")
        next(v for k, v in scale.items() if k.endswith("state_independent_scale")).fill_(-0.3)
    state_dim = training_step.OBS_DIM + training_step.NUM_CONTEXTS
    hand = training_step.HandwrittenIQL(
        buffer.sds.action_space, state_dim, hidden, depth, training_step.Config(), compile_loss=False
    )
    hand.copy_weights(loss_module)
    sample = buffer.sample()
    assert sample["is_fictitious"].any() and (sample["next", "terminated"].any())
    example = losses_of(sample.clone())
    hand_written = hand.losses(sample[:batch_size], sample[batch_size:])
    assert set(hand_written) == {"loss_actor", "loss_qvalue", "loss_value"}
    for key, value in hand_written.items():
        torch.testing.assert_close(value, example[key], rtol=1e-6, atol=1e-6)


def test_the_matmul_floor_replays_the_products_of_the_update(capsys):
    training_step = load_script("benchmarks/training_step.py")
    update_flops = load_script("benchmarks/update_flops.py")
    buffer = training_step.make_buffer(16, 200, torch.Generator().manual_seed(0))
    for name in ("iql", "cql"):
        update = training_step.example_update(name, buffer.sds, 16, 1, None)
        floor, products = training_step.matmul_floor(update, buffer.sample())
        with update_flops.MatmulFlops() as replayed:
            floor()
        loss_module, *_ = training_step.make_example(name, buffer.sds, 16, 1)
        counted = update_flops.update_flops(
            training_step.SDSLoss(loss_module), buffer.sample(), training_step.LOSS_TERMS[name]
        )
        assert products > 0 and replayed.total == counted


def test_the_training_step_benchmark_times_every_way(capsys):
    training_step = load_script("benchmarks/training_step.py")
    argv = ["--batch-size", "8", "--hidden", "8", "--depth", "1", "--size", "100", "--seconds", "0.01"]
    training_step.main([*argv, "--repeats", "1", "--no-compile"])
    rows = [
        line.split("|")[1:-1] for line in capsys.readouterr().out.splitlines() if line.startswith(("| iql", "| cql"))
    ]
    ways = [(loss.strip(), way.strip().split(" (")[0]) for loss, way, *_ in rows]
    assert ways == [
        ("iql", "example"),
        ("iql", "plain loss on B labelled rows"),
        ("iql", "hand-written"),
        ("iql", "matmul floor"),
        ("cql", "example"),
        ("cql", "plain loss on B labelled rows"),
        ("cql", "matmul floor"),
    ]
    assert all(float(row[2]) > 0 for row in rows)
    assert [row[3].strip() for row in rows if row[1].strip() == "example"] == ["1.00x", "1.00x"]


@pytest.mark.parametrize("write", [True, False], ids=["written", "dry run"])
def test_rekeying_moves_only_the_records_of_the_old_code_of_a_labelling_that_learns_the_same_bits(
    rekey, tmp_path, write
):
    quick = tmp_path / "records" / "quick"
    moved = record(quick, labels="sds", seed=0, code="old-sds")
    other_code = record(quick, labels="sds", seed=1, code="older-sds")
    other_bits = record(quick, labels="oracle", seed=0, code="old-oracle")
    (quick / "summary.json").write_text('{"success": 0.5}')  # not a run's record: left alone
    untouched = {path: path.read_text() for path in (other_code, other_bits, quick / "summary.json")}
    before, after = {"sds": "old-sds", "oracle": "old-oracle"}, {"sds": "new-sds", "oracle": "new-oracle"}
    counts = rekey.rekey_records(tmp_path / "records", before, after, {"sds": True, "oracle": False}, write=write)
    assert counts == {"sds": 1, "oracle": 0}
    assert {path: path.read_text() for path in untouched} == untouched
    moved_record = json.loads(moved.read_text())
    assert (moved_record["code"], moved_record.get("rekeyed_from")) == (
        ("new-sds", "old-sds") if write else ("old-sds", None)
    )
