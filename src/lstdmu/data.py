"""Batches of transitions ``(s, a, s')`` with Gymnasium's episode-end semantics.

``terminated`` means the MDP ended in an absorbing state (the state landed in is
counted once, nothing after it); ``truncated`` means a time limit cut the episode
(the estimators bootstrap through it by default). Field names follow Minari.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from ._atomic import atomic_open
from .errors import DataError

__all__ = ["Transitions", "collect", "concatenate", "iter_chunks"]

_REQUIRED = ("observations", "actions", "next_observations", "terminations", "truncations")
_OPTIONAL = ("episode_starts", "rewards", "weights")
FIELDS = _REQUIRED + _OPTIONAL


def _as_array(name: str, value: Any) -> np.ndarray:
    if value is None:
        raise DataError(f"Transitions.{name}: expected an array, got None")
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists and the like
        raise DataError(
            f"Transitions.{name}: expected an array, got {type(value).__name__}"
        ) from exc
    if arr.dtype == object:
        raise DataError(f"Transitions.{name}: expected a numeric array, got dtype object")
    return arr


def _check_finite(name: str, arr: np.ndarray) -> None:
    if arr.dtype.kind in "fc" and not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr.reshape(len(arr), -1)).all(axis=1))[0])
        raise DataError(
            f"Transitions.{name}: expected finite values, got {arr[bad]!r} at index {bad}"
        )


def _check_bool(name: str, arr: np.ndarray, n: int) -> np.ndarray:
    if arr.shape != (n,):
        raise DataError(f"Transitions.{name}: expected shape ({n},), got {arr.shape}")
    if arr.dtype == bool:
        return arr
    if arr.dtype.kind in "iu" and np.all((arr == 0) | (arr == 1)):
        return arr.astype(bool)
    raise DataError(f"Transitions.{name}: expected a boolean array, got dtype {arr.dtype}")


@dataclass(frozen=True, kw_only=True, eq=False)
class Transitions:
    """A batch of ``n`` transitions.

    Parameters
    ----------
    observations : ndarray of shape (n, *obs_shape)
        States ``s_t``; integer ``(n,)`` for finite state spaces.
    actions : ndarray of shape (n,), integer
        Actions ``a_t`` (indices of a discrete action space).
    next_observations : ndarray of shape (n, *obs_shape)
        States ``s_{t+1}``; for a terminated transition, the terminal state.
    terminations : ndarray of shape (n,), bool
        The MDP ended at ``s_{t+1}`` (absorbing).
    truncations : ndarray of shape (n,), bool
        A time limit cut the episode after this transition.
    episode_starts : ndarray of shape (n,), bool, optional
        The first transition of each episode. Default: the first transition and
        every one that follows a terminated or truncated one.
    rewards : ndarray of shape (n,), float, optional
        Rewards as recorded (Gymnasium's ``r_{t+1}``); unused by apprenticeship learning.
    weights : ndarray of shape (n,), float, optional
        Non-negative sample weights (default 1).
    """

    observations: np.ndarray
    actions: np.ndarray
    next_observations: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    episode_starts: np.ndarray | None = None
    rewards: np.ndarray | None = None
    weights: np.ndarray | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        obs = _as_array("observations", self.observations)
        if obs.ndim == 0:
            raise DataError(
                "Transitions.observations: expected shape (n, *obs_shape), got a scalar"
            )
        n = len(obs)
        if n == 0:
            raise DataError("Transitions: expected at least one transition, got 0")
        if obs.dtype.kind not in "iuf":
            raise DataError(
                f"Transitions.observations: expected an integer or float array, got {obs.dtype}"
            )
        nxt = _as_array("next_observations", self.next_observations)
        if nxt.shape != obs.shape:
            raise DataError(
                f"Transitions.next_observations: expected shape {obs.shape} (as observations), "
                f"got {nxt.shape}"
            )
        if nxt.dtype.kind not in "iuf" or (nxt.dtype.kind == "f") != (obs.dtype.kind == "f"):
            raise DataError(
                f"Transitions.next_observations: expected the dtype kind of observations "
                f"({obs.dtype}), got {nxt.dtype}"
            )
        _check_finite("observations", obs)
        _check_finite("next_observations", nxt)
        act = _as_array("actions", self.actions)
        if act.shape != (n,):
            raise DataError(f"Transitions.actions: expected shape ({n},), got {act.shape}")
        if act.dtype.kind not in "iu":
            raise DataError(
                f"Transitions.actions: expected an integer array, got dtype {act.dtype}"
            )
        if np.any(act < 0):
            bad = int(np.flatnonzero(act < 0)[0])
            raise DataError(
                f"Transitions.actions: expected non-negative action indices, got {act[bad]} "
                f"at index {bad}"
            )
        term = _check_bool("terminations", _as_array("terminations", self.terminations), n)
        trunc = _check_bool("truncations", _as_array("truncations", self.truncations), n)
        if self.episode_starts is None:
            starts = np.empty(n, dtype=bool)
            starts[0] = True
            starts[1:] = term[:-1] | trunc[:-1]
        else:
            starts = _check_bool(
                "episode_starts", _as_array("episode_starts", self.episode_starts), n
            )
        set_(self, "observations", obs)
        set_(self, "next_observations", nxt)
        set_(self, "actions", act.astype(np.int64, copy=False))
        set_(self, "terminations", term)
        set_(self, "truncations", trunc)
        set_(self, "episode_starts", starts)
        for name in ("rewards", "weights"):
            value = getattr(self, name)
            if value is None:
                continue
            arr = _as_array(name, value)
            if arr.shape != (n,):
                raise DataError(f"Transitions.{name}: expected shape ({n},), got {arr.shape}")
            if arr.dtype.kind not in "iuf":
                raise DataError(
                    f"Transitions.{name}: expected a float array, got dtype {arr.dtype}"
                )
            arr = arr.astype(np.float64, copy=False)
            _check_finite(name, arr)
            if name == "weights" and np.any(arr < 0):
                bad = int(np.flatnonzero(arr < 0)[0])
                raise DataError(
                    f"Transitions.weights: expected non-negative weights, got {arr[bad]} "
                    f"at index {bad}"
                )
            set_(self, name, arr)

    # ----------------------------------------------------------------- basics
    def __len__(self) -> int:
        return len(self.actions)

    def __repr__(self) -> str:
        return (
            f"Transitions(n={len(self)}, obs_shape={self.obs_shape}, episodes={self.n_episodes}, "
            f"terminated={int(self.terminations.sum())}, truncated={int(self.truncations.sum())})"
        )

    @property
    def obs_shape(self) -> tuple[int, ...]:
        """Shape of one observation (``()`` for integer states)."""
        return tuple(self.observations.shape[1:])

    @property
    def n_episodes(self) -> int:
        """Number of episode starts in the batch."""
        return int(self.episode_starts.sum())

    @property
    def start_observations(self) -> np.ndarray:
        """The first observation of each episode, shape ``(n_episodes, *obs_shape)``."""
        return self.observations[self.episode_starts]

    @property
    def sample_weights(self) -> np.ndarray:
        """``weights``, or ones when none were given."""
        return np.ones(len(self)) if self.weights is None else self.weights

    def _fields(self) -> dict[str, np.ndarray | None]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def __getitem__(self, index: slice | np.ndarray | Sequence[int]) -> Transitions:
        """Select transitions by slice, integer indices or boolean mask."""
        if isinstance(index, int | np.integer):
            index = slice(int(index), int(index) + 1 or None)
        out = {k: (None if v is None else v[index]) for k, v in self._fields().items()}
        return Transitions(**out)

    def replace(self, **changes: Any) -> Transitions:
        """A copy with some fields replaced (validated again)."""
        unknown = set(changes) - set(FIELDS)
        if unknown:
            raise DataError(
                f"Transitions.replace: expected fields among {FIELDS}, got {sorted(unknown)}"
            )
        return Transitions(**{**self._fields(), **changes})

    def iter_chunks(self, chunk_size: int) -> Iterator[Transitions]:
        """Consecutive slices of at most ``chunk_size`` transitions."""
        if int(chunk_size) < 1:
            raise DataError(f"chunk_size: expected a positive integer, got {chunk_size}")
        for lo in range(0, len(self), int(chunk_size)):
            yield self[lo : lo + int(chunk_size)]

    def check_actions(self, n_actions: int) -> None:
        """Raise ``DataError`` unless every action is in ``[0, n_actions)``."""
        bad = np.flatnonzero(self.actions >= n_actions)
        if bad.size:
            raise DataError(
                f"Transitions.actions: expected actions in [0, {n_actions}), got "
                f"{int(self.actions[bad[0]])} at index {int(bad[0])}"
            )

    # -------------------------------------------------------------------- I/O
    def save(self, path: str | os.PathLike) -> Path:
        """Write an uncompressed ``.npz`` atomically (temporary file, then rename)."""
        path = Path(path)
        if path.suffix != ".npz":
            path = (
                path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
            )
        arrays = {k: v for k, v in self._fields().items() if v is not None}
        with atomic_open(path, "wb") as fh:
            np.savez(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Transitions:
        """Read a ``.npz`` written by :meth:`save` (never unpickles)."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as npz:
                names = set(npz.files)
                missing = [k for k in _REQUIRED if k not in names]
                if missing:
                    raise DataError(
                        f"{path}: expected the fields {list(_REQUIRED)}, missing {missing} "
                        f"(found {sorted(names)})"
                    )
                unknown = names - set(FIELDS)
                if unknown:
                    raise DataError(
                        f"{path}: expected only the fields {list(FIELDS)}, "
                        f"got also {sorted(unknown)}"
                    )
                arrays = {k: npz[k] for k in npz.files}
        except DataError:
            raise
        except FileNotFoundError:
            raise
        except ValueError as exc:  # object arrays would need pickle
            raise DataError(f"{path}: expected plain numeric arrays, got {exc}") from exc
        except Exception as exc:  # not a zip, truncated file, ...
            raise DataError(f"{path}: expected an .npz archive, could not read it ({exc})") from exc
        try:
            return cls(**arrays)
        except DataError as exc:
            raise DataError(f"{path}: {exc}") from exc


def concatenate(parts: Iterable[Transitions]) -> Transitions:
    """Join batches end to end (each keeps its episode starts)."""
    parts = list(parts)
    if not parts:
        raise DataError("concatenate: expected at least one Transitions, got none")
    out: dict[str, Any] = {}
    for name in FIELDS:
        values = [getattr(p, name) for p in parts]
        if name == "weights" and any(v is not None for v in values):
            values = [p.sample_weights for p in parts]
        if any(v is None for v in values):
            if any(v is not None for v in values):
                raise DataError(f"concatenate: {name} is given in some parts but not in others")
            continue
        shapes = {v.shape[1:] for v in values}
        if len(shapes) > 1:
            raise DataError(f"concatenate: {name} shapes differ across parts: {sorted(shapes)}")
        out[name] = np.concatenate(values)
    return Transitions(**out)


def iter_chunks(source: Transitions | Iterable[Transitions]) -> Iterator[Transitions]:
    """Iterate the chunks of a source: a ``Transitions`` is its own single chunk."""
    if isinstance(source, Transitions):
        yield source
        return
    try:
        iterator = iter(source)
    except TypeError:
        raise DataError(
            f"data: expected Transitions or an iterable of Transitions, got {type(source).__name__}"
        ) from None
    seen = False
    for chunk in iterator:
        if not isinstance(chunk, Transitions):
            raise DataError(f"data chunk: expected Transitions, got {type(chunk).__name__}")
        seen = True
        yield chunk
    if not seen:
        raise DataError("data: expected at least one chunk of transitions, got an empty source")


def _policy_actions(policy: Any, obs: np.ndarray, rng: np.random.Generator, n_actions: int) -> int:
    if isinstance(policy, str):
        if policy != "random":
            raise DataError(f"policy: expected a callable or 'random', got {policy!r}")
        return int(rng.integers(n_actions))
    sample = getattr(policy, "sample", None)
    if not (callable(sample) or callable(policy)):
        raise DataError(
            f"policy: expected a callable, an object with sample(obs, rng) or 'random', "
            f"got {type(policy).__name__}"
        )
    from .policies import act  # policies does not import data: no cycle, lazily anyway

    return int(act(policy, obs[None], rng, n_actions)[0])


def collect(
    env: Any,
    policy: Callable[[np.ndarray], np.ndarray] | str = "random",
    *,
    n_transitions: int | None = None,
    n_episodes: int | None = None,
    seed: int | np.random.Generator,
) -> Transitions:
    """Record transitions from a Gymnasium environment with a discrete action space.

    Parameters
    ----------
    env : gymnasium.Env or str
        An environment (or its id); termination and truncation are recorded as it
        reports them, so a time limit must come from the environment itself.
    policy : callable or "random"
        A callable from a batch of observations ``(1, *obs_shape)`` to integer
        actions, an object with ``sample(obs, rng)`` for a stochastic policy, or
        ``"random"`` (uniform actions).
    n_transitions, n_episodes : int
        When to stop: exactly one of them. With ``n_transitions`` the last episode
        may be cut short (its last transition is then neither terminated nor
        truncated).
    seed : int or numpy.random.Generator
        Seeds the first ``reset`` and the random actions.
    """
    import gymnasium as gym

    if isinstance(env, gym.vector.VectorEnv):  # episodes of every sub-environment, contiguous
        from .collection import collect_vector

        return collect_vector(
            env, policy, n_transitions=n_transitions, n_episodes=n_episodes, seed=seed
        )
    if isinstance(env, str):
        env = gym.make(env)
    if (n_transitions is None) == (n_episodes is None):
        raise DataError(
            f"collect: expected exactly one of n_transitions and n_episodes, got "
            f"n_transitions={n_transitions}, n_episodes={n_episodes}"
        )
    limit = n_transitions if n_transitions is not None else n_episodes
    if int(limit) < 1:
        raise DataError(f"collect: expected a positive count, got {limit}")
    if not isinstance(env.action_space, gym.spaces.Discrete):
        raise DataError(f"collect: expected a Discrete action space, got {env.action_space}")
    n_actions = int(env.action_space.n)
    offset = int(env.action_space.start)
    rng = np.random.default_rng(seed)
    cols: dict[str, list] = {k: [] for k in FIELDS[:-1]}
    obs, _ = env.reset(seed=int(rng.integers(2**31)))
    episodes, start = 0, True
    while True:
        if n_transitions is not None and len(cols["actions"]) >= n_transitions:
            break
        a = _policy_actions(policy, np.asarray(obs), rng, n_actions)
        nxt, reward, terminated, truncated, _ = env.step(a + offset)
        for key, value in (
            ("observations", obs),
            ("actions", a),
            ("next_observations", nxt),
            ("terminations", terminated),
            ("truncations", truncated),
            ("episode_starts", start),
            ("rewards", reward),
        ):
            cols[key].append(value)
        start = bool(terminated or truncated)
        if start:
            episodes += 1
            if n_episodes is not None and episodes >= n_episodes:
                break
            obs, _ = env.reset()
        else:
            obs = nxt
    return Transitions(**{k: np.asarray(v) for k, v in cols.items()})
