"""Minari loader tests, on small datasets recorded here from real gymnasium envs with random actions."""

from __future__ import annotations

import hashlib
import os
import shutil
import socket
from pathlib import Path
from unittest import mock

import gymnasium as gym
import gymnasium_robotics
import minari
import minari.storage.hosting
import numpy as np
import pytest
import torch
from minari.data_collector import EpisodeBuffer
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, SliceSampler
from torchrl.data.datasets import MinariExperienceReplay
from torchrl.envs.transforms import ExcludeTransform

from torchrl_sds.data import load_minari_transitions, minari_replay_buffer

gym.register_envs(gymnasium_robotics)

# Minari asks for author, description, ... when a dataset is created; irrelevant here.
pytestmark = pytest.mark.filterwarnings("ignore:.*is set to None:UserWarning")

MAZE_ID = "sds/pointmaze-umaze-random-v0"  # Dict observations, Box actions, truncated episodes
CARTPOLE_ID = "sds/cartpole-random-v0"  # Box observations, Discrete actions, terminated episodes
MAZE_EPISODE_CAPS = [50, 17, 33]  # the time limit is 50; lower caps cut episodes as a collector would
CARTPOLE_EPISODE_CAPS = [200, 200, 200, 5]


def record_random_dataset(root: Path, dataset_id: str, env: gym.Env, episode_caps, seed: int) -> list[dict]:
    """Steps ``env`` with random actions, writes the episodes as a Minari dataset, returns what was stepped.

    ``minari.DataCollector`` needs jax (``minari[create]``) to buffer steps, so the steps are
    buffered here and written with ``minari.create_dataset_from_buffers``, the same storage
    code. As the collector does, an episode cut short gets its last step marked truncated.
    """
    env.action_space.seed(seed)
    recorded, buffers = [], []
    for episode_id, cap in enumerate(episode_caps):
        observation, _ = env.reset(seed=seed + episode_id)
        observations, actions, rewards, terminations, truncations = [observation], [], [], [], []
        for _ in range(cap):
            actions.append(env.action_space.sample())
            observation, reward, terminated, truncated, _ = env.step(actions[-1])
            observations.append(observation)
            rewards.append(reward)
            terminations.append(terminated)
            truncations.append(truncated)
            if terminated or truncated:
                break
        truncations[-1] = not terminations[-1]
        if isinstance(observation, dict):
            observations = {key: np.stack([obs[key] for obs in observations]) for key in observation}
        else:
            observations = np.stack(observations)
        episode = dict(
            observations=observations,
            actions=np.stack(actions),
            rewards=np.array(rewards),
            terminations=np.array(terminations),
            truncations=np.array(truncations),
        )
        recorded.append(episode)
        buffers.append(EpisodeBuffer(id=episode_id, **episode))
    with mock.patch.dict(os.environ, MINARI_DATASETS_PATH=str(root)):
        minari.create_dataset_from_buffers(dataset_id, buffers, env=env)
    return recorded


@pytest.fixture(scope="module")
def datasets_root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("minari_datasets")


@pytest.fixture(scope="module")
def recorded(datasets_root) -> dict[str, list[dict]]:
    # dense rewards, so that random steps earn non-zero rewards to check
    maze = gym.make("PointMaze_UMaze-v3", max_episode_steps=50, reward_type="dense")
    return {
        MAZE_ID: record_random_dataset(datasets_root, MAZE_ID, maze, MAZE_EPISODE_CAPS, seed=0),
        CARTPOLE_ID: record_random_dataset(
            datasets_root, CARTPOLE_ID, gym.make("CartPole-v1"), CARTPOLE_EPISODE_CAPS, seed=0
        ),
    }


@pytest.fixture(autouse=True)
def no_network(monkeypatch):
    """Every test here runs offline: a connection attempt or a Minari download fails it."""

    def refuse(*args, **kwargs):
        raise AssertionError("network access attempted")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "create_connection", refuse)
    monkeypatch.setattr(minari.storage.hosting, "download_dataset", refuse)
    monkeypatch.setattr(minari, "download_dataset", refuse)


def observation_leaves(observations) -> dict[str, np.ndarray]:
    return observations if isinstance(observations, dict) else {"": observations}


def loaded_leaves(data, key) -> dict[str, torch.Tensor]:
    value = data[key]
    if isinstance(value, torch.Tensor):
        return {"": value}
    return {name: value[name] for name in value.keys()}


@pytest.mark.parametrize("dataset_id", [MAZE_ID, CARTPOLE_ID])
class TestLoadedEqualsRecorded:
    """Regression test for the all-zero upstream loader: the data is what the env produced."""

    def test_every_transition_is_the_recorded_one(self, datasets_root, recorded, dataset_id):
        data = load_minari_transitions(dataset_id, root=datasets_root)
        assert data.batch_size == (sum(len(episode["rewards"]) for episode in recorded[dataset_id]),)
        for episode_id, episode in enumerate(recorded[dataset_id]):
            rows = data[data["episode"] == episode_id]
            current = loaded_leaves(rows, "observation")
            following = loaded_leaves(rows, ("next", "observation"))
            for name, observations in observation_leaves(episode["observations"]).items():
                expected = torch.as_tensor(observations, dtype=torch.float32)
                assert expected.any(), "the recorded data itself must not be zero"
                torch.testing.assert_close(current[name], expected[:-1], rtol=0, atol=0)
                torch.testing.assert_close(following[name], expected[1:], rtol=0, atol=0)
            expected_action = torch.as_tensor(episode["actions"])
            torch.testing.assert_close(rows["action"], expected_action.to(rows["action"].dtype), rtol=0, atol=0)
            torch.testing.assert_close(
                rows["next", "reward"], torch.as_tensor(episode["rewards"], dtype=torch.float32).unsqueeze(-1)
            )
            assert rows["next", "terminated"].squeeze(-1).tolist() == episode["terminations"].tolist()
            assert rows["next", "truncated"].squeeze(-1).tolist() == episode["truncations"].tolist()
            assert rows["next", "done"].squeeze(-1).tolist() == [False] * (len(rows) - 1) + [True]

    def test_no_entry_is_all_zero(self, datasets_root, dataset_id):
        data = load_minari_transitions(dataset_id, root=datasets_root)
        for key in ["action", ("next", "reward"), ("next", "done")]:
            assert data[key].any(), key
        for key in ["observation", ("next", "observation")]:
            for name, value in loaded_leaves(data, key).items():
                assert (value != 0).any(-1).all(), (key, name)

    def test_dtypes_and_shapes(self, datasets_root, dataset_id):
        data = load_minari_transitions(dataset_id, root=datasets_root)
        num_transitions = data.batch_size[0]
        for key in ["observation", ("next", "observation")]:
            for value in loaded_leaves(data, key).values():
                assert value.dtype == torch.float32
        assert data["action"].dtype == (torch.float32 if dataset_id == MAZE_ID else torch.int64)
        assert data["next", "reward"].dtype == torch.float32
        for flag in ["terminated", "truncated", "done"]:
            assert data["next", flag].dtype == torch.bool
            assert data["next", flag].shape == (num_transitions, 1)
        assert data["next", "reward"].shape == (num_transitions, 1)
        assert data["episode"].dtype == data["step"].dtype == torch.int64

    def test_episode_and_step_ids(self, datasets_root, recorded, dataset_id):
        data = load_minari_transitions(dataset_id, root=datasets_root)
        lengths = torch.tensor([len(episode["rewards"]) for episode in recorded[dataset_id]])
        expected_episode = torch.repeat_interleave(torch.arange(len(lengths)), lengths)
        expected_step = torch.cat([torch.arange(length) for length in lengths.tolist()])
        torch.testing.assert_close(data["episode"], expected_episode)
        torch.testing.assert_close(data["step"], expected_step)

    def test_next_observation_is_the_next_rows_within_an_episode(self, datasets_root, dataset_id):
        data = load_minari_transitions(dataset_id, root=datasets_root)
        same_episode = data["episode"][1:] == data["episode"][:-1]
        for name, following in loaded_leaves(data, ("next", "observation")).items():
            current = loaded_leaves(data, "observation")[name]
            assert (following[:-1][same_episode] == current[1:][same_episode]).all()
        # an episode's last transition ends it: none reaches into the next episode
        done = data["next", "done"].squeeze(-1)
        assert done[:-1][~same_episode].all() and not done[:-1][same_episode].any() and done[-1]


def test_recorded_episodes_cover_termination_and_truncation(recorded):
    cartpole = recorded[CARTPOLE_ID]
    assert any(episode["terminations"][-1] for episode in cartpole)
    assert cartpole[-1]["truncations"][-1] and len(cartpole[-1]["rewards"]) == 5
    assert all(episode["truncations"][-1] for episode in recorded[MAZE_ID])
    assert [len(episode["rewards"]) for episode in recorded[MAZE_ID]] == MAZE_EPISODE_CAPS


def test_dict_observations_are_nested(datasets_root):
    data = load_minari_transitions(MAZE_ID, root=datasets_root)
    expected = {"observation": 4, "achieved_goal": 2, "desired_goal": 2}
    for key in ["observation", ("next", "observation")]:
        assert {name: data[key][name].shape[-1] for name in data[key].keys()} == expected


def test_ids_and_paths_give_the_same_data(datasets_root, monkeypatch):
    by_id = load_minari_transitions(MAZE_ID, root=datasets_root)
    dataset_dir = datasets_root / MAZE_ID
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(datasets_root))
    for dataset in [MAZE_ID, dataset_dir, dataset_dir / "data", str(dataset_dir)]:
        assert (load_minari_transitions(dataset) == by_id).all(), dataset


def test_missing_id_names_it_and_where_it_looked(tmp_path):
    with pytest.raises(FileNotFoundError) as error:
        load_minari_transitions("D4RL/antmaze/medium-play-v1", root=tmp_path)
    message = str(error.value)
    assert "'D4RL/antmaze/medium-play-v1'" in message
    assert str(tmp_path) in message
    assert "minari download D4RL/antmaze/medium-play-v1" in message and "root=" in message
    assert list(tmp_path.iterdir()) == [], "looking up an id must not create anything"


def test_missing_id_default_folder_is_minaris(tmp_path, monkeypatch):
    monkeypatch.delenv("MINARI_DATASETS_PATH", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    with pytest.raises(FileNotFoundError, match=str(tmp_path / ".minari" / "datasets")):
        load_minari_transitions("D4RL/antmaze/medium-play-v1")
    assert not (tmp_path / ".minari").exists()


def test_missing_path(tmp_path):
    with pytest.raises(FileNotFoundError, match=str(tmp_path / "nowhere")):
        load_minari_transitions(tmp_path / "nowhere")


def test_folder_without_metadata_is_not_a_dataset(tmp_path):
    with pytest.raises(ValueError, match=str(tmp_path / "metadata.json")):
        load_minari_transitions(tmp_path)


def copy_dataset(datasets_root: Path, dataset_id: str, destination: Path) -> Path:
    """A copy to damage; the recorded dataset stays intact for the other tests."""
    copy = destination / dataset_id
    shutil.copytree(datasets_root / dataset_id, copy)
    return copy / "data" / "main_data.hdf5"


def test_missing_main_data_file(datasets_root, tmp_path):
    main_data_file = copy_dataset(datasets_root, CARTPOLE_ID, tmp_path)
    main_data_file.unlink()
    with pytest.raises(ValueError, match=f"{main_data_file} is missing"):
        load_minari_transitions(CARTPOLE_ID, root=tmp_path)


@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_corrupt_main_data_file(datasets_root, tmp_path, damage):
    main_data_file = copy_dataset(datasets_root, CARTPOLE_ID, tmp_path)
    content = main_data_file.read_bytes()
    main_data_file.write_bytes(content[: len(content) // 2] if damage == "truncated" else b"not hdf5" * 100)
    damaged = main_data_file.read_bytes()
    with pytest.raises(ValueError, match=str(main_data_file)):
        load_minari_transitions(CARTPOLE_ID, root=tmp_path)
    assert main_data_file.read_bytes() == damaged


def snapshot(folder: Path) -> dict[str, tuple]:
    return {
        str(path.relative_to(folder)): (
            hashlib.sha256(path.read_bytes()).hexdigest(),
            path.stat().st_mtime_ns,
        )
        for path in sorted(folder.rglob("*"))
        if path.is_file()
    }


def test_loading_modifies_no_file(datasets_root, recorded, tmp_path):
    before = snapshot(datasets_root)
    load_minari_transitions(MAZE_ID, root=datasets_root)
    load_minari_transitions(datasets_root / CARTPOLE_ID)
    minari_replay_buffer(MAZE_ID, root=datasets_root, storage=LazyMemmapStorage(100, scratch_dir=tmp_path))
    assert snapshot(datasets_root) == before


class TestReplayBuffer:
    def test_holds_every_transition(self, datasets_root):
        data = load_minari_transitions(MAZE_ID, root=datasets_root)
        buffer = minari_replay_buffer(MAZE_ID, root=datasets_root, batch_size=8)
        assert len(buffer) == data.numel() == sum(MAZE_EPISODE_CAPS)
        assert isinstance(buffer._storage, LazyTensorStorage)
        assert (buffer[:].exclude("index") == data).all()
        assert buffer.sample().batch_size == (8,)

    def test_memmap_storage_keeps_content(self, datasets_root, tmp_path):
        data = load_minari_transitions(MAZE_ID, root=datasets_root)
        storage = LazyMemmapStorage(data.numel(), scratch_dir=tmp_path)
        buffer = minari_replay_buffer(MAZE_ID, root=datasets_root, storage=storage)
        stored = buffer[:]
        assert stored["observation", "observation"].any()
        assert (stored.exclude("index") == data).all()

    def test_too_small_storage_is_refused(self, datasets_root):
        with pytest.raises(ValueError, match="storage holds 10 transitions"):
            minari_replay_buffer(MAZE_ID, root=datasets_root, storage=LazyTensorStorage(10))

    def test_slices_stay_within_an_episode(self, datasets_root):
        sampler = SliceSampler(slice_len=5, traj_key="episode")
        buffer = minari_replay_buffer(MAZE_ID, root=datasets_root, sampler=sampler, batch_size=20)
        for slice_ in buffer.sample().reshape(4, 5).unbind(0):
            assert (slice_["episode"] == slice_["episode"][0]).all()
            assert (slice_["step"].diff() == 1).all()

    def test_transform_applies_to_samples(self, datasets_root):
        buffer = minari_replay_buffer(MAZE_ID, root=datasets_root, transform=ExcludeTransform("step"), batch_size=4)
        assert "step" not in buffer.sample().keys() and "episode" in buffer.sample().keys()


def test_upstream_minari_experience_replay_stores_zeros(datasets_root, recorded, tmp_path, monkeypatch):
    """Documents torchrl 0.14.1's MinariExperienceReplay on this same offline dataset.

    It fills a TensorDict with the right data, then replaces it with
    ``td_data.memmap_like(self.data_path_root)`` (minari_data.py, line 470): a memory map of
    the same shapes and none of the content. Every entry it serves is zero, also when loaded
    again from its files. If this test fails, upstream changed: check whether it is fixed.
    """
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(datasets_root))
    torchrl_root = tmp_path / "torchrl"
    first = MinariExperienceReplay(MAZE_ID, batch_size=4, root=torchrl_root, load_from_local_minari=True)[:]
    reloaded = MinariExperienceReplay(MAZE_ID, batch_size=4, root=torchrl_root, download=False)[:]
    ours = load_minari_transitions(MAZE_ID, root=datasets_root)
    for data in [first, reloaded]:
        assert set(data.keys(True, True)) == set(ours.keys(True, True)) - {"step"}
        assert data.batch_size == ours.batch_size
        for key, value in data.items(True, True):
            assert not value.any(), f"upstream {key} is no longer all zero"
    assert ours["observation", "observation"].any() and ours["next", "done"].any()
