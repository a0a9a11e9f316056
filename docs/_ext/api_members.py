"""The API index's ``.. api-members:: <module>`` directive: a module's public names, one page each.

A module's public names are its ``__all__``. The directive renders the module's docstring and
an autosummary table of those names, leaving out objects an earlier ``api-members`` of the same
page already lists (so a package's re-exports appear once, under the package). Their stub pages
(``generated/<name>.rst``, from ``_templates/autosummary/``) are written when the build starts,
and a public name of the package that no ``api-members`` lists is a warning, so a module that
moves or appears needs one line in the index and cannot be forgotten.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
import tempfile
from pathlib import Path

from sphinx.errors import PycodeError
from sphinx.ext.autosummary.generate import generate_autosummary_docs
from sphinx.pycode import ModuleAnalyzer
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective

logger = logging.getLogger(__name__)

STUBS = "generated"  # the stub pages' folder, relative to the docs' source folder
_documented: dict[tuple, str] = {}  # identity of each listed object -> the name of its page
_DIRECTIVE = re.compile(r"^\s*\.\. api-members::\s*(\S+)\s*$", flags=re.M)


def _identity(name: str, obj) -> tuple:
    """What makes two public names the same object: a class or function is one object under
    all its import paths; constants (strings may be interned) count by name and object."""
    if inspect.isclass(obj) or inspect.isroutine(obj):
        return (obj.__module__, obj.__qualname__)
    return (name.rpartition(".")[2], id(obj))


def _documented_at(module_name: str, name: str, obj) -> str:
    """Where a constant's ``#:`` comment is: the module itself or, for a package's re-export,
    the submodule it comes from (autodoc finds the comment only there)."""
    for candidate in _modules_of(module_name):
        try:
            attribute_docs = ModuleAnalyzer.for_module(candidate).find_attr_docs()
        except PycodeError:
            continue
        if ("", name) in attribute_docs and getattr(importlib.import_module(candidate), name, None) is obj:
            return f"{candidate}.{name}"
    return f"{module_name}.{name}"


def public_names(module_name: str, seen: set) -> list[str]:
    """The fully qualified names in ``module_name.__all__`` whose objects are not in ``seen``
    (which gains them)."""
    module = importlib.import_module(module_name)
    names = []
    for name in getattr(module, "__all__", ()):
        obj = getattr(module, name)
        key = _identity(name, obj)
        if key not in seen:
            seen.add(key)
            names.append(f"{module_name}.{name}" if key[0] != name else _documented_at(module_name, name, obj))
    return names


class ApiMembers(SphinxDirective):
    """``.. api-members:: module``: the module's name and docstring, then its public names in a table."""

    required_arguments = 1

    def run(self):
        module = self.arguments[0]
        seen = self.env.temp_data.setdefault("api_members_seen", set())
        entries = "\n".join(f"   ~{name}" for name in public_names(module, seen))
        # the table's names are full ones (a re-exported constant's page is under its own module)
        text = f"""\
.. rubric:: ``{module}``

.. automodule:: {module}
   :no-members:

.. currentmodule:: None

.. autosummary::
   :toctree: {STUBS}
   :nosignatures:

{entries}
"""
        return self.parse_text_to_nodes(text)


def _index_modules(srcdir: Path) -> dict[Path, list[str]]:
    """The modules each page's ``api-members`` directives list, in order."""
    pages = {}
    for page in sorted([*srcdir.glob("**/*.md"), *srcdir.glob("**/*.rst")]):
        if STUBS not in page.relative_to(srcdir).parts and (modules := _DIRECTIVE.findall(page.read_text())):
            pages[page] = modules
    return pages


def write_stubs(app) -> None:
    """Write the stub page of every name an ``api-members`` lists (and remove stale ones); warn
    about a public name of the documented packages that none lists."""
    srcdir, listed = Path(app.srcdir), set()
    with tempfile.TemporaryDirectory() as scratch:
        index = Path(scratch) / "names.rst"
        lines = [".. autosummary::", f"   :toctree: {STUBS}", ""]
        for modules in _index_modules(srcdir).values():
            seen = set()
            for module in modules:
                for name in public_names(module, seen):
                    lines.append(f"   {name}")
                    _documented.setdefault(_identity(name, _resolve(name)), name)
            listed |= seen
        index.write_text("\n".join(lines) + "\n")
        written = generate_autosummary_docs([str(index)], output_dir=srcdir / STUBS, app=app)
    for stale in set((srcdir / STUBS).glob("*.rst")) - set(written):
        stale.unlink()
    for package in app.config.api_packages:
        for module_name in _modules_of(package):
            for name in public_names(module_name, set(listed)):
                logger.warning("%s is public (in its module's __all__) but no api-members directive lists it", name)


def _resolve(name: str):
    """The object a dotted name imports, or None."""
    module_name, attributes = name, []
    while module_name:
        try:
            obj = importlib.import_module(module_name)
            break
        except ImportError:
            module_name, _, attribute = module_name.rpartition(".")
            attributes.insert(0, attribute)
    else:
        return None
    for attribute in attributes:
        obj = getattr(obj, attribute, None)
    return obj


def resolve_alias(app, env, node, contnode):
    """A reference to a listed object by another of its names (its defining module's path, as
    evaluated annotations write it, or a package's re-export) goes to its page; so does a bare
    class name that only one listed object has (``MazeTask`` in a docstring's types)."""
    if node.get("refdomain") != "py":
        return None
    target = node["reftarget"]
    if "." in target:
        obj = _resolve(target)
        name = _documented.get(_identity(target, obj)) if obj is not None else None
    else:
        matches = [full for full in _documented.values() if full.rpartition(".")[2] == target]
        name = matches[0] if len(matches) == 1 else None
    if name is None or name == target:
        return None
    return env.domains["py"].resolve_xref(env, node["refdoc"], app.builder, node["reftype"], name, node, contnode)


def _modules_of(package: str) -> list[str]:
    """The module, and all its submodules if it is a package, by name."""
    root = importlib.import_module(package)
    submodules = pkgutil.walk_packages(getattr(root, "__path__", []), prefix=f"{package}.")
    return [package, *(info.name for info in submodules)]


def setup(app):
    app.add_config_value("api_packages", [], "env")
    app.add_directive("api-members", ApiMembers)
    app.connect("builder-inited", write_stubs)
    app.connect("missing-reference", resolve_alias)
    return {"parallel_read_safe": True}
