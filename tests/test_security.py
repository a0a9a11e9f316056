"""What the project reads never runs code, and what it writes is whole, from one writer, in its place.

The files come from the threat model of docs/reliability.md: checkpoints, goal-example folders
and run records may come from someone else. Each malicious file here would run a shell command
that creates a marker file if anything unpickled it.
"""

from __future__ import annotations

import ast
import json
import math
import multiprocessing
import os
import stat
import subprocess
import time
from pathlib import Path

import pytest
import torch
from conftest import folder_held_by_another_process, load_script
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tensordict import NonTensorData, TensorDict

from sds_paper.records import read_record
from sds_paper.resume import TrainingCheckpoint, drop_logged_after
from torchrl_sds import ContextGoalDataset
from torchrl_sds.files import (
    load_checkpoint,
    load_memmap_safely,
    save_atomically,
    sole_writer,
    write_manifest,
    write_text_atomically,
)

ROOT = Path(__file__).resolve().parents[1]


class _RunsACommand:
    """Unpickled, it runs ``touch <marker>``: what a malicious file would do."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


@pytest.fixture
def marker(tmp_path):
    path = tmp_path / "code-ran"
    yield path
    assert not path.exists(), "a load ran the file's code"


# --- checkpoints -------------------------------------------------------------------------------


@pytest.mark.parametrize("where", ["top", "nested", "history"])
def test_a_checkpoint_that_needs_pickle_is_refused_unread(tmp_path, marker, where):
    state = {"step": 1, "loss_module": {}, "optimizer": {}, "rng": torch.get_rng_state(), "history": [], "config": {}}
    payload = _RunsACommand(marker)
    if where == "top":
        state["extra"] = payload
    elif where == "nested":
        state["loss_module"] = {"weight": [payload]}
    else:
        state["history"] = [(1, payload)]
    path = tmp_path / "checkpoint.pt"
    torch.save(state, path)
    with pytest.raises(RuntimeError, match=r"checkpoint.pt' holds an object only pickle can rebuild \(posix.system\)"):
        load_checkpoint(path)
    with pytest.raises(RuntimeError, match="refused unread"):
        TrainingCheckpoint(path, {}).load()


def test_the_examples_resume_path_refuses_a_malicious_checkpoint_before_any_work(tmp_path, marker):
    example = load_script("paper/sds_maze.py")
    cfg = example.Config(maze="UMaze", data_size="tiny", output_dir=str(tmp_path / "run"), data_root=str(tmp_path))
    (tmp_path / "run").mkdir()
    torch.save({"step": _RunsACommand(marker)}, tmp_path / "run" / "checkpoint.pt")
    with pytest.raises(RuntimeError, match="only pickle can rebuild"):
        example.main(cfg, dataset_sha256="not needed: refused first")
    assert not (tmp_path / "sds").exists()  # no data recorded: refused before any work


def test_a_genuine_checkpoint_loads_as_it_was_saved(tmp_path):
    net = torch.nn.Linear(3, 2)
    optimizer = torch.optim.Adam(net.parameters())
    net(torch.randn(4, 3)).sum().backward()
    optimizer.step()
    run = TrainingCheckpoint(tmp_path / "checkpoint.pt", {"lr": 1e-3, "steps": 5})
    run.save(5, net, optimizer, history=[(5, {"test": 0.5})], train_seconds=1.5)
    state = run.load()
    assert state["history"] == [(5, {"test": 0.5})] and state["train_seconds"] == 1.5
    assert torch.equal(state["loss_module"]["weight"], net.weight.detach())
    assert state["optimizer"]["state"][0]["exp_avg"].shape == net.weight.shape


@pytest.mark.parametrize("saved, asked", [(20, 10), (31, 30)])
def test_a_checkpoint_past_the_runs_steps_is_refused(tmp_path, saved, asked):
    net = torch.nn.Linear(2, 1)
    optimizer = torch.optim.Adam(net.parameters())
    path = tmp_path / "checkpoint.pt"
    TrainingCheckpoint(path, {"steps": saved}, may_change={"steps"}, limit="steps").save(saved, net, optimizer, [])
    shorter = TrainingCheckpoint(path, {"steps": asked}, may_change={"steps"}, limit="steps")
    with pytest.raises(RuntimeError, match=f"at step {saved}, past steps={asked}: a run cannot resume back to fewer"):
        shorter.load()
    same = TrainingCheckpoint(path, {"steps": saved}, may_change={"steps"}, limit="steps")
    assert same.load()["step"] == saved  # the finished run itself resumes (and is evaluated again)


def test_an_embedding_cache_that_needs_pickle_is_refused_unread(tmp_path, marker):
    from torchrl_sds.language import SentenceEncoder

    path = tmp_path / "embeddings.pt"
    torch.save({"sentences": ["go left"], "embeddings": _RunsACommand(marker)}, path)
    with pytest.raises(RuntimeError, match="embeddings.pt' holds an object only pickle can rebuild"):
        SentenceEncoder(model="unused", cache_path=path)


def test_an_embedding_cache_round_trips(tmp_path):
    from torchrl_sds.language import SentenceEncoder

    path = tmp_path / "embeddings.pt"
    save_atomically(path, {"sentences": ["go left", "go right"], "embeddings": torch.eye(2)})
    encoder = SentenceEncoder(model="unused", cache_path=path)
    assert len(encoder) == 2 and torch.equal(encoder(["go right"]), torch.tensor([[0.0, 1.0]]))


# --- goal-example folders ----------------------------------------------------------------------


def _goal_folder(tmp_path) -> Path:
    goals = TensorDict({"observation": torch.randn(4, 3), ("pixels", "rgb"): torch.zeros(4, 2, dtype=torch.uint8)}, [4])
    path = tmp_path / "goals"
    ContextGoalDataset(torch.tensor([0, 1, 1, 0]), goals).save(path)
    return path


@pytest.mark.parametrize("manifest", [True, False], ids=["with-manifest", "without-manifest"])
@pytest.mark.parametrize("where", [("extra",), ("goal", "extra"), ("goal", "pixels", "extra")])
def test_a_goal_folder_with_a_pickled_entry_is_refused_unread(tmp_path, marker, manifest, where):
    data = TensorDict({"context": torch.zeros(3), "goal": TensorDict({"observation": torch.randn(3, 2)}, [3])}, [3])
    data[where] = NonTensorData(_RunsACommand(marker), batch_size=[3])
    path = tmp_path / "goals"
    data.memmap(path)
    if manifest:
        write_manifest(path)
    with pytest.raises(ValueError, match=r"extra.* not a plain tensor.*refused unread"):
        ContextGoalDataset.load(path)


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda p: (p / "goal" / "other.pickle").write_bytes(b"\x80\x04."), "other.pickle' is not one of the folder"),
        (lambda p: (p / "context.memmap").write_bytes(b"\0" * 8), "holds 8 bytes where dtype torch.int64"),
        (lambda p: (p / "goal" / "meta.json").write_text("{"), "is not a TensorDict folder's metadata"),
        (lambda p: _edit_meta(p / "meta.json", _type="<class 'os.system'>"), "describes a \"<class 'os.system'>\""),
        (lambda p: _edit_meta(p / "goal" / "meta.json", observation={"dtype": "object"}), "not a plain tensor"),
        (lambda p: _edit_meta(p / "meta.json", **{"../x": {"type": "TensorDict"}}), "not a tensor or a TensorDict"),
    ],
    ids=["stray-pickle", "truncated", "torn-meta", "foreign-type", "object-dtype", "path-out"],
)
def test_a_damaged_goal_folder_without_a_manifest_is_refused_naming_the_file(tmp_path, damage, message):
    path = _goal_folder(tmp_path)
    (path / "manifest.json").unlink()
    damage(path)
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        ContextGoalDataset.load(path)


def test_a_goal_folder_whose_tensor_links_out_of_it_is_refused(tmp_path):
    path = _goal_folder(tmp_path)
    (path / "manifest.json").unlink()
    outside = tmp_path / "outside.memmap"
    outside.write_bytes((path / "context.memmap").read_bytes())
    (path / "context.memmap").unlink()
    (path / "context.memmap").symlink_to(outside)
    with pytest.raises(ValueError, match="not a plain file of the folder"):
        ContextGoalDataset.load(path)


def test_a_manifest_naming_a_file_outside_its_folder_is_refused(tmp_path):
    path = _goal_folder(tmp_path)
    manifest = json.loads((path / "manifest.json").read_text())
    manifest["../../etc/passwd"] = {"bytes": 1, "sha256": "0"}
    (path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="a file outside the folder"):
        ContextGoalDataset.load(path)


def _edit_meta(path: Path, **entries):
    meta = json.loads(path.read_text())
    meta.update(entries)
    path.write_text(json.dumps(meta))


def test_a_saved_goal_folder_loads_back_exactly(tmp_path):
    path = _goal_folder(tmp_path)
    loaded, direct = ContextGoalDataset.load(path), load_memmap_safely(path)
    assert torch.equal(loaded.contexts, torch.tensor([0, 1, 1, 0])) and loaded.contexts.dtype == torch.int64
    assert loaded.goals["pixels", "rgb"].dtype == torch.uint8
    assert torch.equal(direct["goal", "observation"], loaded.goals["observation"])


_CORRUPTIONS = st.sampled_from(["truncate", "extend", "flip", "delete", "garbage-json", "stray"])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(corruption=_CORRUPTIONS, which=st.integers(0, 10), data=st.binary(max_size=64), manifest=st.booleans())
def test_a_corrupted_goal_folder_loads_exactly_or_is_refused_with_a_named_error(
    tmp_path_factory, corruption, which, data, manifest
):
    path = _goal_folder(tmp_path_factory.mktemp("fuzz"))
    original = ContextGoalDataset.load(path)
    if not manifest:
        (path / "manifest.json").unlink()
    files = sorted(p for p in path.rglob("*") if p.is_file())
    before = {p: p.read_bytes() for p in files}
    target = files[which % len(files)]
    if corruption == "truncate":
        target.write_bytes(target.read_bytes()[: len(data) % max(1, target.stat().st_size)])
    elif corruption == "extend":
        target.write_bytes(target.read_bytes() + data)
    elif corruption == "flip" and target.stat().st_size:
        raw = bytearray(target.read_bytes())
        raw[len(data) % len(raw)] ^= 0xFF
        target.write_bytes(bytes(raw))
    elif corruption == "delete":
        target.unlink()
    elif corruption == "garbage-json":
        target.with_name("meta.json").write_bytes(data)
    elif corruption == "stray":
        (target.parent / "other.pickle").write_bytes(data)
    try:
        loaded = ContextGoalDataset.load(path)
    except (ValueError, FileNotFoundError, TypeError) as error:
        assert str(path) in str(error) or "goals" in str(error) or "contexts" in str(error)
        return
    # a folder left as it was loads exactly; one whose tensors' bytes changed (no manifest to tell)
    # loads with the shapes and dtypes its metadata declare
    assert set(loaded.goals.keys(True, True)) == set(original.goals.keys(True, True))
    for key, value in original.goals.items(True, True):
        assert loaded.goals[key].shape == value.shape and loaded.goals[key].dtype == value.dtype
    if {p: p.read_bytes() for p in sorted(p for p in path.rglob("*") if p.is_file())} == before:
        assert torch.equal(loaded.contexts, original.contexts)
        assert (loaded.goals == original.goals).all()


# --- run records -------------------------------------------------------------------------------

_GOOD_RECORD = {"config": {"seed": 0}, "success": {"same": 0.5}, "history": [[10, {"same": 0.5}]], "code": "abc"}


@pytest.mark.parametrize(
    "change, problem",
    [
        ({"success": None}, "it has no success"),
        ({"history": []}, "its history holds no evaluation"),
        ({"success": {"same": "0.5"}}, "its success is not a probability"),
        ({"success": {"same": math.nan}}, "its success is not a probability"),
        ({"success": {"same": 7.5}}, "its success is not a probability"),
        ({"history": [[10, {"same": -0.1}]]}, "its history holds"),
        ({"history": [["10", {"same": 0.1}]]}, "its history holds"),
        ({"context_blind_success": {"same": True}}, "its context_blind_success is not a probability"),
        ({"code": 12}, "its code is 12, not a string"),
        ({"libraries": ["torch"]}, "its libraries are"),
        ({"libraries": {"torch": 2.13}}, "its libraries are"),
        ({"train_seconds": math.inf * -1}, "its train_seconds is -inf"),
    ],
)
def test_a_malformed_record_is_refused_naming_the_file(tmp_path, change, problem):
    record = {**_GOOD_RECORD, **change}
    record = {k: v for k, v in record.items() if v is not None}
    path = tmp_path / "seed=0.json"
    path.write_text(json.dumps(record))
    with pytest.raises(ValueError, match=rf"seed=0.json is not a run's record \({problem}"):
        read_record(path)


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda children: st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=12,
)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    replaced=st.dictionaries(st.sampled_from(["config", "success", "history", "code", "train_seconds"]), _JSON),
    tail=st.binary(max_size=8),
)
def test_the_record_reader_returns_a_valid_record_or_a_named_value_error(tmp_path_factory, replaced, tail):
    path = tmp_path_factory.mktemp("records") / "run.json"
    path.write_bytes(json.dumps({**_GOOD_RECORD, **replaced}).encode() + tail)
    try:
        record = read_record(path)
    except ValueError as error:
        assert str(path) in str(error)
        return
    assert all(0.0 <= value <= 1.0 for value in record["success"].values())
    assert record["history"] and all(isinstance(step, int) for step, _ in record["history"])


# --- writing -----------------------------------------------------------------------------------


def _write_many(path: str, writer: int, count: int) -> int:
    failures = 0
    for k in range(count):
        try:
            save_atomically(path, {"writer": writer, "k": k, "weights": torch.full((2_000,), float(k))})
        except OSError:
            failures += 1
    return failures


def test_two_processes_writing_one_checkpoint_never_leave_it_unreadable(tmp_path):
    path = tmp_path / "checkpoint.pt"
    save_atomically(path, {"writer": -1, "k": -1, "weights": torch.zeros(2_000)})
    context = multiprocessing.get_context("spawn")
    with context.Pool(2) as pool:
        writers = pool.starmap_async(_write_many, [(str(path), 0, 150), (str(path), 1, 150)])
        reads = 0
        while not writers.ready() or reads < 50:
            state = torch.load(path, weights_only=True)  # raises if a reader ever met a torn file
            assert torch.equal(state["weights"], torch.full((2_000,), float(state["k"]))) or state["k"] == -1
            reads += 1
        assert writers.get() == [0, 0]
    assert torch.load(path, weights_only=True)["k"] == 149
    assert list(tmp_path.glob("*.partial")) == [] and list(tmp_path.glob(".*.partial")) == []


@pytest.mark.parametrize("kind", ["symlink", "folder", "fifo"])
def test_a_write_through_anything_but_a_plain_file_is_refused(tmp_path, kind):
    path = tmp_path / "record.json"
    target = tmp_path / "elsewhere.json"
    if kind == "symlink":
        target.write_text("{}")
        path.symlink_to(target)
    elif kind == "folder":
        path.mkdir()
    else:
        os.mkfifo(path)
    with pytest.raises(FileExistsError, match="record.json' is .*refusing to write through it"):
        write_text_atomically(path, '{"success": 1}')
    assert not target.exists() or target.read_text() == "{}"


def test_a_second_writer_of_a_run_folder_is_refused_naming_the_first(tmp_path):
    with folder_held_by_another_process(tmp_path) as pid:
        with pytest.raises(RuntimeError, match=rf"another process \(pid {pid}\) is writing into"):
            with sole_writer(tmp_path):
                pass
    with sole_writer(tmp_path):  # the lock went with its process
        pass


@pytest.mark.parametrize(
    "logged, kept",
    [
        ("10,0.5\n20,0.4\n30,0.3\n", "10,0.5\n20,0.4\n"),
        ("10,0.5\n20,0.4\n\n", "10,0.5\n20,0.4\n"),  # a blank last row
        ("10,0.5\n20,0.4\n30,0.", "10,0.5\n20,0.4\n"),  # torn by the kill: no newline
        ("10,0.5\n20,0.4\n3", "10,0.5\n20,0.4\n"),
        ("10,0.5\n20,0.4\n\x00\x00\n", "10,0.5\n20,0.4\n"),  # a block of zeros after a crash
        ("10,0.5\n20,0.4\n", "10,0.5\n20,0.4\n"),
    ],
    ids=["after", "blank", "torn-value", "torn-step", "zeros", "none"],
)
def test_a_resumed_runs_logs_drop_rows_after_the_checkpoint_and_torn_ones(tmp_path, logged, kept):
    (tmp_path / "loss.csv").write_text(logged)
    dropped = drop_logged_after(tmp_path, 20)
    assert (tmp_path / "loss.csv").read_text() == kept
    assert dropped == len(logged.splitlines(keepends=True)) - len(kept.splitlines(keepends=True))


# --- the static guarantee ----------------------------------------------------------------------

#: Calls that unpickle (or import what a file names) whatever their arguments.
_UNSAFE_CALLS = {
    *("pickle.load", "pickle.loads", "pickle.Unpickler", "cloudpickle.load", "cloudpickle.loads"),
    *("dill.load", "dill.loads", "joblib.load", "marshal.load", "marshal.loads", "shelve.open"),
    *("pd.read_pickle", "pandas.read_pickle", "yaml.unsafe_load", "yaml.full_load", "torch.serialization.load"),
    *("TensorDict.load", "TensorDictBase.load"),
}


def _dotted(node: ast.AST) -> str:
    if isinstance(node, ast.Attribute):
        return f"{_dotted(node.value)}.{node.attr}"
    return node.id if isinstance(node, ast.Name) else ""


def _keyword(call: ast.Call, name: str):
    for keyword in call.keywords:
        if keyword.arg == name:
            return keyword.value.value if isinstance(keyword.value, ast.Constant) else "not a constant"
    return None


def _calls(source: str):
    """Every call of ``source``."""
    return (node for node in ast.walk(ast.parse(source)) if isinstance(node, ast.Call))


def _loads_unsafely(node: ast.Call) -> bool:
    name = _dotted(node.func)
    unsafe = name in _UNSAFE_CALLS
    unsafe |= name == "torch.load" and _keyword(node, "weights_only") is not True
    unsafe |= name in ("np.load", "numpy.load") and _keyword(node, "allow_pickle") not in (None, False)
    # tensordict's reader imports the module a folder's metadata names, with or without pickle
    unsafe |= name.endswith("load_memmap")
    loader = next((_dotted(k.value) for k in node.keywords if k.arg == "Loader"), None)
    return unsafe or (name == "yaml.load" and loader not in ("yaml.SafeLoader", "yaml.CSafeLoader"))


def unsafe_loads(source: str) -> list[str]:
    """The calls of ``source`` that may unpickle: ``line: call``."""
    return [f"{node.lineno}: {ast.unparse(node)}" for node in _calls(source) if _loads_unsafely(node)]


@pytest.mark.parametrize(
    "source, unsafe",
    [
        ("torch.load(path)", True),
        ("torch.load(path, weights_only=False)", True),
        ("torch.load(path, weights_only=flag)", True),
        ("torch.load(path, weights_only=True, map_location='cpu')", False),
        ("pickle.loads(data)", True),
        ("np.load(path, allow_pickle=True)", True),
        ("np.load(path)", False),
        ("yaml.load(text)", True),
        ("yaml.load(text, Loader=yaml.SafeLoader)", False),
        ("yaml.safe_load(text)", False),
        ("TensorDict.load_memmap(path)", True),
        ("TensorDict.load_memmap(path, allow_pickle=False)", True),
        ("load_memmap_safely(path)", False),
        ("td.load_memmap(path)", True),
        ("joblib.load(path)", True),
        ("pickle.dumps(data)", False),  # writing a pickle runs nothing
    ],
)
def test_the_scan_finds_every_unsafe_load_and_only_those(source, unsafe):
    assert bool(unsafe_loads(source)) is unsafe


def _project_files() -> list[Path]:
    tracked = subprocess.run(["git", "ls-files", "*.py"], capture_output=True, text=True, cwd=ROOT, check=True)
    return [ROOT / name for name in tracked.stdout.split()]


def test_no_code_of_the_project_loads_anything_unsafely():
    files = _project_files()
    assert any(path.name == "files.py" for path in files)  # the scan sees the project
    found = {str(path.relative_to(ROOT)): unsafe_loads(path.read_text()) for path in files}
    assert {name: calls for name, calls in found.items() if calls} == {}


#: Calls that write a file in place, and each place that may: not a file a reader could meet torn.
_WRITE_METHODS = {"write_text", "write_bytes", "savefig", "memmap", "memmap_like", "to_csv"}
_WRITE_FUNCTIONS = {"torch.save", "json.dump", "np.save", "numpy.save", "pickle.dump", "shutil.copy", "shutil.copyfile"}
_IN_PLACE_WRITES_ALLOWED = {
    # a lock file: its content is never read back, the kernel lock is the point
    ("paper/lanes.py", "open(path, 'w')"),
    ("torchrl_sds/data/maze_data.py", "open(Path(root) / f\".recording-{name.replace('/', '_')}.lock\", 'w')"),
    # a job's output, streamed by its process as it runs
    ("paper/lanes.py", "open(log, 'w')"),
    # the benchmark's scratch data, marked whole by a marker written after it (atomically)
    ("benchmarks/memmap.py", "transitions_with_episodes(1).expand(size).memmap_like(path)"),
    # into a folder of this writer alone, renamed into place once whole
    ("torchrl_sds/goals.py", "self._data.memmap(staging, copy_existing=True)"),
    # into a private temporary folder
    ("docs/_ext/api_members.py", "index.write_text('\\n'.join(lines) + '\\n')"),
}


def _writes_in_place(node: ast.Call) -> bool:
    name = _dotted(node.func)
    writes = name in _WRITE_FUNCTIONS
    writes |= isinstance(node.func, ast.Attribute) and node.func.attr in _WRITE_METHODS
    if name == "open":
        modes = [*node.args[1:2], *(k.value for k in node.keywords if k.arg == "mode")]
        mode = modes[0] if modes else None
        writes |= mode is not None and not (isinstance(mode, ast.Constant) and set(mode.value) <= {"r", "b", "t"})
    return writes


def in_place_writes(source: str) -> list[str]:
    """The calls of ``source`` that write a file in place (not through ``torchrl_sds.files``)."""
    return [ast.unparse(node) for node in _calls(source) if _writes_in_place(node)]


@pytest.mark.parametrize(
    "source, writes",
    [
        ("path.write_text(text)", True),
        ("fig.savefig(path, dpi=120)", True),
        ("torch.save(state, path)", True),
        ("open(path, 'a')", True),
        ("open(path, mode='wb')", True),
        ("open(path)", False),
        ("open(path, 'rb')", False),
        ("write_text_atomically(path, text)", False),
        ("path.read_text()", False),
    ],
)
def test_the_scan_finds_every_write_in_place_and_only_those(source, writes):
    assert bool(in_place_writes(source)) is writes


def test_every_file_the_project_writes_goes_through_the_one_writer():
    writers = {}
    for path in _project_files():
        name = str(path.relative_to(ROOT))
        if name.startswith("tests/") or name == "torchrl_sds/files.py":  # tests make damaged files on purpose
            continue
        calls = [call for call in in_place_writes(path.read_text()) if (name, call) not in _IN_PLACE_WRITES_ALLOWED]
        if calls:
            writers[name] = calls
    assert writers == {}


# --- what a review of the readers and the writer found ---------------------------------------


@pytest.mark.parametrize(
    "meta, message",
    [
        ({"": {"type": "TensorDict"}}, "has an entry '' that is not a tensor"),
        ({".hidden": {"type": "TensorDict"}}, "has an entry '.hidden' that is not a tensor"),
        ({"context": {"device": "cpu", "shape": [1e400], "dtype": "torch.int64", "is_nested": False}}, "shape"),
        ({"context": {"device": "cpu", "shape": [2**70], "dtype": "torch.int64", "is_nested": False}}, "shape"),
        ({"context": {"device": "cpu", "shape": "4", "dtype": "torch.int64", "is_nested": False}}, "shape"),
        ({"context": {"device": "cpu", "shape": [4], "dtype": [], "is_nested": False}}, "dtype"),
        ({"shape": "4"}, "is not a TensorDict folder's metadata"),
        ({"shape": [4e400]}, "is not a TensorDict folder's metadata"),
        ({"device": ["cpu"]}, "is not a TensorDict folder's metadata"),
    ],
    ids=[
        "empty-key",
        "dot-key",
        "inf-size",
        "huge-size",
        "string-shape",
        "list-dtype",
        "folder-string-shape",
        "folder-inf-shape",
        "list-device",
    ],
)
def test_malformed_metadata_is_refused_with_a_named_error_never_a_crash(tmp_path, meta, message):
    path = _goal_folder(tmp_path)
    (path / "manifest.json").unlink()
    _edit_meta(path / "meta.json", **meta)
    with pytest.raises(ValueError, match=message) as refused:
        ContextGoalDataset.load(path)
    assert str(path) in str(refused.value)


@pytest.mark.parametrize("name", ["meta.json", "manifest.json"])
@pytest.mark.parametrize("kind", ["fifo", "link-out", "folder"])
def test_metadata_that_is_not_a_plain_file_of_the_folder_is_refused_unread(tmp_path, name, kind):
    path = _goal_folder(tmp_path)
    if name == "meta.json":  # the folder's reader, past the manifest (which would refuse it first)
        (path / "manifest.json").unlink()
    target = path / name
    outside = tmp_path / "outside.json"
    outside.write_bytes(target.read_bytes())
    target.unlink()
    if kind == "fifo":
        os.mkfifo(target)  # read, it would block forever
    elif kind == "link-out":
        target.symlink_to(outside)
    else:
        target.mkdir()
    with pytest.raises(ValueError, match=f"{name}' is not a plain file of the saved folder|{name}' is not a manifest"):
        ContextGoalDataset.load(path)


@pytest.mark.parametrize("change", ["empty-manifest", "file-added"])
def test_a_file_the_manifest_does_not_list_is_refused(tmp_path, change):
    path = _goal_folder(tmp_path)
    if change == "empty-manifest":
        (path / "manifest.json").write_text("{}")
    else:
        (path / "goal" / "notes.txt").write_text("added after the save")
    with pytest.raises(ValueError, match="holds files its manifest does not list"):
        ContextGoalDataset.load(path)


def test_a_write_leaves_another_targets_live_side_file_alone(tmp_path):
    # ".seed.4000000.json.<pid>..." is the side file of "seed.4000000.json", not a dead writer of "seed"
    other = tmp_path / f".seed.4000000.json.{os.getpid()}.abcd1234.partial"
    other.write_text("a live write")
    os.utime(other, (0, 0))  # old enough to be swept, were it "seed"'s
    write_text_atomically(tmp_path / "seed", "{}")
    assert other.exists()
    dead = tmp_path / ".seed.999999999.abcd1234.partial"  # no such process
    dead.write_text("a killed write")
    os.utime(dead, (0, 0))
    write_text_atomically(tmp_path / "seed", "{}")
    assert not dead.exists()


def test_a_rewritten_file_keeps_its_mode_and_a_new_one_gets_the_umasks(tmp_path):
    private = tmp_path / "private.json"
    private.write_text("{}")
    private.chmod(0o600)
    write_text_atomically(private, '{"a": 1}')
    assert stat.S_IMODE(private.stat().st_mode) == 0o600
    write_text_atomically(tmp_path / "new.json", "{}")
    mask = os.umask(0o022)
    os.umask(mask)
    assert stat.S_IMODE((tmp_path / "new.json").stat().st_mode) == 0o666 & ~mask


def test_a_saved_goal_folder_has_the_mode_mkdir_gives(tmp_path):
    path = _goal_folder(tmp_path)
    (tmp_path / "made").mkdir()
    assert stat.S_IMODE(path.stat().st_mode) == stat.S_IMODE((tmp_path / "made").stat().st_mode)


@pytest.mark.parametrize("entry, found", [({"config": [1]}, "config a list"), ({"step": "9"}, "step a str")])
def test_a_checkpoint_whose_entries_have_other_types_is_refused_naming_them(tmp_path, entry, found):
    state = {"step": 1, "loss_module": {}, "optimizer": {}, "rng": torch.get_rng_state(), "history": [], "config": {}}
    torch.save({**state, **entry}, tmp_path / "checkpoint.pt")
    with pytest.raises(RuntimeError, match=f"is not a checkpoint of this script \\({found}\\)"):
        TrainingCheckpoint(tmp_path / "checkpoint.pt", {}, limit=None).load()


def test_a_sole_writer_within_another_of_the_same_folder_is_refused_and_a_forked_child_holds_nothing(tmp_path):
    with sole_writer(tmp_path):
        with pytest.raises(RuntimeError, match="writes into .* already"):
            with sole_writer(tmp_path):
                pass
        child = os.fork()
        if child == 0:  # the child lives on after the parent leaves the block
            time.sleep(3)
            os._exit(0)
    try:
        with sole_writer(tmp_path):  # free: the child closed its copy of the lock
            pass
    finally:
        os.waitpid(child, 0)
