import contextlib
import dataclasses
import importlib.util
import itertools
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

# Under pytest-xdist the cores are shared out among the workers (and the scripts they run):
# torch's default of one thread per core in every worker would oversubscribe them.
if "PYTEST_XDIST_WORKER_COUNT" in os.environ:
    CORES = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()  # usable cores
    THREADS = max(1, CORES // int(os.environ["PYTEST_XDIST_WORKER_COUNT"]))
    os.environ["OMP_NUM_THREADS"] = str(THREADS)
    torch.set_num_threads(THREADS)

DEVICES = [torch.device("cpu")] + ([torch.device("cuda:0")] if torch.cuda.is_available() else [])


@pytest.fixture(params=DEVICES, ids=str)
def device(request):
    return request.param


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


def load_script(relative_path: str):
    """A script of the repository (``examples/...``, ``benchmarks/...``) loaded as a module, and
    registered in ``sys.modules`` under its file name, where dataclasses look their module up.
    Its folder goes on ``sys.path``, as when Python runs it (benchmarks import ``seed_stats``)."""
    path = Path(__file__).parents[1] / relative_path
    if str(path.parent) not in sys.path:
        sys.path.insert(0, str(path.parent))
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def run_script(relative_path: str, *arguments: str, cwd=None) -> subprocess.CompletedProcess:
    """A script of the repository run as its users run it, with ``arguments`` (hydra's overrides)."""
    path = Path(__file__).parents[1] / relative_path
    return subprocess.run([sys.executable, str(path), *arguments], capture_output=True, text=True, timeout=600, cwd=cwd)


def compose_config(relative_dir: str, overrides=(), with_hydra: bool = False):
    """The config a script's ``@hydra.main`` composes from ``relative_dir`` (``paper/configs/...``,
    ``examples/sds_iql``) with ``overrides``; a script with a schema must be loaded first (it registers it)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(Path(__file__).parents[1] / relative_dir), version_base=None):
        return compose("config", overrides=list(overrides), return_hydra_config=with_hydra)


def help_meanings(help_text: str, config_class) -> dict[str, str]:
    """``{name: the meaning shown under it}`` for each field of ``config_class`` that a script's
    ``--help`` lists as ``name=default`` (``sds_paper.cli.help_page``), rewrapped on one line."""
    meanings = {}
    for f in dataclasses.fields(config_class):
        _, found, entry = help_text.partition(f"\n  {f.name}={f.default}  (")
        if found:
            lines = itertools.takewhile(lambda line: line.startswith(" " * 6), entry.splitlines()[1:])
            meanings[f.name] = " ".join(" ".join(lines).split())
    return meanings


_HOLD_FOLDER = """
import sys, time
from torchrl_sds.files import sole_writer
with sole_writer(sys.argv[1]):
    print("holding", flush=True)
    time.sleep(60)
"""


@contextlib.contextmanager
def folder_held_by_another_process(folder):
    """Another process holds ``folder`` as its sole writer (``torchrl_sds.files.sole_writer``)
    for the block, as a worker a killed multirun left running would; yields its pid."""
    holder = subprocess.Popen([sys.executable, "-c", _HOLD_FOLDER, str(folder)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "holding"
        yield holder.pid
    finally:
        holder.kill()
        holder.wait()
        holder.stdout.close()
