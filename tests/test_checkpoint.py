"""TrainingCheckpoint: a resumed run continues exactly, and a checkpoint of another run is refused."""

from __future__ import annotations

import pytest
import torch

from sds_paper.resume import TrainingCheckpoint


def make_run():
    net = torch.nn.Linear(3, 1)
    return net, torch.optim.Adam(net.parameters(), lr=0.1)


def train(net, optimizer, steps):
    for _ in range(steps):
        loss = net(torch.randn(8, 3)).pow(2).mean()  # draws from the global RNG
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()


@pytest.mark.parametrize("counter", ["step", "frames"])
def test_a_resumed_run_equals_the_uninterrupted_one(tmp_path, counter):
    config = {"lr": 0.1, "steps": 6}
    torch.manual_seed(0)
    straight = make_run()
    train(*straight, 6)
    torch.manual_seed(0)
    net, optimizer = make_run()
    train(net, optimizer, 3)
    TrainingCheckpoint(tmp_path / "c.pt", config, counter=counter).save(3, net, optimizer, [(3, 0.5)])
    torch.manual_seed(123)  # a new process: other weights, another RNG state
    resumed = make_run()
    run = TrainingCheckpoint(tmp_path / "c.pt", config, counter=counter)
    state = run.load()
    assert run.restore(state, *resumed) == 3 and state["history"] == [(3, 0.5)]
    train(*resumed, 3)
    for a, b in zip(straight[0].parameters(), resumed[0].parameters()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_logged_rows_after_the_checkpoint_go(tmp_path):
    net, optimizer = make_run()
    run = TrainingCheckpoint(tmp_path / "c.pt", {})
    run.save(20, net, optimizer, [])
    (tmp_path / "scalars").mkdir()
    (tmp_path / "scalars" / "loss.csv").write_text("10,1.0\n20,0.5\n30,0.2\n")
    run.restore(run.load(), net, optimizer, scalars_dir=tmp_path / "scalars")
    assert (tmp_path / "scalars" / "loss.csv").read_text() == "10,1.0\n20,0.5\n"


@pytest.mark.parametrize(
    "recorded, config, may_change, defaults, message",
    [
        ({"lr": 0.1}, {"lr": 0.2}, (), None, "another configuration \\(lr: 0.1, not 0.2\\)"),
        ({"lr": 0.1}, {"lr": 0.1, "depth": 3}, (), None, "another configuration \\(depth: 'unset', not 3\\)"),
        ({"lr": 0.1}, {"lr": 0.1, "depth": 3}, (), {"depth": 2}, "another configuration \\(depth: 2, not 3\\)"),
        ({"lr": 0.1}, {"lr": 0.1, "depth": 2}, (), {"depth": 2}, None),
        ({"lr": 0.1, "steps": 5}, {"lr": 0.1, "steps": 9}, ("steps",), None, None),
    ],
    ids=["changed", "added", "added_off_default", "added_at_default", "may_change"],
)
def test_settings_must_match_the_recorded_ones(tmp_path, recorded, config, may_change, defaults, message):
    net, optimizer = make_run()
    TrainingCheckpoint(tmp_path / "c.pt", recorded).save(1, net, optimizer, [])
    run = TrainingCheckpoint(tmp_path / "c.pt", config, may_change=may_change, defaults=defaults)
    if message is None:
        assert run.load()["step"] == 1
    else:
        with pytest.raises(RuntimeError, match=f"c.pt comes from a run with {message}; .*delete .* to start over"):
            run.load()


def test_identity_entries_are_saved_and_must_match(tmp_path):
    net, optimizer = make_run()
    TrainingCheckpoint(tmp_path / "c.pt", {}, identity={"dataset": "a-v0"}).save(1, net, optimizer, [])
    assert TrainingCheckpoint(tmp_path / "c.pt", {}, identity={"dataset": "a-v0"}).load()["dataset"] == "a-v0"
    with pytest.raises(RuntimeError, match="was trained on dataset 'a-v0', not 'b-v0'"):
        TrainingCheckpoint(tmp_path / "c.pt", {}, identity={"dataset": "b-v0"}).load()


@pytest.mark.parametrize("saved, stale", [("v1", False), ("v0", True), (None, True)])
def test_a_checkpoint_of_another_version_is_stale_and_the_run_starts_over(tmp_path, saved, stale):
    net, optimizer = make_run()
    TrainingCheckpoint(tmp_path / "c.pt", {}, version={} if saved is None else {"code": saved}).save(
        1, net, optimizer, []
    )
    run = TrainingCheckpoint(tmp_path / "c.pt", {}, version={"code": "v1"})
    if stale:
        with pytest.warns(UserWarning, match=f"c.pt was saved by code '{saved or 'unversioned'}', not 'v1'"):
            assert run.load() is None
    else:
        assert run.load()["code"] == "v1"


@pytest.mark.parametrize("content", [b"", b"garbage" * 10, "foreign"])
def test_a_damaged_or_foreign_file_is_refused(tmp_path, content):
    path = tmp_path / "c.pt"
    if content == "foreign":
        torch.save({"weights": torch.zeros(2)}, path)
    else:
        path.write_bytes(content)
    with pytest.raises(RuntimeError, match="c.pt.*(is not a readable checkpoint|lacks).*delete .* to start over"):
        TrainingCheckpoint(path, {}).load()
