"""A finished run's record: its settings, results and the version of the code that learned them.

A rerun of the same settings returns the record at once instead of training again, and a
change of the learning code makes the record stale instead of silently reused. The pages of
``paper/results.py`` are built from records alone.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.metadata
import json
import sys
from pathlib import Path

import torch
import torchrl

import torchrl_sds
from torchrl_sds.files import write_text_atomically

__all__ = ["LIBRARIES", "PACKAGES", "code_version", "find_record", "library_versions", "read_record", "write_record"]

#: The packages whose code determines what a run learns: the method's and the benchmark's.
PACKAGES = (Path(torchrl_sds.__file__).resolve().parent, Path(__file__).resolve().parent)
BASELINES = PACKAGES[1] / "baselines"
#: The libraries whose versions shape what a run learns (its numerics, simulators and data
#: readers); a record carries theirs (:func:`library_versions`).
LIBRARIES = ("torch", "torchrl", "tensordict", "numpy", "gymnasium", "gymnasium-robotics", "mujoco", "minari", "h5py")
#: Modules that only draw: what a run learns does not depend on them.
DRAWING = ("torchrl_sds/tasks/pictures.py", "sds_paper/training_plots.py")


@functools.cache
def _source(path: Path) -> str:
    """``path``'s text, read once per process: a process's version is that of the code it loaded,
    even if the files change while it runs (a sweep's worker trains job after job)."""
    return path.read_text()


def _without_docstrings(tree: ast.AST) -> str:
    """``tree``'s code without its docstrings, comments and layout."""
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr):
            if isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
                node.body = body[1:] or [ast.Pass()]
    return ast.unparse(tree)


def _code_of(path: Path) -> str:
    """``path``'s Python code without its comments, docstrings and layout."""
    return _without_docstrings(ast.parse(_source(path)))


def code_version(*scripts: str | Path, labelling: str | None = None) -> str:
    """A short hash of the code that determines what a run learns.

    It covers the modules of ``torchrl_sds`` and ``sds_paper`` (:data:`PACKAGES`) except those
    that only draw (:data:`DRAWING`), the ``scripts`` (the driver that ran), and the versions
    of torch and torchrl. Comments, docstrings and formatting are left out, so that editing
    prose keeps the records valid; any change of code makes them stale. Each file is read once
    per process: the version is that of the code this process loaded.

    With ``labelling``, a key of :data:`sds_paper.baselines.LABELLINGS`, the version is that
    labelling's: of the ``sds_paper.baselines`` package it covers the labelling's module, the
    baseline modules it imports, and the functions of the package's ``__init__`` with the
    labelling's registry entry. A change to one baseline (or a new one) leaves the records of the
    others valid.

    Examples:
        >>> version = code_version()
        >>> len(version), version == code_version()
        (12, True)
        >>> sds = code_version(labelling="sds")
        >>> sds == code_version(labelling="sds"), sds == version
        (True, False)
    """
    digest = hashlib.sha256(f"torch {torch.__version__} torchrl {torchrl.__version__}".encode())
    modules = {p: p.relative_to(package.parent) for package in PACKAGES for p in sorted(package.rglob("*.py"))}
    modules = {p: name for p, name in modules.items() if name.as_posix() not in DRAWING}
    if labelling is not None:
        used = _labelling_modules(labelling)
        modules = {p: name for p, name in modules.items() if p.parent != BASELINES or p in used}
        digest.update(_registry_code(labelling).encode())
    scripts = {Path(script).resolve(): Path(Path(script).name) for script in scripts}
    for path, name in {**modules, **scripts}.items():
        digest.update(f"\n# {name.as_posix()}\n{_code_of(path)}".encode())
    return digest.hexdigest()[:12]


def _labelling_function(labelling: str):
    from sds_paper.baselines import LABELLINGS  # only when asked: it imports the tasks and the data

    if labelling not in LABELLINGS:
        raise ValueError(f"Unknown labelling {labelling!r}; expected one of {list(LABELLINGS)}.")
    function = LABELLINGS[labelling]
    if not getattr(function, "__module__", "").startswith("sds_paper.baselines."):
        raise ValueError(f"The labelling {labelling!r} is not a function of a module of sds_paper.baselines.")
    return function


def _labelling_modules(labelling: str) -> set[Path]:
    """The labelling's module and the modules of ``sds_paper.baselines`` it imports, directly or not.

    Absolute and relative imports of a module of the package are followed; an import of a name
    from the package itself (its ``__init__``, which imports every baseline) counts as all of them.
    """
    module = Path(sys.modules[_labelling_function(labelling).__module__].__file__).resolve()
    every = {p for p in BASELINES.glob("*.py") if p.name != "__init__.py"}
    found, todo = set(), [module]
    while todo:
        path = todo.pop()
        if path in found:
            continue
        found.add(path)
        for node in ast.walk(ast.parse(_source(path))):
            if isinstance(node, ast.Import):
                named = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level > 1:
                continue  # a module outside the baselines, covered anyway
            elif isinstance(node, ast.ImportFrom):
                origin = ".".join(filter(None, ["sds_paper.baselines" if node.level else "", node.module]))
                # from a package, each name may be a module of it
                named = [origin] if origin != "sds_paper.baselines" else [f"{origin}.{a.name}" for a in node.names]
            else:
                continue
            for name in named:
                if name == "sds_paper.baselines":
                    todo += every
                elif name.startswith("sds_paper.baselines."):
                    target = BASELINES / f"{name.split('.')[2]}.py"
                    todo += [target] if target.exists() else every  # a name of __init__: every baseline
    return found


def _registry_code(labelling: str) -> str:
    """What ``sds_paper/baselines/__init__.py`` does for ``labelling``: its functions and the entry's target."""
    tree = ast.parse(_source(BASELINES / "__init__.py"))
    tree.body = [node for node in tree.body if isinstance(node, (ast.FunctionDef, ast.ClassDef))]
    function = _labelling_function(labelling)
    return f"labelling {labelling}: {function.__module__}.{function.__qualname__}\n{_without_docstrings(tree)}"


def library_versions() -> dict[str, str | None]:
    """The installed version of each of :data:`LIBRARIES` (``None`` where one is not installed).

    Examples:
        >>> library_versions()["torch"] == torch.__version__
        True
    """
    versions = {}
    for name in LIBRARIES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def _probability(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and 0.0 <= value <= 1.0


def _check_record(record) -> str | None:
    """What makes ``record`` not a finished run's record, or ``None`` if nothing does."""
    if not isinstance(record, dict) or not isinstance(record.get("config"), dict):
        return "it has no config"
    for name in ("success", "context_blind_success"):
        rates = record.get(name)
        if name == "success" and rates is None:
            return "it has no success"
        per_test_set = isinstance(rates, dict) and rates and all(map(_probability, rates.values()))
        if rates is not None and not per_test_set:
            return f"its {name} is not a probability per test set ({str(rates)[:80]})"
    history = record.get("history")
    if not isinstance(history, list) or not history:
        return "its history holds no evaluation"
    for entry in history:
        evaluation = isinstance(entry, list) and len(entry) == 2 and isinstance(entry[1], dict)
        if not evaluation or not isinstance(entry[0], int) or not all(map(_probability, entry[1].values())):
            return f"its history holds {str(entry)[:80]}, not [step, {{test set: success}}]"
    for name in ("code", "dataset", "dataset_sha256"):
        if name in record and not isinstance(record[name], str):
            return f"its {name} is {record[name]!r}, not a string"
    libraries = record.get("libraries", {})
    if not isinstance(libraries, dict) or not all(v is None or isinstance(v, str) for v in libraries.values()):
        return f"its libraries are {str(libraries)[:80]}, not a version (or null) per library"
    seconds = record.get("train_seconds", 0.0)
    if not isinstance(seconds, (int, float)) or isinstance(seconds, bool) or not seconds >= 0:
        return f"its train_seconds is {seconds!r}"
    return None


def read_record(path: str | Path) -> dict:
    """The record at ``path``; a ``ValueError`` naming the file if it is truncated or is not a
    finished run's record: no settings, no success, no evaluation in its history, or a success
    that is not a probability (NaN, 7.5, a string).

    Examples:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "seed0.json"
        >>> _ = path.write_text('{"config": {"seed": 0}, "succ')
        >>> read_record(path)
        Traceback (most recent call last):
        ...
        ValueError: ...seed0.json is truncated or corrupt (...); delete it to train
        the run again.
        >>> _ = path.write_text(
        ...     '{"config": {"seed": 0}, "success": {"same": 7.5}, '
        ...     '"history": [[10, {"same": 7.5}]]}'
        ... )
        >>> read_record(path)
        Traceback (most recent call last):
        ...
        ValueError: ...seed0.json is not a run's record (its success is not a
        probability per test set ...
    """
    path = Path(path)
    try:
        record = json.loads(path.read_bytes())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{path} is truncated or corrupt ({error}); delete it to train the run again.") from error
    problem = _check_record(record)
    if problem is not None:
        raise ValueError(f"{path} is not a run's record ({problem}); delete it to train the run again.")
    return record


def find_record(path: str | Path, config: dict, *, ignore=(), **entries) -> dict | None:
    """The record at ``path`` if it is one of a finished run of ``config`` and ``entries``, else ``None``.

    The record matches when its settings equal ``config`` but for the names in ``ignore`` (those
    that do not change what a run learns: where it is kept, its device) and each of ``entries``
    (the code version, the dataset's id) equals the record's.

    Examples:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "run.json"
        >>> write_record(
        ...     path,
        ...     {
        ...         "config": {"seed": 0, "device": "cpu"},
        ...         "code": "abc",
        ...         "success": {"test": 0.5},
        ...         "history": [[10, {"test": 0.5}]],
        ...     },
        ... )
        >>> on_gpu = {"seed": 0, "device": "cuda"}
        >>> find_record(path, on_gpu, ignore={"device"}, code="abc")["success"]
        {'test': 0.5}
        >>> # made by other code
        >>> find_record(path, {"seed": 0, "device": "cpu"}, code="def") is None
        True
    """
    path = Path(path)
    if not path.exists():
        return None
    record = read_record(path)
    learned = lambda settings: {k: v for k, v in settings.items() if k not in ignore}  # noqa: E731
    if learned(record["config"]) != learned(config):
        return None
    if any(record.get(name) != value for name, value in entries.items()):
        return None
    return record


def write_record(path: str | Path, record: dict) -> None:
    """Writes ``record`` as JSON to ``path`` (whole or not at all), creating its folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomically(path, json.dumps(record, indent=1))
