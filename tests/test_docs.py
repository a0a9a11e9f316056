"""The documentation site builds without a warning, and its code runs."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).parents[1] / "docs"


def test_sphinx_site_builds_warning_free(tmp_path):
    build = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(DOCS), str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, build.stderr[-4000:]
    api = (tmp_path / "api.html").read_text()
    assert "SDSTransform" in api and "fictitious_ratio" in api  # autodoc found the docstrings
    assert (tmp_path / "tutorial.html").exists()


@pytest.mark.parametrize("page", ["own_data.md"])
def test_python_blocks_of_a_page_run(page):
    blocks = re.findall(r"```python\n(.*?)```", (DOCS / page).read_text(), flags=re.S)
    assert blocks
    for block in blocks:
        exec(compile(block, f"{page} block", "exec"), {})
