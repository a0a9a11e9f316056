"""Sphinx configuration of the torchrl-sds documentation (``python -m sphinx -W docs build``)."""

import shutil
from pathlib import Path

import torchrl_sds

HERE = Path(__file__).parent
# the tutorial notebook lives with the examples; the site renders a copy (not executed: the
# test suite runs it)
shutil.copy(HERE.parent / "examples" / "notebooks" / "sds_quickstart.ipynb", HERE / "tutorial.ipynb")

project = "torchrl-sds"
release = version = torchrl_sds.__version__
extensions = ["myst_nb", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.intersphinx"]
exclude_patterns = ["_build", "build"]
nb_execution_mode = "off"
myst_heading_anchors = 3
autodoc_member_order = "bysource"
autodoc_typehints = "description"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
intersphinx_mapping = {}  # offline builds: no inventories fetched
# The Markdown pages also read well on GitHub, where they link to source files outside docs/
# (examples/, benchmarks/); Sphinx cannot resolve those, and they are not errors of the site.
suppress_warnings = ["myst.xref_missing"]
html_theme = "alabaster"
html_title = "torchrl-sds"


def _init_signature(app, what, name, obj, options, signature, return_annotation):
    """Classes whose metaclass defines ``__call__`` (TorchRL's losses, replay buffers, envs and
    modules) would show ``(*args, **kwargs)``: show their ``__init__``'s parameters instead."""
    import inspect

    if what != "class" or "__init__" not in vars(obj):
        return None
    parameters = list(inspect.signature(obj.__init__).parameters.values())[1:]  # without self
    # the types are in the description (autodoc_typehints), as for the other signatures
    parameters = [p.replace(annotation=inspect.Parameter.empty) for p in parameters]
    return str(inspect.Signature(parameters)), return_annotation


def setup(app):
    app.connect("autodoc-process-signature", _init_signature)
