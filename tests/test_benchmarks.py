"""benchmarks/results.py: the table, intervals and plots it writes, and reuse of finished runs."""

from __future__ import annotations

import dataclasses
import json
import shutil
from types import SimpleNamespace

import pytest
from conftest import load_script


@pytest.fixture(scope="module")
def results():
    return load_script("benchmarks/results.py")


def test_seed_interval(results):
    mean, low, high = results.seed_interval([0.5, 0.7, 0.6])
    assert mean == pytest.approx(0.6)
    # t(0.975, 2) = 4.303, sd = 0.1
    assert (high - low) / 2 == pytest.approx(4.303 * 0.1 / 3**0.5, rel=1e-3)
    assert results.seed_interval([1.0, 1.0]) == (1.0, 1.0, 1.0)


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
)


def tiny_quick_mode(results, tmp_path, monkeypatch, seeds):
    config = {**TINY, "data_root": str(tmp_path / "minari")}
    monkeypatch.setitem(
        results.MODES, "quick", dict(tasks=["four_rooms"], methods=["sds", "oracle"], seeds=seeds, config=config)
    )


def forbid_training(results, monkeypatch):
    """Make ``results`` fail the test if it trains a run: what it reports must be reused."""
    example = results.load_example()
    stub = SimpleNamespace(
        Config=example.Config,
        NOT_LEARNED=example.NOT_LEARNED,
        main=lambda cfg: pytest.fail(f"trained {cfg.output_dir}"),
    )
    monkeypatch.setattr(results, "load_example", lambda: stub)


def test_quick_mode_writes_table_and_plots_and_reuses_runs(results, tmp_path, monkeypatch):
    tiny_quick_mode(results, tmp_path, monkeypatch, seeds=2)
    argv = ["--runs-dir", str(tmp_path / "runs"), "--docs-dir", str(tmp_path)]
    results.main(argv)
    text = (tmp_path / "results.md").read_text()
    assert "`python benchmarks/results.py`" in text and "2 seeds" in text
    (row,) = [line for line in text.splitlines() if line.startswith("| four_rooms / other_rooms")]
    assert row.count("[") == 2  # one interval per method
    for picture in ("results.png", "results_curves.png", "results_values_four_rooms.png"):
        assert (tmp_path / picture).stat().st_size > 10_000
    assert "(results_values_four_rooms.png)" in text
    # a second call reuses every finished run, and so does one from a moved runs directory
    forbid_training(results, monkeypatch)
    results.main(argv)
    assert row in (tmp_path / "results.md").read_text().splitlines()
    (tmp_path / "runs").rename(tmp_path / "moved")
    results.main(["--runs-dir", str(tmp_path / "moved"), "--docs-dir", str(tmp_path)])
    assert row in (tmp_path / "results.md").read_text().splitlines()
    # ... and one on a machine without the runs: the page comes back from the records beside it
    assert sorted(p.name for p in (tmp_path / "records" / "quick" / "four_rooms" / "sds").iterdir()) == [
        "seed0.json",
        "seed1.json",
    ]
    shutil.rmtree(tmp_path / "moved")
    results.main(argv)
    assert (tmp_path / "results.md").read_text() == text


def test_a_record_of_other_settings_is_not_reused(results, tmp_path, monkeypatch):
    tiny_quick_mode(results, tmp_path, monkeypatch, seeds=1)
    argv = ["--runs-dir", str(tmp_path / "runs"), "--docs-dir", str(tmp_path)]
    results.main(argv)
    shutil.rmtree(tmp_path / "runs")
    monkeypatch.setitem(results.MODES["quick"]["config"], "steps", 20)  # the same runs, trained longer
    example, trained = results.load_example(), []
    monkeypatch.setattr(example, "main", lambda cfg, main=example.main: trained.append(cfg.labels) or main(cfg))
    monkeypatch.setattr(results, "load_example", lambda: example)
    results.main(argv)
    assert trained == ["sds", "oracle"]
    record = json.loads((tmp_path / "records" / "quick" / "four_rooms" / "sds" / "seed0.json").read_text())
    assert record["config"]["steps"] == 20  # the new run's summary replaced the old record


def test_finished_only_reports_the_finished_runs_and_trains_none(results, tmp_path, monkeypatch):
    argv = ["--runs-dir", str(tmp_path / "runs"), "--docs-dir", str(tmp_path)]
    tiny_quick_mode(results, tmp_path, monkeypatch, seeds=1)
    results.main(argv)  # seed 0 of both methods
    tiny_quick_mode(results, tmp_path, monkeypatch, seeds=2)
    forbid_training(results, monkeypatch)
    results.main([*argv, "--finished-only"])
    text = (tmp_path / "results.md").read_text()
    assert "2 runs of 4" in text and "2 seeds planned" in text
    (row,) = [line for line in text.splitlines() if line.startswith("| four_rooms / other_rooms")]
    assert row.count("(1 seed)") == 2 and "[" not in row  # no interval from one seed
    assert "NaN" not in (tmp_path / "results.json").read_text()  # one seed's missing interval is null
    # a subset of the methods is its own command, and says so
    results.main([*argv, "--finished-only", "--methods", "sds"])
    assert "`python benchmarks/results.py --methods sds`: 1 run of 2" in (tmp_path / "results.md").read_text()


def test_finished_only_ablations_report_the_finished_runs_and_train_none(results, tmp_path, monkeypatch):
    argv = ["--mode", "ablations", "--seeds", "1", "--runs-dir", str(tmp_path / "runs"), "--docs-dir", str(tmp_path)]
    tiny_quick_mode(results, tmp_path, monkeypatch, seeds=1)
    monkeypatch.setattr(results, "ABLATIONS", [("default", {})])
    results.main(argv)
    monkeypatch.setattr(results, "ABLATIONS", [("default", {}), ("loss=cql", {"loss": "cql"})])
    forbid_training(results, monkeypatch)
    results.main([*argv, "--finished-only"])
    text = (tmp_path / "ablations.md").read_text()
    assert "1 run of 2" in text and "| default |" in text and "loss=cql" not in text


def test_a_claimed_run_is_refused_to_others_until_let_go(results, tmp_path):
    (tmp_path / ".running").write_text("12345")  # left by a process that died: no lock on it
    first = results.claim(tmp_path)
    assert first is not None and results.claim(tmp_path) is None
    first.close()
    second = results.claim(tmp_path)
    assert second is not None
    second.close()


@pytest.mark.parametrize(
    "means, bold", [((0.4, 0.6), [False, True]), ((0.5, 0.5), [True, True]), ((0.0, 0.0), [False, False])]
)
def test_table_bolds_the_best_mean_and_names_missing_seeds(results, means, bold):
    rows = {
        ("four_rooms", "other_rooms"): {
            "sds": dict(mean=means[0], low=means[0] - 0.1, high=means[0] + 0.1, seeds=3, blind=0.3),
            "oracle": dict(mean=means[1], low=means[1], high=means[1], seeds=1, blind=0.3),
        }
    }
    row = results.markdown_table(rows, ["sds", "oracle", "pds"], seeds=3).splitlines()[-1]
    sds, oracle, pds, blind = [cell.strip() for cell in row.split("|")[2:-1]]
    assert [cell.startswith("**") for cell in (sds, oracle)] == bold
    assert f"{means[0]:.2f} [{means[0] - 0.1:.2f}, {means[0] + 0.1:.2f}]" in sds
    assert oracle.strip("*") == f"{means[1]:.2f} (1 seed)"
    assert (pds, blind) == ("-", "0.30")


def test_runs_are_reported_in_their_order_whichever_finishes_first(results, tmp_path, monkeypatch):
    runs = {("four_rooms", "sds", seed): (tmp_path / f"seed{seed}", {}) for seed in range(3)}
    records = {key: tmp_path / "records" / f"seed{key[-1]}.json" for key in runs}
    polls = iter([None, None, {"run": 2}, {"run": 0}, None, {"run": 1}])  # of seeds 0-2, then of 1

    def finished(example, directory, settings, record):
        # a run's record is written in the poll that finds it finished, not when all are
        assert sorted(p.name for p in (tmp_path / "records").glob("*")) == sorted(
            f"seed{key[-1]}.json" for key in runs if key in found
        )
        summary = next(polls)
        if summary is not None:
            found.add(("four_rooms", "sds", summary["run"]))
        return summary

    found = set()
    monkeypatch.setattr(results, "finished", finished)
    monkeypatch.setattr(results, "claim", lambda directory: None)  # another process trains them
    summaries = results.run_all(None, runs, records, poll_seconds=0)
    assert list(summaries) == list(runs) and [s["run"] for s in summaries.values()] == [0, 1, 2]
    assert all(json.loads(records[key].read_text()) == summaries[key] for key in runs)


def test_mean_curve_averages_the_steps_every_seed_evaluated(results):
    histories = [
        [(5, {"a": 0.0}), (10, {"a": 0.2}), (20, {"a": 0.4})],  # resumed with another eval_every
        [(10, {"a": 0.4}), (20, {"a": 0.8})],
    ]
    steps, mean = results.mean_curve(histories, "a")
    assert steps == [10, 20] and mean == pytest.approx([0.3, 0.6])


def test_a_run_recorded_before_a_setting_existed_is_reused_only_at_its_default(results, tmp_path):
    example = results.load_example()
    settings = {"task": "four_rooms", "steps": 10}
    config = dataclasses.asdict(example.Config(output_dir=str(tmp_path), logger="", **settings))
    older = {k: v for k, v in config.items() if k != "depth"}  # as written before "depth" existed
    (tmp_path / "summary.json").write_text(json.dumps({"config": older}))
    assert results.finished(example, tmp_path, settings) == {"config": older}
    # how a run computes does not make it another run
    assert results.finished(example, tmp_path, {**settings, "compile": True, "device": "cuda"}) == {"config": older}
    assert results.finished(example, tmp_path, {**settings, "depth": 3}) is None
    assert results.finished(example, tmp_path, {**settings, "steps": 11}) is None


@pytest.mark.parametrize("robot", ["point", "ant"])
def test_a_run_on_other_data_is_not_reused(results, tmp_path, robot):
    example = results.load_example()
    settings = {"task": "four_rooms", "robot": robot}
    config = dataclasses.asdict(example.Config(output_dir=str(tmp_path), logger="", **settings))
    current = results.dataset_id("Medium", robot, "diverse", "quick")
    for dataset, reused in ((current, True), (current.replace("-v0", "-old-v0"), False)):
        summary = {"config": config, "dataset": dataset}
        (tmp_path / "summary.json").write_text(json.dumps(summary))
        assert (results.finished(example, tmp_path, settings) == summary) is reused


@pytest.mark.parametrize("pages", [["language"], ["antmaze"], ["language", "antmaze"]])
def test_results_page_ends_with_the_other_modes_tables_once(results, tmp_path, pages):
    (tmp_path / "results.md").write_text("# Results\n\n| a | b |\n|---|---|\n| x | 1 |\n")
    for mode in pages:
        (tmp_path / f"results_{mode}.md").write_text(
            f"# {mode}\n\nProduced by `x`: 3 runs of 8 (so far)\n\n| task | sds |\n|---|---|\n| {mode}-row | 0.5 |\n"
        )
    for _ in range(2):  # rewriting replaces the sections instead of adding them again
        results.append_sections(tmp_path)
    text = (tmp_path / "results.md").read_text()
    assert text.startswith("# Results\n\n| a | b |") and text.count("| x | 1 |") == 1
    headers = {"language": "## Instructions as contexts", "antmaze": "## AntMaze"}
    for mode, header in headers.items():
        assert text.count(header) == (mode in pages) and text.count(f"| {mode}-row | 0.5 |") == (mode in pages)
        assert text.count(f"--mode {mode}`, 3 runs of 8;") == (mode in pages)  # a partial page stays marked
    if len(pages) == 2:
        assert text.index("## Instructions as contexts") < text.index("## AntMaze")


@pytest.mark.parametrize(
    "argv",
    [["--seeds", "0"], ["--seeds", "-2"], ["--seeds", "three"], ["--tasks", "five_rooms"]],
    ids=["seeds_0", "seeds_negative", "seeds_word", "unknown_task"],
)
def test_a_wrong_argument_is_refused_before_any_work(results, argv, tmp_path):
    with pytest.raises(SystemExit):
        results.main([*argv, "--runs-dir", str(tmp_path), "--docs-dir", str(tmp_path)])
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    "script, argv",
    [
        ("sampling", ["--repeats", "0"]),
        ("training_step", ["--batch-sizes", "0"]),
        ("memory", ["--batches", "-1"]),
        ("kill_resume", ["--trials", "0"]),
    ],
)
def test_benchmark_scripts_refuse_counts_below_one(script, argv):
    import subprocess
    import sys
    from pathlib import Path

    path = Path(__file__).parents[1] / "benchmarks" / f"{script}.py"
    done = subprocess.run([sys.executable, str(path), *argv], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "must be at least 1" in done.stderr


@pytest.mark.parametrize("damage", ["truncated", "not_a_summary"])
def test_a_damaged_record_is_refused_naming_the_file(results, tmp_path, damage):
    record = tmp_path / "seed0.json"
    record.write_text('{"config": {"seed": 0}, "succ' if damage == "truncated" else '{"success": 0.5}')
    with pytest.raises(ValueError, match="seed0.json .*delete it to train the run again"):
        results.read_summary(record)
