"""The package's metadata gives ranges; constraints.txt pins the tested set inside them."""

from __future__ import annotations

import configparser
import importlib.metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement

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
