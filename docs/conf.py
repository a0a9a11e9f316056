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
