"""Many rollouts at once on a batched simulator, and the Monte-Carlo feature expectation.

A batched simulator has ``reset_batch(n, rng) -> obs`` and
``step_batch(obs, actions, rng) -> (next_obs, rewards, terminated)`` on arrays;
both environments of lstdmu provide them (``gymnasium.make(id).unwrapped``).
Any other Gymnasium environment (single or vector) is run by
:func:`lstdmu.evaluate` (returns per episode) or :func:`lstdmu.collect`
(transitions). Policies act through :class:`lstdmu.policies.Actor`: any policy
object, ``sample``-able object or plain callable (of a batch or of one
observation) works.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._params import short_repr
from ..data import Transitions
from ..errors import DataError
from ..features.maps import FeatureMap, as_feature_map, known_n_features
from ..policies.base import Actor, GreedyBank, GreedyPolicy, greedy_actions

__all__ = [
    "MonteCarloEstimate",
    "RolloutBatch",
    "as_simulator",
    "montecarlo_mu",
    "montecarlo_mu_many",
    "rollout",
    "simulate",
]


def as_simulator(sim: Any) -> Any:
    """A batched simulator from itself, a Gymnasium env or an env id."""
    if isinstance(sim, str):
        import gymnasium as gym

        sim = gym.make(sim)
    inner = getattr(sim, "unwrapped", sim)
    for obj in (sim, inner):
        if callable(getattr(obj, "reset_batch", None)) and callable(
            getattr(obj, "step_batch", None)
        ):
            return obj
    raise DataError(
        f"simulator: expected an object with reset_batch(n, rng) and step_batch(obs, actions, rng) "
        f"(a batched lstdmu environment), got {type(sim).__name__}; to run a policy in any "
        "Gymnasium environment use lstdmu.evaluate (returns per episode) or lstdmu.collect "
        "(transitions)"
    )


def _actor(policy: Any, sim: Any) -> Actor:
    n_actions = getattr(getattr(sim, "action_space", None), "n", None)
    return Actor(policy, None if n_actions is None else int(n_actions))


@dataclass(frozen=True, eq=False)
class RolloutBatch:
    """Outcome of :func:`rollout`.

    Attributes
    ----------
    lengths : ndarray (n,) int
        Actions taken before termination or the horizon.
    terminated : ndarray (n,) bool
    returns : ndarray (n,)
        Discounted sum of the simulator's step rewards.
    feature_sums : ndarray (n, p) or None
        ``sum_{t<min(T,H)} gamma^t phi(s_t) + 1[terminated] gamma^T phi(s_T)``.
    """

    __repr__ = short_repr

    lengths: np.ndarray
    terminated: np.ndarray
    returns: np.ndarray
    feature_sums: np.ndarray | None


def rollout(
    simulator: Any,
    policy: Any,
    *,
    n_rollouts: int,
    horizon: int,
    seed: int | np.random.Generator,
    gamma: float = 1.0,
    phi: FeatureMap | None = None,
    start_observations: np.ndarray | None = None,
    groups: np.ndarray | None = None,
) -> RolloutBatch:
    """Run ``n_rollouts`` episodes of ``policy`` in lock-step (only live ones step).

    ``groups`` (n_rollouts,) gives each rollout's component of a policy bank
    (:class:`lstdmu.policies.GreedyBank`): many policies evaluated in one batch.
    ``seed``: an int or a ``numpy.random.Generator`` (used as is, so a caller's stream
    goes on).
    """
    rng = np.random.default_rng(seed)
    sim = as_simulator(simulator)
    n, horizon = int(n_rollouts), int(horizon)
    if n < 1 or horizon < 0:
        raise DataError(f"rollout: expected n_rollouts >= 1 and horizon >= 0, got {n}, {horizon}")
    if groups is not None:
        groups = np.asarray(groups)
        if groups.shape != (n,) or not callable(getattr(policy, "act_grouped", None)):
            raise DataError(
                f"rollout: groups needs a policy bank and shape ({n},), got "
                f"{type(policy).__name__} and shape {groups.shape}"
            )
    if start_observations is None:
        obs = sim.reset_batch(n, rng)
    else:
        starts = np.asarray(start_observations)
        obs = starts[rng.integers(len(starts), size=n)]
    actor = _actor(policy, sim)
    phi = None if phi is None else as_feature_map(phi)
    comps = policy.draw(n, rng) if callable(getattr(policy, "draw", None)) else groups
    # a greedy policy on the reward features' basis reuses them (one evaluation per step)
    shared = (
        phi is not None
        and isinstance(policy, GreedyPolicy | GreedyBank)
        and policy.psi_sa.base is phi
    )
    w_t = (
        policy.weights.reshape(policy.n_actions, -1).T if isinstance(policy, GreedyPolicy) else None
    )
    lengths = np.zeros(n, dtype=np.int64)
    terminated = np.zeros(n, dtype=bool)
    returns = np.zeros(n)
    sums = None
    # the live rollouts are kept compact: rows are dropped when they end, so no step
    # gathers or scatters over the whole batch
    idx = np.arange(n)
    o = obs
    g = comps
    ret = np.zeros(n)
    acc = None
    discount = 1.0
    for t in range(horizon):
        if idx.size == 0:
            break
        if phi is not None:
            f = phi(o)
            if acc is None:
                acc = np.zeros((len(o), f.shape[1]))
                sums = np.zeros((n, f.shape[1]))
            acc += discount * f
        if shared and w_t is not None:
            a = greedy_actions(f @ w_t)
        elif shared:
            a = policy.act_on_features(f, g)
        else:
            a = actor(o, rng, g)
        nxt, r, term = sim.step_batch(o, a, rng)
        ret += discount * np.asarray(r, dtype=np.float64)
        discount *= gamma
        term = np.asarray(term, dtype=bool)
        if term.any() or t == horizon - 1:
            done = term if t < horizon - 1 else np.ones_like(term)
            ended = idx[done]
            lengths[ended] = t + 1
            returns[ended] = ret[done]
            terminated[idx[term]] = True
            if acc is not None:
                if term.any():
                    acc[term] += discount * phi(nxt[term])
                sums[ended] = acc[done]
                acc = acc[~done]
            keep = ~done
            idx, o, ret = idx[keep], nxt[keep], ret[keep]
            g = None if g is None else g[keep]
        else:
            o = nxt
    if phi is not None and sums is None:
        sums = np.zeros((n, known_n_features(phi) or 0))
    return RolloutBatch(lengths, terminated, returns, sums)


@dataclass(frozen=True, eq=False)
class MonteCarloEstimate:
    """``mu(s0)`` by Monte Carlo: ``mean`` (p,), its ``standard_error`` (p,), ``n_rollouts``."""

    __repr__ = short_repr

    mean: np.ndarray
    standard_error: np.ndarray
    n_rollouts: int
    lengths: np.ndarray

    def at_start(self, start_observations: Any = None) -> np.ndarray:
        if start_observations is not None:
            raise DataError("a Monte-Carlo estimate is fixed to its start distribution")
        return self.mean


def montecarlo_mu(
    simulator: Any,
    policy: Any,
    phi: FeatureMap | Any,
    *,
    gamma: float,
    n_rollouts: int,
    horizon: int,
    seed: int | np.random.Generator,
    start_observations: np.ndarray | None = None,
) -> MonteCarloEstimate:
    """Abbeel & Ng's estimate ``mu_hat(s0) = 1/m sum_h sum_t gamma^t phi(s_t^(h))``.

    Rollouts start from the simulator's start distribution (or a sample of
    ``start_observations``) and stop at termination, the terminal state's
    features counted once, or after ``horizon`` actions.
    """
    if not 0.0 <= float(gamma) < 1.0:
        raise DataError(f"gamma: expected a discount in [0, 1), got {gamma}")
    rng = np.random.default_rng(seed)
    out = rollout(
        simulator,
        policy,
        n_rollouts=n_rollouts,
        horizon=horizon,
        seed=rng,
        gamma=gamma,
        phi=as_feature_map(phi),
        start_observations=start_observations,
    )
    sums = out.feature_sums
    se = sums.std(axis=0, ddof=1) / np.sqrt(len(sums)) if len(sums) > 1 else np.zeros(sums.shape[1])
    return MonteCarloEstimate(sums.mean(axis=0), se, len(sums), out.lengths)


def simulate(
    simulator: Any,
    policy: Any,
    *,
    n_episodes: int,
    horizon: int,
    seed: int | np.random.Generator,
    start_observations: np.ndarray | None = None,
) -> Transitions:
    """Record ``n_episodes`` episodes of at most ``horizon`` steps as ``Transitions``.

    Episodes run in lock-step on the batched simulator; the result is ordered
    episode by episode. An episode that reaches the horizon without terminating
    ends with ``truncated=True``. ``seed``: an int or a ``numpy.random.Generator``.
    """
    rng = np.random.default_rng(seed)
    sim = as_simulator(simulator)
    n, horizon = int(n_episodes), int(horizon)
    if n < 1 or horizon < 1:
        raise DataError(f"simulate: expected n_episodes >= 1 and horizon >= 1, got {n}, {horizon}")
    if start_observations is None:
        obs = sim.reset_batch(n, rng)
    else:
        starts = np.asarray(start_observations)
        obs = starts[rng.integers(len(starts), size=n)]
    actor = _actor(policy, sim)
    comps = policy.draw(n, rng) if callable(getattr(policy, "draw", None)) else None
    steps: list[tuple] = []
    live = np.arange(n)
    for t in range(horizon):
        if live.size == 0:
            break
        o = obs[live]
        a = actor(o, rng, None if comps is None else comps[live])
        nxt, r, term = sim.step_batch(o, a, rng)
        term = np.asarray(term, dtype=bool)
        trunc = ~term if t == horizon - 1 else np.zeros_like(term)
        steps.append((live, t, o, a, nxt, np.asarray(r, float), term, trunc))
        obs[live] = nxt
        live = live[~term]
    ep = np.concatenate([s[0] for s in steps])
    tt = np.concatenate([np.full(len(s[0]), s[1]) for s in steps])
    order = np.lexsort((tt, ep))
    cat = [np.concatenate([s[i] for s in steps])[order] for i in range(2, 8)]
    return Transitions(
        observations=cat[0],
        actions=cat[1],
        next_observations=cat[2],
        rewards=cat[3],
        terminations=cat[4],
        truncations=cat[5],
        episode_starts=tt[order] == 0,
    )


def montecarlo_mu_many(
    simulator: Any,
    policies: list[Any],
    phi: FeatureMap | Any,
    *,
    gamma: float,
    n_rollouts: int,
    horizon: int,
    seed: int | np.random.Generator,
) -> np.ndarray:
    """:func:`montecarlo_mu` of many policies, shape ``(len(policies), p)``.

    Greedy policies on the basis of ``phi`` are simulated together in one batch
    (a :class:`~lstdmu.policies.GreedyBank`); any other policy on its own.
    """
    rng = np.random.default_rng(seed)
    phi = as_feature_map(phi)
    banked = [
        i for i, p in enumerate(policies) if isinstance(p, GreedyPolicy) and p.psi_sa.base is phi
    ]
    if banked:  # one bank per state-action basis: keep those of the first
        sa = policies[banked[0]].psi_sa
        banked = [i for i in banked if policies[i].psi_sa is sa]
    out: list[np.ndarray | None] = [None] * len(policies)
    if banked:
        bank = GreedyBank([policies[i] for i in banked])
        groups = np.repeat(np.arange(len(banked)), int(n_rollouts))
        sums = rollout(
            simulator,
            bank,
            n_rollouts=len(groups),
            horizon=horizon,
            seed=rng,
            gamma=gamma,
            phi=phi,
            groups=groups,
        ).feature_sums
        means = sums.reshape(len(banked), int(n_rollouts), -1).mean(axis=1)
        for k, i in enumerate(banked):
            out[i] = means[k]
    for i, p in enumerate(policies):
        if out[i] is None:
            out[i] = montecarlo_mu(
                simulator, p, phi, gamma=gamma, n_rollouts=n_rollouts, horizon=horizon, seed=rng
            ).mean
    return np.stack(out) if out else np.zeros((0, known_n_features(phi) or 0))
