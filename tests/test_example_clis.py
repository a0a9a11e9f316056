"""The examples' command lines (hydra, ``sds_paper.cli``): every setting documented in
``--help``, and a wrong value refused before any work, naming the setting."""

from __future__ import annotations

import re

import pytest
from conftest import help_meanings, load_script, run_script

from sds_paper.baselines import LABELLINGS
from sds_paper.cli import field_docs


@pytest.mark.parametrize(
    "script, shown",
    [
        ("paper/sds_maze", [f"labels=sds  (str: {' | '.join(LABELLINGS)})", "preset: paper, quick", "sweep: "]),
        ("paper/ant_controller", ["training_maze=open  (str: open | UMaze | Medium | Large)"]),
        ("paper/sds_gridworld", ["loss=iql  (str: iql | cql)"]),
    ],
)
def test_help_lists_every_setting_with_its_default_and_meaning(script, shown):
    config = load_script(f"{script}.py").Config
    done = run_script(f"{script}.py", "--help")
    assert done.returncode == 0, done.stderr
    docs = field_docs(config)
    assert all(docs.values()), "a setting has no comment to show"
    assert help_meanings(done.stdout, config) == docs
    assert all(line in done.stdout for line in shown)


REFUSALS = [
    ("paper/sds_maze", ["compile=maybe"], "Value 'maybe' is not a valid bool.*full_key: compile"),
    ("paper/sds_maze", ["labels=sdss"], "refused, before any work: labels must be one of"),
    ("paper/sds_maze", ["steps=0"], "refused, before any work: steps must be positive, got 0"),
    ("paper/sds_maze", ["-m", "seed=0,-1"], "refused, before any work: seed must be non-negative, got -1"),
    ("paper/ant_controller", ["compile=maybe"], "Value 'maybe' is not a valid bool.*full_key: compile"),
    ("paper/ant_controller", ["traversal_maze=Huge"], "refused, before any work: traversal_maze must be one of"),
    ("paper/ant_controller", ["tau=2"], "refused, before any work: tau must be in \\[0, 1\\], got 2.0"),
    ("paper/sds_gridworld", ["steps=many"], "Value 'many' of type 'str' could not be converted to Integer.*steps"),
    ("paper/sds_gridworld", ["loss=dqn"], "refused, before any work: loss must be one of"),
    (
        "paper/sds_gridworld",
        ["fictitious_ratio=1.5"],
        "refused, before any work: fictitious_ratio must be in \\[0, 1\\]",
    ),
]


@pytest.mark.parametrize(
    "script, overrides, message", REFUSALS, ids=[f"{script}:{overrides[-1]}" for script, overrides, _ in REFUSALS]
)
def test_a_wrong_value_on_the_command_line_is_refused_naming_it_before_any_work(tmp_path, script, overrides, message):
    data_root = [f"data_root={tmp_path / 'minari'}"] if script == "paper/sds_maze" else []  # the one loading data
    done = run_script(f"{script}.py", *overrides, f"output_dir={tmp_path / 'run'}", *data_root)
    assert done.returncode == 1 and re.search(message, done.stderr, flags=re.DOTALL), done.stderr
    assert not any(tmp_path.iterdir())  # no folder made, no data loaded
