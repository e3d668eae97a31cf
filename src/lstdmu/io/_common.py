"""Shared checks and the atomic writer of the loaders and savers."""

from __future__ import annotations

import sys
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._atomic import atomic_path
from ..data import Transitions, concatenate
from ..errors import DataError

__all__ = [
    "FIELD_ALIASES",
    "NoTerminalInfoWarning",
    "atomic_path",
    "canonical_field",
    "check_transitions",
    "expected_n_actions",
]

REQUIRED = ("observations", "actions", "next_observations")
TERMINAL = ("terminations", "truncations")
OPTIONAL = ("episode_starts", "rewards", "weights")
FILE_FIELDS = REQUIRED + TERMINAL + OPTIONAL
# The names other libraries give the same arrays (Gymnasium's step, d3rlpy, Minari,
# imitation, Stable-Baselines3 buffers): read as lstdmu's own.
FIELD_ALIASES = {
    "obs": "observations",
    "observation": "observations",
    "states": "observations",
    "next_obs": "next_observations",
    "next_observation": "next_observations",
    "next_states": "next_observations",
    "acts": "actions",
    "action": "actions",
    "terminals": "terminations",
    "terminated": "terminations",
    "timeouts": "truncations",
    "truncated": "truncations",
    "rews": "rewards",
    "reward": "rewards",
}
# A name whose meaning lstdmu cannot guess: refused with what to do instead.
_AMBIGUOUS = {
    "dones": "'dones' mixes episodes ended in the MDP with episodes cut by a time limit: "
    "rename it 'terminations' if the episodes ended in the MDP (a goal, a fall), "
    "'truncations' if a time limit cut them, or give both",
}


def canonical_field(key: str, source: str) -> str:
    """lstdmu's name for an array called ``key`` (itself, or the field it is an alias of)."""
    if key in FILE_FIELDS:
        return key
    if key in FIELD_ALIASES:
        return FIELD_ALIASES[key]
    if key in _AMBIGUOUS:
        raise DataError(f"{source}: {_AMBIGUOUS[key]}")
    raise DataError(
        f"{source}: expected only the fields {list(FILE_FIELDS)} (or their common aliases "
        f"{sorted(FIELD_ALIASES)}), got also {key!r}: rename it, e.g. "
        "np.savez(path, observations=..., actions=..., next_observations=..., "
        "terminations=..., truncations=...)"
    )


def joined(data: Transitions | Iterable[Transitions]) -> Transitions:
    """``data``, its chunks joined in memory if it is an iterable of them."""
    return data if isinstance(data, Transitions) else concatenate(data)


class NoTerminalInfoWarning(UserWarning):
    """A dataset came without any termination or truncation information."""


_PACKAGE_DIR = str(Path(__file__).resolve().parents[1])


def _caller_stacklevel() -> int:
    """The stack level of the first frame outside lstdmu (the user's call)."""
    frame, level = sys._getframe(1), 1
    while frame is not None and frame.f_code.co_filename.startswith(_PACKAGE_DIR):
        frame, level = frame.f_back, level + 1
    return level


def warn_no_terminal_info(source: str, interpretation: str) -> None:
    warnings.warn(
        f"{source}: no terminal information (neither terminations nor truncations); "
        f"{interpretation}",
        NoTerminalInfoWarning,
        stacklevel=_caller_stacklevel(),
    )


def expected_n_actions(n_actions: int | None, action_space: Any) -> int | None:
    """``n_actions``, or the size of a Discrete ``action_space``."""
    if action_space is not None:
        n = getattr(action_space, "n", None)
        if n is None:
            raise DataError(f"action_space: expected a Discrete space, got {action_space}")
        if n_actions is not None and int(n_actions) != int(n):
            raise DataError(
                f"n_actions={n_actions} and action_space={action_space} disagree: expected one "
                "number of actions"
            )
        return int(n)
    return None if n_actions is None else int(n_actions)


def build(source: str, fields: dict[str, Any], where: str = "") -> Transitions:
    """``Transitions(**fields)`` with the source named in any error."""
    try:
        return Transitions(**fields)
    except DataError as exc:
        raise DataError(f"{source}{where}: {exc}") from None


def check_transitions(
    t: Transitions,
    source: str,
    *,
    n_actions: int | None = None,
    obs_shape: Sequence[int] | None = None,
    where: str = "",
) -> Transitions:
    """Check actions against ``n_actions`` and observations against ``obs_shape``."""
    if n_actions is not None:
        try:
            t.check_actions(int(n_actions))
        except DataError as exc:
            raise DataError(f"{source}{where}: {exc}") from None
    if obs_shape is not None and tuple(t.obs_shape) != tuple(int(d) for d in obs_shape):
        raise DataError(
            f"{source}{where}: observations: expected shape (n, {', '.join(map(str, obs_shape))})"
            f" (obs_shape={tuple(obs_shape)}), got {t.observations.shape}"
        )
    return t


def starts_from_ends(ends: np.ndarray, first: bool) -> np.ndarray:
    """Episode starts: after every end; the first one is ``first`` (carried across chunks)."""
    starts = np.empty(len(ends), dtype=bool)
    if len(ends):
        starts[0] = first
        starts[1:] = ends[:-1]
    return starts


def episode_bounds(t: Transitions) -> list[tuple[int, int]]:
    """``(start, end)`` of each run between episode starts (the first one always starts)."""
    starts = np.flatnonzero(t.episode_starts)
    if starts.size == 0 or starts[0] != 0:
        starts = np.concatenate([[0], starts])
    ends = np.append(starts[1:], len(t))
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def check_continuous(t: Transitions, who: str, target: str) -> None:
    """Episodes stored as one observation sequence need ``s'_t == s_{t+1}`` inside them."""
    inner = np.flatnonzero(~t.episode_starts[1:])
    if inner.size == 0:
        return
    a = t.next_observations[inner].reshape(inner.size, -1)
    b = t.observations[inner + 1].reshape(inner.size, -1)
    bad = np.flatnonzero(np.any(a != b, axis=1))
    if bad.size:
        i = int(inner[bad[0]])
        raise DataError(
            f"{who}: expected next_observations[t] == observations[t + 1] inside every "
            f"episode ({target} stores one observation sequence per episode), got "
            f"{t.next_observations[i]!r} != {t.observations[i + 1]!r} at t = {i}; mark "
            "episode_starts[t + 1] = True to start a new episode there"
        )
