"""Checks of data and settings as they enter: errors that name the entry (the count and the first
bad rows) or the setting."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import torch
from tensordict import NestedKey, unravel_key

__all__ = [
    "check_keys",
    "check_rows",
    "check_transitions",
    "non_finite_rows",
    "non_negative_int",
    "positive_int",
]

#: How many offending rows an error lists.
SHOWN_ROWS = 10


def non_finite_rows(value: torch.Tensor, batch_dims: int = 1) -> torch.Tensor | None:
    """A mask of the rows (the flattened first ``batch_dims`` dims) holding NaN or inf; None if
    ``value`` is not floating point."""
    if not value.is_floating_point():
        return None
    rows = value.shape[:batch_dims].numel()
    return (~torch.isfinite(value)).reshape(rows, -1).any(-1)


def check_rows(bad: torch.Tensor | None, name: str, problem: str) -> None:
    """Raises ``ValueError`` if any row of the flat mask ``bad`` is set, naming ``name``, how many
    rows and the first ones."""
    if bad is None or not bool(bad.any()):
        return
    rows = bad.nonzero().flatten()
    raise ValueError(f"{name}: {len(rows)} of {bad.numel()} rows {problem}; the first: {rows[:SHOWN_ROWS].tolist()}.")


def check_keys(owner: str, keys: Sequence[tuple[str, NestedKey]]) -> None:
    """Raises ``ValueError`` unless the entries ``keys`` (each an argument's name and its key) are
    distinct, none lies inside another (writing ``"obs"`` would replace ``("obs", "x")``), and none
    is or lies under ``"next"``, whose entries ``owner`` reads and writes through the same keys.

    Examples:
        >>> # valid: returns None
        >>> check_keys("Join", [("in_key", "obs"), ("out_key", "joined")])
        >>> check_keys("Join", [("in_key", "obs"), ("out_key", "obs")])
        Traceback (most recent call last):
        ...
        ValueError: Join: out_key and in_key are both 'obs'; the entries it reads and
        writes must be distinct.
        >>> check_keys("Join", [("in_key", "obs"), ("out_key", ("obs", "joined"))])
        Traceback (most recent call last):
        ...
        ValueError: Join: out_key=('obs', 'joined') lies inside in_key='obs'; the
        entries it reads and writes ...
    """
    seen = []
    for name, key in keys:
        key = unravel_key(key)
        path = key if isinstance(key, tuple) else (key,)
        if path[0] == "next":
            raise ValueError(
                f"{owner}: {name}={key!r} is or lies under 'next', which holds the next state's entries under "
                "the same keys as the root's; the entries it reads and writes must be distinct."
            )
        for other_name, other_key, other in seen:
            (inner_name, inner_key, inner), (outer_name, outer_key, outer) = sorted(
                [(name, key, path), (other_name, other_key, other)], key=lambda entry: -len(entry[2])
            )
            if inner[: len(outer)] != outer:
                continue
            problem = (
                f"{name} and {other_name} are both {key!r}"
                if inner == outer
                else f"{inner_name}={inner_key!r} lies inside {outer_name}={outer_key!r}"
            )
            raise ValueError(f"{owner}: {problem}; the entries it reads and writes must be distinct.")
        seen.append((name, key, path))


def _int_at_least(lowest: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < lowest:
            raise argparse.ArgumentTypeError(f"must be at least {lowest}, got {value}")
        return value

    parse.__name__ = f"int_at_least_{lowest}"
    return parse


#: argparse ``type`` for counts and sizes (at least 1) and for seeds (at least 0): ``0`` or
#: ``-3`` is refused at the command line instead of meaning a default or failing later.
positive_int = _int_at_least(1)
non_negative_int = _int_at_least(0)


def check_transitions(dynamics, action_space, *, observation_keys=("observation",), action_key="action") -> None:
    """Raises ``ValueError`` unless every entry SDS reads of the transitions ``dynamics`` is valid.

    The observation keys, at the root and under ``"next"``, must be finite, and every action a
    real action of ``action_space`` (an :class:`~torchrl_sds.AugmentedActionSpace`): finite and
    within its bounds, an index below its ``n`` (index ``n`` would pass for ``a+``), or one-hot.
    The error names the entry, how many rows fail and the first ones (of the flattened batch).
    Data of no transition are refused too.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from torchrl_sds import AugmentedActionSpace
        >>> space = AugmentedActionSpace(Bounded(-1.0, 1.0, shape=(2,)))
        >>> observation = torch.zeros(3, 4)
        >>> dynamics = TensorDict(
        ...     observation=observation,
        ...     action=torch.zeros(3, 2),
        ...     next={"observation": observation},
        ...     batch_size=[3],
        ... )
        >>> check_transitions(dynamics, space)  # valid: returns None
        >>> dynamics["action"][1] = 2.0
        >>> check_transitions(dynamics, space)
        Traceback (most recent call last):
        ...
        ValueError: 'action': 1 of 3 rows hold no real action of the spec (...);
        the first: [1].
    """
    if dynamics.batch_size.numel() == 0:  # TensorDict.numel() counts at least 1
        raise ValueError(
            f"The play data hold 0 transitions (batch size {tuple(dynamics.batch_size)}): SDS relabels "
            "dynamics transitions, so it needs at least one."
        )

    def entry(key):
        value = dynamics.get(key, None)
        if value is None:
            raise KeyError(
                f"The transitions have no entry {key!r}; they hold {sorted(dynamics.keys(True, True), key=str)}."
            )
        return value

    for key in observation_keys:
        for where in (key, ("next", *key) if isinstance(key, tuple) else ("next", key)):
            check_rows(
                non_finite_rows(entry(where), dynamics.batch_dims), repr(where), "hold non-finite values (NaN or inf)"
            )
    action = entry(action_key)
    action_space.check(action, action_key)
    check_rows(
        action_space.invalid_rows(action),
        repr(action_key),
        f"hold no real action of the spec (actions must be {action_space.describe_valid()})",
    )
