"""sds_paper.records: a run's record, reused only for the same settings and code."""

from __future__ import annotations

import pytest

from sds_paper import baselines, records
from sds_paper.records import code_version, find_record, write_record

SCRIPT = '''"""A script."""


def main(steps):
    """Trains."""
    return steps * 2  # the update
'''


@pytest.mark.parametrize(
    "edit, stale",
    [
        (lambda s: s.replace("# the update", "# the doubled update"), False),
        (lambda s: s.replace('"""Trains."""', '"""Trains for ``steps``."""'), False),
        (lambda s: s.replace("return steps * 2", "return (steps *\n            2)"), False),
        (lambda s: s.replace("steps * 2", "steps * 3"), True),
    ],
    ids=["comment", "docstring", "layout", "code"],
)
def test_only_a_change_of_code_changes_the_version(tmp_path, edit, stale):
    script = tmp_path / "example.py"
    script.write_text(SCRIPT)
    before = code_version(script)
    script.write_text(edit(SCRIPT))
    assert code_version(script) == before  # this process runs the code it read first
    records._source.cache_clear()  # as a new process
    assert (code_version(script) != before) is stale


PROVENANCE = {"code": "abc", "dataset": "tiny-v0", "dataset_sha256": "d1", "libraries": {"numpy": "2.4.6"}}


@pytest.mark.parametrize(
    "changed, entries",
    [
        ({"steps": 20}, {}),
        ({}, {"code": "def"}),
        ({}, {"dataset": "tiny-old-v0"}),
        ({}, {"dataset_sha256": "d2"}),  # the same id, other data
        ({}, {"libraries": {"numpy": "2.5.0"}}),
    ],
    ids=["steps", "code", "dataset", "data", "libraries"],
)
def test_a_record_is_found_only_for_its_settings_code_data_and_libraries(tmp_path, changed, entries):
    path = tmp_path / "run.json"
    config = {"seed": 0, "steps": 10, "device": "cpu"}
    write_record(path, {"config": config, "success": {"test": 0.5}, "history": [[10, {"test": 0.5}]], **PROVENANCE})
    assert find_record(path, {**config, "device": "cuda"}, ignore={"device"}, **PROVENANCE)
    assert find_record(path, {**config, **changed}, ignore={"device"}, **{**PROVENANCE, **entries}) is None
    assert find_record(tmp_path / "none.json", config) is None


def test_a_record_made_before_records_carried_their_provenance_is_not_reused(tmp_path):
    path = tmp_path / "run.json"
    finished = {"success": {"test": 0.5}, "history": [[10, {"test": 0.5}]]}
    write_record(path, {"config": {"seed": 0}, **finished, "code": "abc"})
    assert find_record(path, {"seed": 0}, **PROVENANCE) is None


LABELLINGS = list(baselines.LABELLINGS)


@pytest.mark.parametrize(
    "module, stale",
    [
        ("sds_paper/baselines/rp.py", {"rp"}),
        ("sds_paper/baselines/reward_models.py", {"rp", "uds_rp", "pds"}),
        (
            "sds_paper/baselines/hindsight.py",
            {"goal_prediction", "goal_prediction_state"},
        ),  # imported by goal_prediction.py
        ("sds_paper/baselines/goal_prediction.py", {"goal_prediction", "goal_prediction_state"}),  # one module, both
        ("sds_paper/baselines/labelling.py", set(LABELLINGS)),
        ("sds_paper/baselines/__init__.py", set(LABELLINGS)),  # make_labelling
        ("torchrl_sds/transform.py", set(LABELLINGS)),
        ("sds_paper/training_plots.py", set()),  # it only draws
    ],
)
def test_a_labellings_version_covers_its_own_baselines_and_the_common_code(monkeypatch, module, stale):
    before = {name: records.code_version(labelling=name) for name in [*LABELLINGS, None]}
    edited = package_file(module)
    assert edited.exists()
    edit = "def edited():\n    return 1\n"  # a function: what counts of __init__ is its functions
    monkeypatch.setattr(records, "_source", lambda path: path.read_text() + (edit if path == edited else ""))
    after = {name: records.code_version(labelling=name) for name in [*LABELLINGS, None]}
    assert {name for name in LABELLINGS if after[name] != before[name]} == stale
    assert (after[None] != before[None]) is (module not in records.DRAWING)  # the whole package's version


def package_file(module: str):
    """``module`` (``package/path.py``) in the package of :data:`records.PACKAGES` it names."""
    return next(package.parent / module for package in records.PACKAGES if module.startswith(f"{package.name}/"))


def test_every_module_that_only_draws_exists():
    assert all(package_file(module).exists() for module in records.DRAWING)


@pytest.mark.parametrize(
    "line, added",
    [
        ("from .hindsight import GoalReachedReward", {"hindsight.py"}),
        ("from . import goal_generator", {"goal_generator.py"}),
        ("import sds_paper.baselines.oracle as oracle", {"oracle.py"}),
        ("from sds_paper.baselines import RewardModel", "every"),  # through __init__, which imports all
        ("from ..transform import SDSTransform", set()),  # outside the baselines
    ],
)
def test_a_labellings_modules_follow_every_form_of_import(monkeypatch, line, added):
    rp = records.BASELINES / "rp.py"
    monkeypatch.setattr(records, "_source", lambda path: path.read_text() + (f"\n{line}\n" if path == rp else ""))
    modules = {path.name for path in records._labelling_modules("rp")}
    every = {path.name for path in records.BASELINES.glob("*.py")} - {"__init__.py"}
    assert modules == (
        every if added == "every" else {"rp.py", "reward_models.py", "labelling.py", "reward_labels.py"} | added
    )


def test_an_unknown_labelling_has_no_version():
    with pytest.raises(ValueError, match="Unknown labelling 'sdss'"):
        code_version(labelling="sdss")
