"""Runs sweeps' grids in lanes, one process per job, for a machine without a scheduler.

The lanes share one queue: the named sweeps' jobs in their grids' order (``results.grid``:
seed-major), those whose record the current code made, of the settings the sweep plans, left
out. Each lane claims the first job that no running lane holds, runs it as a one-job multirun of
``paper/sds_maze.py`` (docs/sweeps.md), so that a job's memory goes with its process, and
claims the next when it is done; a lane that finishes early so takes over the work of the others,
however long their jobs are. A claim is a file naming its lane's process, and a claim whose
process is gone is free again, as is a broken one that names no process (warned about, naming
the file). A job resumes from its checkpoint if it has one, so a killed lane loses at most a
checkpoint's steps when a lane is started again. With ``--commit`` each record is committed as
its job finishes.

Two lanes on two cores, one thread each, the sweeps in the order the issue would cut them last
(the main table first, the optional ten seeds last):

    OMP_NUM_THREADS=1 python paper/lanes.py quick ablations held_out language quick_ten_seeds --lane 0 --commit &
    OMP_NUM_THREADS=1 python paper/lanes.py quick ablations held_out language quick_ten_seeds --lane 1 --commit &

``touch outputs/lanes/stop`` ends each lane when its current job is done; a SIGTERM (``kill``) or
Ctrl-C ends a lane at once, with its job's whole process group.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

from results import PAGES, RECORDS, SCRIPT, current_code, differing, grid, planned_config, record_path

from sds_paper.records import read_record
from torchrl_sds.files import write_text_atomically

ROOT = Path(__file__).resolve().parents[1]
LANES = ROOT / "outputs" / "lanes"


def recorded(path: Path, sweep: str | None = None, job: dict | None = None) -> bool:
    """Whether ``path`` holds a record that the current code of its labelling made and, given the ``job``
    of ``sweep``, of the settings the sweep plans for it (``results.planned_config``), as its page needs.

    A file there that is not a record (``read_record`` refuses it) is warned about, naming it, and counts
    as none: its job is tried once, and its run refuses the file in turn, in the job's log.
    """
    if not path.exists():
        return False
    try:
        record = read_record(path)
    except ValueError as error:
        warnings.warn(f"{error} Its job counts as not recorded.", stacklevel=2)
        return False
    if record.get("code") != current_code(record["config"].get("labels")):
        return False
    return job is None or not differing(record, planned_config(sweep, job))


def pending_jobs(sweeps: list[str], records: Path = RECORDS) -> list[tuple[str, dict]]:
    """The sweeps' jobs, ``(sweep, job)``, in their grids' order, the ones recorded as planned (:func:`recorded`)
    left out."""
    jobs = [(sweep, job) for sweep in sweeps for job in grid(sweep)]
    return [(sweep, job) for sweep, job in jobs if not recorded(record_path(sweep, job, records), sweep, job)]


@contextlib.contextmanager
def locked(path: Path):
    """Holds the lock file at ``path``, one process at a time."""
    with open(path, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield


def running(pid: int) -> bool:
    """Whether a process ``pid`` exists."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's
        return True
    return True


def claim_path(sweep: str, job: dict, lanes: Path) -> Path:
    """The file by which a lane holds the job: its sweep's folder, named as the job's record."""
    return lanes / "claims" / sweep / f"{record_path(sweep, job).stem}.pid"


def holder(path: Path) -> int | None:
    """The process that the claim file at ``path`` names; None where there is no claim, or a broken one
    that names no process (``12ab``, empty, binary: a claim cut short, a stray file), which is warned
    about, naming the file, and is free: the lanes go on unattended."""
    try:
        text = path.read_bytes()
    except FileNotFoundError:
        return None
    pid = text.strip()
    if pid.isdigit() and 0 < int(pid) < 2**31:  # ASCII digits of a pid_t; 0 and -1 would name process groups
        return int(pid)
    warnings.warn(f"{path} holds {text[:40]!r}, not a lane's process id: a broken claim, taken over", stacklevel=2)
    return None


def claim(sweeps: list[str], lanes: Path, skip: set = frozenset(), records: Path = RECORDS) -> tuple[str, dict] | None:
    """Claims for this process, in the lanes' folder ``lanes``, the first pending job of the sweeps that no
    running process holds and that is not in ``skip`` (keys ``(sweep, record name)``); None where there is none.
    A broken claim (:func:`holder`) holds nothing."""
    with locked(lanes / "claims.lock"):
        for sweep, job in pending_jobs(sweeps, records):
            path = claim_path(sweep, job, lanes)
            if (sweep, path.stem) in skip:
                continue
            pid = holder(path)
            if pid is not None and running(pid):
                continue
            path.parent.mkdir(parents=True, exist_ok=True)
            write_text_atomically(path, str(os.getpid()))
            return sweep, job
    return None


def commit(path: Path, message: str, root: Path = ROOT) -> None:
    """Commits the record at ``path`` alone (whatever else is staged stays staged), one lane at a time;
    a record already committed as it is (by another lane) is left alone."""
    with locked(LANES / "git.lock"):
        changed = subprocess.run(
            ["git", "status", "--porcelain", "--", str(path)], cwd=root, check=True, capture_output=True, text=True
        )
        if not changed.stdout.strip():
            return
        subprocess.run(["git", "add", str(path)], cwd=root, check=True)
        subprocess.run(["git", "commit", "-q", "-m", message, "--", str(path)], cwd=root, check=True)


def exited(pid: int) -> bool:
    """Whether child ``pid`` has ended, found without reaping it: ``Popen.wait``, interrupted by the
    signal whose handler asks, holds the lock that ``Popen.wait(timeout)`` and ``Popen.poll`` need."""
    try:
        return os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None
    except ChildProcessError:  # already reaped
        return True


def run_job(command: list[str], log: Path, grace_seconds: float = 30.0) -> int:
    """Runs a job's ``command`` in a process group of its own, its output into ``log``, and returns its
    exit status. A SIGTERM or SIGINT to the lane ends the job's whole group (SIGTERM, then SIGKILL
    once the job has ended or ``grace_seconds`` have passed), then the lane: hydra's joblib workers
    outlive a killed parent, and one left training would write the job's checkpoint beside the
    job's next start."""
    with open(log, "w") as output:
        job = subprocess.Popen(command, cwd=ROOT, stdout=output, stderr=output, start_new_session=True)

        def end_job(signum, frame):
            try:
                os.killpg(job.pid, signal.SIGTERM)
            except ProcessLookupError:
                raise SystemExit(128 + signum) from None
            deadline = time.monotonic() + grace_seconds
            while not exited(job.pid) and time.monotonic() < deadline:
                time.sleep(0.1)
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
    parser.add_argument("--lane", type=int, required=True, help="this lane's number, which names its job's log")
    parser.add_argument("--commit", action="store_true", help="commit each record as its job finishes")
    args = parser.parse_args(argv)
    LANES.mkdir(parents=True, exist_ok=True)
    print(f"lane {args.lane}: {len(pending_jobs(args.sweeps))} jobs not yet recorded", flush=True)
    failed = set()  # tried by this lane and left unrecorded: not claimed again, so a broken job cannot loop
    while not (LANES / "stop").exists():
        claimed = claim(args.sweeps, LANES, skip=failed)
        if claimed is None:
            print(f"{time.strftime('%F %T')} no job left to claim", flush=True)
            return
        sweep, job = claimed
        overrides = [f"{k}={v}" for k, v in job.items()]
        path = record_path(sweep, job)
        print(f"{time.strftime('%F %T')} start sweep={sweep} {' '.join(overrides)}", flush=True)
        log = LANES / f"job-{args.lane}.log"
        try:
            status = run_job([sys.executable, str(SCRIPT), "-m", f"sweep={sweep}", *overrides], log)
        finally:
            claim_path(sweep, job, LANES).unlink(missing_ok=True)
        print(f"{time.strftime('%F %T')} exit {status}: {path.relative_to(ROOT)}", flush=True)
        if not recorded(path, sweep, job):  # the next job overwrites the log: keep why this one failed
            failed.add((sweep, path.stem))
            print("".join(log.read_text(errors="replace").splitlines(keepends=True)[-20:]), flush=True)
        elif args.commit:
            commit(path, f"Record: {sweep} sweep, {', '.join(overrides)}")
    print(f"{LANES / 'stop'} exists: stopping", flush=True)


if __name__ == "__main__":
    main()
