"""The tutorial notebooks run top to bottom: their code cells, in order, in one namespace."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).parents[1] / "examples" / "notebooks").glob("*.ipynb"))


def test_the_tutorial_is_found():
    assert "sds_quickstart.ipynb" in [path.name for path in NOTEBOOKS]


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs(notebook, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # its data and outputs land in a scratch directory
    cells = json.loads(notebook.read_text())["cells"]
    namespace = {"__name__": "__main__"}
    for number, cell in enumerate(c for c in cells if c["cell_type"] == "code"):
        exec(compile("".join(cell["source"]), f"{notebook.name}[code cell {number}]", "exec"), namespace)
    assert 0.0 <= namespace["result"]["success"] <= 1.0
