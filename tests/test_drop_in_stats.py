"""paper/drop_in.py: run records in, per-seed values out (the statistics are rliable's)."""

from __future__ import annotations

import json

import pytest
from conftest import load_script


@pytest.fixture(scope="module")
def drop_in():
    return load_script("paper/drop_in.py")


def test_an_example_run_and_a_logged_run_are_recorded_per_arm_and_seed(drop_in, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "summary.json").write_text(
        json.dumps(
            {
                "success": {"other_rooms": 0.62},
                "success_per_context": {"other_rooms": {"1": 1.0}},
                "history": [[5000, {"other_rooms": 0.62}]],
                "context_blind_success": {"other_rooms": 0.38},
                "train_seconds": 12.0,
                "config": {"seed": 3, "actor_rows": "separate"},
            }
        )
    )
    records = tmp_path / "records"
    drop_in.record(run, "separate", records)
    log = tmp_path / "run.log"
    log.write_text("success 0.10 over 100 episodes\nsuccess 0.70 over 100 episodes\n")
    drop_in.record_log(log, "torchrl_iql_sds_loss", 1, "python iql_offline.py", records)
    assert drop_in.load(records) == {"separate": {3: 0.62}, "torchrl_iql_sds_loss": {1: 0.70}}
    recorded = json.loads((records / "separate" / "seed3.json").read_text())
    assert recorded["command"] == "python paper/sds_maze.py actor_rows=separate seed=3"


def test_an_unfinished_log_is_refused(drop_in, tmp_path):
    log = tmp_path / "run.log"
    log.write_text("step 100\n")
    with pytest.raises(ValueError, match="did not finish"):
        drop_in.record_log(log, "arm", 0, "cmd", tmp_path)
