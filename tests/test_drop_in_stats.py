"""paper/drop_in.py: the sweeps' records of each arm in, per-seed and late values out (the statistics are rliable's)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import load_script


@pytest.fixture(scope="module")
def drop_in():
    return load_script("paper/drop_in.py")


def write_runs(drop_in, records, finals, **config):
    """A record per arm and seed: success ``finals[arm index] + seed / 100`` at the end, 0 before the last third."""
    for index, (arm, (sweep, name, _)) in enumerate(drop_in.ARMS.items()):
        for seed in drop_in.SEEDS:
            final = finals[index] + seed / 100
            history = [[step, {"other_rooms": final if step >= 40 else 0.0}] for step in (20, 40, 60)]
            record = {
                "success": {"other_rooms": final},
                "history": history,
                "config": {"seed": seed, "steps": 60, "actor_rows": arm, "record": name} | config.get(arm, {}),
            }
            path = records / sweep / f"{name.format(seed=seed)}.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(record))


def test_each_arm_is_a_row_of_its_seeds_final_and_late_success(drop_in, tmp_path):
    write_runs(drop_in, tmp_path, [0.9, 0.8, 0.5, 0.7, 0.1])
    header, _, *rows = drop_in.table(drop_in.load(tmp_path), reps=200).splitlines()
    assert header.startswith("| update, actor | per seed |") and len(rows) == len(drop_in.ARMS)
    cells = [[cell.strip() for cell in row.strip("|").split("|")] for row in rows]
    assert [row[0] for row in cells] == list(drop_in.ARMS)
    assert cells[2][1] == "0.50, 0.51, 0.52" and cells[2][2].startswith("0.51 [")
    assert cells[2][4].startswith("0.51 [")  # the last third: the evaluations at steps 40 and 60, both final
    assert cells[0][5:] == ["", ""]  # the default is compared with nothing
    # the stock TanhNormal with SDSLoss's TanhNormal, whose every seed beats every one of it
    assert cells[4][5] == "SDSLoss, TanhNormal" and cells[4][6].startswith("1.00 [")


def test_a_missing_run_is_named_with_the_commands_that_train_it(drop_in, tmp_path):
    write_runs(drop_in, tmp_path, [0.9] * len(drop_in.ARMS))
    missing = tmp_path / "ablations" / "ablation=actor_rows_all_tanh_normal,seed=1.json"
    missing.unlink()
    with pytest.raises(SystemExit, match=f"{missing}.*\n.*sweep=quick.*\n.*sweep=ablations"):
        drop_in.load(tmp_path)


def test_an_arm_that_changes_another_setting_is_refused(drop_in, tmp_path):
    write_runs(drop_in, tmp_path, [0.9] * len(drop_in.ARMS), **{"stock, Gaussian": {"steps": 30}})
    with pytest.raises(ValueError, match=r"stock, Gaussian's seed 0 differs in \['steps'\]"):
        drop_in.load(tmp_path)


def test_the_pages_table_is_what_the_script_prints_from_the_records(drop_in):
    page = (Path(__file__).parents[1] / "docs" / "drop_in.md").read_text()
    assert f"\n\n{drop_in.table(drop_in.load())}\n\n" in page
