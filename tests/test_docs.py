"""The documentation site builds without a warning, renders the API as it should, and its code runs."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).parents[1] / "docs"
TORCH, TENSORDICT, TORCHRL = (
    "https://docs.pytorch.org/docs/stable/",
    "https://docs.pytorch.org/tensordict/stable/",
    "https://docs.pytorch.org/rl/stable/",
)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    build = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(DOCS), str(out)],
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, build.stderr[-4000:]
    return out


def _page(site, name: str) -> str:
    return (site / "generated" / f"{name}.html").read_text()


def _signature(html: str, name: str) -> str:
    """The text of the signature of ``name`` on its page."""
    match = re.search(rf'<dt class="sig sig-object py" id="{re.escape(name)}">(.*?)</dt>', html, flags=re.S)
    assert match, name
    return re.sub(r"<[^>]+>", "", match.group(1))


def test_every_public_name_has_a_page_linked_from_the_index(site):
    api = (site / "api.html").read_text()
    for name in ["torchrl_sds.SDSTransform", "torchrl_sds.SDSReplayBuffer", "torchrl_sds.tasks.gridworld.GridWorldEnv"]:
        assert (site / "generated" / f"{name}.html").exists()
        assert f'href="generated/{name}.html' in api


@pytest.mark.parametrize(
    "name, parameter",
    [
        ("torchrl_sds.SDSReplayBuffer", "sds"),
        ("torchrl_sds.tasks.gridworld.GridWorldEnv", "layout"),
        ("torchrl_sds.tasks.evaluation.OraclePolicy", "task"),
        ("torchrl_sds.tasks.evaluation.WanderingPolicy", "task"),
    ],
)
def test_class_signatures_show_the_init_parameters(site, name, parameter):
    signature = re.sub(r"\s+", "", _signature(_page(site, name), name))
    assert f"({parameter}" in signature and "*args" not in signature


def test_sds_transform_page(site):
    html = _page(site, "torchrl_sds.SDSTransform")
    text = re.sub(r"<[^>]+>", "", html)
    assert 'id="torchrl_sds.SDSTransform.fictitious_ratio"' in html
    # each keyword argument is listed once (in "Keyword Arguments", not again under "Parameters")
    assert len(re.findall(r"<strong>action_spec</strong>", html)) == 1
    assert ":keyword" not in text
    # forward is the labellers' shared one, with its own docstring rather than TorchRL's generic one
    assert "Reads the input tensordict" not in text
    base = _page(site, "torchrl_sds.transform.ReplayBufferTransform")
    forward = base.partition('id="torchrl_sds.transform.ReplayBufferTransform.forward"')[2].partition("</dt>")[2]
    assert re.sub(r"<[^>]+>", "", forward.partition("</dd>")[0]).lstrip().startswith("The labelled batch of a sample")


def test_types_link_into_torch_tensordict_and_torchrl(site):
    html = _page(site, "torchrl_sds.SDSTransform")
    for url in [
        f"{TORCH}tensors.html#torch.Tensor",
        f"{TENSORDICT}reference/generated/tensordict.TensorDictBase.html",
        f"{TORCHRL}reference/generated/torchrl.data.TensorSpec.html",
        f"{TORCHRL}reference/generated/torchrl.envs.EnvBase.html",
    ]:
        assert f'href="{url}' in html, url


def test_the_tutorial_is_executed(site):
    html = (site / "tutorial.html").read_text()
    assert html.count('class="cell_output') >= 4
    assert "fictitious rows:" in html and "success " in html


@pytest.mark.parametrize("page", ["own_data.md"])
def test_python_blocks_of_a_page_run(page):
    blocks = re.findall(r"```python\n(.*?)```", (DOCS / page).read_text(), flags=re.S)
    assert blocks
    for block in blocks:
        exec(compile(block, f"{page} block", "exec"), {})


def test_every_test_a_page_names_exists():
    """The pages cite tests as evidence (``tests/x.py::test_y``): each cited file and name must exist."""
    root = Path(__file__).parents[1]
    missing = []
    for page in [root / "README.md", *sorted((root / "docs").glob("*.md"))]:
        for path, names in re.findall(r"(tests/[\w/]+\.py)((?:::\w+)*)", page.read_text()):
            source = root / path
            text = source.read_text() if source.exists() else None
            if text is None or any(not re.search(rf"(def|class) {name}\b", text) for name in names.split("::")[1:]):
                missing.append(f"{page.name}: {path}{names}")
    assert not missing, "pages cite tests that do not exist:\n" + "\n".join(missing)
