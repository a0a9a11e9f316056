"""The documentation site builds without a warning, renders the API as it should, and its code runs."""

from __future__ import annotations

import re
import shutil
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


# What overflows the article's column at a window width: a table or code block wider than its box, a clipped
# title. The column is the article's; tables scroll inside their container, code blocks inside themselves.
OVERFLOWS = """() => {
    const article = document.querySelector("article.bd-article");
    if (!article) return [];
    const column = article.getBoundingClientRect().width;
    const found = [];
    const check = (selector, kind, box) => {
        for (const element of article.querySelectorAll(selector)) {
            const text = element.innerText.slice(0, 40).replace(/\\s+/g, " ");
            if (element.scrollWidth > box(element) + 1) found.push(`${kind} ${element.scrollWidth} px: ${text}`);
        }
    };
    check("table", "table", () => column);
    check("pre", "code", (element) => element.clientWidth);
    check("h1", "title", (element) => element.clientWidth);
    return found.map((text) => `${column.toFixed(0)} px column, ${text}`);
}"""


@pytest.fixture(scope="module")
def browser():
    """Headless Chromium (Debian's ``chromium``; scripts/test.sh installs it as root), driven by playwright."""
    sync_api = pytest.importorskip("playwright.sync_api")
    executable = shutil.which("chromium")
    if executable is None:
        pytest.skip("no chromium on PATH (Debian: apt-get install chromium)")
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=executable, args=["--no-sandbox"])
        yield browser
        browser.close()


def overflows(browser, pages: list[Path], width: int) -> list[str]:
    """What overflows on each page at ``width`` px (:data:`OVERFLOWS`), as ``page: what`` lines."""
    tab = browser.new_page(viewport={"width": width, "height": 900})
    found = []
    for page in pages:
        tab.goto(page.as_uri())
        found += [f"{page.name}: {what}" for what in tab.evaluate(OVERFLOWS)]
    tab.close()
    return found


@pytest.mark.parametrize("too_wide", [False, True])
def test_the_overflow_check_sees_a_wide_table_a_wide_code_block_and_a_clipped_title(browser, tmp_path, too_wide):
    text = "x" * (400 if too_wide else 20)
    html = (
        "<html><body style='width: 600px'><article class='bd-article'>"
        f"<h1 style='overflow: hidden'>{text}</h1><table><tr><td>{text}</td></tr></table>"
        f"<pre style='overflow: auto'>{text}</pre></article></body></html>"
    )
    (tmp_path / "page.html").write_text(html)
    found = overflows(browser, [tmp_path / "page.html"], 1280)
    assert [line.split(", ", 1)[1].split(" ")[0] for line in found] == (["table", "code", "title"] if too_wide else [])


def test_no_table_code_block_or_title_overflows_at_1280_px(site, browser):
    pages = sorted(site.glob("*.html")) + sorted((site / "generated").glob("*.html"))
    found = overflows(browser, pages, 1280)
    assert not found, f"{len(found)} overflow the column at 1280 px:\n" + "\n".join(found)


def _toctrees() -> dict[str, list[str]]:
    """The front page's toctrees: caption -> the pages it lists."""
    index = (DOCS / "index.md").read_text()
    trees = {}
    for body in re.findall(r"```\{toctree\}\n(.*?)```", index, flags=re.S):
        caption = re.search(r"^:caption: (.+)$", body, flags=re.M).group(1)
        trees[caption] = [line.strip() for line in body.splitlines() if line.strip() and not line.startswith(":")]
    return trees


def archived(page: str) -> bool:
    """A page of superseded, pilot or never-run material says so in its front matter (``archived: true``)."""
    source = DOCS / f"{page}.md"  # the tutorial is a notebook, current by construction
    front_matter = r"---\n(?:.*\n)*?archived: true\n(?:.*\n)*?---\n"
    return source.exists() and re.match(front_matter, source.read_text()) is not None


def test_archived_pages_are_listed_in_the_archive_only():
    trees = _toctrees()
    assert "Archive" in trees and trees["Archive"]
    misplaced = [
        f"{page} ({caption})"
        for caption, pages in trees.items()
        for page in pages
        if archived(page) != (caption == "Archive")
    ]
    assert not misplaced, "archived pages outside the Archive, or current pages inside it: " + ", ".join(misplaced)
    every_archived = {path.stem for path in DOCS.glob("*.md") if archived(path.stem)}
    assert every_archived <= set(trees["Archive"])


def test_math_renders_offline(site, browser):
    tab = browser.new_page()
    tab.goto((site / "concepts.html").as_uri())
    tab.wait_for_selector("mjx-container", timeout=20_000)  # MathJax ships with the site
    text = tab.inner_text("article")
    tab.close()
    assert "\\(" not in text and "$G_c$" not in text
