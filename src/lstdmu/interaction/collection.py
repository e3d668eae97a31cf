"""Transitions from Gymnasium environments: :func:`collect` (one environment or a vector one).

From a vector environment (``SyncVectorEnv``, ``AsyncVectorEnv``, :func:`collect_vector`)
every sub-environment's episode is recorded contiguously, so the result has the
same episode structure as :func:`collect` on one environment. All three
autoreset modes of Gymnasium 1.x are handled:

- ``NEXT_STEP`` (the default): the step after an episode's end only resets that
  sub-environment (its action is ignored); that step is not a transition.
- ``SAME_STEP``: the step that ends an episode returns the next episode's first
  observation; the true next observation comes from ``infos["final_obs"]``.
- ``DISABLED``: ended sub-environments are reset here with ``reset_mask``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..data import FIELDS, Transitions, concatenate
from ..errors import DataError
from ..policies.base import Actor, MixturePolicy, check_fits

__all__ = ["collect", "collect_vector"]


def _mode(envs: Any) -> str:
    from gymnasium.vector import AutoresetMode

    mode = envs.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
    mode = AutoresetMode(mode) if not isinstance(mode, AutoresetMode) else mode
    return mode.name


def _draw(policy: Any, n: int, rng: np.random.Generator) -> np.ndarray | None:
    """A mixture's component for each of ``n`` new episodes (None for any other policy)."""
    return policy.draw(n, rng) if isinstance(policy, MixturePolicy) else None


def collect_vector(
    envs: Any,
    policy: Any = "random",
    *,
    n_transitions: int | None = None,
    n_episodes: int | None = None,
    seed: int | np.random.Generator,
) -> Transitions:
    """Record transitions from a ``gymnasium.vector.VectorEnv`` with a Discrete action space.

    Parameters
    ----------
    envs : gymnasium.vector.VectorEnv
        ``single_action_space`` must be Discrete; observations arrays.
    policy : callable, policy object or "random"
        As for :func:`collect`; a batch policy is called on the sub-environments
        that act at this step only, ``(m, *obs_shape)``.
    n_transitions, n_episodes : int
        Exactly one. With ``n_episodes``, the first ``n_episodes`` episodes to
        start are each recorded to their end (sub-environments with nothing left
        to do idle, their steps discarded), so long episodes are not
        under-represented. With ``n_transitions``, the finished episodes then the
        running ones, cut to exactly that many (a cut episode ends neither
        terminated nor truncated).
    seed : int or numpy.random.Generator
        Seeds the reset (sub-environment ``i`` gets ``seed_0 + i``) and the actions.

    Returns
    -------
    Transitions
        Episodes contiguous, in the order they finished (ties by sub-environment
        index), then the running ones.
    """
    import gymnasium as gym

    if not isinstance(envs, gym.vector.VectorEnv):
        raise DataError(
            f"collect_vector: expected a gymnasium VectorEnv, got {type(envs).__name__}"
        )
    if (n_transitions is None) == (n_episodes is None):
        raise DataError(
            f"collect_vector: expected exactly one of n_transitions and n_episodes, got "
            f"n_transitions={n_transitions}, n_episodes={n_episodes}"
        )
    limit = int(n_transitions if n_transitions is not None else n_episodes)
    if limit < 1:
        raise DataError(f"collect_vector: expected a positive count, got {limit}")
    space = envs.single_action_space
    if not isinstance(space, gym.spaces.Discrete):
        raise DataError(f"collect_vector: expected a Discrete action space, got {space}")
    n_actions, offset = int(space.n), int(space.start)
    check_fits(policy, envs.single_observation_space, space)
    actor = Actor(policy, n_actions)
    mode = _mode(envs)
    k = int(envs.num_envs)
    rng = np.random.default_rng(seed)

    obs, _ = envs.reset(seed=int(rng.integers(2**31)))
    comps = _draw(policy, k, rng)
    obs = np.array(obs)
    if obs.dtype == object or obs.dtype.kind not in "iuf":
        raise DataError(f"collect_vector: expected array observations, got dtype {obs.dtype}")
    running: list[list[tuple]] = [[] for _ in range(k)]
    finished: list[list[tuple]] = []
    skip = np.zeros(k, dtype=bool)  # NEXT_STEP: this sub-environment's next step is a reset
    # With n_episodes, the first n_episodes episodes *started* are each run to their end:
    # keeping the first ones to *finish* would favour short episodes.
    active = np.ones(k, dtype=bool)
    started = k
    if n_episodes is not None and n_episodes < k:
        active[n_episodes:] = False
        started = n_episodes
    recorded = 0

    def enough() -> bool:
        if n_episodes is not None:
            return len(finished) >= n_episodes
        return recorded >= limit

    while not enough():
        acting = np.flatnonzero(~skip & active)
        actions = np.zeros(k, dtype=np.int64)  # ignored where skip; anything valid elsewhere
        if acting.size:
            part = None if comps is None else comps[acting]
            actions[acting] = actor(obs[acting], rng, part)
        nxt, rew, term, trunc, info = envs.step(actions + offset)
        nxt = np.array(nxt)
        ended = np.zeros(k, dtype=bool)
        for i in range(k):
            if skip[i] or not active[i]:
                skip[i] = False
                continue
            done = bool(term[i] or trunc[i])
            final = nxt[i].copy()  # nxt is written below in DISABLED mode
            if done and mode == "SAME_STEP":
                final = np.asarray(info["final_obs"][i])
            running[i].append(
                (obs[i], int(actions[i]), final, bool(term[i]), bool(trunc[i]), float(rew[i]))
            )
            recorded += 1
            if done:
                finished.append(running[i])
                running[i] = []
                ended[i] = True
                if comps is not None:
                    comps[i] = policy.draw(1, rng)[0]
                if n_episodes is not None:
                    active[i] = started < n_episodes
                    started += int(active[i])
        if mode == "NEXT_STEP":
            skip = ended
        elif mode == "DISABLED":
            reset = np.asarray(term, dtype=bool) | np.asarray(trunc, dtype=bool)  # idle ones too
            if reset.any():
                fresh, _ = envs.reset(options={"reset_mask": reset})
                nxt[reset] = np.asarray(fresh)[reset]
        obs = nxt

    episodes = finished[:n_episodes] if n_episodes is not None else finished + running
    parts = [_to_transitions(ep) for ep in episodes if ep]
    data = concatenate(parts)
    return data if n_episodes is not None else data[:limit]


def _to_transitions(steps: list[tuple]) -> Transitions:
    o, a, nx, te, tr, r = zip(*steps, strict=True)
    starts = np.zeros(len(steps), dtype=bool)
    starts[0] = True
    return Transitions(
        observations=np.stack(o),
        actions=np.asarray(a, dtype=np.int64),
        next_observations=np.stack(nx).astype(np.asarray(o[0]).dtype, copy=False),
        terminations=np.asarray(te),
        truncations=np.asarray(tr),
        episode_starts=starts,
        rewards=np.asarray(r),
    )


def collect(
    env: Any,
    policy: Callable[[np.ndarray], np.ndarray] | str = "random",
    *,
    n_transitions: int | None = None,
    n_episodes: int | None = None,
    seed: int | np.random.Generator,
    reset_options: dict[str, Any] | None = None,
) -> Transitions:
    """Record transitions from a Gymnasium environment with a discrete action space.

    Parameters
    ----------
    env : gymnasium.Env or str
        An environment (or its id); termination and truncation are recorded as it
        reports them, so a time limit must come from the environment itself.
    policy : callable, policy object or "random"
        Any policy of :mod:`lstdmu.policies` (a :class:`~lstdmu.policies.MixturePolicy`
        draws one component per episode from the seeded generator), an object
        with ``sample(obs, rng)`` for a stochastic policy, ``"random"`` (uniform
        actions), or a plain callable written either for a batch of observations
        ``(m, *obs_shape) -> (m,)`` integer actions or for one Gymnasium
        observation ``obs -> int``. Which one is decided at the first step (see
        :class:`lstdmu.policies.Actor`): it is called on the batch, and if that
        does not return ``(m,)`` actions, on the first observation alone, and
        then so for the whole collection. A policy of this module whose
        observation shape, states or action count does not fit the environment
        is refused before any step; a wrong output (a float, a string, an
        out-of-range action, an array of the wrong length) is a ``DataError``
        naming the policy.
    n_transitions, n_episodes : int
        When to stop: exactly one of them. With ``n_transitions`` the last episode
        may be cut short (its last transition is then neither terminated nor
        truncated).
    seed : int or numpy.random.Generator
        Seeds the first ``reset`` and the random actions.
    reset_options : dict, optional
        Passed to every ``env.reset(options=...)``, e.g. ``{"low": -1.2, "high": 0.5}``
        for MountainCar's start positions: data that cover more of the state space.
        Not for vector environments (their autoreset takes no options).
    """
    import gymnasium as gym

    if isinstance(env, gym.vector.VectorEnv):  # episodes of every sub-environment, contiguous
        if reset_options is not None:
            raise DataError(
                "reset_options: expected a single environment (a vector env's autoreset "
                f"takes no options), got {type(env).__name__}"
            )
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
    check_fits(policy, env.observation_space, env.action_space)
    actor = Actor(policy, n_actions)
    rng = np.random.default_rng(seed)
    cols: dict[str, list] = {k: [] for k in FIELDS[:-1]}
    if reset_options is not None and not isinstance(reset_options, dict):
        raise DataError(f"reset_options: expected a dict, got {type(reset_options).__name__}")
    obs, _ = env.reset(seed=int(rng.integers(2**31)), options=reset_options)
    comp = _draw(policy, 1, rng)
    episodes, start = 0, True
    while True:
        if n_transitions is not None and len(cols["actions"]) >= n_transitions:
            break
        a = int(actor(np.asarray(obs)[None], rng, comp)[0])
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
            obs, _ = env.reset(options=reset_options)
            comp = _draw(policy, 1, rng)
        else:
            obs = nxt
    return Transitions(**{k: np.asarray(v) for k, v in cols.items()})
