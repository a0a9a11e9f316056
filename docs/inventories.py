"""Writes ``docs/_inventories/{torch,tensordict,torchrl}.inv``: intersphinx inventories of the
installed packages, so that the offline docs build links into their sites
(``python docs/inventories.py [--sources torchrl=rl/docs/source tensordict=tensordict/docs/source]``;
rerun when the pinned versions change).

Each public class and function of a project's documented modules is mapped to the page the
project's site generates for it: autosummary pages named after the module the site documents
it under (TorchRL lists ``Transform`` under ``torchrl.envs.transforms``, so its page is
``reference/generated/torchrl.envs.transforms.Transform.html``), with the class's own methods
and properties as anchors on its page. Each object is also entered under its defining module's
path (``tensordict.base.TensorDictBase``), which is how autodoc writes evaluated annotations.

The module a site documents an object under is its own choice (``ReplayBuffer`` under
``torchrl.data``, ``Transform`` under ``torchrl.envs.transforms``): given the site's sources
(``--sources``, a checkout's ``docs/source``), the pages are exactly its autosummary entries
that resolve in the installed package; without them, the first module of ``PROJECTS`` that
exports an object names its page.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import re
import zlib
from pathlib import Path

from torchrl_sds.files import write_bytes_atomically

OUT = Path(__file__).parent / "_inventories"

#: project -> (its documented modules, the first that exports an object naming its page;
#: the generated pages' folder)
PROJECTS = {
    "torchrl": (
        [
            "torchrl.envs.transforms",
            "torchrl.envs",
            "torchrl.envs.libs.gym",
            "torchrl.data.replay_buffers",
            "torchrl.data",
            "torchrl.modules",
            "torchrl.objectives",
            "torchrl.objectives.value",
            "torchrl.collectors",
            "torchrl.trainers",
            "torchrl.record",
            "torchrl.record.loggers",
            "torchrl",
        ],
        "reference/generated/",
    ),
    "tensordict": (["tensordict.nn.distributions", "tensordict.nn", "tensordict"], "reference/generated/"),
    "torch": (["torch", "torch.nn", "torch.nn.functional", "torch.optim", "torch.autograd"], "generated/"),
}

#: torch objects documented on a page of their own rather than an autosummary page
TORCH_PAGES = {
    "torch.Tensor": "tensors.html#torch.Tensor",
    "torch.Size": "size.html#torch.Size",
    "torch.dtype": "tensor_attributes.html#torch.dtype",
    "torch.device": "tensor_attributes.html#torch.device",
    "torch.layout": "tensor_attributes.html#torch.layout",
    "torch.memory_format": "tensor_attributes.html#torch.memory_format",
    "torch.nn.Parameter": "generated/torch.nn.parameter.Parameter.html",
}
#: torch modules whose objects share one page, anchored by their defining path
TORCH_MODULE_PAGES = {"torch.distributions": "distributions.html", "torch.utils.data": "data.html"}


def _public(module) -> dict[str, object]:
    names = getattr(module, "__all__", None) or [n for n in dir(module) if not n.startswith("_")]
    return {n: getattr(module, n) for n in names if hasattr(module, n)}


def _documentable(obj, root: str) -> bool:
    return (inspect.isclass(obj) or inspect.isroutine(obj)) and (getattr(obj, "__module__", None) or "").startswith(
        root
    )


def _members(cls) -> dict[str, str]:
    """The class's own public methods and properties, by role."""
    roles = {}
    for name, value in vars(cls).items():
        if name.startswith("_"):
            continue
        if isinstance(value, property):
            roles[name] = "property"
        elif inspect.isroutine(value) or isinstance(value, (classmethod, staticmethod)):
            roles[name] = "method"
    return roles


def documented_names(sources: Path) -> list[str]:
    """The names of a Sphinx site's generated pages: its autosummary entries with a
    ``:toctree:``, each under the ``currentmodule`` before it."""
    names = []
    for page in sorted(sources.rglob("*.rst")):
        module, in_table = None, False
        for line in page.read_text().splitlines():
            if match := re.match(r"\.\. currentmodule:: (\S+)", line):
                module = match.group(1)
            elif re.match(r"\s*\.\. autosummary::", line):
                in_table = False  # until its :toctree: option
            elif re.match(r"\s+:toctree:", line):
                in_table = True
            elif in_table and (match := re.fullmatch(r"\s+~?([\w.]+)\s*", line)) and module:
                names.append(f"{module}.{match.group(1)}")
            elif line.strip() and not line.startswith(" "):
                in_table = False
    return names


def _resolve(name: str):
    module_name, _, attribute = name.rpartition(".")
    try:
        return getattr(importlib.import_module(module_name), attribute)
    except (ImportError, AttributeError):
        return None


def entries(project: str, sources: Path | None = None) -> dict[tuple[str, str], str]:
    """(name, role) -> URL relative to the project's site."""
    modules, folder = PROJECTS[project]
    pages: dict[int, tuple[str, str]] = {}  # id(obj) -> (page name, url)
    found: dict[int, tuple[object, set[str]]] = {}  # id(obj) -> (obj, names)
    for full in documented_names(sources) if sources else []:
        obj = _resolve(full)
        if _documentable(obj, project) and id(obj) not in pages:
            pages[id(obj)] = (full, f"{folder}{full}.html")
            found[id(obj)] = (obj, {full})
    for module_name in modules:
        for name, obj in _public(importlib.import_module(module_name)).items():
            if not _documentable(obj, project):
                continue
            full = f"{module_name}.{name}"
            if id(obj) not in pages:
                if sources:  # not a page of the site
                    continue
                url = TORCH_PAGES.get(full, f"{folder}{full}.html")
                pages[id(obj)] = (full, url)
            found.setdefault(id(obj), (obj, set()))[1].add(full)
    if project == "torch":
        for module_name, page in TORCH_MODULE_PAGES.items():
            for name, obj in _public(importlib.import_module(module_name)).items():
                if _documentable(obj, module_name) and id(obj) not in pages:
                    defining = f"{obj.__module__}.{obj.__qualname__}"
                    pages[id(obj)] = (defining, f"{page}#{defining}")
                    found[id(obj)] = (obj, {f"{module_name}.{name}"})
    inventory = {}
    for key, (obj, names) in found.items():
        page, url = pages[key]
        names.add(f"{obj.__module__}.{obj.__qualname__}")
        role = "class" if inspect.isclass(obj) else "function"
        members = _members(obj) if inspect.isclass(obj) else {}
        page_url = url.partition("#")[0]
        for name in names:
            inventory[(name, role)] = url if "#" in url else f"{url}#{page}"
            for member, member_role in members.items():
                anchor = f"{page}.{member}"
                if page == "torch.Tensor":  # each Tensor method has a page of its own
                    inventory[(f"{name}.{member}", member_role)] = f"{folder}{anchor}.html#{anchor}"
                else:
                    inventory[(f"{name}.{member}", member_role)] = f"{page_url}#{anchor}"
    return inventory


def write(project: str, version: str, path: Path, sources: Path | None = None) -> None:
    """The inventory in Sphinx's format (version 2: a header, then zlib-compressed lines)."""
    lines = "".join(f"{name} py:{role} 1 {url} -\n" for (name, role), url in sorted(entries(project, sources).items()))
    header = f"# Sphinx inventory version 2\n# Project: {project}\n# Version: {version}\n"
    header += "# The remainder of this file is compressed using zlib.\n"
    write_bytes_atomically(path, header.encode() + zlib.compress(lines.encode(), 9))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.partition("\n\n")[0])
    parser.add_argument("--sources", nargs="*", default=[], metavar="PROJECT=DOCS_SOURCE")
    sources = {project: Path(path) for project, _, path in (s.partition("=") for s in parser.parse_args().sources)}
    OUT.mkdir(exist_ok=True)
    for project in PROJECTS:
        version = importlib.import_module(project).__version__.split("+")[0]
        write(project, version, OUT / f"{project}.inv", sources.get(project))
        print(OUT / f"{project}.inv", (OUT / f"{project}.inv").stat().st_size, "bytes")
