"""Synthetic batches for testing estimators, solvers and your own extensions.

Like ``numpy.testing``: data of known shape and dynamics, seeded, and the assertions that
compare them, so that a new feature map, policy or file reader can be checked against the
library's own results without writing a data set by hand. The project's tests and
benchmarks use these makers (one definition).

The data have the shapes of the paper's two benchmarks (SPEC 3):

- pendulum: states uniform in ``[-1.5, 1.5] x [-3, 3]`` (the region the pendulum basis
  covers), uniformly random actions among 3, the next state from the real dynamics
  (:meth:`~lstdmu.envs.pendulum.InvertedPendulumEnv.step_batch`), terminated where the
  pole falls (about 3 % of the transitions), truncations sprinkled;
- GridWorld: uniformly random non-goal cells (0 to 23) and actions among 4, the real
  slippery moves, terminated on entering the goal (cell 24), truncations sprinkled.

A truncation is never put on a terminated transition. Episode starts follow the ends:
the first transition starts an episode when ``first`` is true (so that a chunked source
and its concatenation agree) and every one after an end does.

Examples
--------
>>> from lstdmu import lstd_mu
>>> from lstdmu.features import pendulum_features
>>> from lstdmu.testing import pendulum_transitions
>>> phi, _ = pendulum_features()
>>> data = pendulum_transitions(1000, seed=0)
>>> lstd_mu(data, phi, phi, gamma=0.9).weights.shape
(10, 10)
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from .data import FIELDS, Transitions
from .envs.gridworld import gridworld_step_batch
from .envs.pendulum import InvertedPendulumEnv
from .errors import DataError
from .features.maps import StateAction, Tabular

__all__ = [
    "GRIDWORLD_TRUNCATION_RATE",
    "PENDULUM_TRUNCATION_RATE",
    "SyntheticChunks",
    "assert_same_transitions",
    "gridworld_features",
    "gridworld_reward",
    "gridworld_transitions",
    "pendulum_reward",
    "pendulum_transitions",
]

PENDULUM_TRUNCATION_RATE = 0.5 / 100
GRIDWORLD_TRUNCATION_RATE = 5 / 100

_PENDULUM = InvertedPendulumEnv()


def _batch(
    obs: np.ndarray,
    act: np.ndarray,
    step: tuple[np.ndarray, np.ndarray, np.ndarray],
    rng: np.random.Generator,
    truncation_rate: float,
    weighted: bool,
    first: bool,
) -> Transitions:
    if not 0.0 <= truncation_rate <= 1.0:
        raise DataError(f"truncation_rate: expected a number in [0, 1], got {truncation_rate!r}")
    nxt, rew, term = step
    trunc = (rng.random(len(obs)) < truncation_rate) & ~term
    starts = np.empty(len(obs), dtype=bool)
    starts[0] = first
    starts[1:] = term[:-1] | trunc[:-1]
    return Transitions(
        observations=obs,
        actions=act,
        next_observations=nxt,
        terminations=term,
        truncations=trunc,
        episode_starts=starts,
        rewards=rew,
        weights=rng.uniform(0.5, 2.0, len(obs)) if weighted else None,
    )


def pendulum_transitions(
    n: int,
    seed: Any,
    *,
    truncation_rate: float = PENDULUM_TRUNCATION_RATE,
    weighted: bool = False,
    first: bool = True,
) -> Transitions:
    """``n`` synthetic inverted-pendulum transitions (see the module docstring).

    Parameters
    ----------
    n : int
        The number of transitions.
    seed : int, sequence of int or numpy.random.Generator
        What ``numpy.random.default_rng`` takes; the same seed gives the same batch.
    truncation_rate : float
        The probability that a non-terminated transition is truncated.
    weighted : bool
        Draw sample weights uniform in ``[0.5, 2]`` (after everything else, so that the
        other fields are those of the unweighted batch).
    first : bool
        Whether the first transition starts an episode.
    """
    rng = np.random.default_rng(seed)
    obs = np.column_stack([rng.uniform(-1.5, 1.5, n), rng.uniform(-3.0, 3.0, n)])
    act = rng.integers(3, size=n)
    step = _PENDULUM.step_batch(obs, act, rng)
    return _batch(obs, act, step, rng, truncation_rate, weighted, first)


def gridworld_transitions(
    n: int,
    seed: Any,
    *,
    truncation_rate: float = GRIDWORLD_TRUNCATION_RATE,
    weighted: bool = False,
    first: bool = True,
) -> Transitions:
    """``n`` synthetic GridWorld transitions (see the module docstring); the parameters
    are those of :func:`pendulum_transitions`."""
    rng = np.random.default_rng(seed)
    s = rng.integers(24, size=n)
    a = rng.integers(4, size=n)
    step = gridworld_step_batch(s, a, rng)
    return _batch(s, a, step, rng, truncation_rate, weighted, first)


def pendulum_reward(observations: np.ndarray) -> np.ndarray:
    """The pendulum's true reward of states: 0 while upright, -1 once fallen (SPEC 3)."""
    return InvertedPendulumEnv.state_rewards(observations)


def gridworld_reward(observations: np.ndarray) -> np.ndarray:
    """The GridWorld's true reward of states: 1 at the goal (cell 24), 0 elsewhere."""
    return (np.asarray(observations) == 24).astype(np.float64)


def gridworld_features() -> tuple[Tabular, StateAction]:
    """The GridWorld's tabular basis: one-hot cells (25) and cell-action pairs (100)."""
    t = Tabular(25)
    return t, StateAction(t, 4)


@dataclass(frozen=True)
class SyntheticChunks:
    """A re-iterable source of ``n`` synthetic transitions in chunks of ``chunk_size``.

    Each chunk is generated when it is reached and never kept, so memory stays that of one
    chunk; iterating again yields the same chunks (chunk ``i`` is seeded by ``(seed, i)``),
    so LSPI can read it once per iteration. Episode starts carry across chunks.

    Parameters
    ----------
    n, chunk_size : int
        The number of transitions, and of transitions per chunk (the last may be shorter).
    seed : int
        The seed of the whole source.
    kind : {"pendulum", "gridworld"}
        Which maker: :func:`pendulum_transitions` or :func:`gridworld_transitions`, each
        at its default truncation rate.
    """

    n: int
    chunk_size: int
    seed: int = 0
    kind: str = "pendulum"

    def __post_init__(self) -> None:
        if self.kind not in _MAKERS:
            raise DataError(f"kind: expected one of {sorted(_MAKERS)}, got {self.kind!r}")

    def __iter__(self) -> Iterator[Transitions]:
        make = _MAKERS[self.kind]
        first = True
        for i, lo in enumerate(range(0, self.n, self.chunk_size)):
            chunk = make(min(self.chunk_size, self.n - lo), (self.seed, i), first=first)
            first = bool(chunk.terminations[-1] or chunk.truncations[-1])
            yield chunk


_MAKERS: dict[str, Callable[..., Transitions]] = {
    "gridworld": gridworld_transitions,
    "pendulum": pendulum_transitions,
}


def assert_same_transitions(actual: Transitions, desired: Transitions) -> None:
    """Every field equal, with the same dtype (an absent field absent in both).

    Raises
    ------
    AssertionError
        Naming the first field that differs.
    """
    for name in FIELDS:
        x, y = getattr(actual, name), getattr(desired, name)
        if (x is None) != (y is None):
            raise AssertionError(f"{name}: present in one batch only")
        if x is None:
            continue
        if x.dtype != y.dtype:
            raise AssertionError(f"{name}: dtype {x.dtype} != {y.dtype}")
        np.testing.assert_array_equal(x, y, err_msg=name)
