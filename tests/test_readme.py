"""The README is a front page: small, the two commands first, and a usage snippet that runs."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

from torchrl_sds import CatContext
from torchrl_sds.suite import load_task

ROOT = Path(__file__).parents[1]
README = (ROOT / "README.md").read_text()


def blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", README, flags=re.S)


def commands(script: str) -> list[str]:
    """The command lines of a shell script or block: comments and blank lines dropped."""
    lines = (line.split("#", 1)[0].strip() for line in script.splitlines())
    return [line for line in lines if line]


def test_the_readme_stays_under_8_kb():
    assert len(README.encode()) < 8 * 1024


def test_the_readmes_results_table_is_the_results_pages():
    start, end = "<!-- the quick sweep's table", "<!-- end of the quick sweep's table -->"
    shown = README.split(start)[1].split("\n", 1)[1].split(end)[0].strip("\n")
    page = (ROOT / "docs" / "results.md").read_text()
    assert shown.startswith("| method |") and f"\n\n{shown}\n\n" in page


def test_the_readme_opens_with_the_two_commands():
    title, blank, fence, *_ = README.splitlines()
    assert title.startswith("# ") and not blank and fence == "```bash"
    assert commands(blocks("bash")[0]) == ["bash scripts/demo.sh", "bash scripts/test.sh"]


def test_ci_runs_exactly_the_readmes_test_command_and_it_runs_ruff():
    shell_setup = ("set ", "cd ")
    ci = [line for line in commands((ROOT / ".ci" / "run").read_text()) if not line.startswith(shell_setup)]
    assert ci == [commands(blocks("bash")[0])[1]]
    assert {"ruff check .", "ruff format --check ."} <= set(commands((ROOT / "scripts" / "test.sh").read_text()))


def iql_networks(env) -> dict:
    """Stock one-input networks reading ``"observation_context"``, acting in the env's augmented actions."""
    spec = env.action_spec_unbatched
    state_dim = env.observation_spec["observation_context"].shape[-1]
    action_dim = spec.shape[-1]
    actor = ProbabilisticActor(
        TensorDictSequential(
            TensorDictModule(
                MLP(in_features=state_dim, out_features=2 * action_dim, num_cells=[32]),
                in_keys=["observation_context"],
                out_keys=["params"],
            ),
            TensorDictModule(NormalParamExtractor(), in_keys=["params"], out_keys=["loc", "scale"]),
        ),
        in_keys=["loc", "scale"],
        spec=spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": spec.space.low, "high": spec.space.high},
    )
    qvalue = ValueOperator(
        MLP(in_features=state_dim + action_dim, out_features=1, num_cells=[32]),
        in_keys=["observation_context", "action"],
    )
    value = ValueOperator(MLP(in_features=state_dim, out_features=1, num_cells=[32]), in_keys=["observation_context"])
    return {"actor": actor, "qvalue": qvalue, "value": value}


@pytest.fixture(scope="module")
def loaded(tmp_path_factory):
    return load_task(
        "four_rooms", "UMaze", data_size="tiny", data_root=str(tmp_path_factory.mktemp("minari")), progress=False
    )


def test_the_usage_snippet_trains_on_a_shipped_task(loaded):
    (snippet,) = blocks("python")
    env = loaded.make_env(transforms=[CatContext(loaded.context_spec)])
    names = {
        "play": loaded.transitions,
        "goal_contexts": loaded.goal_data.contexts,
        "goal_states": loaded.goal_data.goals["observation"],
        "env": env,
        "context_spec": loaded.context_spec,
        "num_steps": 3,
        **iql_networks(env),
    }
    before = [p.detach().clone() for p in names["actor"].parameters()]
    exec(compile(snippet, "README.md", "exec"), names)
    batch = names["buffer"].sample()
    assert batch["is_fictitious"].sum() == 128  # "half goal examples with a+, half relabelled play"
    assert batch["observation_context"].shape[-1] == env.observation_spec["observation_context"].shape[-1]
    assert all(torch.isfinite(names["losses"][key]) for key in ("loss_actor", "loss_qvalue", "loss_value"))
    assert any(not torch.equal(b, p) for b, p in zip(before, names["actor"].parameters()))
