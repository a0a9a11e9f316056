"""Sphinx configuration of the torchrl-sds documentation (``python -m sphinx -W docs build``)."""

import sys
from pathlib import Path

import torchrl_sds
from torchrl_sds.files import write_bytes_atomically

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE / "_ext"))
# the tutorial notebook lives with the examples; the site executes a copy at build time
TUTORIAL = HERE.parent / "examples" / "notebooks" / "sds_quickstart.ipynb"
write_bytes_atomically(HERE / "tutorial.ipynb", TUTORIAL.read_bytes())

project = "torchrl-sds"
release = version = torchrl_sds.__version__
extensions = [
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.intersphinx",
    "api_members",
    "sphinx-mathjax-offline",  # MathJax ships with the site: its math renders offline too
]
exclude_patterns = ["_build", "build", "_inventories"]
templates_path = ["_templates"]
myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath"]  # $G_c$ is math
# The Markdown pages also read well on GitHub, where they link to source files outside docs/
# (examples/, benchmarks/); Sphinx cannot resolve those, and they are not errors of the site.
suppress_warnings = ["myst.xref_missing"]

# -- the tutorial: executed at build time, in a scratch directory (it records its tiny dataset)
nb_execution_mode = "force"
nb_execution_in_temp = True
nb_execution_timeout = 300
nb_execution_raise_on_error = True
nb_merge_streams = True
nb_output_stderr = "remove"  # import-time warnings of gymnasium's env registry are not the tutorial

# -- the API: one page per public name (api_members.py writes the stubs), signatures with types
api_packages = ["torchrl_sds", "sds_paper"]
autosummary_generate = False  # api_members.py generates the stubs
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_preserve_defaults = True
# a method without a docstring of its own is not documented with its base class's (TorchRL's
# and torch's generic texts say nothing about ours)
autodoc_inherit_docstrings = False
python_maximum_signature_line_length = 100  # longer signatures: one parameter a line
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_preprocess_types = True  # the types of Args entries are links too
# the short names of other projects' types that docstrings use (ours resolve by themselves)
napoleon_type_aliases = {
    name: f":py:class:`~{full}`"
    for name, full in {
        "Tensor": "torch.Tensor",
        "torch.Tensor": "torch.Tensor",
        "TensorDict": "tensordict.TensorDict",
        "TensorDictBase": "tensordict.TensorDictBase",
        "TensorSpec": "torchrl.data.TensorSpec",
        "Storage": "torchrl.data.Storage",
        "Sampler": "torchrl.data.replay_buffers.Sampler",
        "Transform": "torchrl.envs.transforms.Transform",
        "EnvBase": "torchrl.envs.EnvBase",
        "LossModule": "torchrl.objectives.LossModule",
    }.items()
}

# -- links into torch, tensordict and torchrl: inventories made from the installed packages
# (inventories.py), since the build runs offline
intersphinx_mapping = {
    name: (url, str(HERE / "_inventories" / f"{name}.inv"))
    for name, url in {
        "torch": "https://docs.pytorch.org/docs/stable/",
        "tensordict": "https://docs.pytorch.org/tensordict/stable/",
        "torchrl": "https://docs.pytorch.org/rl/stable/",
    }.items()
}

html_theme = "pydata_sphinx_theme"
html_title = "torchrl-sds"
html_static_path = ["_static"]
html_css_files = ["wide.css"]
html_theme_options = {
    "navbar_center": ["doors.html"],  # the user's path; the whole site is in the sidebar
    "navigation_with_keys": False,
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": [],
}
html_sidebars = {"**": ["site-nav"]}
toc_object_entries_show_parents = "hide"  # "forward()" in a class page's contents, not its full name


def _init_signature(app, what, name, obj, options, signature, return_annotation):
    """Classes whose metaclass defines ``__call__`` (TorchRL's losses, replay buffers, envs) or
    whose base defines a pass-through ``__new__`` (tensordict's modules) would show
    ``(*args, **kwargs)``: show their ``__init__``'s parameters instead."""
    from sphinx.ext.autodoc.preserve_defaults import update_defvalue
    from sphinx.util.inspect import signature as signature_of
    from sphinx.util.inspect import stringify_signature

    from_metaclass_or_new = type(obj).__call__ is not type.__call__ or signature == "(*args, **kwargs)"
    if what != "class" or not from_metaclass_or_new or obj.__init__ is object.__init__:
        return None
    update_defvalue(app, obj.__init__, True)
    init = signature_of(obj.__init__, bound_method=True, type_aliases=app.config.autodoc_type_aliases)
    return stringify_signature(init, show_return_annotation=False, unqualified_typehints=True), return_annotation


def _no_builtin_docstring(app, what, name, obj, options, lines):
    """A constant without a ``#:`` comment would show its type's docstring (``dict()`` ->
    new empty dictionary...): show none."""
    if what == "data" and lines and "\n".join(lines).strip() == (type(obj).__doc__ or "").strip():
        lines.clear()


def setup(app):
    app.connect("autodoc-process-signature", _init_signature)
    app.connect("autodoc-process-docstring", _no_builtin_docstring)
