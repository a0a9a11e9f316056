"""Minari datasets as flat TorchRL transitions, read from local files only.

TorchRL's own ``MinariExperienceReplay`` (torchrl 0.14.1) fills a TensorDict with the dataset
and then swaps it for ``td_data.memmap_like(...)``, a new memory map that keeps the shapes but
none of the content, so every entry it serves is zero. This module reads the dataset with
Minari's reader instead and never downloads: it is meant for machines without internet, where
the dataset was copied into the local Minari folder by hand.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_sds._extras import missing_extra

__all__ = ["load_minari_transitions", "minari_replay_buffer"]

_MAIN_DATA_FILE = "main_data.hdf5"
_METADATA_FILE = "metadata.json"


def load_minari_transitions(dataset: str | os.PathLike, *, root: str | os.PathLike | None = None) -> TensorDict:
    """Loads every transition of a local Minari dataset into one flat TensorDict.

    Minari stores ``T + 1`` observations for the ``T`` actions of an episode; transition ``t``
    pairs observation ``t`` with observation ``t + 1``, so no transition crosses an episode
    boundary. Infos are not loaded. Nothing is downloaded and no file is written.

    Args:
        dataset (str or path): a Minari dataset id (``"D4RL/antmaze/medium-play-v1"``), looked
            up in the local Minari datasets folder, or the path of a dataset folder (the one
            that holds ``data/``, or ``data/`` itself). A :class:`~pathlib.Path`, an absolute
            path or an existing directory is read as a path, any other string as an id.

    Keyword Args:
        root (str or path, optional): the Minari datasets folder to look ids up in. Defaults
            to ``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets`` (Minari's own default).

    Returns:
        A TensorDict of batch size ``[num_transitions]`` with ``"observation"`` (a tensor, or
        a nested TensorDict for a ``Dict`` observation space), ``"action"``, ``"episode"`` and
        ``"step"`` (int64 episode id and index within the episode), and under ``"next"`` the
        same observation structure plus ``"reward"``, ``"terminated"``, ``"truncated"`` and
        ``"done"`` of shape ``[num_transitions, 1]``. Floating-point data is float32 (rewards
        included), flags are bool, other dtypes are kept.

    Raises:
        FileNotFoundError: the id or path is not on disk. The message says where it looked
            and how to get the dataset there.
        ValueError: the folder is not a readable Minari dataset (e.g. a missing, corrupt or
            truncated ``main_data.hdf5``); the message names the file.

    Examples:
        Record two short random Pendulum episodes into a temporary Minari folder,
        then load them by id:

        >>> import os, tempfile
        >>> from unittest import mock
        >>> import gymnasium as gym, minari
        >>> from minari.data_collector import EpisodeBuffer
        >>> env = gym.make("Pendulum-v1")
        >>> _ = env.action_space.seed(0)
        >>> def random_episode(seed, num_steps=4):
        ...     observations = [env.reset(seed=seed)[0]]
        ...     actions = [env.action_space.sample() for _ in range(num_steps)]
        ...     steps = [env.step(action) for action in actions]
        ...     return EpisodeBuffer(
        ...         observations=observations + [step[0] for step in steps],
        ...         actions=actions,
        ...         rewards=[step[1] for step in steps],
        ...         terminations=[False] * num_steps,
        ...         truncations=[False] * (num_steps - 1) + [True],
        ...     )
        >>> root = tempfile.mkdtemp()
        >>> # MINARI_DATASETS_PATH: where minari writes
        >>> with mock.patch.dict(os.environ, MINARI_DATASETS_PATH=root):
        ...     _ = minari.create_dataset_from_buffers(
        ...         "sds/pendulum-random-v0",
        ...         [random_episode(0), random_episode(1)],
        ...         env=env,
        ...     )
        >>> data = load_minari_transitions("sds/pendulum-random-v0", root=root)
        >>> data.batch_size, data["observation"].shape, data["action"].dtype
        (torch.Size([8]), torch.Size([8, 3]), torch.float32)
        >>> data["episode"].tolist(), data["step"].tolist()
        ([0, 0, 0, 0, 1, 1, 1, 1], [0, 1, 2, 3, 0, 1, 2, 3])
        >>> data["next", "done"].squeeze(-1).tolist()
        [False, False, False, True, False, False, False, True]
        >>> bool((data["next", "observation"][:3] == data["observation"][1:4]).all())
        True

        A D4RL dataset copied into ``~/.minari/datasets`` loads the same way:

        >>> dataset = "D4RL/antmaze/medium-play-v1"
        >>> maze = load_minari_transitions(dataset)  # doctest: +SKIP
        >>> sorted(maze["observation"].keys())  # doctest: +SKIP
        ['achieved_goal', 'desired_goal', 'observation']
    """
    minari_dataset, main_data_file = _open_dataset(_find_data_dir(dataset, root))
    columns = defaultdict(list)
    try:
        # Per-episode reads, one array per entry: the per-step work is all in numpy.
        for episode in minari_dataset.iterate_episodes():
            num_steps = len(episode.rewards)
            for key, observations in _leaves(episode.observations, ("observation",)):
                if len(observations) != num_steps + 1:
                    raise ValueError(
                        f"episode {episode.id} of {main_data_file} has {len(observations)} "
                        f"observations for {num_steps} steps; Minari stores one more observation than steps."
                    )
                columns[key].append(observations[:-1])
                columns[("next", *key)].append(observations[1:])
            for key, actions in _leaves(episode.actions, ("action",)):
                columns[key].append(actions)
            columns[("next", "reward")].append(episode.rewards.reshape(num_steps, 1))
            columns[("next", "terminated")].append(episode.terminations.reshape(num_steps, 1))
            columns[("next", "truncated")].append(episode.truncations.reshape(num_steps, 1))
            columns[("episode",)].append(np.full(num_steps, episode.id, dtype=np.int64))
            columns[("step",)].append(np.arange(num_steps, dtype=np.int64))
    except (OSError, KeyError) as err:  # h5py reports corrupt or truncated files as OSError
        raise ValueError(
            f"{main_data_file} could not be read as Minari data (corrupt or truncated? copy the dataset again): {err}"
        ) from err
    if not columns:
        raise ValueError(f"{main_data_file} holds no episodes.")

    transitions = TensorDict(
        {key: torch.from_numpy(_concatenate(arrays)) for key, arrays in columns.items()},
        batch_size=[sum(len(steps) for steps in columns[("step",)])],
    )
    for flag in ("terminated", "truncated"):
        transitions["next", flag] = transitions["next", flag].bool()
    transitions["next", "done"] = transitions["next", "terminated"] | transitions["next", "truncated"]
    return transitions


def minari_replay_buffer(
    dataset: str | os.PathLike,
    *,
    root: str | os.PathLike | None = None,
    storage=None,
    transform=None,
    batch_size: int | None = None,
    sampler=None,
) -> TensorDictReplayBuffer:
    """A replay buffer holding every transition of a local Minari dataset.

    The transitions of :func:`load_minari_transitions` are written once into the storage.

    Args:
        dataset (str or path): a Minari dataset id or dataset folder, as in
            :func:`load_minari_transitions`.

    Keyword Args:
        root (str or path, optional): the Minari datasets folder to look ids up in, as in
            :func:`load_minari_transitions`.
        storage (Storage, optional): where the transitions go, e.g. a
            :class:`~torchrl.data.LazyMemmapStorage` for datasets larger than memory. It must
            have room for all of them. Defaults to a
            :class:`~torchrl.data.LazyTensorStorage` of exactly that size.
        transform (Transform, optional): applied to sampled batches.
        batch_size (int, optional): the default sample size.
        sampler (Sampler, optional): defaults to uniform sampling. Use
            ``SliceSampler(traj_key="episode", ...)`` for sub-trajectories.

    Examples:
        >>> import os, tempfile
        >>> from unittest import mock
        >>> import gymnasium as gym, minari
        >>> from minari.data_collector import EpisodeBuffer
        >>> env = gym.make("Pendulum-v1")
        >>> _ = env.action_space.seed(0)
        >>> actions = [env.action_space.sample() for _ in range(6)]
        >>> observations = [env.reset(seed=0)[0]]
        >>> observations += [env.step(action)[0] for action in actions]
        >>> episode = EpisodeBuffer(
        ...     observations=observations,
        ...     actions=actions,
        ...     rewards=[0.0] * 6,
        ...     terminations=[False] * 6,
        ...     truncations=[False] * 5 + [True],
        ... )
        >>> root = tempfile.mkdtemp()
        >>> with mock.patch.dict(os.environ, MINARI_DATASETS_PATH=root):
        ...     _ = minari.create_dataset_from_buffers(
        ...         "sds/pendulum-random-v0", [episode], env=env
        ...     )
        >>> buffer = minari_replay_buffer(
        ...     "sds/pendulum-random-v0", root=root, batch_size=4
        ... )
        >>> len(buffer), buffer.sample()["next", "observation"].shape
        (6, torch.Size([4, 3]))
    """
    transitions = load_minari_transitions(dataset, root=root)
    num_transitions = transitions.numel()
    if storage is None:
        storage = LazyTensorStorage(num_transitions)
    elif getattr(storage, "max_size", num_transitions) < num_transitions:
        # A smaller storage would silently overwrite the first transitions with the last ones.
        raise ValueError(f"storage holds {storage.max_size} transitions, {dataset} has {num_transitions}.")
    buffer = TensorDictReplayBuffer(storage=storage, sampler=sampler, transform=transform, batch_size=batch_size)
    buffer.extend(transitions)
    return buffer


def _find_data_dir(dataset: str | os.PathLike, root: str | os.PathLike | None) -> Path:
    """The ``data/`` folder of a dataset given by id or path, or FileNotFoundError."""
    path = Path(dataset).expanduser()
    if isinstance(dataset, os.PathLike) or path.is_absolute() or path.is_dir():
        if not path.is_dir():
            raise FileNotFoundError(f"No Minari dataset folder at {path}.")
        return path / "data" if (path / "data").is_dir() else path

    # Minari's own lookup order, without minari.load_dataset: that creates the datasets
    # folder if it is missing and may download.
    datasets_root = Path(root or os.environ.get("MINARI_DATASETS_PATH") or "~/.minari/datasets").expanduser()
    data_dir = datasets_root / dataset / "data"
    if not data_dir.is_dir():
        raise FileNotFoundError(
            f"Minari dataset {dataset!r} is not on disk: searched the Minari datasets folder "
            f"{datasets_root} and found no {data_dir}. This loader never downloads. On a machine "
            f"with internet run `minari download {dataset}`, copy ~/.minari/datasets/{dataset} to "
            f"{datasets_root / dataset}, or pass root= (or set MINARI_DATASETS_PATH) to the folder "
            f"that holds {dataset}/."
        )
    return data_dir


def _open_dataset(data_dir: Path):
    """A read-only ``minari.MinariDataset`` and the file it reads, or ValueError naming the file."""
    minari = _import_minari()
    metadata_file = data_dir / _METADATA_FILE
    if not metadata_file.is_file():
        raise ValueError(f"{data_dir} is not a Minari dataset folder: {metadata_file} is missing.")
    try:
        data_format = json.loads(metadata_file.read_text()).get("data_format", "hdf5")
    except (UnicodeDecodeError, json.JSONDecodeError, AttributeError) as err:
        raise ValueError(f"{metadata_file} is not valid Minari metadata: {err}") from err
    main_data_file = data_dir / _MAIN_DATA_FILE if data_format == "hdf5" else data_dir
    if not main_data_file.exists():
        raise ValueError(f"{data_dir} is not a complete Minari dataset: {main_data_file} is missing.")
    try:
        return minari.MinariDataset(data_dir), main_data_file
    except (ValueError, KeyError, OSError) as err:
        raise ValueError(f"{data_dir} could not be opened as a Minari dataset: {err}") from err


def _leaves(value, key: tuple[str, ...]):
    """``(key, array)`` for each array of a Minari episode entry, nested dicts (Dict spaces) flattened."""
    if isinstance(value, dict):
        for name, subvalue in value.items():
            yield from _leaves(subvalue, (*key, name))
    elif isinstance(value, np.ndarray) and value.dtype.kind in "biuf":
        yield key, value
    else:
        kind = f"an array of dtype {value.dtype}" if isinstance(value, np.ndarray) else type(value).__name__
        raise NotImplementedError(f"{'/'.join(key)} is {kind}: only numeric arrays and Dict spaces of them load.")


def _concatenate(arrays: list[np.ndarray]) -> np.ndarray:
    # Cast while concatenating, so float64 data never exists twice in memory.
    return np.concatenate(arrays, dtype=np.float32 if arrays[0].dtype.kind == "f" else None)


def _import_minari():
    try:
        import minari
    except ImportError as err:
        raise missing_extra(__name__, "mazes", err) from err
    return minari
