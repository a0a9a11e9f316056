"""The package's metadata gives ranges; constraints.txt pins the tested set inside them."""

from __future__ import annotations

import configparser
import importlib.metadata
import json
import re
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest
from packaging.requirements import Requirement

import torchrl_sds

ROOT = Path(__file__).parents[1]
PINNED = ("torch", "torchrl", "tensordict")


def install_requires() -> dict[str, Requirement]:
    config = configparser.ConfigParser()
    config.read(ROOT / "setup.cfg")
    lines = [line for line in config["options"]["install_requires"].splitlines() if line.strip()]
    return {(requirement := Requirement(line)).name: requirement for line in lines}


def constraints() -> dict[str, str]:
    lines = (ROOT / "constraints.txt").read_text().splitlines()
    pins = [line.split("==") for line in lines if line.strip() and not line.startswith("#")]
    return {name.strip(): version.strip() for name, version in pins}


@pytest.mark.parametrize("name", PINNED)
def test_the_metadata_gives_a_range_and_the_constraints_a_version_inside_it(name):
    requirement = install_requires()[name]
    assert not any(spec.operator in ("==", "===") for spec in requirement.specifier), requirement
    assert requirement.specifier.contains(constraints()[name])


@pytest.mark.parametrize("name", PINNED)
def test_the_tests_run_on_the_pinned_set(name):
    assert importlib.metadata.version(name).split("+")[0] == constraints()[name]


def extras() -> set[str]:
    config = configparser.ConfigParser()
    config.read(ROOT / "setup.cfg")
    return set(config["options.extras_require"])


# What a user of the method imports: none of it may need an optional stack.
CORE = (
    "torchrl_sds",
    "torchrl_sds.actions",
    "torchrl_sds.buffer",
    "torchrl_sds.files",
    "torchrl_sds.context",
    "torchrl_sds.env",
    "torchrl_sds.goals",
    "torchrl_sds.loss",
    "torchrl_sds.transform",
    "torchrl_sds.validation",
    "torchrl_sds.tasks",  # the tasks' geometry and contexts, and the gridworld: no simulator
    "torchrl_sds.tasks.gridworld",
)

IMPORT_EVERY_MODULE = """
import importlib, json, pkgutil, torchrl_sds
outcome = {}
for module in ["torchrl_sds", *(m.name for m in pkgutil.walk_packages(torchrl_sds.__path__, "torchrl_sds."))]:
    try:
        importlib.import_module(module)
        outcome[module] = None
    except ImportError as error:
        outcome[module] = str(error)
print(json.dumps(outcome))
"""


@pytest.fixture(scope="module")
def fresh_venv(tmp_path_factory) -> Path:
    """A venv holding the wheel ``python -m build`` makes and only its required dependencies (the tested versions)."""
    folder = tmp_path_factory.mktemp("wheel")
    build = [sys.executable, "-m", "build", "--no-isolation", "--outdir", str(folder), str(ROOT)]
    subprocess.run(build, check=True, capture_output=True)  # the sdist and, from it, the wheel
    (wheel,) = folder.glob("torchrl_sds-*.whl")
    venv = folder / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    install = [str(python), "-m", "pip", "--disable-pip-version-check", "-q", "install"]
    subprocess.run([*install, "-c", str(ROOT / "constraints.txt"), str(wheel)], check=True)
    return python


def test_a_fresh_venv_with_only_the_required_dependencies_imports_the_core_and_names_the_extras(fresh_venv):
    done = subprocess.run([str(fresh_venv), "-c", IMPORT_EVERY_MODULE], capture_output=True, text=True, check=True)
    outcome = json.loads(done.stdout.splitlines()[-1])
    assert set(CORE) <= set(outcome) and all(outcome[module] is None for module in CORE), outcome
    failed = {module: message for module, message in outcome.items() if message is not None}
    named = {module: re.search(r"pip install 'torchrl-sds\[(\w+)\]'", message) for module, message in failed.items()}
    assert all(match is not None and match.group(1) in extras() for match in named.values()), failed
    assert failed, "the fresh venv has no optional stack, so the modules that need one must refuse"


def test_the_wheel_and_the_sdist_hold_the_method_and_not_the_benchmark(fresh_venv):
    (wheel,) = fresh_venv.parents[2].glob("torchrl_sds-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        tops = {name.split("/")[0] for name in archive.namelist()}
    assert tops == {"torchrl_sds", f"torchrl_sds-{torchrl_sds.__version__}.dist-info"}
    (sdist,) = fresh_venv.parents[2].glob("torchrl_sds-*.tar.gz")
    with tarfile.open(sdist) as archive:
        names = {name.split("/", 2)[1] for name in archive.getnames() if name.count("/")}
    assert "torchrl_sds" in names and not names & {"paper", "sds_paper", "examples", "benchmarks", "docs"}


def test_the_fresh_venv_holds_no_optional_stack(fresh_venv):
    optional = ("gymnasium", "hydra", "matplotlib", "minari")
    probe = f"import importlib.util as u; print([m for m in {optional!r} if u.find_spec(m)])"
    done = subprocess.run([str(fresh_venv), "-c", probe], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
