"""A training run's checkpoint: its state saved atomically and resumed exactly, or refused when it is another run's."""

from __future__ import annotations

import warnings
from collections.abc import Collection
from pathlib import Path

import torch

from torchrl_sds.files import load_checkpoint, save_atomically, write_text_atomically

__all__ = ["TrainingCheckpoint", "cuda_rng_state", "drop_logged_after", "set_cuda_rng_state"]

_MISSING = object()


def cuda_rng_state() -> list[torch.Tensor] | None:
    """Every GPU's random state (sampling on a GPU draws from it), or ``None`` without CUDA.

    Examples:
        >>> # a no-op round trip, with or without a GPU
        >>> set_cuda_rng_state(cuda_rng_state())
    """
    return torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None


def set_cuda_rng_state(state: list[torch.Tensor] | None) -> None:
    """Restores :func:`cuda_rng_state`'s result; ``None`` (a checkpoint without one) leaves it."""
    if state is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([s.cpu() for s in state])


def drop_logged_after(scalars_dir: str | Path, step: int) -> int:
    r"""Removes from each ``step,value`` CSV file under ``scalars_dir`` (TorchRL's CSV logger's
    ``scalars/``) the rows of steps after ``step``; returns how many went.

    A run killed after its last checkpoint had logged steps that its resumed run, starting
    from that checkpoint, logs again: without this the logs hold those rows twice. Blank rows
    and a last row torn by the kill (no newline, or not ``step,value``) go too.

    Examples:
        >>> import tempfile
        >>> folder = Path(tempfile.mkdtemp())
        >>> _ = (folder / "loss.csv").write_text("10,0.5\n20,0.4\n30,0.3\n")
        >>> drop_logged_after(folder, 20), (folder / "loss.csv").read_text()
        (1, '10,0.5\n20,0.4\n')
    """
    dropped = 0
    for path in sorted(Path(scalars_dir).rglob("*.csv")):
        text = path.read_text()
        rows = text.splitlines(keepends=True)
        kept = [row for row in rows if _logged_step(row) is not None and _logged_step(row) <= step]
        if len(kept) < len(rows):
            write_text_atomically(path, "".join(kept))
            dropped += len(rows) - len(kept)
    return dropped


def _logged_step(row: str) -> float | None:
    """The step of a whole ``step,value`` row; ``None`` for a blank row or one torn by a kill
    (no newline yet, or not two numbers)."""
    step, _, value = row.partition(",")
    if not row.endswith("\n"):
        return None
    try:
        float(value)
        return float(step)
    except ValueError:
        return None


class TrainingCheckpoint:
    """A training run's checkpoint: saved atomically, resumed exactly, refused when it is not this run's.

    A rerun of the same command resumes where the last checkpoint left off: the loss module's
    weights, the optimizer's state, the CPU and GPU random states, the run's history (an
    evaluation curve, say) and its progress counter come back as they were, so the resumed run
    computes what the uninterrupted one would have. :meth:`load` reads and checks the file
    before any other work: an empty, truncated or garbage file, one of another script, or one
    of a run with other settings raises a ``RuntimeError`` naming the file and the remedy. One
    saved by another version of the code is stale: the run starts over, with a warning.

    Args:
        path (str or Path): the checkpoint file.
        config (dict): this run's settings, recorded with every save.

    Keyword Args:
        may_change (collection of str, optional): the settings a resumed run may change (how
            long it goes on, where it computes); every other setting must be the recorded
            one. Defaults to none.
        defaults (dict, optional): the value of each setting a checkpoint does not record
            (one added since it was written). Defaults to none: then such a setting differs.
        identity (dict, optional): more entries a resumed run must share with the checkpoint,
            each saved with it (e.g. ``{"dataset": ...}``, the id of the data it trains on).
        version (dict, optional): entries that version the checkpoint, each saved with it (e.g.
            ``{"code": ...}``, the version of the learning code): where one differs, :meth:`load`
            warns and returns ``None``, and the run starts over. Defaults to none.
        counter (str, optional): the entry counting the run's progress. Defaults to ``"step"``.
        limit (str, optional): the setting the counter runs up to (e.g. ``"steps"``): a
            checkpoint past it is refused, since the run it would resume cannot end there (its
            weights and history are of a longer run). Defaults to none.
        map_location (optional): as in :func:`torch.load`.

    Examples:
        >>> import tempfile, torch
        >>> net = torch.nn.Linear(2, 1)
        >>> optimizer = torch.optim.Adam(net.parameters())
        >>> path = Path(tempfile.mkdtemp()) / "checkpoint.pt"
        >>> run = TrainingCheckpoint(
        ...     path, {"lr": 1e-3, "steps": 10}, may_change={"steps"}
        ... )
        >>> run.load() is None  # nothing to resume yet
        True
        >>> run.save(10, net, optimizer, history=[(10, 0.5)])
        >>> longer = TrainingCheckpoint(
        ...     path, {"lr": 1e-3, "steps": 20}, may_change={"steps"}
        ... )
        >>> state = longer.load()
        >>> longer.restore(state, net, optimizer), state["history"]
        (10, [(10, 0.5)])
        >>> TrainingCheckpoint(
        ...     path, {"lr": 1e-2, "steps": 20}, may_change={"steps"}
        ... ).load()
        Traceback (most recent call last):
        ...
        RuntimeError: ... comes from a run with another configuration
        (lr: 0.001, not 0.01); ...
        >>> import warnings
        >>> with warnings.catch_warnings(record=True) as caught:
        ...     warnings.simplefilter("always")
        ...     TrainingCheckpoint(
        ...         path, {"lr": 1e-3, "steps": 10}, version={"code": "new"}
        ...     ).load() is None
        True
        >>> str(caught[0].message).endswith(
        ...     "was saved by code 'unversioned', not 'new': the run starts over."
        ... )
        True
    """

    def __init__(
        self,
        path: str | Path,
        config: dict,
        *,
        may_change: Collection[str] = (),
        defaults: dict | None = None,
        identity: dict | None = None,
        version: dict | None = None,
        counter: str = "step",
        limit: str | None = None,
        map_location=None,
    ):
        self.path = Path(path)
        self.config = dict(config)
        self.may_change = set(may_change)
        self.defaults = dict(defaults or {})
        self.identity = dict(identity or {})
        self.version = dict(version or {})
        self.counter = counter
        self.limit = limit
        self.map_location = map_location

    def load(self) -> dict | None:
        """The checkpoint's state if there is one and it is this run's; ``None`` if there is none."""
        if not self.path.exists():
            return None
        state = load_checkpoint(
            self.path,
            map_location=self.map_location,
            required=(self.counter, "loss_module", "optimizer", "rng", "history", "config"),
        )
        start_over = f"pass another output directory or delete {self.path.parent} to start over."
        if not isinstance(state["config"], dict):
            kind = type(state["config"]).__name__
            raise RuntimeError(f"{self.path} is not a checkpoint of this script (config a {kind}); {start_over}")
        recorded = {**self.defaults, **state["config"]}
        changed = sorted(
            key
            for key in {*recorded, *self.config} - self.may_change
            if recorded.get(key, _MISSING) != self.config.get(key, _MISSING)
        )
        if changed:
            differences = ", ".join(
                f"{key}: {recorded.get(key, 'unset')!r}, not {self.config.get(key, 'unset')!r}" for key in changed
            )
            raise RuntimeError(f"{self.path} comes from a run with another configuration ({differences}); {start_over}")
        for key, value in self.identity.items():
            if state.get(key, value) != value:
                raise RuntimeError(f"{self.path} was trained on {key} {state[key]!r}, not {value!r}; {start_over}")
        kinds = {self.counter: int, "history": list, "rng": torch.Tensor}
        wrong = [key for key, kind in kinds.items() if not isinstance(state[key], kind) or isinstance(state[key], bool)]
        if wrong:
            found = ", ".join(f"{key} a {type(state[key]).__name__}" for key in wrong)
            raise RuntimeError(f"{self.path} is not a checkpoint of this script ({found}); {start_over}")
        for key, value in self.version.items():
            saved = state.get(key, "unversioned")
            if saved != value:
                warnings.warn(
                    f"{self.path} was saved by {key} {saved!r}, not {value!r}: the run starts over.", stacklevel=2
                )
                return None
        if self.limit is not None and state[self.counter] > self.config[self.limit]:
            raise RuntimeError(
                f"{self.path} is at {self.counter} {state[self.counter]}, past {self.limit}={self.config[self.limit]}: "
                f"a run cannot resume back to fewer; {start_over}"
            )
        return state

    def restore(
        self, state: dict, loss_module: torch.nn.Module, optimizer: torch.optim.Optimizer, *, scalars_dir=None
    ) -> int:
        """Puts ``state``'s weights, optimizer state and random states back; returns its counter.

        With ``scalars_dir`` (a CSV logger's ``scalars/``), the rows logged after the
        checkpoint by the interrupted run go (:func:`drop_logged_after`): the resumed run logs
        them again.
        """
        loss_module.load_state_dict(state["loss_module"])
        optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["rng"].cpu())
        set_cuda_rng_state(state.get("cuda_rng"))
        if scalars_dir is not None:
            drop_logged_after(scalars_dir, state[self.counter])
        return state[self.counter]

    def save(
        self, count: int, loss_module: torch.nn.Module, optimizer: torch.optim.Optimizer, history: list, **extra
    ) -> None:
        """Saves the run at ``count`` (:func:`save_atomically`) with its settings, identity, version and ``extra``."""
        state = {
            self.counter: count,
            "loss_module": loss_module.state_dict(),
            "optimizer": optimizer.state_dict(),
            "rng": torch.get_rng_state(),
            "cuda_rng": cuda_rng_state(),
            "history": history,
            "config": self.config,
            **self.identity,
            **self.version,
            **extra,
        }
        save_atomically(self.path, state)
