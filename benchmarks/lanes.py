"""Runs sweeps' grids in lanes, one process per job, for a machine without a scheduler.

The jobs of the named sweeps, in their grids' order (``results.grid``: seed-major), are dealt
to ``--lanes`` lanes in turn; this process runs lane ``--lane``'s jobs one after another, each as
a one-job multirun of ``examples/sds_maze.py`` (docs/sweeps.md), so that a job's memory goes
with its process. A job whose record the current code made is skipped without starting its
process; any other resumes from its checkpoint if it has one, so a killed lane loses at most a
checkpoint's steps when it is started again. With ``--commit`` each record is committed as its
job finishes, under a lock that the lanes share.

Two lanes on two cores, one thread each, the main table first:

    OMP_NUM_THREADS=1 python benchmarks/lanes.py quick ablations held_out quick_ten_seeds language --lane 0 --commit &
    OMP_NUM_THREADS=1 python benchmarks/lanes.py quick ablations held_out quick_ten_seeds language --lane 1 --commit &

``touch outputs/lanes/stop`` ends each lane when its current job is done; a SIGTERM (``kill``) or
Ctrl-C ends a lane at once, with its job's whole process group.
"""

from __future__ import annotations

import argparse
import fcntl
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from results import PAGES, SCRIPT, current_code, grid

from torchrl_sds.records import read_record
from torchrl_sds.validation import positive_int

ROOT = Path(__file__).resolve().parents[1]
RECORDS = ROOT / "docs" / "records"
LANES = ROOT / "outputs" / "lanes"


def record_path(sweep: str, job: dict, records: Path = RECORDS) -> Path:
    """Where the job's record goes: its sweep's folder, named as hydra names the job (sorted overrides)."""
    name = ",".join(sorted(f"{k}={v}" for k, v in job.items()))
    return records / PAGES[sweep].get("records", sweep) / f"{name}.json"


def recorded(path: Path) -> bool:
    """Whether ``path`` holds a record that the current code of its labelling made."""
    if not path.exists():
        return False
    record = read_record(path)
    return record.get("code") == current_code(record["config"].get("labels"))


def lane_jobs(sweeps: list[str], lane: int, lanes: int, records: Path = RECORDS) -> list[tuple[str, dict]]:
    """The lane's share of the sweeps' jobs, ``(sweep, job)``: every ``lanes``-th, the recorded ones left out."""
    jobs = [(sweep, job) for sweep in sweeps for job in grid(sweep)]
    return [(s, job) for s, job in jobs[lane::lanes] if not recorded(record_path(s, job, records))]


def commit(path: Path, message: str, root: Path = ROOT) -> None:
    """Commits the record at ``path`` alone (whatever else is staged stays staged), one lane at a time;
    a record already committed as it is (by another lane) is left alone."""
    with open(LANES / "git.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        changed = subprocess.run(
            ["git", "status", "--porcelain", "--", str(path)], cwd=root, check=True, capture_output=True, text=True
        )
        if not changed.stdout.strip():
            return
        subprocess.run(["git", "add", str(path)], cwd=root, check=True)
        subprocess.run(["git", "commit", "-q", "-m", message, "--", str(path)], cwd=root, check=True)


def run_job(command: list[str], log: Path, grace_seconds: float = 30.0) -> int:
    """Runs a job's ``command`` in a process group of its own, its output into ``log``, and returns its
    exit status. A SIGTERM or SIGINT to the lane ends the job's whole group (SIGKILL after
    ``grace_seconds``), then the lane: hydra's joblib workers outlive a killed parent, and one left
    training would write the job's checkpoint beside the job's next start."""
    with open(log, "w") as output:
        job = subprocess.Popen(command, cwd=ROOT, stdout=output, stderr=output, start_new_session=True)

        def end_job(signum, frame):
            os.killpg(job.pid, signal.SIGTERM)
            try:
                job.wait(timeout=grace_seconds)
            except subprocess.TimeoutExpired:
                pass
            try:  # the leader gone, its workers may linger
                os.killpg(job.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            raise SystemExit(128 + signum)

        previous = {s: signal.signal(s, end_job) for s in (signal.SIGTERM, signal.SIGINT)}
        try:
            return job.wait()
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweeps", nargs="+", choices=sorted(PAGES), help="sweeps whose jobs to run, in this order")
    parser.add_argument("--lane", type=int, required=True, help="this lane, from 0")
    parser.add_argument("--lanes", type=positive_int, default=2, help="lanes sharing the jobs (one per core)")
    parser.add_argument("--commit", action="store_true", help="commit each record as its job finishes")
    args = parser.parse_args(argv)
    if not 0 <= args.lane < args.lanes:
        parser.error(f"--lane must be in [0, {args.lanes}), got {args.lane}")
    LANES.mkdir(parents=True, exist_ok=True)
    jobs = lane_jobs(args.sweeps, args.lane, args.lanes)
    print(f"lane {args.lane} of {args.lanes}: {len(jobs)} jobs to run", flush=True)
    for sweep, job in jobs:
        if (LANES / "stop").exists():
            print(f"{LANES / 'stop'} exists: stopping", flush=True)
            return
        overrides = [f"{k}={v}" for k, v in job.items()]
        message = f"Record: {sweep} sweep, {', '.join(overrides)}"
        path = record_path(sweep, job)
        if recorded(path):  # made since the lane started, by hand or by another lane
            print(f"{time.strftime('%F %T')} already recorded: {path.relative_to(ROOT)}", flush=True)
        else:
            print(f"{time.strftime('%F %T')} start sweep={sweep} {' '.join(overrides)}", flush=True)
            log = LANES / f"job-{args.lane}.log"
            status = run_job([sys.executable, str(SCRIPT), "-m", f"sweep={sweep}", *overrides], log)
            print(f"{time.strftime('%F %T')} exit {status}: {path.relative_to(ROOT)}", flush=True)
            if status != 0:  # the next job overwrites the log: keep why this one failed
                print("".join(log.read_text().splitlines(keepends=True)[-20:]), flush=True)
        if args.commit and recorded(path):
            commit(path, message)


if __name__ == "__main__":
    main()
