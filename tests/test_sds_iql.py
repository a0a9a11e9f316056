"""examples/sds_iql: the short example trains on SDS batches with a stock IQL loss and reports success."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from conftest import compose_config, load_script, run_script
from tensordict import TensorDict

EXAMPLE = Path(__file__).parents[1] / "examples" / "sds_iql"


def tiny(data_root, *overrides):
    settings = ["env.maze=UMaze", "env.data_size=tiny", f"env.data_root={data_root}", "optim.batch_size=16"]
    return [*settings, "network.hidden=16", *overrides]


@pytest.fixture(scope="module")
def learner(tmp_path_factory):
    """The example's task, buffer, networks and loss, built by its own ``utils.py`` on tiny data."""
    utils = load_script("examples/sds_iql/utils.py")
    cfg = compose_config("examples/sds_iql", tiny(tmp_path_factory.mktemp("minari")))
    task = utils.make_task(cfg)
    buffer, sds = utils.make_replay_buffer(cfg, task)
    actor, qvalue, value = utils.make_model(cfg, task, sds.action_space)
    loss_module, target_updater = utils.make_loss(cfg, actor, qvalue, value)
    return cfg, buffer, sds, (actor, qvalue, value), loss_module


def test_a_sample_is_the_critics_sds_batch_then_the_actors_relabelled_rows(learner):
    cfg, buffer, _, _, _ = learner
    batch = buffer.sample()
    rows = cfg.optim.batch_size
    assert batch.shape == (2 * rows,)
    critic, actor = batch[:rows], batch[rows:]
    assert not critic["is_actor_batch"].any() and actor["is_actor_batch"].all()
    assert critic["is_fictitious"].sum() == round(cfg.sds.fictitious_ratio * rows)
    assert not actor["is_fictitious"].any()
    assert critic["next", "done"][critic["is_fictitious"]].all()  # a+ ends the episode


def test_the_q_network_reads_every_action_the_env_takes_as_a_plus_as_a_plus(learner):
    _, _, sds, (_, qvalue, _), _ = learner
    space = sds.action_space
    exact = space.fictitious((1,))
    read_as_a_plus = torch.full_like(exact, 0.7)  # a real part, and an extra channel the env reads as a+
    assert space.is_fictitious(read_as_a_plus).all() and not torch.equal(read_as_a_plus, exact)
    rows = TensorDict(observation=torch.randn(1, 4).expand(2, 4), context=torch.tensor([1, 1]), batch_size=[2])
    rows["action"] = torch.cat([exact, read_as_a_plus])
    read = qvalue(rows)
    assert torch.equal(read["canonical_action"][0], read["canonical_action"][1])  # exactly a+, both
    q = read["state_action_value"]
    torch.testing.assert_close(q[0], q[1])  # the same input row (a batch's rows may round apart)


def test_one_step_of_the_examples_loss_moves_every_network(learner):
    _, buffer, _, _, loss_module = learner
    networks = [loss_module.actor_network_params, loss_module.qvalue_network_params, loss_module.value_network_params]
    before = [torch.cat([p.detach().flatten().clone() for p in net.values(True, True)]) for net in networks]
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=1e-3)
    losses = loss_module(buffer.sample())
    assert all(torch.isfinite(losses[key]) for key in ("loss_actor", "loss_qvalue", "loss_value"))
    (losses["loss_actor"] + losses["loss_qvalue"] + losses["loss_value"]).backward()
    optimizer.step()
    after = [torch.cat([p.detach().flatten() for p in net.values(True, True)]) for net in networks]
    assert all(not torch.equal(b, a) for b, a in zip(before, after))


def test_the_example_trains_and_reports_the_success_on_each_test_set_and_context(tmp_path):
    overrides = tiny(tmp_path / "minari", "optim.steps=20", "eval.every=10", "eval.episodes=4", "logger.log_every=10")
    done = run_script("examples/sds_iql/sds_iql.py", *overrides, f"logger.output_dir={tmp_path / 'out'}", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "step 10: " in done.stdout and "step 20: " in done.stdout
    final = [line for line in done.stdout.splitlines() if line.startswith("four_rooms/")]
    assert final and all("over 4 episodes" in line for line in final)
    assert (tmp_path / "out" / "sds_iql" / "scalars" / "loss_actor.csv").exists()


def test_the_example_stays_short():
    lines = sum(len(path.read_text().splitlines()) for path in EXAMPLE.iterdir() if path.is_file())
    assert lines <= 200
